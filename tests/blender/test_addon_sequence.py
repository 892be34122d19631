"""Fit Sequence: the frames of one person (a folder of generated scans with landmarks beside them)
fitted natively with one identity; the face takes the shared neutral and its keys one keyframe
per frame from the frames' weights; bad input, a cancelled fit and undo leave the scene as it was
(run inside Blender)."""
import bpy
import numpy as np
import pytest

from bl_helpers import *  # noqa: F401,F403

FRAMES = 3


@pytest.fixture(scope="module")
def frames_dir(tsm, facekit, tmp_path_factory):
    """FRAMES re-triangulated, posed frames of one person (synthetic.sequence), PLY scans named in
    time order with <name>_landmarks.txt beside each."""
    folder = tmp_path_factory.mktemp("sequence")
    for k, f in enumerate(syn.sequence(facekit, 5, frames=FRAMES)):
        tsm.write_ply(str(folder / f"f{k}.ply"), tsm.Mesh(f["vertices"], f["faces"]))
        tsm.write_landmarks(str(folder / f"f{k}_landmarks.txt"), f["landmark_indices"], f["landmark_positions"])
    return folder


def scene_state(face):
    scene = bpy.context.scene
    return (fingerprint(face), keys_state(face), face.data.shape_keys is not None and
            face.data.shape_keys.animation_data is not None, face.animation_data is not None and
            face.animation_data.action is not None, scene.frame_start, scene.frame_end)


def test_fit_sequence_keys_every_frame_with_the_native_weights(tsm, model, frames_dir):
    face, cage = add_face()
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start, scene.frame_end = 5, 250
    name, before = face.name, scene_state(face)
    bpy.ops.ed.undo_push(message="before the sequence")
    assert bpy.ops.tsplinemm.fit_sequence("EXEC_DEFAULT", True, filepath=str(frames_dir)) == {"FINISHED"}
    face = bpy.data.objects[name]
    # The native fit of the same frames with the same options.
    seq = sub("sequence_fit")
    frames, cuts = seq.read_frames(str(frames_dir))
    entry, cage = sub("face_data").check_face(face)
    truth = seq.run_fit_sequence(entry.fitter, seq.fit_arguments(frames, cuts, "tsmm-ref", 0.1))
    # The face is the shared neutral in frame 0's pose.
    assert np.allclose(np.array(face.matrix_world), truth["frames"][0]["model_to_scan"], atol=1e-5)
    assert np.allclose(sub("face_data").read_cage(cage, entry.n)[0], truth["identity_control_points"], atol=1e-5)
    alpha, beta = sub("face_data").coefficients(face)
    assert np.allclose(alpha, truth["identity"], atol=1e-5) and not beta.any()
    # One keyframe per frame on every key the model's expressions make, the sequence's weights.
    action = face.data.shape_keys.animation_data.action
    keyed = 0
    for key in face.data.shape_keys.key_blocks:
        weights = [f["expressions"].get(key.name) for f in truth["frames"]]
        if weights[0] is None:
            continue
        curve = action.fcurves.find(f'key_blocks["{key.name}"].value')
        co = np.empty(len(curve.keyframe_points) * 2, np.float32)
        curve.keyframe_points.foreach_get("co", co)
        co = co.reshape(-1, 2)
        assert np.array_equal(co[:, 0], [5, 6, 7]) and np.allclose(co[:, 1], weights, atol=1e-6), key.name
        keyed += 1
    assert keyed >= 4 and max(max(f["expressions"].values()) for f in truth["frames"]) > 0.2
    assert (scene.frame_start, scene.frame_end) == (5, 7)
    assert "3 frames" in face.tsplinemm.fit_summary and "% of the eye distance" in face.tsplinemm.fit_summary
    # Head Motion: on each frame the face stands in that frame's pose in its scan.
    poses = [np.asarray(f["model_to_scan"]) for f in truth["frames"]]
    assert max(np.abs(p - poses[0]).max() for p in poses) > 1e-3  # the generated head moves
    for k, pose in enumerate(poses):
        scene.frame_set(5 + k)
        assert np.allclose(np.array(face.matrix_world), pose, atol=1e-4), k
    scene.frame_set(5)
    # One undo: the face, its keys and the frame range as they were.
    bpy.ops.ed.undo()
    assert scene_state(bpy.data.objects[name]) == before


def test_bad_frames_and_a_cancelled_fit_leave_the_scene_unchanged(tsm, model, frames_dir, tmp_path):
    face, _ = add_face()
    before = scene_state(face)
    with pytest.raises(RuntimeError, match="no folder or list file of frames at"):
        bpy.ops.tsplinemm.fit_sequence(filepath=str(tmp_path / "missing"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(RuntimeError, match="holds no .obj, .ply or .stl scan"):
        bpy.ops.tsplinemm.fit_sequence(filepath=str(tmp_path / "empty"))
    # A frame the fit cannot take (a handful of points) fails the sequence, naming it.
    bad = tmp_path / "bad"
    bad.mkdir()
    tsm.write_ply(str(bad / "a0.ply"), tsm.Mesh(np.random.default_rng(1).normal(size=(12, 3)), np.zeros((0, 3), int)))
    for k in range(2):
        (bad / f"f{k}.ply").write_bytes((frames_dir / f"f{k}.ply").read_bytes())
    with pytest.raises(RuntimeError, match=r"Fit failed: frame 1 \('.*a0.ply'\)"):
        bpy.ops.tsplinemm.fit_sequence(filepath=str(bad))
    assert scene_state(face) == before
    # Cancelled (what Esc does) while frame 2 is fitted: nothing changes.
    stages = []
    sub("fitting").PROGRESS_HOOKS.append(lambda stage, fraction: stages.append(stage) or not stage.startswith("frame 2"))
    assert bpy.ops.tsplinemm.fit_sequence(filepath=str(frames_dir)) == {"CANCELLED"}
    # (Frames may be fitted at once, so frame 2 can report before frame 1 does.)
    assert stages and stages[-1].startswith("frame 2")
    assert scene_state(face) == before
