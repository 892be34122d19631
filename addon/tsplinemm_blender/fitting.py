"""Fitting: the scan's arrays from a Blender object (never modified), the fit's arguments and the
add-on's one call of the native Fitter.fit (run_fit), and FitJob, which runs it either
synchronously (execute) or on a worker thread (the modal operator; the native fit releases the
GIL, and the progress callback only stores numbers)."""
import threading

import numpy as np

from . import mesh_data, native
from .model_cache import FaceError

METHODS = [
    ("tsmm-ref", "Shape Units + Refinement", "Algorithm 1 (per-SU coefficients) then Algorithm 2 "
     "(detail refinement of the control points): T-splineMM_Ref"),
    ("tsmm-su", "Shape Units", "Algorithm 1 only: per-shape-unit identity/expression coefficients "
     "(T-splineMM_SUs)"),
]

# The fit buttons' tooltips (the operator's description for each method).
METHOD_TOOLTIPS = {
    "tsmm-ref": "Fit the face to the selected scan: the identity and expression of each shape unit, then "
                "the detail of every control point (the paper's T-splineMM_Ref). The closest fit: pick it "
                "for the face you keep (about a second on a 10k-vertex scan)",
    "tsmm-su": "Fit only the identity and expression of each shape unit, no per-point detail (the paper's "
               "T-splineMM_SUs). Smoother and closer to the model's faces: pick it for noisy or partial "
               "scans, or to start from sliders you will edit",
}
BUTTON_LABELS = {"tsmm-ref": "Fit with Details", "tsmm-su": "Fit Shape Units Only"}
DOUBTFUL_FIT = ("the fit may be wrong: compare it with the scan (the heat map) before using it; "
                "placing landmarks usually helps")

# Callables (stage, fraction) -> bool|None called on every progress report; False cancels.
# Scripts and tests use this to cancel a fit that runs synchronously.
PROGRESS_HOOKS = []

_fit_lock = threading.Lock()


class ScanError(FaceError):
    pass


def scan_arrays(scan, depsgraph):
    """World-space vertices (n, 3) float64 and triangles (t, 3) of the evaluated scan (modifiers
    applied). The scan's own data is only read."""
    if scan.type != "MESH":
        raise ScanError(f"'{scan.name}' is a {scan.type.lower()} object, not a mesh")
    evaluated = scan.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        if len(mesh.vertices) == 0:
            raise ScanError(f"the scan '{scan.name}' has no vertices (empty mesh)")
        vertices = mesh_data.transform(evaluated.matrix_world, mesh_data.coords(mesh))
        tris = mesh_data.triangles(mesh) if len(mesh.polygons) else np.zeros((0, 3), np.int32)
    finally:
        evaluated.to_mesh_clear()
    if not np.isfinite(vertices).all():
        raise ScanError(f"the scan '{scan.name}' has non-finite vertex positions")
    return vertices, tris


def fit_arguments(vertices, faces, method, up, forward, identity_only=False, mirror_missing=True,
                  landmark_indices=None, landmark_positions=None):
    """The keyword arguments of one fit (run_fit): the scan's world-space vertices (n, 3) and
    triangles (t, 3) (none for a point cloud), the method, the scan's up and forward directions,
    and optionally the landmarks' iBUG-68 indices and world positions."""
    kwargs = dict(vertices=vertices, faces=faces if len(faces) else None, method=method,
                  up=np.asarray(up, np.float64), forward=np.asarray(forward, np.float64),
                  identity_only=identity_only)
    options = native.get().FitOptions()  # the core's option tree (FitOptions in fit_options.h)
    if not mirror_missing:
        options.targets.mirror_weight = 0.0
    kwargs.update(options=options)
    if landmark_indices is not None:
        kwargs.update(landmark_indices=landmark_indices, landmark_positions=landmark_positions)
    return kwargs


def run_fit(fitter, arguments, progress=None):
    """The add-on's one call of the native Fitter.fit (arguments: fit_arguments()); progress is
    called as (stage, fraction) and returns False to cancel (raises FitCancelled then)."""
    if progress is not None:
        arguments = dict(arguments, progress=progress)
    return fitter.fit(**arguments)


class FitJob:
    """One fit (run_fit with the kwargs of fit_arguments, or call(fitter, kwargs, progress) doing
    another native fit) with progress and cancellation."""

    def __init__(self, fitter, call=None, **kwargs):
        self.fitter = fitter
        self.call = call  # None: run_fit (looked up when the job runs)
        self.kwargs = kwargs
        self.stage = "starting"
        self.fraction = 0.0
        self.cancel_requested = False
        self.cancelled = False
        self.error = ""
        self.result = None
        self.thread = None
        self.on_progress = None  # main-thread only (synchronous runs)

    def _progress(self, stage, fraction):
        self.stage, self.fraction = stage, float(fraction)
        for hook in list(PROGRESS_HOOKS):
            if hook(stage, fraction) is False:
                self.cancel_requested = True
        if self.on_progress is not None:
            self.on_progress(stage, fraction)
        return not self.cancel_requested

    def cancel(self):
        self.cancel_requested = True

    def run(self):
        tsm = native.get()
        if not _fit_lock.acquire(blocking=False):
            self.error = "another fit is running; wait for it or cancel it (Esc)"
            return
        try:
            self.result = (self.call or run_fit)(self.fitter, self.kwargs, self._progress)
        except tsm.FitCancelled:
            self.cancelled = True
        except Exception as e:  # ValueError for bad scans/landmarks; anything else is reported too
            self.error = str(e) or type(e).__name__
        finally:
            _fit_lock.release()

    def start(self):
        self.thread = threading.Thread(target=self.run, name="tsplinemm-fit", daemon=True)
        self.thread.start()

    def done(self):
        return self.thread is None or not self.thread.is_alive()

    def wait(self, timeout=None):
        if self.thread is not None:
            self.thread.join(timeout)
        return self.done()


SCAN_UNITS = (("m", 1.0), ("cm", 0.01), ("mm", 0.001), ("in", 0.0254))
EYE_DISTANCE_M = 0.095  # an adult's outer-eye-corner distance, about 9-10 cm


def length_text(value, eye, scale_length=1.0):
    """A length in the scan's units ('0.119 mm'): a scan file carries no unit, and Blender's
    importers take its numbers as metres, so the unit is the one in which the fitted face's eye
    distance `eye` is nearest to a real one (what the native fit assumes without landmarks)."""
    if not (np.isfinite(value) and eye > 0):
        return f"{value:.3g}"
    unit, _ = min(SCAN_UNITS, key=lambda u: abs(np.log(eye * scale_length * u[1] / EYE_DISTANCE_M)))
    return f"{value * scale_length:.3g} {unit}"


def fit_summary(method, scan_name, result, entry, unit_settings, seconds):
    """(one line for the panel, trusted): the mean distance to the scan in the scan's units
    (length_text) and in % of the fitted face's outer-eye-corner distance; not trusted when the fit
    did not converge or its report calls it doubtful (the reasons then end the line)."""
    distance = float(result.get("report", {}).get("mean_distance", float("nan")))
    fitted = np.asarray(result["fitted"], np.float64)
    right, left = entry.landmark_vertices[list(native.get().ibug.EYE_CORNERS)]
    eye = float(np.linalg.norm(fitted[right] - fitted[left]))
    percent = f" = {100.0 * distance / eye:.2f} % of the eye distance" if eye > 0 else ""
    converged = bool(result.get("converged", True))
    reliability = result.get("report", {}).get("reliability", {})
    doubtful = bool(reliability.get("doubtful", False))
    length = length_text(distance, eye, unit_settings.scale_length)
    text = (f"{method} on '{scan_name}': mean distance {length}{percent}, "
            f"{seconds:.1f} s" + ("" if converged else " (not converged)")
            + (f" ({'; '.join(reliability.get('reasons', []))})" if doubtful else ""))
    return text, converged and not doubtful
