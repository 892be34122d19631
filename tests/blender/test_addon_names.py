"""The expression keys' naming styles (ARKit by default, ICT-FaceKit, capitalised): names, the
combined browInnerUp, renaming in place with keyframes kept, refusals that change nothing, and
files whose keys carry ICT names (run inside Blender)."""
import bpy
import numpy as np
import pytest

from bl_helpers import *  # noqa: F401,F403


def modes_of(model):
    return np.asarray(model.expression_basis).T.reshape(len(model.expression_names), -1, 3)


def exported(model):
    face, cage, alpha, beta = posed_face(model, seed=7)
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    return face, cage


def names(face):
    return [k.name for k in face.data.shape_keys.key_blocks]


def offset(model, face, key):
    return key_coords(face, key) - key_coords(face, "Basis")


def mode_offset(model, *ict):
    modes = modes_of(model)
    return sum(model.evaluate(modes[list(model.expression_names).index(n)]) -
               model.evaluate(np.zeros_like(modes[0])) for n in ict)


def keyframes(face, key):
    action = face.data.shape_keys.animation_data.action
    curve = action.fcurves.find(f'key_blocks["{key}"].value')
    assert curve is not None, f"no keyframes on {key}"
    return [tuple(p.co) for p in curve.keyframe_points]


def animate(face, key, values):
    block = face.data.shape_keys.key_blocks[key]
    for frame, value in values:
        block.value = value
        block.keyframe_insert("value", frame=frame)


def test_keys_carry_arkit_names_by_default(model):
    face, cage = exported(model)
    assert face.tsplinemm.key_names == "ARKIT"
    assert names(face) == ["Basis", "Scan", "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft",
                           "eyeLookUpLeft", "eyeBlinkRight", "eyeLookInRight", "jawOpen", "mouthSmileLeft",
                           "mouthSmileRight", "browInnerUp"]  # Apple's order
    # browInnerUp moves both ICT halves at once; the others one mode each.
    np.testing.assert_allclose(offset(model, face, "browInnerUp"),
                               mode_offset(model, "browInnerUp_L", "browInnerUp_R"), atol=2e-4)
    np.testing.assert_allclose(offset(model, face, "eyeBlinkLeft"), mode_offset(model, "eyeBlink_L"), atol=2e-4)
    # The β sliders say the same names.
    labels = sub("key_names").labels(tuple(c.name for c in face.tsplinemm.expression), "ARKIT")
    by_mode = dict(zip(model.expression_names, labels))
    assert by_mode["eyeBlink_L"] == "eyeBlinkLeft" and by_mode["browInnerUp_R"] == "browInnerUp (right half)"
    assert by_mode["jawOpen"] == "jawOpen"


def test_changing_the_style_renames_in_place_with_keyframes(model):
    face, cage = exported(model)
    pg = face.tsplinemm
    animate(face, "eyeBlinkLeft", [(1, 0.0), (5, 1.0), (9, 0.0)])
    animate(face, "browInnerUp", [(2, 0.0), (6, 0.7)])
    own = face.shape_key_add(name="mySculpt", from_mix=False)
    pg.key_names = "ICT"
    assert names(face) == ["Basis", "Scan", "eyeBlink_L", "eyeLookDown_L", "eyeLookIn_L", "eyeLookOut_L",
                           "eyeLookUp_L", "eyeBlink_R", "eyeLookIn_R", "jawOpen", "mouthSmile_L",
                           "mouthSmile_R", "browInnerUp_L", "mySculpt", "browInnerUp_R"]
    assert keyframes(face, "eyeBlink_L") == [(1, 0.0), (5, 1.0), (9, 0.0)]
    # One ARKit key -> both halves, both with its animation and each with its own mode.
    assert keyframes(face, "browInnerUp_L") == keyframes(face, "browInnerUp_R") == [(2, 0.0), (6, pytest.approx(0.7))]
    np.testing.assert_allclose(offset(model, face, "browInnerUp_L"), mode_offset(model, "browInnerUp_L"), atol=2e-4)
    np.testing.assert_allclose(offset(model, face, "browInnerUp_R"), mode_offset(model, "browInnerUp_R"), atol=2e-4)
    assert "mySculpt" in names(face) and "mySculpt" not in [m.name for m in pg.managed_keys]
    # The keys still follow the face under their new names.
    P = coords(cage)
    P[200] += (0.0, 0.3, 0.0)
    sub("mesh_data").set_coords(cage.data, P)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(coords(cage)), atol=2e-4)
    assert not any(m.edited for m in pg.managed_keys)
    # And back: the halves (animated alike) make one browInnerUp again.
    pg.key_names = "CAPITALISED"
    assert names(face)[:13] == ["Basis", "Scan", "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft",
                                "EyeLookOutLeft", "EyeLookUpLeft", "EyeBlinkRight", "EyeLookInRight", "JawOpen",
                                "MouthSmileLeft", "MouthSmileRight", "BrowInnerUp"]
    assert keyframes(face, "BrowInnerUp") == [(2, 0.0), (6, pytest.approx(0.7))]
    np.testing.assert_allclose(offset(model, face, "BrowInnerUp"),
                               mode_offset(model, "browInnerUp_L", "browInnerUp_R"), atol=2e-4)
    pg.key_names = "ARKIT"
    assert keyframes(face, "eyeBlinkLeft") == [(1, 0.0), (5, 1.0), (9, 0.0)]
    assert len(face.data.shape_keys.animation_data.action.fcurves) == 2


def test_a_rename_that_would_lose_animation_or_a_key_is_refused(model):
    face, cage = exported(model)
    pg = face.tsplinemm
    pg.key_names = "ICT"
    animate(face, "browInnerUp_L", [(1, 0.0), (4, 1.0)])
    animate(face, "browInnerUp_R", [(1, 0.0), (8, 1.0)])
    before = keys_state(face)
    pg.key_names = "ARKIT"
    assert pg.key_names == "ICT"  # went back
    assert "animated differently" in pg.shape_key_notice and "browInnerUp" in pg.shape_key_notice
    assert keys_state(face) == before
    # A key of the user's named like a key of the style: refused too.
    fcurves = face.data.shape_keys.animation_data.action.fcurves
    for half in ("browInnerUp_L", "browInnerUp_R"):
        fcurves.remove(fcurves.find(f'key_blocks["{half}"].value'))
    face.shape_key_add(name="eyeBlinkLeft", from_mix=False)
    before = keys_state(face)
    pg.key_names = "ARKIT"
    assert pg.key_names == "ICT" and "'eyeBlinkLeft'" in pg.shape_key_notice
    assert keys_state(face) == before


def test_a_key_edited_by_hand_keeps_its_name(model):
    face, cage = exported(model)
    pg = face.tsplinemm
    edited = key_coords(face, "eyeBlinkLeft")
    edited[100:150] += (0.0, 0.0, 0.4)
    face.data.shape_keys.key_blocks["eyeBlinkLeft"].data.foreach_set("co", edited.astype(np.float32).ravel())
    bpy.context.view_layer.update()
    sub("face_sync").sync(face, force=True)
    assert pg.managed_keys["eyeBlinkLeft"].edited
    pg.key_names = "ICT"
    np.testing.assert_array_equal(key_coords(face, "eyeBlinkLeft"), edited.astype(np.float32))  # untouched
    assert "eyeBlinkLeft" not in [m.name for m in pg.managed_keys]  # the user's key now
    np.testing.assert_allclose(offset(model, face, "eyeBlink_L"), mode_offset(model, "eyeBlink_L"), atol=2e-4)
    assert not pg.managed_keys["eyeBlink_L"].edited


def test_a_file_with_ict_named_keys_keeps_working(model, tmp_path):
    face, cage = exported(model)
    pg = face.tsplinemm
    pg.key_names = "ICT"
    pg.property_unset("key_names")  # as an older add-on saved it: no style, ICT-named keys
    assert pg.key_names == "ARKIT" and "eyeBlink_L" in names(face)
    path, name = str(tmp_path / "old_keys.blend"), face.name
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    face = bpy.data.objects[name]
    cage = face.tsplinemm.cage
    assert face.tsplinemm.key_names == "ICT"  # the style of its keys, nothing renamed
    assert "eyeBlink_L" in names(face) and "eyeBlinkLeft" not in names(face)
    P = coords(cage)
    P[321] += (0.2, 0.0, 0.0)
    sub("mesh_data").set_coords(cage.data, P)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(offset(model, face, "eyeBlink_L"), mode_offset(model, "eyeBlink_L"), atol=2e-4)
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(coords(cage)), atol=2e-4)
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    assert "eyeBlink_L" in names(face)
    face.tsplinemm.key_names = "ARKIT"
    assert "eyeBlinkLeft" in names(face) and "eyeBlink_L" not in names(face)


def test_the_panel_offers_the_style_and_the_sliders_say_its_names(model):
    face, cage = exported(model)
    select_only(face)
    log = draw(bpy.types.TSPLINEMM_PT_export)
    assert ("prop", "key_names") in log and ("operator", "tsplinemm.import_live_link") in log
    pg = face.tsplinemm
    i = [c.name for c in pg.expression].index("eyeBlink_L")

    def slider_label(style):
        pg.key_names = style
        rec = []
        bpy.types.TSPLINEMM_UL_coefficients.draw_item(None, bpy.context, RecordingLayout(rec), pg, pg.expression[i],
                                                      0, pg, "expression_index", i)
        return [text for kind, text in rec if kind == "label"]

    assert slider_label("ARKIT") == ["eyeBlinkLeft"]
    assert slider_label("CAPITALISED") == ["EyeBlinkLeft"]
    assert slider_label("ICT") == ["eyeBlink_L"]
    # The import menu offers the capture.
    assert sub("operators").draw_import_menu in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()


def test_one_undo_reverts_a_style_change(model):
    face, cage = exported(model)
    animate(face, "browInnerUp", [(1, 0.0), (3, 0.5)])
    def shapes(obj):  # names, coordinates, relative keys (values come from the keyframes)
        return [(n, co, rel) for n, co, _, rel, _ in keys_state(obj)]

    name, before = face.name, shapes(face)
    bpy.ops.ed.undo_push(message="ARKit names")
    face.tsplinemm.key_names = "ICT"
    bpy.ops.ed.undo_push(message="ICT names")  # what the UI pushes after a property change
    assert "browInnerUp_R" in names(face)
    bpy.ops.ed.undo()
    face = bpy.data.objects[name]
    assert face.tsplinemm.key_names == "ARKIT" and shapes(face) == before
    assert keyframes(face, "browInnerUp") == [(1, 0.0), (3, 0.5)]
