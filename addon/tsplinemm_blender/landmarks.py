"""iBUG-68 landmark empties on a scan: names and sets, default positions (the face's landmark
points when it sits on the scan, else the model's mean face aligned to the scan by the native
auto_initial_alignment), projection onto the scan along the face's forward direction (what a
front view shows), the scan's symmetry plane (native icp_similarity of the mirrored scan) and the
mirroring of left/right partners, once or live while an empty is moved; the empties' indices
and world positions for the fit.

Everything here works on the 68 landmarks (never per scan vertex in Python): the scan is read
with foreach_get and queried with Blender's ray_cast / closest_point_on_mesh or the native
PointCloudIndex.
"""
import bpy
import numpy as np
from mathutils import Matrix, Vector

from . import fitting, mesh_data, native

# Subject's side (iBUG: 36 is the subject's right outer eye corner); R/L partners swap names.
NAMES = (
    [f"jaw_R{8 - i}" for i in range(8)] + ["chin"] + [f"jaw_L{i - 8}" for i in range(9, 17)] +
    ["brow_R_outer", "brow_R_2", "brow_R_mid", "brow_R_4", "brow_R_inner",
     "brow_L_inner", "brow_L_4", "brow_L_mid", "brow_L_2", "brow_L_outer"] +
    ["nose_bridge_top", "nose_bridge_2", "nose_bridge_3", "nose_tip",
     "nose_R_wing", "nose_R", "subnasale", "nose_L", "nose_L_wing"] +
    ["eye_R_outer", "eye_R_upper_outer", "eye_R_upper_inner", "eye_R_inner", "eye_R_lower_inner",
     "eye_R_lower_outer", "eye_L_inner", "eye_L_upper_inner", "eye_L_upper_outer", "eye_L_outer",
     "eye_L_lower_outer", "eye_L_lower_inner"] +
    ["mouth_R_corner", "lip_upper_R_2", "lip_upper_R_1", "lip_upper_mid", "lip_upper_L_1", "lip_upper_L_2",
     "mouth_L_corner", "lip_lower_L_2", "lip_lower_L_1", "lip_lower_mid", "lip_lower_R_1", "lip_lower_R_2"] +
    ["inner_R_corner", "inner_upper_R", "inner_upper_mid", "inner_upper_L", "inner_L_corner", "inner_lower_L",
     "inner_lower_mid", "inner_lower_R"])
SET_ITEMS = [
    ("REQUIRED", "Required (5)", "Nose tip, outer eye corners and mouth corners: what the fitter needs. "
     "Enough for a roughly frontal scan with a calm face"),
    ("STANDARD", "Standard (12)", "The required ones plus chin, top of the nose bridge, subnasale, inner eye "
     "corners and lip middles: for posed or expressive scans (an open mouth, a smile)"),
    ("ALL", "All 68", "Every iBUG-68 landmark: when the jaw line, brows or lips must be pinned where you put "
     "them"),
]


# The iBUG-68 numbers come from the native core (_tsplinemm.ibug, core/ibug.h), read when first
# needed, so the add-on registers (and says why) without the module.

def ibug():
    return native.get().ibug


_mirror = None


def mirror_of(index):
    """Row of a landmark's left/right counterpart (itself on the midline): ibug68_mirror_rows."""
    global _mirror
    if _mirror is None:
        _mirror = tuple(int(j) for j in native.get().ibug68_mirror_rows(list(range(len(NAMES)))))
    return _mirror[index]


def required():
    """Nose tip, outer eye corners, mouth corners."""
    b = ibug()
    return (b.NOSE_TIP, b.RIGHT_EYE_OUTER, b.LEFT_EYE_OUTER, b.MOUTH_RIGHT, b.MOUTH_LEFT)


def landmark_set(key):
    """The iBUG-68 indices of a SET_ITEMS key, sorted."""
    b = ibug()
    if key == "REQUIRED":
        return tuple(sorted(required()))
    if key == "STANDARD":
        return tuple(sorted(required() + (b.CHIN, b.NOSE_BRIDGE_TOP, b.NOSE_BOTTOM, b.RIGHT_EYE_INNER,
                                          b.LEFT_EYE_INNER, b.UPPER_LIP_TOP, b.LOWER_LIP_BOTTOM)))
    return tuple(range(b.COUNT))


def eye_distance(positions):
    """Outer-eye-corner distance of landmark positions (an (68, 3) array or a dict by index)."""
    right, left = ibug().EYE_CORNERS
    return float(np.linalg.norm(np.asarray(positions[right]) - np.asarray(positions[left])))


def side(index):
    """'R', 'L' (the subject's) or '' on the midline."""
    tokens = NAMES[index].split("_")
    return "R" if "R" in tokens or any(t.startswith("R") and t[1:].isdigit() for t in tokens) else \
        "L" if "L" in tokens or any(t.startswith("L") and t[1:].isdigit() for t in tokens) else ""


def empty_name(face, index):
    return f"{face.name}_LM{index:02d}_{NAMES[index]}"


def fit_problem(indices):
    """What the fitter would refuse about this set of landmark indices ('' when fine)."""
    b = ibug()
    have = set(int(i) for i in indices)
    missing = [i for i in (b.NOSE_TIP, b.MOUTH_RIGHT, b.MOUTH_LEFT) if i not in have]
    outer, inner = (b.RIGHT_EYE_OUTER, b.LEFT_EYE_OUTER), (b.RIGHT_EYE_INNER, b.LEFT_EYE_INNER)
    if not (set(outer) <= have or set(inner) <= have):
        missing.append(f"{outer[0]}+{outer[1]} or {inner[0]}+{inner[1]}")
    return "" if not missing else "missing " + ", ".join(f"{m} ({NAMES[m]})" if isinstance(m, int) else m
                                                         for m in missing)


# --------------------------------------------------------------------------------------------
# Geometry


def reflect(points, point, normal):
    points = np.asarray(points, np.float64)
    return points - 2.0 * ((points - point) @ normal)[..., None] * normal


def plane_from_pairs(positions):
    """(point, unit normal subject's right -> left) from left/right landmark pairs, or None."""
    diffs, mids = [], []
    for i, p in positions.items():
        j = mirror_of(i)
        if side(i) == "R" and j in positions:
            diffs.append(positions[j] - p)
            mids.append(0.5 * (positions[j] + p))
        elif side(i) == "":
            mids.append(p)
    if not diffs:
        return None
    normal = np.sum(diffs, axis=0)
    length = np.linalg.norm(normal)
    if length == 0:
        return None
    return np.mean(mids, axis=0), normal / length


def refine_plane(scan_points, point, normal, center, radius, max_points=20000):
    """Symmetry plane of the scan near center: the scan mirrored across (point, normal) is matched
    to itself by the native similarity ICP (rigid); the composed improper motion is the refined
    reflection. Returns (point, normal, ok)."""
    tsm = native.get()
    pts = np.asarray(scan_points, np.float64)
    near = pts[np.linalg.norm(pts - center, axis=1) < radius]
    if len(near) < 200:
        return point, normal, False
    if len(near) > max_points:
        near = near[np.linspace(0, len(near) - 1, max_points).astype(np.int64)]
    index = tsm.PointCloudIndex(near)
    options = tsm.IcpOptions(with_scale=False, max_iterations=50)
    p, n = np.asarray(point, np.float64), np.asarray(normal, np.float64)
    for _ in range(2):
        motion, _report = tsm.icp_similarity(reflect(near, p, n), index, options=options)
        m = np.asarray(motion.matrix(), np.float64)
        house = np.eye(3) - 2.0 * np.outer(n, n)
        a = m[:3, :3] @ house
        b = m[:3, :3] @ (2.0 * n * (n @ p)) + m[:3, 3]
        values, vectors = np.linalg.eigh(0.5 * (a + a.T))
        n_new = vectors[:, 0] * np.sign(vectors[:, 0] @ n or 1.0)
        p_new = 0.5 * (p + (a @ p + b))
        if n_new @ n < np.cos(np.radians(25.0)) or abs((p_new - p) @ n) > 0.25 * radius or values[0] > -0.8:
            return point, normal, False
        p, n = p_new, n_new / np.linalg.norm(n_new)
    return p, n, True


class ScanSurface:
    """Snapping and projection onto a scan object (its evaluated mesh, world coordinates)."""

    def __init__(self, scan, depsgraph):
        self.scan = scan
        self.evaluated = scan.evaluated_get(depsgraph)
        self.matrix = self.evaluated.matrix_world.copy()
        self.inverse = self.matrix.inverted()
        self.has_faces = len(self.evaluated.data.polygons) > 0
        self._points = None
        self._index = None

    @property
    def points(self):
        """World positions of the scan's (evaluated) vertices, read once when first needed."""
        if self._points is None:
            mesh = self.evaluated.to_mesh()
            try:
                self._points = mesh_data.transform(self.matrix, mesh_data.coords(mesh))
            finally:
                self.evaluated.to_mesh_clear()
        return self._points

    def _nearest_vertex(self, p):
        if self._index is None:
            self._index = native.get().PointCloudIndex(self.points)
        idx, _ = self._index.nearest(np.asarray([p], np.float64))
        return self.points[int(idx[0])]

    def snap(self, p):
        """Closest point of the scan surface (or vertex, for a point cloud)."""
        if self.has_faces:
            ok, loc, _n, _i = self.evaluated.closest_point_on_mesh(self.inverse @ Vector(p))
            if ok:
                return np.array(self.matrix @ loc)
        return self._nearest_vertex(p)

    def project(self, p, forward, reach):
        """The scan point seen at p from the front: first hit of a ray from p + reach * forward
        toward -forward. Near the silhouette (jaw line, where such rays graze the surface) the hit
        can land far away: then, or without a hit, the closest scan point is taken."""
        closest = self.snap(p)
        if self.has_faces:
            origin = self.inverse @ Vector(p + reach * forward)
            direction = (self.inverse.to_3x3() @ Vector(-forward)).normalized()
            ok, loc, _n, _i = self.evaluated.ray_cast(origin, direction)
            if ok:
                hit = np.array(self.matrix @ loc)
                if np.linalg.norm(hit - p) <= max(2.0 * np.linalg.norm(closest - p), 0.02 * reach):
                    return hit
        return closest


# --------------------------------------------------------------------------------------------
# Default positions


def face_landmark_points(face, entry, depsgraph):
    """World positions of the model's landmark vertices on the face as shown (shape keys mixed)."""
    evaluated = face.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        points = mesh_data.transform(evaluated.matrix_world, mesh_data.coords(mesh))
    finally:
        evaluated.to_mesh_clear()
    return points[entry.landmark_vertices]


def _unit(v):
    v = np.asarray(v, np.float64)
    return v / max(np.linalg.norm(v), 1e-30)


def defaults(face, entry, surface, source, up, forward, depsgraph):
    """Initial landmark positions before projection: dict with positions (68, 3), forward, up,
    symmetry plane guess (point, normal), eye distance (world) and the source used."""
    points = face_landmark_points(face, entry, depsgraph)
    m3 = np.array(face.matrix_world.to_3x3(), np.float64)
    face_info = dict(positions=points, forward=_unit(m3 @ (0, 0, 1)), up=_unit(m3 @ (0, 1, 0)),
                     plane=(mesh_data.transform(face.matrix_world, np.zeros((1, 3)))[0], _unit(m3 @ (1, 0, 0))),
                     eye=eye_distance(points), source="face")
    if source == "FACE":
        return face_info
    if source == "AUTO":
        gaps = [np.linalg.norm(surface.snap(points[i]) - points[i]) for i in required()]
        if np.median(gaps) < 0.05 * max(face_info["eye"], 1e-30):
            return face_info  # the face already sits on the scan (fitted or placed there)
    if source == "FIT":
        return _from_quick_fit(face, entry, surface, up, forward, depsgraph)
    tsm = native.get()
    try:
        motion, report = tsm.auto_initial_alignment(entry.mean_surface, surface.points, np.asarray(up, np.float64),
                                                    np.asarray(forward, np.float64))
    except ValueError as e:
        raise ValueError(f"could not find the face on the scan ({e}); move the T-spline face onto it "
                         "(or fit once without landmarks) and place the landmarks from the face") from None
    positions = np.asarray(motion.apply(entry.mean_surface[entry.landmark_vertices]), np.float64)
    dirs = np.asarray(motion.apply_to_directions(np.eye(3)), np.float64)
    return dict(positions=positions, forward=_unit(dirs[2]), up=_unit(dirs[1]),
                plane=(np.asarray(motion.apply(np.zeros((1, 3))), np.float64)[0], _unit(dirs[0])),
                eye=eye_distance(positions),
                source="aligned model" + ("" if report.converged else " (alignment not converged)"))


def _from_quick_fit(face, entry, surface, up, forward, depsgraph):
    """A landmark-free fit (shape units only) of the face's model; the face itself is not changed."""
    vertices, tris = fitting.scan_arrays(surface.scan, depsgraph)
    result = fitting.run_fit(entry.fitter, fitting.fit_arguments(vertices, tris, "tsmm-su", up, forward))
    positions = np.asarray(result["fitted"], np.float64)[entry.landmark_vertices]
    m = np.asarray(result["model_to_scan"], np.float64)[:3, :3]
    origin = np.asarray(result["model_to_scan"], np.float64)[:3, 3]
    return dict(positions=positions, forward=_unit(m[:, 2]), up=_unit(m[:, 1]), plane=(origin, _unit(m[:, 0])),
                eye=eye_distance(positions), source="quick landmark-free fit")


def symmetrize(positions, point, normal):
    """Left/right partners mirror each other across the plane (their average), midline landmarks
    lie on it. positions: dict index -> (3,) world."""
    out = dict(positions)
    for i, p in positions.items():
        j = mirror_of(i)
        if j == i:
            out[i] = p - ((p - point) @ normal) * normal
        elif side(i) == "R" and j in positions:
            mean = 0.5 * (p + reflect(positions[j], point, normal))
            out[i], out[j] = mean, reflect(mean, point, normal)
    return out


# --------------------------------------------------------------------------------------------
# Empties and the stored plane


def landmark_objects(face):
    coll = face.tsplinemm.landmarks
    if coll is None:
        return []
    return sorted((o for o in coll.all_objects if o.tsplinemm.role == "LANDMARK" and o.tsplinemm.landmark_index >= 0),
                  key=lambda o: o.tsplinemm.landmark_index)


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
        raise fitting.ScanError("two landmark empties have the same iBUG-68 index")
    return indices, positions


def positions_of(objs):
    return {o.tsplinemm.landmark_index: np.array(o.matrix_world.translation) for o in objs}


def store_plane(face, scan, point, normal):
    """The plane in the scan's local frame (it moves with the scan)."""
    pg = face.tsplinemm
    inv = scan.matrix_world.inverted()
    pg.symmetry_point = inv @ Vector(point)
    pg.symmetry_normal = (scan.matrix_world.to_3x3().transposed() @ Vector(normal)).normalized()


def world_plane(face):
    """(point, unit normal) in world coordinates, or None when not estimated."""
    pg = face.tsplinemm
    scan = pg.landmark_scan
    normal = Vector(pg.symmetry_normal)
    if scan is None or normal.length == 0:
        return None
    m = scan.matrix_world
    n = (m.inverted().to_3x3().transposed() @ normal).normalized()
    return np.array(m @ Vector(pg.symmetry_point)), np.array(n)


_written = {}  # empty name -> world location the add-on just gave it (not a user move)


def set_location(obj, location):
    m = obj.matrix_world.copy()
    m.translation = Vector(location)
    obj.matrix_world = m
    _written[obj.name] = tuple(float(x) for x in location)


def _is_our_move(obj):
    written = _written.pop(obj.name, None)
    return written is not None and (Vector(written) - obj.matrix_world.translation).length <= 1e-6 * max(
        1.0, Vector(written).length)


def mirror_partner(face, obj, surface=None, plane=None):
    """Moves obj's partner to obj's mirror position (snapped to the scan). Returns the partner."""
    plane = plane or world_plane(face)
    if plane is None:
        return None
    index = obj.tsplinemm.landmark_index
    partner_index = mirror_of(index)
    if partner_index == index:
        return None
    partner = next((o for o in landmark_objects(face) if o.tsplinemm.landmark_index == partner_index), None)
    if partner is None:
        return None
    target = reflect(np.array(obj.matrix_world.translation), *plane)
    if surface is not None:
        target = surface.snap(target)
    set_location(partner, target)
    return partner


def landmarks_moved(objects):
    """Depsgraph handler part: with the face's Symmetric option on, a landmark the user moved
    drags its partner to the mirror position (both moved together: left alone)."""
    moved = [o for o in objects if not _is_our_move(o)]
    names = {o.name for o in moved}
    surfaces = {}
    for obj in moved:
        face = obj.tsplinemm.face
        if face is None or face.tsplinemm.role != "FACE" or not face.tsplinemm.landmarks_symmetric:
            continue
        index = obj.tsplinemm.landmark_index
        if not 0 <= index < len(NAMES) or mirror_of(index) == index:
            continue
        partner = next((o for o in landmark_objects(face) if o.tsplinemm.landmark_index == mirror_of(index)), None)
        if partner is None or partner.name in names:
            continue
        scan = face.tsplinemm.landmark_scan
        surface = None
        if scan is not None and scan.type == "MESH":
            if scan.name not in surfaces:
                surfaces[scan.name] = ScanSurface(scan, bpy.context.evaluated_depsgraph_get())
            surface = surfaces[scan.name]
        mirror_partner(face, obj, surface)


def symmetry_setting_changed(face):
    """Symmetric switched on: estimate the plane from the placed pairs if there is none yet."""
    pg = face.tsplinemm
    if not pg.landmarks_symmetric or Vector(pg.symmetry_normal).length > 0 or pg.landmark_scan is None:
        return
    plane = plane_from_pairs(positions_of(landmark_objects(face)))
    if plane is not None:
        surface = ScanSurface(pg.landmark_scan, bpy.context.evaluated_depsgraph_get())
        eye = _eye_of(positions_of(landmark_objects(face)))
        point, normal, _ok = refine_plane(surface.points, *plane, center=plane[0], radius=1.3 * eye)
        store_plane(face, pg.landmark_scan, point, normal)


def _eye_of(positions):
    if all(i in positions for i in ibug().EYE_CORNERS):
        return eye_distance(positions)
    pts = np.array(list(positions.values()))
    return float(np.linalg.norm(np.ptp(pts, axis=0))) if len(pts) > 1 else 1.0


# --------------------------------------------------------------------------------------------
# Placement (the operator's work)


def place(context, face, entry, scan, indices, symmetric=False, source="AUTO", up=(0, 0, 1), forward=(0, -1, 0),
          only_missing=False):
    """Places (or moves) the empties of `indices` on the scan. Returns a summary dict."""
    depsgraph = context.evaluated_depsgraph_get()
    surface = ScanSurface(scan, depsgraph)
    if len(surface.points) == 0:
        raise ValueError(f"the scan '{scan.name}' has no vertices")
    start = defaults(face, entry, surface, source, up, forward, depsgraph)
    eye = max(start["eye"], 1e-12)
    fwd = start["forward"]
    existing = {o.tsplinemm.landmark_index: o for o in landmark_objects(face)}
    todo = [i for i in indices if not (only_missing and i in existing)]
    positions = {i: surface.project(start["positions"][i], fwd, reach=1.5 * eye) for i in todo}
    # Adjusted landmarks the user keeps count for the plane too.
    known = {**positions_of(existing.values()), **positions}
    guess = plane_from_pairs(known) or start["plane"]
    center = np.mean([known[i] for i in known], axis=0)
    point, normal, refined = refine_plane(surface.points, guess[0], guess[1], center=center, radius=1.3 * eye)
    if symmetric:
        positions = {i: surface.snap(p) for i, p in symmetrize(positions, point, normal).items()}
    coll = face.tsplinemm.landmarks
    if coll is None or coll.name not in bpy.data.collections:
        coll = bpy.data.collections.new(face.name + "_landmarks")
        context.scene.collection.children.link(coll)
        face.tsplinemm.landmarks = coll
    elif coll not in context.scene.collection.children_recursive:  # unlinked by the user since
        context.scene.collection.children.link(coll)
    size = max(0.03 * eye, 1e-5)
    for i in todo:  # at most 68 landmarks, not a per-vertex loop
        empty = existing.get(i)
        if empty is None:
            empty = bpy.data.objects.new(empty_name(face, i), None)
            empty.empty_display_type = "SPHERE"
            coll.objects.link(empty)
            empty.tsplinemm.role = "LANDMARK"
            empty.tsplinemm.landmark_index = i
            empty.tsplinemm.face = face
        empty.empty_display_size = size
        set_location(empty, positions[i])
    pg = face.tsplinemm
    pg.landmark_scan = scan
    store_plane(face, scan, point, normal)
    pg.landmarks_symmetric = symmetric
    all_indices = sorted(set(existing) | set(todo))
    return dict(placed=len(todo), kept=len(existing) - len(set(existing) & set(todo)), collection=coll.name,
                source=start["source"], plane_refined=refined, forward=fwd, up=start["up"], eye=eye,
                center=center, problem=fit_problem(all_indices))


def mirror(face, mode="ACTIVE", selected=()):
    """Mirrors landmarks across the stored plane: ACTIVE (the selected ones onto their partners),
    RIGHT_TO_LEFT, LEFT_TO_RIGHT, or AVERAGE (both sides meet halfway). Returns the count moved."""
    plane = world_plane(face)
    if plane is None:
        raise ValueError("no symmetry plane yet: place the landmarks with Place Landmarks first")
    pg = face.tsplinemm
    surface = ScanSurface(pg.landmark_scan, bpy.context.evaluated_depsgraph_get()) \
        if pg.landmark_scan is not None and pg.landmark_scan.type == "MESH" else None
    objs = landmark_objects(face)
    by_index = {o.tsplinemm.landmark_index: o for o in objs}
    moved = 0
    if mode == "AVERAGE":
        new = symmetrize(positions_of(objs), *plane)
        for i, p in new.items():
            set_location(by_index[i], surface.snap(p) if surface is not None else p)
            moved += 1
        return moved
    if mode == "ACTIVE":
        sources = [o for o in selected if o.tsplinemm.role == "LANDMARK" and o.tsplinemm.face == face]
    else:
        want = "R" if mode == "RIGHT_TO_LEFT" else "L"
        sources = [o for o in objs if side(o.tsplinemm.landmark_index) == want]
    names = {o.name for o in sources}
    for obj in sources:
        partner_index = mirror_of(obj.tsplinemm.landmark_index)
        partner = by_index.get(partner_index)
        if partner is None or partner.name in names and mode == "ACTIVE":
            continue
        if mirror_partner(face, obj, surface, plane) is not None:
            moved += 1
    return moved


def snap_to_scan(scene):
    """Snapping to faces while landmark empties are moved; the settings it replaces are kept on the
    scene and come back with restore_snap (so cage edits later do not snap)."""
    ts, pg = scene.tool_settings, scene.tsplinemm
    if not pg.snap_saved:
        pg.saved_use_snap = ts.use_snap
        pg.saved_snap_elements = ",".join(sorted(ts.snap_elements))
        pg.snap_saved = True
    ts.use_snap = True
    ts.snap_elements = {"FACE"}


def restore_snap(scene):
    """Puts back the snapping settings snap_to_scan replaced. Returns True when it did."""
    ts, pg = scene.tool_settings, scene.tsplinemm
    if not pg.snap_saved:
        return False
    ts.use_snap = pg.saved_use_snap
    ts.snap_elements = set(e for e in pg.saved_snap_elements.split(",") if e) or {"INCREMENT"}
    pg.snap_saved = False
    return True


def view_matrix(forward, up):
    """Rotation of a 3D View looking at the face from the front (view -Z = -forward, view Y = up)."""
    back = _unit(forward)
    up = _unit(np.asarray(up, np.float64) - (np.asarray(up, np.float64) @ back) * back)
    right = np.cross(up, back)
    return Matrix([list(right), list(up), list(back)]).transposed()
