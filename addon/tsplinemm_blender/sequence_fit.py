"""Fit Sequence: the frames of one person (scan files: a folder of them, or a fit-sequence list;
landmark files beside them as fit-sequence reads them, docs/sequences.md) fitted natively with one
identity (Fitter.fit_sequence). The face takes the sequence's neutral identity, as Fit Scan applies
a neutral fit, and its shape keys one keyframe per frame from the frames' expression weights at the
scene's frame rate (capture.play_capture, as a Live Link Face CSV is played back).

read_frames() reads the scans (main thread), fitting.FitJob runs the native fit (a worker thread
with progress and Esc, or synchronously), apply() puts the result on the face."""
import os

import numpy as np
from mathutils import Matrix

from . import capture, face_actions, face_data, fitting, native
from .model_cache import FaceError

EULER_MODES = {"XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"}


def read_frames(path):
    """The sequence at `path` (a folder or a list file) as Fitter.fit_sequence's frames (each with
    its scan's path as its name) and its cuts (frames starting a new shot). Raises FaceError (one
    line) for a missing path, a folder without scans, or a frame that cannot be read."""
    tsm = native.get()
    path = os.path.normpath(os.path.abspath(path)) if path else ""
    if not path or not os.path.exists(path):
        raise FaceError(f"no folder or list file of frames at '{path}'")
    try:
        entries = tsm.read_sequence_list(path)
        frames = []
        for scan, marks, _stem, _cut in entries:
            mesh = tsm.read_mesh(scan)
            faces = np.asarray(mesh.faces)
            frame = dict(vertices=np.asarray(mesh.vertices, np.float64), faces=faces if len(faces) else None,
                         name=scan)
            if marks:
                lm = tsm.read_landmarks(marks)
                frame.update(landmark_indices=np.asarray(lm.indices), landmark_positions=np.asarray(lm.positions))
            frames.append(frame)
    except ValueError as e:
        raise FaceError(str(e)) from None
    return frames, [k for k, entry in enumerate(entries) if entry[3]]


def fit_arguments(frames, cuts, method, smooth):
    """The keyword arguments of run_fit_sequence: the frames, their cuts, the fit options (the
    core's defaults with `method`) and the weight on the weights' frame-to-frame change."""
    options = native.get().FitOptions()
    options.method = method
    return dict(frames=frames, cuts=cuts, options=options, smooth=float(smooth))


def run_fit_sequence(fitter, arguments, progress=None):
    """The native Fitter.fit_sequence (arguments: fit_arguments()); progress(stage, fraction)
    returns False to cancel (raises FitCancelled then). A fitting.FitJob's call."""
    return fitter.fit_sequence(**arguments, progress=progress)


def neutral_fit(result):
    """The sequence's shared neutral as a fit result face_actions.apply_fit takes (no expression,
    no expression detail, frame 0's pose, no heat map)."""
    first = result["frames"][0]
    return dict(identity=result["identity"], expression=np.zeros_like(first["expression"]),
                control_points=result["identity_control_points"],
                expression_detail=np.zeros_like(first["expression_detail"]),
                model_to_scan=first["model_to_scan"], vertex_distance=np.zeros(0))


def weights_capture(result, fps):
    """The frames' expression weights (by ARKit name) as a Capture at `fps`: one row per frame."""
    frames = result["frames"]
    names = list(frames[0]["expressions"])
    columns = {name: np.array([f["expressions"][name] for f in frames], np.float64) for name in names}
    return capture.Capture("the fitted sequence", np.arange(len(frames)) / fps, columns)


def frame_poses(face, result):
    """Per frame (location (n, 3), rotation (n, 3) Euler angles in the face's Euler order or (n, 4)
    quaternions when it rotates by quaternion, scale (n, 3)): the frame's model_to_scan, the pose
    of the face in that frame's scan. Consecutive rotations are kept continuous (no 360° jumps,
    no sign flips), so the keys interpolate the short way."""
    quaternions = face.rotation_mode == "QUATERNION"
    mode = face.rotation_mode if face.rotation_mode in EULER_MODES else "XYZ"
    location, rotation, scale, previous = [], [], [], None
    for frame in result["frames"]:
        loc, quat, size = Matrix(np.asarray(frame["model_to_scan"], np.float64).tolist()).decompose()
        if quaternions:
            if previous is not None and previous.dot(quat) < 0:
                quat.negate()
            turn = quat
        else:
            turn = quat.to_euler(mode, previous) if previous is not None else quat.to_euler(mode)
        previous = turn
        location.append(tuple(loc))
        rotation.append(tuple(turn))
        scale.append(tuple(size))
    return np.array(location), np.array(rotation), np.array(scale), ("QUATERNION" if quaternions else mode)


def key_head_motion(face, result, start_frame):
    """Keyframes the face's location, rotation and scale on frames start_frame + f from frame f's
    pose (frame_poses), linear, in the face's own action (keys of those channels in that range
    replaced, others kept): the face, its cage and head move as the head moved in the scans."""
    location, rotation, scale, mode = frame_poses(face, result)
    frames = start_frame + np.arange(len(location), dtype=np.float64)
    face.rotation_mode = mode
    action = capture.action_of(face, f"{face.name}_sequence_head")
    path = "rotation_quaternion" if mode == "QUATERNION" else "rotation_euler"
    for data_path, values in (("location", location), (path, rotation), ("scale", scale)):
        for axis in range(values.shape[1]):
            capture.replace_keyframes(action, data_path, frames, values[:, axis], "Head Motion", axis)


def apply(face, result, scene, head_motion=True):
    """Puts a fit_sequence result on the face: the neutral identity (face_actions.apply_fit), its
    derived shape keys, one keyframe per frame on them from scene.frame_start at the scene's frame
    rate, (head_motion) the face's pose in each frame keyed on the object (key_head_motion), and
    the scene's frame range over the frames. On failure the face is restored and the frame range
    kept (FaceError). Returns play_capture's dict."""
    entry, cage = face_data.check_face(face)
    snap = face_actions.snapshot(face)
    had_action = face.animation_data is not None and face.animation_data.action is not None
    fps = scene.render.fps / scene.render.fps_base
    try:
        face_actions.apply_fit(face, entry, cage, neutral_fit(result))
        face_actions.export_shape_keys(face, scan_value=0.0)
        played = capture.play_capture(face, weights_capture(result, fps), scene.frame_start, head_rotation=False,
                                      eye_rotation=False, scene=scene)
        if head_motion:
            key_head_motion(face, result, scene.frame_start)
    except Exception as e:  # leave the face exactly as it was
        if not had_action and face.animation_data is not None and face.animation_data.action is not None:
            face.animation_data.action = None
        face_actions.restore(face, snap)
        raise FaceError(f"could not apply the sequence: {e}") from None
    scene.frame_end = scene.frame_start + len(result["frames"]) - 1
    played["head_motion"] = bool(head_motion)
    return played


def summary(method, path, result, entry, unit_settings, seconds):
    """(one line for the panel, trusted): the frames, their mean distance to their scans in the
    scans' units and in % of the neutral's outer-eye-corner distance (as fitting.fit_summary says
    it), and which fits may be wrong."""
    frames = result["frames"]
    doubtful = [k + 1 for k, f in enumerate(frames) if f["report"].get("reliability", {}).get("doubtful")]
    converged = all(bool(f.get("converged", True)) for f in frames)
    distance = float(np.mean([f["report"]["mean_distance"] for f in frames]))
    neutral = np.asarray(result["neutral"], np.float64)
    right, left = entry.landmark_vertices[list(native.get().ibug.EYE_CORNERS)]
    eye = float(np.linalg.norm(neutral[right] - neutral[left])) if len(neutral) > max(right, left) else 0.0
    percent = f" = {100.0 * distance / eye:.2f} % of the eye distance" if eye > 0 else ""
    shown = ", ".join(map(str, doubtful[:5])) + (", ..." if len(doubtful) > 5 else "")
    text = (f"{method} sequence '{os.path.basename(os.path.normpath(path))}': {len(frames)} frames, mean distance "
            f"{fitting.length_text(distance, eye, unit_settings.scale_length)}{percent}, {seconds:.1f} s"
            + (f", doubtful frames {shown}: place landmarks on them" if doubtful else "")
            + ("" if converged else " (not converged)"))
    return text, converged and not doubtful
