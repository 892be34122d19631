"""ARKit capture playback: Live Link Face CSVs generated here, in each spelling of the names, onto a
face's shape keys (values, frame timing, columns the face lacks, malformed files refused with
nothing changed, undo; run inside Blender)."""
import math

import bpy
import numpy as np
import pytest

from bl_helpers import *  # noqa: F401,F403

HEAD = ["HeadYaw", "HeadPitch", "HeadRoll"]
EYES = ["LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll"]


def arkit_names():
    return list(sub("native").get().ARKIT_NAMES)


def column_names(style):
    if style == "capitalised":
        return [n[0].upper() + n[1:] for n in arkit_names()]
    if style == "arkit":
        return arkit_names()
    # ICT-FaceKit's spelling: its 53 expressions (the halves for browInnerUp and cheekPuff).
    tsm = sub("native").get()
    return [s for n in arkit_names() for s in tsm.ict_sources(n)]


def curve_values(n_rows, k):
    """A distinct value per column and row, in [0, 1]."""
    return 0.5 + 0.4 * np.sin(0.3 * np.arange(n_rows)[:, None] + 0.7 * np.arange(k)[None, :])


def write_csv(path, names, rows=12, first="01:02:03:10", timecode=None, extra=()):
    values = curve_values(rows, len(names) + len(HEAD) + len(EYES))
    hh, mm, ss, ff = (int(x) for x in first.split(":"))
    lines = [",".join(["Timecode", "BlendShapeCount", *names, *HEAD, *EYES, *extra])]
    for r in range(rows):
        code = timecode(r) if timecode else f"{hh:02d}:{mm:02d}:{ss + (ff + r) // 60:02d}:{(ff + r) % 60:02d}.000"
        cells = [code, str(len(names))] + [f"{v:.6f}" for v in values[r]] + ["0"] * len(extra)
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return values


def exported_face(style="ARKIT"):
    face, cage = add_face()
    face.tsplinemm.key_names = style
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    return face


def fcurve_points(face, key):
    action = face.data.shape_keys.animation_data.action
    curve = action.fcurves.find(f'key_blocks["{key}"].value')
    co = np.empty(len(curve.keyframe_points) * 2, np.float32)
    curve.keyframe_points.foreach_get("co", co)
    return co.reshape(-1, 2)


@pytest.mark.parametrize("spelling", ["capitalised", "arkit", "ict"])
def test_a_capture_plays_back_on_the_keys_in_every_spelling(model, tmp_path, spelling):
    face = exported_face()
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_set(5)
    names = column_names(spelling)
    path = tmp_path / f"take_{spelling}.csv"
    values = write_csv(path, names)
    result = sub("capture").import_live_link_csv(face, str(path), capture_fps=60)
    # Rows at 60 fps onto a 24 fps scene, from the current frame.
    frames = 5 + np.arange(12) * 24 / 60
    assert result["frames"] == 12 and result["first_frame"] == 5
    assert result["last_frame"] == pytest.approx(frames[-1])
    column = {n: values[:, c] for c, n in enumerate(names)}
    key_of = {"capitalised": lambda k: k[0].upper() + k[1:], "arkit": lambda k: k,
              "ict": {"eyeBlinkLeft": "eyeBlink_L", "jawOpen": "jawOpen"}.get}[spelling]
    for key in ("eyeBlinkLeft", "jawOpen"):
        points = fcurve_points(face, key)
        np.testing.assert_allclose(points[:, 0], frames, atol=1e-4)
        np.testing.assert_allclose(points[:, 1], column[key_of(key)], atol=1e-5)
    # browInnerUp: one ARKit column, or the mean of ICT's two halves.
    brow = (column["browInnerUp_L"] + column["browInnerUp_R"]) / 2 if spelling == "ict" else \
        column[key_of("browInnerUp")]
    np.testing.assert_allclose(fcurve_points(face, "browInnerUp")[:, 1], brow, atol=1e-5)
    # The shapes the face lacks are reported, none silently dropped.
    # The eye rotations set the eyeLook keys (the eyeLook columns are superseded, and say so).
    driven = {c for cs in result["keys"].values() for c in cs} & set(names)
    gaze_keys = [k for k in result["keys"] if "eyeLook" in k]
    assert result["eyes"] == "rotation" and len(gaze_keys) == 5 and len(result["superseded"]) == 5
    assert all("eyeLook" in c or "EyeLook" in c for c in result["superseded"])
    assert set(result["missing"]) | driven | set(result["superseded"]) == set(names)
    assert not driven & set(result["missing"])
    assert ("TongueOut" if spelling == "capitalised" else "tongueOut") in result["missing"] or spelling == "ict"
    assert result["unknown"] == []
    # Played back: the key's value follows the capture between frames too.
    scene.frame_set(7)
    t = (7 - 5) * 60 / 24  # row 5
    assert face.data.shape_keys.key_blocks["jawOpen"].value == pytest.approx(column[key_of("jawOpen")][int(t)], abs=1e-5)
    # Eye rotations: keyframed custom properties; the head is left alone unless asked.
    eyes = face.animation_data.action.fcurves.find('["LeftEyeYaw"]')
    assert eyes is not None and len(eyes.keyframe_points) == 12
    assert face.animation_data.action.fcurves.find("rotation_euler", index=0) is None


def test_the_operator_reports_missing_columns_and_head_rotation_is_an_option(model, tmp_path):
    face = exported_face("ICT")
    path = tmp_path / "take.csv"
    write_csv(path, column_names("capitalised"), extra=("Mystery",))
    rotation = face.rotation_euler.copy()
    select_only(face)
    assert bpy.ops.tsplinemm.import_live_link(filepath=str(path), head_rotation=True, start_frame=1) == {"FINISHED"}
    # ICT-named keys: BrowInnerUp drives both halves.
    keys = face.data.shape_keys
    for half in ("browInnerUp_L", "browInnerUp_R"):
        assert keys.animation_data.action.fcurves.find(f'key_blocks["{half}"].value') is not None
    curves = [face.animation_data.action.fcurves.find("rotation_euler", index=i) for i in range(3)]
    assert all(c is not None and len(c.keyframe_points) == 12 for c in curves)
    bpy.context.scene.frame_set(1)
    yaw, pitch, roll = curve_values(12, 52 + 9)[0, 52:55]
    from mathutils import Matrix
    expected = rotation.to_matrix() @ Matrix.Rotation(yaw, 3, "Y") @ Matrix.Rotation(pitch, 3, "X") @ \
        Matrix.Rotation(roll, 3, "Z")
    np.testing.assert_allclose(np.array(face.rotation_euler.to_matrix()), np.array(expected), atol=1e-5)
    # What the face lacks is in the result (and the operator's warning).
    result = sub("capture").import_live_link_csv(face, str(path))
    assert "CheekPuff" in result["missing"] and "TongueOut" in result["missing"]
    assert result["unknown"] == ["Mystery"]


def gaze_of(points, rest):
    """(yaw, pitch) of an eyeball's front (+z) after the rigid motion rest -> points (Kabsch)."""
    u, _, vt = np.linalg.svd((rest - rest.mean(axis=0)).T @ (points - points.mean(axis=0)))
    rotation = vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))]) @ u.T
    g = rotation @ np.array([0.0, 0.0, 1.0])
    return np.arctan2(g[0], g[2]), np.arctan2(-g[1], np.hypot(g[0], g[2]))


def test_eye_rotations_turn_the_eyeballs_through_the_eye_look_keys(model, tmp_path):
    face = exported_face()
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 60, 1.0
    turns = sub("head").eye_look_turns(sub("model_cache").get_model(sub("model_cache").model_path_of(face)))
    # The model's eyeLook keys turn the eyeballs (ICT's own shapes move only the lids): the test
    # model has the left eye's four and eyeLookInRight.
    degrees = {k: np.degrees(max(abs(y), abs(p))) for k, (y, p) in turns.items()}
    assert sorted(turns) == ["eyeLookDownLeft", "eyeLookInLeft", "eyeLookInRight", "eyeLookOutLeft", "eyeLookUpLeft"]
    assert all(abs(d - 30) < 0.5 for k, d in degrees.items() if "In" in k or "Out" in k)
    assert abs(degrees["eyeLookUpLeft"] - 25) < 0.5 and abs(degrees["eyeLookDownLeft"] - 30) < 0.5
    # Both eyes: looking left and a little down, right and up, beyond the keys' range.
    yaw, pitch = np.array([0.0, 0.2, -0.3, 0.9]), np.array([0.0, 0.1, -0.15, 0.0])
    names = arkit_names()
    lines = [",".join(["Timecode", "BlendShapeCount", *names, *EYES])]
    for r in range(4):
        eyes = [yaw[r], pitch[r], 0.0, yaw[r], pitch[r], 0.0]
        lines.append(",".join([f"00:00:01:{r:02d}", "52", *["0.5"] * len(names), *(f"{v:.6f}" for v in eyes)]))
    path = tmp_path / "gaze.csv"
    path.write_text("\n".join(lines) + "\n")
    result = sub("capture").import_live_link_csv(face, str(path), capture_fps=60, start_frame=1)
    assert result["eyes"] == "rotation" and result["keys"]["eyeLookOutLeft"] == ["LeftEyeYaw", "LeftEyePitch"]
    out_left = fcurve_points(face, "eyeLookOutLeft")[:, 1]
    assert out_left[0] == 0 and 0.3 < out_left[1] < 0.45 and out_left[2] == 0 and out_left[3] == pytest.approx(1)
    assert fcurve_points(face, "eyeLookInRight")[1, 1] == pytest.approx(out_left[1], abs=1e-3)  # both 30°
    assert fcurve_points(face, "eyeLookInLeft")[2, 1] > 0 and fcurve_points(face, "eyeLookInLeft")[1, 1] == 0
    assert fcurve_points(face, "eyeLookUpLeft")[2, 1] > 0 and fcurve_points(face, "eyeLookUpLeft")[1, 1] == 0
    # The head's eyeballs, as evaluated at each row's frame, look where the capture says.
    head = face.tsplinemm.head
    parts = sub("model_cache").get_model(sub("model_cache").model_path_of(face)).head
    rest = key_coords(head, "Basis")
    limit = np.radians(30)
    # The left eye has every gaze key; the right eye only turns toward its nose (+x).
    expected = {"eyeball_left": (np.clip(yaw, -limit, limit), pitch),
                "eyeball_right": (np.clip(yaw, 0, limit), np.zeros(4))}
    for r in range(4):
        scene.frame_set(1 + r)
        points = evaluated_coords(head)
        for part, (yaws, pitches) in expected.items():
            ball = parts.part_of_vertex == 1 + parts.part_names.index(part)
            got_yaw, got_pitch = gaze_of(points[ball], rest[ball])
            assert got_yaw == pytest.approx(yaws[r], abs=0.01), (r, part)
            assert got_pitch == pytest.approx(pitches[r], abs=0.01), (r, part)


def with_cell(line, index, text):
    cells = line.split(",")
    cells[index] = text
    return ",".join(cells)


def malformed(tmp_path):
    names = column_names("capitalised")
    good = tmp_path / "good.csv"
    write_csv(good, names)
    lines = good.read_text().splitlines()
    cases = {
        "empty": ("", "is empty"),
        "blank lines only": ("\n\n  \n", "is empty"),
        "no Timecode": ("\n".join([lines[0].replace("Timecode", "Time")] + lines[1:]), "no Timecode column"),
        "header only": (lines[0] + "\n", "no rows of data"),
        "ragged": ("\n".join(lines[:3] + [lines[3].rsplit(",", 2)[0]] + lines[4:]), "line 4: 61 values for 63 columns"),
        "not a number": ("\n".join(lines[:2] + [lines[2].replace(",0.", ",zero.", 1)] + lines[3:]),
                         "line 3, column 'EyeBlinkLeft': 'zero."),
        "nan": ("\n".join(lines[:2] + [with_cell(lines[2], 5, "nan")] + lines[3:]),
                "line 3, column 'EyeLookOutLeft': 'nan' is not a number"),
        "bad timecode": ("\n".join(lines[:5] + ["1:2:3" + lines[5][lines[5].index(","):]] + lines[6:]),
                         "line 6: timecode '1:2:3' is not"),
        "frame past the rate": ("\n".join(lines[:2] + ["00:00:00:75" + lines[2][lines[2].index(","):]] + lines[3:]),
                                "frame 75 of a 60 fps capture"),
        "backwards": ("\n".join(lines[:3] + ["00:00:00:00" + lines[3][lines[3].index(","):]] + lines[4:]),
                      "before the row above it"),
        "repeated column": ("\n".join([lines[0].replace("JawOpen", "EyeBlinkLeft")] + lines[1:]),
                            "column 'EyeBlinkLeft' appears twice"),
        "another face": ("Timecode,Foo,Bar\n00:00:00:01,1,2\n", "names a shape key of"),
    }
    return cases


def test_a_malformed_file_is_refused_with_one_line_and_nothing_changed(model, tmp_path):
    face = exported_face()
    select_only(face)
    before = keys_state(face)
    actions = set(bpy.data.actions.keys())
    for label, (text, message) in malformed(tmp_path).items():
        path = tmp_path / f"{label.replace(' ', '_')}.csv"
        path.write_text(text)
        with pytest.raises(RuntimeError) as error:
            bpy.ops.tsplinemm.import_live_link(filepath=str(path), head_rotation=True)
        assert message in str(error.value), label
        assert len(str(error.value).strip().splitlines()) == 1, label
        assert face.data.shape_keys.animation_data is None and face.animation_data is None, label
        assert keys_state(face) == before and set(bpy.data.actions.keys()) == actions, label
        assert "LeftEyeYaw" not in face.keys(), label
    # Not text, not there, a folder.
    binary = tmp_path / "take.bin"
    binary.write_bytes(bytes(range(256)) * 4)
    for path, message in ((binary, "cannot read"), (tmp_path / "none.csv", "cannot read"), (tmp_path, "cannot read")):
        with pytest.raises(RuntimeError, match=message):
            bpy.ops.tsplinemm.import_live_link(filepath=str(path))
        assert face.data.shape_keys.animation_data is None and keys_state(face) == before
    # A face without keys: no key is made.
    bare, _ = add_face()
    good = tmp_path / "good.csv"
    with pytest.raises(sub("capture").CaptureError, match="no shape keys: press Export Shape Keys"):
        sub("capture").import_live_link_csv(bare, str(good))
    assert bare.data.shape_keys is None and bare.animation_data is None


def test_one_undo_reverts_an_import(model, tmp_path):
    face = exported_face()
    path = tmp_path / "take.csv"
    write_csv(path, column_names("arkit"))
    select_only(face)
    bpy.ops.ed.undo_push(message="before capture")
    assert bpy.ops.tsplinemm.import_live_link("EXEC_DEFAULT", True, filepath=str(path)) == {"FINISHED"}
    name = face.name
    assert bpy.data.objects[name].data.shape_keys.animation_data.action is not None
    bpy.ops.ed.undo()
    face = bpy.data.objects[name]
    keys = face.data.shape_keys
    assert keys.animation_data is None or keys.animation_data.action is None
    assert "LeftEyeYaw" not in face.keys()


def test_existing_keyframes_outside_the_capture_stay(model, tmp_path):
    face = exported_face()
    block = face.data.shape_keys.key_blocks["jawOpen"]
    for frame, value in ((1, 0.2), (100, 0.9)):
        block.value = value
        block.keyframe_insert("value", frame=frame)
    path = tmp_path / "take.csv"
    values = write_csv(path, column_names("arkit"), rows=6)
    sub("capture").import_live_link_csv(face, str(path), start_frame=10)
    points = fcurve_points(face, "jawOpen")
    assert points[0].tolist() == [1.0, pytest.approx(0.2)] and points[-1].tolist() == [100.0, pytest.approx(0.9)]
    assert len(points) == 2 + 6
    assert math.isclose(points[1][0], 10.0)
