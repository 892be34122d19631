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
    """One fit (run_fit with the kwargs of fit_arguments) with progress and cancellation."""

    def __init__(self, fitter, **kwargs):
        self.fitter = fitter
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
            self.result = run_fit(self.fitter, self.kwargs, self._progress)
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
