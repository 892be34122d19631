"""Fitting glue: scan and landmark arrays from Blender objects (never modified), and FitJob,
which runs Fitter.fit either synchronously (execute) or on a worker thread (the modal operator;
the native fit releases the GIL, and the progress callback only stores numbers)."""
import threading

import numpy as np

from . import face as face_logic
from . import mesh_data, native
from .landmarks import landmark_objects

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


class ScanError(face_logic.FaceError):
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


def _world_position(obj):
    """World position of an empty; hidden objects are not evaluated, so their matrix_world may be
    stale: rebuild it from the parent chain then (constraints are only seen on visible ones)."""
    if obj.visible_get():
        return tuple(obj.matrix_world.translation)
    matrix = obj.matrix_basis.copy()
    child = obj
    while child.parent is not None:
        matrix = child.parent.matrix_basis @ child.matrix_parent_inverse @ matrix
        child = child.parent
    return tuple(matrix.translation)


def landmark_arrays(face):
    """(indices (l,), world positions (l, 3)) of the face's landmark empties, or (None, None)."""
    objs = landmark_objects(face)
    if not objs:
        return None, None
    indices = np.array([o.tsplinemm.landmark_index for o in objs], np.int32)
    positions = np.array([_world_position(o) for o in objs], np.float64)
    if len(np.unique(indices)) != len(indices):
        raise ScanError("two landmark empties have the same iBUG-68 index")
    return indices, positions


class FitJob:
    """One call of Fitter.fit with progress and cancellation."""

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
            self.result = self.fitter.fit(progress=self._progress, **self.kwargs)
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
