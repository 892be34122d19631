"""Face logic behind the operators: the model cache (basis matrix computed once per model),
S = B·P in numpy, coefficients -> cage -> surface, and the live-edit handlers.

A face is a surface object (role FACE) with a parented control cage (role CAGE, vertices = control
points in the surface's local frame, edges = T-mesh edges). The cage is the source of truth for the
surface. Coefficients α (identity) and β (expression), per mode and shape unit, move the cage by
the change of the subspace part, so fitted details and hand edits of the cage are kept. The fit's
expression detail is stored on the cage as a point attribute, so the neutral (identity-only) face
is cage - expression part - expression detail; cage edits count as identity.

Shape keys live on the surface (shape_keys.py): once exported, every change of the cage or the
coefficients re-derives them. While the cage is dragged in the UI only Basis and Scan follow at
the live rate; the expression keys are re-derived when the edits pause (KEYS_IDLE), before a
save or a render, and at once in background mode.
"""
import os
import time

import bpy
import numpy as np
from bpy.app.handlers import persistent
from mathutils import Matrix

from . import mesh_data, native, preferences, shape_keys
from .properties import SHAPE_UNITS
from .shape_keys import ShapeKeyError

EXPRESSION_DETAIL = "tsm_expression_detail"
HEAT_COLOR = "tsm_fit_error"
HEAT_DISTANCE = "tsm_fit_distance"


class FaceError(RuntimeError):
    """A user-facing problem with a face (shown by operators with self.report)."""


# --------------------------------------------------------------------------------------------
# Models


class ModelEntry:
    """A loaded model with everything live editing needs precomputed."""

    def __init__(self, path):
        tsm = native.get()
        self.path = path
        try:
            self.model = model = tsm.load_model(path)
        except ValueError as e:
            raise FaceError(str(e)) from None
        self.n = int(model.mean.shape[0])
        self.mean = np.array(model.mean, np.float64)
        self.identity_names = list(model.identity_names)
        self.expression_names = list(model.expression_names)
        self.faces = np.array(model.template_faces, np.int64)
        self.edges = np.array(model.tmesh.edges, np.int64)
        self.landmark_vertices = np.array(model.landmark_vertices, np.int64)
        self.shape_unit = np.array(model.shape_unit, np.int64)
        csr = tsm.Basis(model.tmesh).matrix(model.template_params)
        self.indptr = np.asarray(csr["indptr"], np.int64)
        self.indices = np.asarray(csr["indices"], np.int64)
        self.data = np.asarray(csr["data"], np.float64)
        self.vertex_count = int(csr["shape"][0])
        counts = np.diff(self.indptr)
        self._rows = np.repeat(np.arange(self.vertex_count), counts)
        # The same matrix padded to a fixed width per row (ELL layout): evaluation is then a
        # gather and a row-wise dot product per coordinate, the fastest numpy form found.
        width = int(counts.max()) if len(counts) else 0
        slot = np.arange(len(self.indices)) - np.repeat(self.indptr[:-1], counts)
        self._ell_index = np.zeros((self.vertex_count, width), np.int64)
        self._ell_weight = np.zeros((self.vertex_count, width), np.float64)
        self._ell_index[self._rows, slot] = self.indices
        self._ell_weight[self._rows, slot] = self.data
        # Smooth shape-unit weights of the template vertices: Σ b_i(u_v) over the unit's points.
        unit_of_entry = self.shape_unit[self.indices]
        self.unit_weights = np.bincount(self._rows * len(SHAPE_UNITS) + unit_of_entry, weights=self.data,
                                        minlength=self.vertex_count * len(SHAPE_UNITS)
                                        ).reshape(self.vertex_count, len(SHAPE_UNITS))
        # Bases as (n, 3, N): control point j, coordinate c, mode i.
        self._identity_basis = np.ascontiguousarray(
            np.asarray(model.identity_basis, np.float64).reshape(self.n, 3, -1))
        self._expression_basis = np.ascontiguousarray(
            np.asarray(model.expression_basis, np.float64).reshape(self.n, 3, -1))
        self.expression_modes = np.ascontiguousarray(self._expression_basis.transpose(2, 0, 1))  # (N_ex, n, 3)
        self.mean_surface = self.evaluate(self.mean)
        self.eye_distance = float(_eye_distance(self, self.mean_surface))
        self._fitter = None
        self._mode_surfaces = None
        self._expression_index = {name: i for i, name in enumerate(self.expression_names)}

    def mode_surface(self, name):
        """(V, 3) surface offset of one expression mode (S is linear in P: evaluated once)."""
        if self._mode_surfaces is None:
            self._mode_surfaces = np.stack([self.evaluate(mode) for mode in self.expression_modes]) \
                if len(self.expression_modes) else np.zeros((0, self.vertex_count, 3))
        return self._mode_surfaces[self._expression_index[name]]

    def evaluate(self, control_points):
        """Surface at the template vertices, S = B·P, from the cached basis matrix (~1 ms)."""
        p = np.asarray(control_points, np.float64)
        if p.shape != (self.n, 3):
            raise FaceError(f"{p.shape[0]} control points for a model with {self.n}")
        pt = np.ascontiguousarray(p.T)
        return np.stack([np.einsum("vk,vk->v", self._ell_weight, pt[c].take(self._ell_index)) for c in range(3)],
                        axis=1)

    def subspace(self, alpha, beta):
        """Control points of the subspace part (Eq. 3) for (N_id, 9) α and (N_ex, 9) β: each control
        point takes the coefficients of its own shape unit (as Model.control_points_for_units, in
        numpy: ~1 ms instead of ~30 ms for the full model, which matters while dragging sliders)."""
        p = self.mean.copy()
        for coefficients, basis in ((alpha, self._identity_basis), (beta, self._expression_basis)):
            c = np.asarray(coefficients, np.float64)
            if c.size:
                p += np.einsum("ni,nci->nc", c[:, self.shape_unit].T, basis, optimize=True)
        return p

    @property
    def fitter(self):
        if self._fitter is None:
            self._fitter = native.get().Fitter(self.model)
        return self._fitter

    def summary(self):
        return (f"{os.path.basename(self.path)}: {self.n} control points, {len(self.identity_names)} identity "
                f"modes, {len(self.expression_names)} expressions")


def _eye_distance(entry, surface):
    lm = entry.landmark_vertices
    if len(lm) >= 46:
        return np.linalg.norm(surface[lm[36]] - surface[lm[45]])
    return np.linalg.norm(np.ptp(surface, axis=0))


_models = {}


def get_model(path):
    """The cached ModelEntry of a model file (reloaded when the file changes)."""
    if not path:
        raise FaceError("no model: set one in the add-on preferences or on the face (none is baked in)")
    path = os.path.abspath(path)
    try:
        stat = os.stat(path)
    except OSError:
        raise FaceError(f"model file not found: {path}") from None
    stamp = (stat.st_mtime_ns, stat.st_size)
    cached = _models.get(path)
    if cached is None or cached[0] != stamp:
        try:
            native.get()
        except native.NativeUnavailable as e:
            raise FaceError(str(e)) from None
        _models[path] = (stamp, ModelEntry(path))
    return _models[path][1]


def model_path_of(face):
    path = face.tsplinemm.model_path
    return os.path.abspath(bpy.path.abspath(path)) if path else preferences.default_model_path()


# --------------------------------------------------------------------------------------------
# Face lookup


def owner_face(obj):
    """The face (surface object) an add-on object belongs to, or None."""
    if obj is None:
        return None
    pg = obj.tsplinemm
    if pg.role == "FACE":
        return obj
    if pg.role in {"CAGE", "LANDMARK", "SHAPE_KEYS"}:
        face = pg.face or (obj.parent if pg.role == "CAGE" else None)
        return face if face is not None and face.tsplinemm.role == "FACE" else None
    return None


def active_face(context):
    """The face of the active object, else of the first selected object that belongs to one."""
    face = owner_face(getattr(context, "active_object", None))
    if face is not None:
        return face
    for obj in getattr(context, "selected_objects", None) or []:
        face = owner_face(obj)
        if face is not None:
            return face
    return None


def is_face_part(obj):
    return obj.tsplinemm.role != "NONE"


def check_face(face):
    """(ModelEntry, cage) of a usable face, or FaceError saying what is wrong."""
    pg = face.tsplinemm
    entry = get_model(model_path_of(face))
    cage = pg.cage
    if cage is None or cage.type != "MESH":
        raise FaceError(f"face '{face.name}' has lost its control cage")
    if len(cage.data.vertices) != entry.n:
        raise FaceError(f"cage '{cage.name}' has {len(cage.data.vertices)} vertices but the model has "
                        f"{entry.n} control points (vertices were added or deleted)")
    if len(face.data.vertices) != entry.vertex_count:
        raise FaceError(f"surface '{face.name}' has {len(face.data.vertices)} vertices, the model's "
                        f"template has {entry.vertex_count}")
    if len(pg.identity) != len(entry.identity_names) or len(pg.expression) != len(entry.expression_names):
        raise FaceError(f"face '{face.name}' was made with another model than {entry.path}")
    return entry, cage


# --------------------------------------------------------------------------------------------
# Coefficients


_suspended = 0


class suspended:
    """Context manager: property update callbacks and handlers do nothing inside."""

    def __enter__(self):
        global _suspended
        _suspended += 1

    def __exit__(self, *exc):
        global _suspended
        _suspended -= 1


def _read_collection(coll):
    n = len(coll)
    value = np.empty(n, np.float32)
    units = np.empty(n * len(SHAPE_UNITS), np.float32)
    if n:
        coll.foreach_get("value", value)
        coll.foreach_get("units", units)
    # Rounded to float32 like the stored 'synced' values, so equal coefficients compare equal.
    total = units.reshape(n, len(SHAPE_UNITS)) + value[:, None]
    return total.astype(np.float32).astype(np.float64)


def coefficients(face):
    """Effective (α (N_id, 9), β (N_ex, 9)): each mode's global value plus its unit values."""
    pg = face.tsplinemm
    return _read_collection(pg.identity), _read_collection(pg.expression)


def _write_collection(coll, values):
    values = np.asarray(values, np.float64)
    if values.ndim == 1:
        values = values[:, None]
    if values.shape[1] == 1:
        values = np.repeat(values, len(SHAPE_UNITS), axis=1)
    if len(coll):
        coll.foreach_set("value", np.zeros(len(coll), np.float32))
        coll.foreach_set("units", np.ascontiguousarray(values, np.float32).reshape(-1))


def _read_synced(coll):
    out = np.empty(len(coll) * len(SHAPE_UNITS), np.float32)
    if len(coll):
        coll.foreach_get("synced", out)
    return out.reshape(-1, len(SHAPE_UNITS)).astype(np.float64)


def synced_coefficients(face):
    """(α, β) the cage currently reflects (see TSPLINEMM_PG_coefficient.synced)."""
    pg = face.tsplinemm
    return _read_synced(pg.identity), _read_synced(pg.expression)


def _write_synced(face, alpha, beta):
    pg = face.tsplinemm
    for coll, values in ((pg.identity, alpha), (pg.expression, beta)):
        if len(coll):
            coll.foreach_set("synced", np.ascontiguousarray(values, np.float32).reshape(-1))
    pg.synced_valid = True


def set_coefficients(face, alpha=None, beta=None, sync_now=True, cage_follows=True):
    """Writes α and/or β as per-unit values (global values 0) and re-syncs the face once.
    cage_follows=False: the caller sets the cage to match them (a fit)."""
    pg = face.tsplinemm
    with suspended():
        if alpha is not None:
            _write_collection(pg.identity, alpha)
        if beta is not None:
            _write_collection(pg.expression, beta)
        if not cage_follows:
            _write_synced(face, *coefficients(face))
    if sync_now:
        sync(face)


def coefficients_changed(face):
    if _suspended or face is None or face.tsplinemm.role != "FACE":
        return
    request_sync(face)


def face_setting_changed(face):
    """The face's model file or 'Keys Follow the Face' changed: start afresh and sync (all keys)."""
    if _suspended or face is None or face.tsplinemm.role != "FACE":
        return
    reset_state(face)
    request_sync(face, full=True)


# --------------------------------------------------------------------------------------------
# Cage and surface


class _State:
    __slots__ = ("cage",)

    def __init__(self, cage):
        self.cage = cage  # the cage the surface was last evaluated from


_states = {}  # _key(face) -> _State (runtime only; rebuilt after undo / file load)
def _key(face):
    return face.as_pointer(), face.name


_errors = {}  # face name -> last live-update problem (shown in the panel)


def read_cage(cage):
    if cage.mode == "EDIT":
        cage.update_from_editmode()
    return mesh_data.coords(cage.data)


def expression_detail(cage, n):
    d = mesh_data.point_attribute(cage.data, EXPRESSION_DETAIL)
    return d if d is not None and len(d) == n else np.zeros((n, 3))


def sync(face, force=False, full_keys=True):
    """Brings cage and surface in line with the coefficients and the cage (see the module doc).
    full_keys=False rewrites only the Basis and Scan shape keys (the rest follows later).
    Returns True when the surface was rewritten."""
    entry, cage = check_face(face)
    pg = face.tsplinemm
    alpha, beta = coefficients(face)
    cage_points = read_cage(cage)
    if not pg.synced_valid:  # a face saved before the cage's coefficients were recorded
        with suspended():
            _write_synced(face, alpha, beta)
    state = _states.get(_key(face))
    if state is None or state.cage.shape != cage_points.shape:
        # Fresh start (new session, undo, file load).
        state = _State(cage_points)
        _states[_key(face)] = state
        force = True
    changed = force
    if cage.mode != "EDIT":
        synced_alpha, synced_beta = synced_coefficients(face)
        if not np.array_equal(alpha, synced_alpha) or not np.array_equal(beta, synced_beta):
            # float32 storage of both sides: compare and move with what is stored.
            difference = entry.subspace(alpha, beta) - entry.subspace(synced_alpha, synced_beta)
            with suspended():
                mesh_data.set_coords(cage.data, cage_points + difference)
                _write_synced(face, alpha, beta)
            cage_points = mesh_data.coords(cage.data)
            changed = True
    if changed or not np.array_equal(cage_points, state.cage):
        state.cage = cage_points
        if face.mode != "EDIT":
            with suspended():
                write_surface(face, entry, cage, cage_points, alpha, beta, full_keys)
        _errors.pop(face.name, None)
        return True
    return False


def _neutral_points(entry, cage, cage_points, alpha, beta):
    expression_part = entry.subspace(alpha, beta) - entry.subspace(alpha, np.zeros_like(beta))
    return cage_points - expression_part - expression_detail(cage, entry.n)


def neutral_control_points(face, entry, cage):
    """Identity-only control points: cage minus the expression part and the expression detail."""
    alpha, beta = coefficients(face)
    return _neutral_points(entry, cage, read_cage(cage), alpha, beta)


def write_surface(face, entry, cage, cage_points, alpha, beta, full_keys=True):
    """The surface from the cage: its vertices, or its derived shape keys when it has them."""
    pg = face.tsplinemm
    current = entry.evaluate(cage_points)
    if not shape_keys.has_derived(face):
        if len(pg.managed_keys):
            pg.managed_keys.clear()  # the user removed every shape key
        shape_keys.write_plain(face, current)
        return
    if not pg.shape_keys_live:
        return  # keys switched off or frozen after a hand edit: the surface stays as it is
    neutral = entry.evaluate(_neutral_points(entry, cage, cage_points, alpha, beta))
    notices = shape_keys.update(face, entry, neutral, current, full=full_keys)
    if notices:
        pg.shape_key_notice = "; ".join(notices)
        print(f"T-spline Face '{face.name}': {pg.shape_key_notice}")
    if full_keys:
        _keys_pending.discard(face.name)
    else:
        _keys_pending.add(face.name)
        _schedule_keys()


def reset_state(face=None):
    if face is None:
        _states.clear()
    else:
        _states.pop(_key(face), None)


# --------------------------------------------------------------------------------------------
# Creation


def _link_like(obj, context, like=None):
    collections = list(like.users_collection) if like is not None else []
    if not collections:
        collections = [context.collection or context.scene.collection]
    for c in collections:
        c.objects.link(obj)


def create_face(context, model_path="", matrix=None, name="TSplineFace"):
    """Adds the surface (T-spline at the template vertices, template faces, ICT vertex order) and
    its parented control cage, with the 9 SU vertex groups on both. Returns the surface object."""
    path = os.path.abspath(bpy.path.abspath(model_path)) if model_path else preferences.default_model_path()
    entry = get_model(path)
    surface_points = entry.evaluate(entry.mean)
    mesh = mesh_data.new_polygon_mesh(name, surface_points, entry.faces)
    face = bpy.data.objects.new(name, mesh)
    _link_like(face, context)
    cage_mesh = mesh_data.new_edge_mesh(name + "_cage", entry.mean, entry.edges)
    cage = bpy.data.objects.new(name + "_cage", cage_mesh)
    _link_like(cage, context)
    with suspended():
        cage.parent = face
        cage.display_type = "WIRE"
        cage.show_in_front = True
        cage.hide_render = True
        pg = face.tsplinemm
        pg.role = "FACE"
        pg.model_path = model_path
        pg.cage = cage
        pg.model_summary = entry.summary()
        for name_ in entry.identity_names:
            pg.identity.add().name = name_
        for name_ in entry.expression_names:
            pg.expression.add().name = name_
        pg.synced_valid = True  # all zero, as the cage (the mean)
        cpg = cage.tsplinemm
        cpg.role = "CAGE"
        cpg.face = face
        mesh_data.set_point_attribute(cage_mesh, EXPRESSION_DETAIL, np.zeros((entry.n, 3)))
        for k, unit in enumerate(SHAPE_UNITS):
            mesh_data.set_vertex_group_members(cage, "SU_" + unit, np.flatnonzero(entry.shape_unit == k))
            mesh_data.set_vertex_group_weights(face, "SU_" + unit, entry.unit_weights[:, k])
        if matrix is not None:
            face.matrix_world = matrix
    reset_state(face)
    sync(face, force=True)
    return face


# --------------------------------------------------------------------------------------------
# Snapshots (restore after a cancelled or failed operation)


def snapshot(face):
    entry, cage = check_face(face)
    pg = face.tsplinemm
    snap = {"matrix": face.matrix_world.copy(), "cage": mesh_data.coords(cage.data),
            "surface": mesh_data.coords(face.data), "detail": expression_detail(cage, entry.n),
            "fit_summary": pg.fit_summary, "attributes": {}, "keys": shape_keys.snapshot(face)}
    for coll in ("identity", "expression"):
        c = getattr(pg, coll)
        value = np.empty(len(c), np.float32)
        units = np.empty(len(c) * len(SHAPE_UNITS), np.float32)
        synced = np.empty(len(c) * len(SHAPE_UNITS), np.float32)
        if len(c):
            c.foreach_get("value", value)
            c.foreach_get("units", units)
            c.foreach_get("synced", synced)
        snap[coll] = (value, units, synced)
    snap["synced_valid"] = pg.synced_valid
    for name, width in ((HEAT_DISTANCE, 1), (HEAT_COLOR, 4)):
        attr = face.data.attributes.get(name)
        snap["attributes"][name] = None if attr is None else _attribute_values(attr, width)
    return snap


def _attribute_values(attr, width):
    field = "color" if attr.data_type in {"FLOAT_COLOR", "BYTE_COLOR"} else "value"
    out = np.empty(len(attr.data) * width, np.float32)
    attr.data.foreach_get(field, out)
    return out


def restore(face, snap):
    _, cage = check_face(face)
    pg = face.tsplinemm
    with suspended():
        for coll in ("identity", "expression"):
            c = getattr(pg, coll)
            if len(c):
                c.foreach_set("value", snap[coll][0])
                c.foreach_set("units", snap[coll][1])
                c.foreach_set("synced", snap[coll][2])
        pg.synced_valid = snap["synced_valid"]
        mesh_data.set_coords(cage.data, snap["cage"])
        mesh_data.set_point_attribute(cage.data, EXPRESSION_DETAIL, snap["detail"])
        mesh_data.set_coords(face.data, snap["surface"])
        shape_keys.restore(face, snap["keys"])
        face.matrix_world = snap["matrix"]
        pg.fit_summary = snap["fit_summary"]
        for name, values in snap["attributes"].items():
            mesh_data.remove_attribute(face.data, name)
            if values is not None and name == HEAT_DISTANCE:
                mesh_data.set_point_attribute(face.data, name, values, kind="FLOAT")
            elif values is not None:
                mesh_data.set_point_colors(face.data, name, values.reshape(-1, 4))
    reset_state(face)
    sync(face, force=True)


# --------------------------------------------------------------------------------------------
# Fit results and exports


def heat_colors(distance, maximum):
    """Blue (0) - cyan - green - yellow - red (>= maximum) as (n, 4) linear RGBA."""
    t = np.clip(np.asarray(distance, np.float64) / max(maximum, 1e-30), 0.0, 1.0)
    stops = np.linspace(0.0, 1.0, 5)
    r = np.interp(t, stops, [0, 0, 0, 1, 1])
    g = np.interp(t, stops, [0, 1, 1, 1, 0])
    b = np.interp(t, stops, [1, 1, 0, 0, 0])
    return np.column_stack([r, g, b, np.ones_like(t)])


def apply_fit(face, entry, cage, result, heat_map=False, heat_max=0.0):
    """Puts a Fitter result on the face: coefficients, cage = fitted control points (model frame),
    expression detail, surface, and object matrix = model_to_scan (the scan's world frame)."""
    control_points = np.asarray(result["control_points"], np.float64)
    with suspended():
        set_coefficients(face, result["identity"], result["expression"], sync_now=False, cage_follows=False)
        mesh_data.set_coords(cage.data, control_points)
        mesh_data.set_point_attribute(cage.data, EXPRESSION_DETAIL, result["expression_detail"])
        face.matrix_world = Matrix(np.asarray(result["model_to_scan"], np.float64).tolist())
        distance = np.asarray(result["vertex_distance"], np.float64)
        if heat_map and len(distance) == entry.vertex_count:
            finite = distance[np.isfinite(distance)]
            top = heat_max if heat_max > 0 else (np.percentile(finite, 95) if len(finite) else 1.0)
            mesh_data.set_point_attribute(face.data, HEAT_DISTANCE, np.nan_to_num(distance), kind="FLOAT")
            mesh_data.set_point_colors(face.data, HEAT_COLOR, heat_colors(np.nan_to_num(distance), top))
        else:
            mesh_data.remove_attribute(face.data, HEAT_DISTANCE)
            mesh_data.remove_attribute(face.data, HEAT_COLOR)
    reset_state(face)
    sync(face, force=True)


def export_shape_keys(face, parts=False, overwrite_edited=False, scan_value=1.0):
    """Derived shape keys on the surface (shape_keys.py): Basis = neutral identity, Scan = the face
    as it is, one key per model expression (its ARKit name) = that mode on the neutral, and with
    parts the Mean / Identity / Expression keys. Returns the number of derived keys."""
    entry, cage = check_face(face)
    if face.mode != "OBJECT":
        raise FaceError(f"switch '{face.name}' to Object Mode first")
    alpha, beta = coefficients(face)
    cage_points = read_cage(cage)
    neutral = entry.evaluate(_neutral_points(entry, cage, cage_points, alpha, beta))
    current = entry.evaluate(cage_points)
    try:
        with suspended():
            count = shape_keys.export(face, entry, neutral, current, parts, overwrite_edited, scan_value)
    except ShapeKeyError as e:
        raise FaceError(str(e)) from None
    _keys_pending.discard(face.name)
    reset_state(face)
    return count


def remove_shape_keys(face):
    entry, cage = check_face(face)
    with suspended():
        removed = shape_keys.remove(face)
    _keys_pending.discard(face.name)
    reset_state(face)
    sync(face, force=True)
    return removed


# --------------------------------------------------------------------------------------------
# Live editing: handlers, throttled by the preferences' rate


_pending = {}  # face name -> rewrite every shape key now (True) or only Basis and Scan (False)
_last_flush = 0.0
_timer_registered = False
_keys_pending = set()  # faces whose expression keys wait for a full update
_keys_timer_registered = False
KEYS_IDLE = 0.25  # seconds without edits before the expression keys are re-derived
stats = {"updates": 0, "seconds": 0.0}


def request_sync(face, full=None):
    """Schedules a sync of the face at the preferences' rate. full: also rewrite every shape key
    (default: in background mode; in the UI the expression keys follow when the edits pause)."""
    global _timer_registered
    full = bpy.app.background if full is None else full
    _pending[face.name] = _pending.get(face.name, False) or full
    if bpy.app.background:
        flush()
        return
    interval = 1.0 / max(preferences.max_update_rate(), 1e-3)
    wait = interval - (time.perf_counter() - _last_flush)
    if wait <= 0:
        flush()
    elif not _timer_registered:
        _timer_registered = True
        bpy.app.timers.register(_on_timer, first_interval=wait)


def _on_timer():
    global _timer_registered
    _timer_registered = False
    flush()
    return None


def flush():
    """Syncs every face with a pending change now."""
    global _last_flush
    pending = dict(_pending)
    _pending.clear()
    _last_flush = time.perf_counter()
    for name, full in pending.items():
        face = bpy.data.objects.get(name)
        if face is None or face.tsplinemm.role != "FACE":
            continue
        start = time.perf_counter()
        try:
            if sync(face, force=full and name in _keys_pending, full_keys=full):
                stats["updates"] += 1
                stats["seconds"] += time.perf_counter() - start
        except (FaceError, native.NativeUnavailable) as e:
            _errors[name] = str(e)


def _schedule_keys():
    global _keys_timer_registered
    if bpy.app.background:
        return  # no event loop: request_sync asks for full updates there; saves flush the rest
    if not _keys_timer_registered:
        _keys_timer_registered = True
        bpy.app.timers.register(_on_keys_timer, first_interval=KEYS_IDLE)


def _on_keys_timer():
    global _keys_timer_registered
    idle = time.perf_counter() - _last_flush
    if idle < KEYS_IDLE:
        return KEYS_IDLE - idle  # still editing: look again later
    _keys_timer_registered = False
    flush_keys()
    return None


def flush_keys():
    """Brings every face's shape keys fully up to date (after live edits, before saves/renders)."""
    flush()
    names = list(_keys_pending)
    _keys_pending.clear()
    for name in names:
        face = bpy.data.objects.get(name)
        if face is None or face.tsplinemm.role != "FACE" or face.mode == "EDIT":
            continue
        try:
            sync(face, force=True)
        except (FaceError, native.NativeUnavailable) as e:
            _errors[name] = str(e)


def keys_pending(face):
    return face.name in _keys_pending


def live_error(face):
    return _errors.get(face.name, "")


def _animation_playing():
    try:
        return any(w.screen is not None and w.screen.is_animation_playing
                   for w in bpy.context.window_manager.windows)
    except Exception:
        return False


@persistent
def on_depsgraph_update(scene, depsgraph):
    if _suspended:
        return
    faces, meshes, moved = set(), set(), []
    for update in depsgraph.updates:
        idb = update.id
        if isinstance(idb, bpy.types.Object):
            obj = idb.original
            role = obj.tsplinemm.role
            if role == "CAGE" and update.is_updated_geometry:
                face = owner_face(obj)
                if face is not None:
                    faces.add(face)
            elif role == "LANDMARK" and update.is_updated_transform:
                moved.append(obj)
        elif isinstance(idb, bpy.types.Mesh):
            meshes.add(idb.original.name)
    if moved:
        from . import landmarks

        landmarks.landmarks_moved(moved)
    if not scene.tsplinemm.live_update:
        return
    if meshes:
        for obj in scene.objects:
            if obj.type == "MESH" and obj.tsplinemm.role == "CAGE" and obj.data.name in meshes:
                face = owner_face(obj)
                if face is not None:
                    faces.add(face)
    for face in faces:
        request_sync(face)


@persistent
def on_frame_change(scene, depsgraph=None):
    """Keyframed or driven coefficients: fcurves set values without update callbacks. Every shape
    key follows at once, except during playback in the UI (they catch up when it stops)."""
    if _suspended:
        return
    full = bpy.app.background or not _animation_playing()
    for obj in scene.objects:
        if obj.tsplinemm.role == "FACE" and obj.animation_data is not None:
            request_sync(obj, full=full)


@persistent
def on_save_or_render(*_args):
    """Nothing half-updated is saved or rendered."""
    if _pending or _keys_pending:
        flush_keys()


def check_faces_after_load():
    """After a file load: a face whose model file is missing (or does not fit) keeps its mesh as
    saved; say so once, in the console and in the panel."""
    for obj in bpy.data.objects:
        if obj.tsplinemm.role != "FACE":
            continue
        try:
            check_face(obj)
        except (FaceError, native.NativeUnavailable) as e:
            _errors[obj.name] = (f"{e}. The surface, its shape keys and groups stay as saved and usable; "
                                 "set the face's Model to a valid .tsmm to edit it again")
            print(f"T-spline Face '{obj.name}': {_errors[obj.name]}")


def _resync_derived_keys():
    """After undo/redo/load in the UI: re-derive keys a snapshot may hold half-updated."""
    for obj in bpy.data.objects:
        if obj.tsplinemm.role == "FACE" and shape_keys.has_derived(obj) and obj.tsplinemm.shape_keys_live:
            _keys_pending.add(obj.name)
    if _keys_pending:
        _schedule_keys()


@persistent
def on_reload(*_args):
    """Undo, redo and file loads replace the data: runtime states start afresh."""
    _states.clear()
    _pending.clear()
    _keys_pending.clear()
    _errors.clear()
    if not bpy.app.background:
        _resync_derived_keys()


@persistent
def on_load(*_args):
    on_reload()
    check_faces_after_load()


HANDLERS = (
    (bpy.app.handlers.depsgraph_update_post, on_depsgraph_update),
    (bpy.app.handlers.frame_change_post, on_frame_change),
    (bpy.app.handlers.undo_post, on_reload),
    (bpy.app.handlers.redo_post, on_reload),
    (bpy.app.handlers.load_post, on_load),
    (bpy.app.handlers.save_pre, on_save_or_render),
    (bpy.app.handlers.render_init, on_save_or_render),
)


def register():
    for handlers, fn in HANDLERS:
        if fn not in handlers:
            handlers.append(fn)
    try:
        check_faces_after_load()  # enabled with faces in the scene
    except AttributeError:  # bpy.data is restricted while Blender starts up (load_post follows)
        pass


def unregister():
    global _timer_registered, _keys_timer_registered
    try:
        flush_keys()  # leave no face half-updated behind
    except Exception as e:  # never block disabling the add-on
        print(f"T-spline Face: {e}")
    for handlers, fn in HANDLERS:
        # Compare by name too: a reloaded module's function is a different object.
        for h in list(handlers):
            if h is fn or (getattr(h, "__module__", None) == fn.__module__ and h.__name__ == fn.__name__):
                handlers.remove(h)
    for timer in (_on_timer, _on_keys_timer):
        if bpy.app.timers.is_registered(timer):
            bpy.app.timers.unregister(timer)
    _timer_registered = _keys_timer_registered = False
    _states.clear()
    _pending.clear()
    _keys_pending.clear()
    _errors.clear()
