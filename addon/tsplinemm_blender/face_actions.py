"""Changes of a whole face, behind the operators: set its coefficients, create it (surface, cage
and shape-unit vertex groups), snapshot and restore it around an operation that may fail, put a
fit result on it (with the error heat map), export and remove its derived shape keys. Each ends
with a sync (face_sync.py)."""
import bpy
import numpy as np
from mathutils import Matrix

from . import face_data, face_sync, fitting, head, mesh_data, model_cache, native, shape_keys
from .constants import EXPRESSION_DETAIL, HEAT_COLOR, HEAT_DISTANCE, INFLUENCE_COLOR, SHAPE_UNITS
from .model_cache import FaceError
from .shape_keys import ShapeKeyError


# --------------------------------------------------------------------------------------------
# Coefficients


def set_coefficients(face, alpha=None, beta=None, sync_now=True, cage_follows=True):
    """Writes α and/or β (face_data.write_collection) and re-syncs the face once.
    cage_follows=False: the caller sets the cage to match them (a fit)."""
    pg = face.tsplinemm
    with face_data.suspended():
        if alpha is not None:
            face_data.write_collection(pg.identity, alpha)
        if beta is not None:
            face_data.write_collection(pg.expression, beta)
        if not cage_follows:
            face_data.write_synced(face, *face_data.coefficients(face))
    if sync_now:
        face_sync.sync(face)


# --------------------------------------------------------------------------------------------
# Creation


def _link_like(obj, context, like=None):
    collections = list(like.users_collection) if like is not None else []
    if not collections:
        collections = [context.collection or context.scene.collection]
    for c in collections:
        c.objects.link(obj)


def create_face(context, model_path="", matrix=None, name="TSplineFace", whole_head=True):
    """Adds the surface (T-spline at the template vertices, template faces, ICT vertex order) and
    its parented control cage, with the 9 SU vertex groups on both, and (whole_head, when the
    model has head parts) the head around it (head.py). Returns the surface object."""
    entry = model_cache.get_model(model_cache.resolve_model_path(model_path))
    surface_points = entry.evaluate(entry.mean)
    mesh = mesh_data.new_polygon_mesh(name, surface_points, entry.faces)
    if entry.face_loop_uvs is not None:
        mesh_data.set_loop_uvs(mesh, head.UV_MAP, entry.face_loop_uvs)  # ICT's face UVs
    face = bpy.data.objects.new(name, mesh)
    _link_like(face, context)
    handles = entry.handles
    cage_mesh = mesh_data.new_edge_mesh(name + "_cage", entry.mean,
                                        entry.edges[handles[entry.edges[:, 0]] & handles[entry.edges[:, 1]]])
    cage_mesh.vertices.foreach_set("hide", ~handles)  # hidden in Edit Mode: neither shown nor selectable
    cage = bpy.data.objects.new(name + "_cage", cage_mesh)
    _link_like(cage, context)
    with face_data.suspended():
        cage.parent = face
        cage.display_type = "WIRE"
        cage.show_in_front = True
        cage.hide_render = True
        pg = face.tsplinemm
        pg.role = "FACE"
        pg.model_path = model_path
        pg.cage = cage
        pg.model_summary = entry.summary()
        pg.key_names = "ARKIT"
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
        if whole_head and entry.head is not None:
            head.create(face, entry)
    face_sync.reset_state(face)
    face_sync.sync(face, force=True)
    return face


def add_head(face):
    """Adds the whole head around an existing face (FaceError for a model without head parts)."""
    entry, _ = face_data.check_face(face)
    if entry.head is None:
        raise FaceError(f"the model of '{face.name}' has no head parts: rebuild it with build-model")
    if head.head_object(face) is None:
        with face_data.suspended():
            head.create(face, entry)
    face_sync.reset_state(face)
    face_sync.sync(face, force=True)
    return head.head_object(face)


def remove_head(face):
    with face_data.suspended():
        head.remove(face)


def placement_on_scan(entry, scan, depsgraph, up=(0.0, 0.0, 1.0), forward=(0.0, -1.0, 0.0)):
    """Matrix that puts the model's mean face over a scan at its size: the native landmark-free
    alignment (auto_initial_alignment: scale, rotation, position), else the scan's bounding box
    (centre, size, the face looking along `forward`). Returns (Matrix, 'aligned' | 'bounding box')."""
    vertices, _tris = fitting.scan_arrays(scan, depsgraph)
    try:
        motion, _report = native.get().auto_initial_alignment(entry.mean_surface, vertices, np.asarray(up, float),
                                                              np.asarray(forward, float))
        return Matrix(np.asarray(motion.matrix(), np.float64).tolist()), "aligned"
    except ValueError:
        pass
    up, forward = np.asarray(up, float), np.asarray(forward, float)
    right = np.cross(up, forward)
    rotation = np.column_stack([right, up, forward])  # the model looks along +z with +y up
    size = np.ptp(vertices, axis=0).max() / max(np.ptp(entry.mean_surface, axis=0).max(), 1e-30)
    matrix = np.eye(4)
    matrix[:3, :3] = rotation * size
    matrix[:3, 3] = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0)) - \
        rotation @ (size * 0.5 * (entry.mean_surface.min(axis=0) + entry.mean_surface.max(axis=0)))
    return Matrix(matrix.tolist()), "bounding box"


# --------------------------------------------------------------------------------------------
# Snapshots (restore after a cancelled or failed operation)


def snapshot(face):
    entry, cage = face_data.check_face(face)
    pg = face.tsplinemm
    cage_points, detail = face_data.read_cage(cage, entry.n)
    snap = {"matrix": face.matrix_world.copy(), "cage": cage_points,
            "surface": mesh_data.coords(face.data), "detail": detail,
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
    _, cage = face_data.check_face(face)
    pg = face.tsplinemm
    with face_data.suspended():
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
    face_sync.reset_state(face)
    face_sync.sync(face, force=True)


# --------------------------------------------------------------------------------------------
# Fit results and exports


def selected_control_points(cage):
    """(n,) bool: the cage's selected vertices (Object or Edit Mode)."""
    if cage.mode == "EDIT":
        return mesh_data.edit_mode_arrays(cage, flag_names=("select",))[1]["select"]
    return mesh_data.vertex_flags(cage.data, "select")


def show_influence(face, entry, selected):
    """The surface weights of the selected control points as the colour attribute INFLUENCE_COLOR
    (blue 0 to red at the largest weight). Returns the number of surface vertices they move."""
    weights = entry.influence(selected)
    mesh_data.set_point_colors(face.data, INFLUENCE_COLOR, heat_colors(weights, max(weights.max(), 1e-6)))
    return int(np.count_nonzero(weights > 1e-6))


CAGE_UNIT_MASK = "TSplineMM Shape Unit"  # the cage's Mask modifier while one unit is shown


def show_cage_unit(face, entry, unit="ALL"):
    """Shows only the cage's handles of one shape unit ('ALL': every handle): the others are hidden
    (in Edit Mode neither drawn nor selectable, and deselected) and, in Object Mode, masked from the
    wire by a Mask modifier on the unit's vertex group. Returns the number of points shown."""
    cage = face.tsplinemm.cage
    if cage is None:
        raise FaceError(f"face '{face.name}' has lost its control cage")
    if unit != "ALL" and unit not in SHAPE_UNITS:
        raise FaceError(f"unknown shape unit '{unit}' (one of ALL, {', '.join(SHAPE_UNITS)})")
    shown = entry.handles.copy()
    if unit != "ALL":
        shown &= entry.shape_unit == SHAPE_UNITS.index(unit)
    editing = cage.mode == "EDIT"
    if editing:  # the edit mesh has no foreach_set: write the flags to the mesh between two toggles
        bpy.ops.object.mode_set(mode="OBJECT")
    mesh = cage.data
    edge_shown = shown[mesh_data.edges(mesh)].all(axis=1)
    for items, keep in ((mesh.vertices, shown), (mesh.edges, edge_shown)):
        items.foreach_set("hide", ~keep)
        items.foreach_set("select", mesh_data.item_flags(items, "select") & keep)
    mask = cage.modifiers.get(CAGE_UNIT_MASK)
    if unit == "ALL":
        if mask is not None:
            cage.modifiers.remove(mask)
    else:
        if mask is None:
            mask = cage.modifiers.new(CAGE_UNIT_MASK, "MASK")
            mask.show_in_editmode = False  # Edit Mode hides by the flags: the edit cage stays plain
        mask.vertex_group = "SU_" + unit
    face.tsplinemm.cage_unit = unit
    mesh.update()
    if editing:
        bpy.ops.object.mode_set(mode="EDIT")
    return int(shown.sum())


NO_DATA_GREY = (0.2, 0.2, 0.2, 1.0)  # linear RGBA of the vertices no scan data reaches


def heat_colors(distance, maximum, no_data=None):
    """Blue (0) - cyan - green - yellow - red (>= maximum) as (n, 4) linear RGBA; the rows
    `no_data` flags (past the scan's own edge: no scan there, so no fit error) neutral grey."""
    t = np.clip(np.asarray(distance, np.float64) / max(maximum, 1e-30), 0.0, 1.0)
    stops = np.linspace(0.0, 1.0, 5)
    r = np.interp(t, stops, [0, 0, 0, 1, 1])
    g = np.interp(t, stops, [0, 1, 1, 1, 0])
    b = np.interp(t, stops, [1, 1, 0, 0, 0])
    rgba = np.column_stack([r, g, b, np.ones_like(t)])
    if no_data is not None:
        rgba[np.asarray(no_data, bool)] = NO_DATA_GREY
    return rgba


def apply_fit(face, entry, cage, result, heat_map=False, heat_max=0.0):
    """Puts a Fitter result on the face: coefficients, cage = fitted control points (model frame),
    expression detail, surface, and object matrix = model_to_scan (the scan's world frame); with
    heat_map the distance to the scan as colours (red at heat_max, 0: the 95th percentile of the
    vertices the scan reaches), the vertices past the scan's own edge and the model's nose
    interior (the nasal passage's walls, which lie inside the nose behind any scan) grey."""
    control_points = np.asarray(result["control_points"], np.float64)
    with face_data.suspended():
        set_coefficients(face, result["identity"], result["expression"], sync_now=False, cage_follows=False)
        mesh_data.set_coords(cage.data, control_points)
        mesh_data.set_point_attribute(cage.data, EXPRESSION_DETAIL, result["expression_detail"])
        face.matrix_world = Matrix(np.asarray(result["model_to_scan"], np.float64).tolist())
        distance = np.asarray(result["vertex_distance"], np.float64)
        past = np.asarray(result.get("vertex_past_scan_edge", ()), bool)
        if len(past) != len(distance):
            past = np.zeros(len(distance), bool)
        interior = np.asarray(entry.model.interior_vertices, np.int64)
        past[interior[interior < len(past)]] = True
        if heat_map and len(distance) == entry.vertex_count:
            finite = distance[np.isfinite(distance) & ~past]
            top = heat_max if heat_max > 0 else (np.percentile(finite, 95) if len(finite) else 1.0)
            mesh_data.set_point_attribute(face.data, HEAT_DISTANCE, np.nan_to_num(distance), kind="FLOAT")
            mesh_data.set_point_colors(face.data, HEAT_COLOR, heat_colors(np.nan_to_num(distance), top, past))
        else:
            mesh_data.remove_attribute(face.data, HEAT_DISTANCE)
            mesh_data.remove_attribute(face.data, HEAT_COLOR)
    face_sync.reset_state(face)
    face_sync.sync(face, force=True)


def export_shape_keys(face, parts=False, overwrite_edited=False, scan_value=1.0):
    """Derived shape keys on the surface (shape_keys.py): Basis = neutral identity, Scan = the face
    as it is, one key per expression key of the face's naming style = its modes on the neutral, and with
    parts the Mean / Identity / Expression keys. Returns the number of derived keys."""
    entry, cage = face_data.check_face(face)
    if face.mode != "OBJECT":
        raise FaceError(f"switch '{face.name}' to Object Mode first")
    cage_points, detail = face_data.read_cage(cage, entry.n)
    neutral = entry.evaluate(face_data.neutral_points(entry, cage_points, detail, face_data.coefficients(face)[1]))
    current = entry.evaluate(cage_points)
    style = face.tsplinemm.key_names
    try:
        with face_data.suspended():
            if shape_keys.has_derived(face) and shape_keys.needs_rename(face, entry, style):
                shape_keys.rename(face, entry, style, neutral, current)
            count = shape_keys.export(face, entry, neutral, current, parts, overwrite_edited, scan_value, style)
            head.follow(face, entry, neutral, current, face_data.coefficients(face)[1])
    except ShapeKeyError as e:
        raise FaceError(str(e)) from None
    face_sync.keys_done(face.name)
    face_sync.reset_state(face)
    return count


def rename_shape_keys(face):
    """Renames the face's derived expression keys to its naming style (key_names) in place,
    keyframes kept (shape_keys.rename). Returns the number renamed; FaceError leaves them as they
    were."""
    entry, cage = face_data.check_face(face)
    if not shape_keys.has_derived(face):
        return 0
    _, beta = face_data.coefficients(face)
    cage_points, detail = face_data.read_cage(cage, entry.n)
    neutral = entry.evaluate(face_data.neutral_points(entry, cage_points, detail, beta))
    current = entry.evaluate(cage_points)
    try:
        with face_data.suspended():
            renamed = shape_keys.rename(face, entry, face.tsplinemm.key_names, neutral, current)
            head.follow(face, entry, neutral, current, beta)
            return renamed
    except ShapeKeyError as e:
        raise FaceError(str(e)) from None


def remove_shape_keys(face):
    entry, cage = face_data.check_face(face)
    with face_data.suspended():
        removed = shape_keys.remove(face)
    face_sync.keys_done(face.name)
    face_sync.reset_state(face)
    face_sync.sync(face, force=True)
    return removed
