"""Shape keys on the face's surface: how they follow cage edits, sliders and fits, and that keys
edited by hand or made by the user are never silently changed (run inside Blender)."""
import bpy
import numpy as np
import pytest

from bl_helpers import *  # noqa: F401,F403


def modes_of(model):
    return np.asarray(model.expression_basis).T.reshape(len(model.expression_names), -1, 3)


def exported_face(model, parts=False):
    face, cage = add_face()
    rng = np.random.default_rng(3)
    n_id, n_ex = len(model.identity_names), len(model.expression_names)
    alpha, beta = rng.normal(size=(n_id, 9)) * 0.5, rng.uniform(0, 0.4, size=(n_ex, 9))
    sub("face_actions").set_coefficients(face, alpha, beta)
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys(parts=parts) == {"FINISHED"}
    return face, cage, alpha, beta


def move_cage(cage, index, offset):
    P = coords(cage)
    P[index] += offset
    sub("mesh_data").set_coords(cage.data, P)
    bpy.context.view_layer.update()
    return P


def neutral_of(model, cage_points, alpha, beta):
    """Neutral control points of a cage without expression detail: cage - expression part."""
    zero = np.zeros_like(beta)
    return cage_points - (np.asarray(model.control_points_for_units(alpha, beta)) -
                          np.asarray(model.control_points_for_units(alpha, zero)))


def test_keys_follow_cage_edits_and_sliders(model):
    face, cage, alpha, beta = exported_face(model)
    modes = modes_of(model)
    # A cage edit counts as identity: Basis, Scan and every expression key move with it.
    P = move_cage(cage, 300, (0.4, -0.3, 0.5))
    neutral = neutral_of(model, P, alpha, beta)
    np.testing.assert_allclose(key_coords(face, "Basis"), model.evaluate(neutral), atol=2e-4)
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(P), atol=2e-4)
    for name, indices in expression_key_modes(model):
        np.testing.assert_allclose(key_coords(face, name), model.evaluate(neutral + modes[indices].sum(0)), atol=2e-4)
    assert not sub("face_sync").keys_pending(face)
    # An expression slider moves Scan only; the Basis (identity) stays.
    basis_before = key_coords(face, "Basis")
    jaw = list(model.expression_names).index("jawOpen")
    face.tsplinemm.expression[jaw].value += 0.7  # the slider starts at the mode's mean over the units
    beta2 = beta.copy()
    beta2[jaw] += 0.7
    np.testing.assert_allclose(key_coords(face, "Basis"), basis_before, atol=1e-5)  # float32 cage round-off
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(coords(cage)), atol=2e-4)
    np.testing.assert_allclose(key_coords(face, "Scan") - key_coords(face, "Basis"),
                               model.evaluate(coords(cage)) - model.evaluate(neutral), atol=2e-4)
    # An identity slider moves the Basis and every key with it.
    face.tsplinemm.identity[0].value += 1.0
    alpha2 = alpha.copy()
    alpha2[0] += 1.0
    neutral2 = neutral_of(model, coords(cage), alpha2, beta2)
    assert np.abs(key_coords(face, "Basis") - basis_before).max() > 1e-3
    np.testing.assert_allclose(key_coords(face, "Basis"), model.evaluate(neutral2), atol=3e-4)
    np.testing.assert_allclose(key_coords(face, "eyeBlinkLeft") - key_coords(face, "Basis"),
                               model.evaluate(modes[list(model.expression_names).index("eyeBlink_L")]), atol=2e-4)
    # What is shown (Scan at 1) is the face as the cage says.
    np.testing.assert_allclose(evaluated_coords(face), model.evaluate(coords(cage)), atol=3e-4)


def test_own_keys_keep_their_offsets(model):
    face, cage, alpha, beta = exported_face(model)
    own = face.shape_key_add(name="mySculpt", from_mix=False)
    offset = np.zeros((len(face.data.vertices), 3))
    offset[100:200] = (0.0, 0.0, 0.3)
    own.data.foreach_set("co", (key_coords(face, "Basis") + offset).astype(np.float32).ravel())
    move_cage(cage, 50, (0.0, 1.0, 0.0))
    face.tsplinemm.identity[1].value = -0.8
    np.testing.assert_allclose(key_coords(face, "mySculpt") - key_coords(face, "Basis"), offset, atol=2e-5)
    assert "mySculpt" not in [m.name for m in face.tsplinemm.managed_keys]
    # A re-export keeps it too.
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    np.testing.assert_allclose(key_coords(face, "mySculpt") - key_coords(face, "Basis"), offset, atol=2e-5)
    # Own keys made before the first export: the reference becomes the Basis, offsets kept.
    face2, cage2 = add_face()
    face2.shape_key_add(name="Key 0", from_mix=False)
    mine = face2.shape_key_add(name="myPose", from_mix=False)
    mine.data.foreach_set("co", (coords(face2) + 0.25).astype(np.float32).ravel())
    move_cage(cage2, 10, (0.2, 0.0, 0.0))  # without derived keys the reference follows the cage
    np.testing.assert_allclose(key_coords(face2, "myPose") - key_coords(face2, "Key 0"), 0.25, atol=2e-5)
    select_only(face2)
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    names = [k.name for k in face2.data.shape_keys.key_blocks]
    assert names[0] == "Basis" and "myPose" in names and "Scan" in names
    np.testing.assert_allclose(key_coords(face2, "myPose") - key_coords(face2, "Basis"), 0.25, atol=2e-5)


def test_a_key_edited_by_hand_is_never_overwritten(model):
    face, cage, alpha, beta = exported_face(model)
    before_basis = key_coords(face, "Basis")
    edited = key_coords(face, "jawOpen")
    edited[2000:2100] += (0.0, -0.5, 0.0)
    face.data.shape_keys.key_blocks["jawOpen"].data.foreach_set("co", edited.astype(np.float32).ravel())
    move_cage(cage, 700, (0.0, 0.0, 0.8))
    # Not re-derived: it keeps the user's shape relative to the (moved) Basis.
    np.testing.assert_allclose(key_coords(face, "jawOpen") - key_coords(face, "Basis"), edited - before_basis, atol=2e-5)
    item = face.tsplinemm.managed_keys["jawOpen"]
    assert item.edited and "jawOpen" in face.tsplinemm.shape_key_notice
    # The other keys still follow.
    modes = modes_of(model)
    i = list(model.expression_names).index("mouthSmile_L")
    np.testing.assert_allclose(key_coords(face, "mouthSmileLeft") - key_coords(face, "Basis"),
                               model.evaluate(modes[i]), atol=2e-4)
    # Export refuses to overwrite it unless asked.
    select_only(face)
    with pytest.raises(RuntimeError, match="edited by hand.*jawOpen"):
        bpy.ops.tsplinemm.export_shape_keys()
    np.testing.assert_allclose(key_coords(face, "jawOpen") - key_coords(face, "Basis"), edited - before_basis, atol=2e-5)
    assert bpy.ops.tsplinemm.export_shape_keys(overwrite_edited=True) == {"FINISHED"}
    j = list(model.expression_names).index("jawOpen")
    np.testing.assert_allclose(key_coords(face, "jawOpen") - key_coords(face, "Basis"), model.evaluate(modes[j]), atol=2e-4)
    assert not face.tsplinemm.managed_keys["jawOpen"].edited


def test_a_hand_edited_basis_freezes_the_keys(model):
    face, cage, alpha, beta = exported_face(model)
    basis = key_coords(face, "Basis")
    basis[10] += (0.0, 0.0, 1.0)
    face.data.shape_keys.key_blocks["Basis"].data.foreach_set("co", basis.astype(np.float32).ravel())
    before = keys_state(face)
    move_cage(cage, 20, (0.5, 0.0, 0.0))
    assert keys_state(face) == before  # nothing rewritten
    assert not face.tsplinemm.shape_keys_live and "Basis" in face.tsplinemm.shape_key_notice
    face.tsplinemm.identity[0].value = 1.0  # a slider does not touch them either
    assert keys_state(face) == before
    # Turning it back on does not overwrite the edited Basis either.
    face.tsplinemm.shape_keys_live = True
    assert keys_state(face) == before and not face.tsplinemm.shape_keys_live
    select_only(face)
    with pytest.raises(RuntimeError, match="edited by hand.*Basis"):
        bpy.ops.tsplinemm.export_shape_keys()
    assert bpy.ops.tsplinemm.export_shape_keys(overwrite_edited=True) == {"FINISHED"}
    assert face.tsplinemm.shape_keys_live
    move_cage(cage, 20, (0.5, 0.0, 0.0))
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(coords(cage)), atol=2e-4)


def test_keys_can_be_switched_off_and_on(model):
    face, cage, alpha, beta = exported_face(model)
    face.tsplinemm.shape_keys_live = False
    before = keys_state(face)
    P = move_cage(cage, 5, (0.0, 0.3, 0.0))
    assert keys_state(face) == before
    face.tsplinemm.shape_keys_live = True  # catches up at once
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(P), atol=2e-4)
    assert face.tsplinemm.shape_key_notice == ""


def test_identity_and_expression_parts(model):
    face, cage, alpha, beta = exported_face(model, parts=True)
    keys = face.data.shape_keys.key_blocks
    assert [k.name for k in keys][-3:] == ["Mean", "Identity", "Expression"]
    assert keys["Mean"].relative_key.name == "Basis"
    assert keys["Identity"].relative_key.name == "Mean" and keys["Expression"].relative_key.name == "Mean"
    mean = model.evaluate(model.mean)
    neutral = model.evaluate(np.asarray(model.control_points_for_units(alpha, np.zeros_like(beta))))
    current = model.evaluate(coords(cage))
    np.testing.assert_allclose(key_coords(face, "Mean"), mean, atol=2e-4)
    # Offsets: exactly the identity-only and the expression-only parts.
    np.testing.assert_allclose(key_coords(face, "Identity") - key_coords(face, "Mean"), neutral - mean, atol=2e-4)
    np.testing.assert_allclose(key_coords(face, "Expression") - key_coords(face, "Mean"), current - neutral, atol=2e-4)
    # Mean + Identity + Expression at 1 (Scan at 0) rebuild the face; without Identity it is the
    # expression on the mean face.
    keys["Scan"].value = 0.0
    for name in ("Mean", "Identity", "Expression"):
        keys[name].value = 1.0
    np.testing.assert_allclose(evaluated_coords(face), current, atol=5e-4)
    keys["Identity"].value = 0.0
    np.testing.assert_allclose(evaluated_coords(face), mean + (current - neutral), atol=5e-4)
    # They follow edits too, and a re-export without parts removes them.
    face.tsplinemm.expression[0].value += 0.5
    np.testing.assert_allclose(key_coords(face, "Expression") - key_coords(face, "Mean"),
                               model.evaluate(coords(cage)) - neutral, atol=3e-4)
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys(parts=False) == {"FINISHED"}
    assert not {"Mean", "Identity", "Expression"} & {k.name for k in face.data.shape_keys.key_blocks}


def test_export_refuses_a_clash_with_a_users_key(model):
    face, cage = add_face()
    face.shape_key_add(name="Basis", from_mix=False)
    face.shape_key_add(name="jawOpen", from_mix=False)  # e.g. imported from another tool
    before = keys_state(face)
    select_only(face)
    with pytest.raises(RuntimeError, match="did not make.*jawOpen"):
        bpy.ops.tsplinemm.export_shape_keys()
    assert keys_state(face) == before and len(face.tsplinemm.managed_keys) == 0


def test_remove_derived_keys(model):
    face, cage, alpha, beta = exported_face(model)
    select_only(face)
    assert bpy.ops.tsplinemm.remove_shape_keys() == {"FINISHED"}
    assert face.data.shape_keys is None and len(face.tsplinemm.managed_keys) == 0
    np.testing.assert_allclose(coords(face), model.evaluate(coords(cage)), atol=2e-4)  # the face as it is
    assert not bpy.ops.tsplinemm.remove_shape_keys.poll()
    # With a key of the user's: it and the Basis stay, derived ones go.
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    face.shape_key_add(name="mine", from_mix=False)
    assert bpy.ops.tsplinemm.remove_shape_keys() == {"FINISHED"}
    assert [k.name for k in face.data.shape_keys.key_blocks] == ["Basis", "mine"]
    move_cage(cage, 3, (0.1, 0.1, 0.1))  # surface follows the cage again
    np.testing.assert_allclose(key_coords(face, "Basis"), model.evaluate(coords(cage)), atol=2e-4)


def test_deferred_keys_catch_up_and_are_flushed_before_saving(model, tmp_path):
    """The UI path: during live edits only Basis and Scan follow; the rest catches up when the
    edits pause, and always before the file is saved."""
    face_sync = sub("face_sync")
    face, cage, alpha, beta = exported_face(model)
    jaw_before = key_coords(face, "jawOpen")
    P = coords(cage)
    P[400] += (0.0, 0.0, 0.6)
    sub("mesh_data").set_coords(cage.data, P)
    assert face_sync.sync(face, full_keys=False)
    neutral = neutral_of(model, P, alpha, beta)
    np.testing.assert_allclose(key_coords(face, "Basis"), model.evaluate(neutral), atol=2e-4)
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(P), atol=2e-4)
    np.testing.assert_array_equal(key_coords(face, "jawOpen"), jaw_before)  # not yet
    assert face_sync.keys_pending(face)
    path = str(tmp_path / "pending.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, copy=True)  # save_pre brings every key up to date
    assert not face_sync.keys_pending(face)
    j = list(model.expression_names).index("jawOpen")
    np.testing.assert_allclose(key_coords(face, "jawOpen"), model.evaluate(neutral + modes_of(model)[j]), atol=2e-4)
    assert not any(m.edited for m in face.tsplinemm.managed_keys)


def test_fit_re_derives_the_keys(tsm, model, scan_data):
    face, cage = add_face()
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    scan = scan_object(scan_data)
    place_clicked_landmarks(face, scan_data)
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.fit_scan(method="tsmm-su") == {"FINISHED"}
    assert [k.name for k in face.data.shape_keys.key_blocks] == ["Basis", "Scan", *expression_keys(model)]
    assert not any(m.edited for m in face.tsplinemm.managed_keys) and face.tsplinemm.shape_keys_live
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(coords(cage)), atol=2e-4)
    neutral = sub("face_data").neutral_control_points(face, *sub("face_data").check_face(face))
    np.testing.assert_allclose(key_coords(face, "Basis"), model.evaluate(neutral), atol=2e-4)
    # What is shown is the fitted face (Scan at 1), not the neutral Basis.
    np.testing.assert_allclose(evaluated_coords(face), model.evaluate(coords(cage)), atol=3e-4)
    assert np.abs(key_coords(face, "Scan") - key_coords(face, "Basis")).max() > 1e-3
