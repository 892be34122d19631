"""Fit Sequence: the frames of one person (scan files: a folder of them, or a fit-sequence list;
landmark files beside them as fit-sequence reads them, docs/sequences.md) fitted natively with one
identity (Fitter.fit_sequence). The face takes the sequence's neutral identity, as Fit Scan applies
a neutral fit, and its shape keys one keyframe per frame from the frames' expression weights at the
scene's frame rate (capture.play_capture, as a Live Link Face CSV is played back).

read_frames() reads the scans (main thread), fitting.FitJob runs the native fit (a worker thread
with progress and Esc, or synchronously), apply() puts the result on the face."""
import os

import numpy as np

from . import capture, face_actions, face_data, native
from .model_cache import FaceError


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


def apply(face, result, scene):
    """Puts a fit_sequence result on the face: the neutral identity (face_actions.apply_fit), its
    derived shape keys, one keyframe per frame on them from scene.frame_start at the scene's frame
    rate, and the scene's frame range over the frames. On failure the face is restored and the
    frame range kept (FaceError). Returns play_capture's dict."""
    entry, cage = face_data.check_face(face)
    snap = face_actions.snapshot(face)
    fps = scene.render.fps / scene.render.fps_base
    try:
        face_actions.apply_fit(face, entry, cage, neutral_fit(result))
        face_actions.export_shape_keys(face, scan_value=0.0)
        played = capture.play_capture(face, weights_capture(result, fps), scene.frame_start, head_rotation=False,
                                      eye_rotation=False, scene=scene)
    except Exception as e:  # leave the face exactly as it was
        face_actions.restore(face, snap)
        raise FaceError(f"could not apply the sequence: {e}") from None
    scene.frame_end = scene.frame_start + len(result["frames"]) - 1
    return played


def summary(method, path, result, seconds):
    """(one line for the panel, trusted): the frames, their mean distance to their scans, and
    how many fits may be wrong."""
    frames = result["frames"]
    doubtful = sum(bool(f["report"].get("reliability", {}).get("doubtful")) for f in frames)
    converged = all(bool(f.get("converged", True)) for f in frames)
    distance = float(np.mean([f["report"]["mean_distance"] for f in frames]))
    text = (f"{method} sequence '{os.path.basename(os.path.normpath(path))}': {len(frames)} frames, mean distance "
            f"{distance:.3g} (scan units), {seconds:.1f} s" + (f", {doubtful} doubtful" if doubtful else "")
            + ("" if converged else " (not converged)"))
    return text, converged and not doubtful
