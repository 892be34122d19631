"""Synthetic scans generated from ICT-FaceKit, and the scores of the paper's protocol (Sec. 4).

Faces are drawn from the full ICT identity space (100 modes, weights ~ N(0, 1)) plus chosen
expressions, re-triangulated (1-to-4 subdivision with jittered new vertices, so they share no
topology with the template), posed randomly in other units, with click-noise landmarks.
"""
import numpy as np

FACE_VERTICES = 9409
NARROW_VERTICES = 6706
EYE_CORNERS = (1507, 3721)  # iBUG 36 and 45 in ICT's topology


def ibug():
    """The native module's iBUG-68 numbering (_tsplinemm.ibug); imported when first needed, so
    callers can put the build folder on sys.path after importing this module."""
    import _tsplinemm

    return _tsplinemm.ibug


def face_triangles(facekit, count=FACE_VERTICES):
    f = facekit.faces
    keep = (f < count).all(axis=1) | ((f[:, :3] < count).all(axis=1) & (f[:, 3] == -1))
    f = f[keep]
    tris = [f[:, [0, 1, 2]], f[f[:, 3] >= 0][:, [0, 2, 3]]]
    return np.vstack(tris)


def draw_face(facekit, rng, identity_scale=1.0, expressions=None):
    """Vertices of a random ICT face (face area) and its neutral version."""
    alpha = rng.normal(scale=identity_scale, size=len(facekit.identity_modes))
    neutral = facekit.neutral.copy()
    for a, mode in zip(alpha, facekit.identity_modes):
        neutral += a * mode
    posed = neutral.copy()
    for name, weight in (expressions or {}).items():
        posed += weight * facekit.expression_modes[facekit.expression_names.index(name)]
    return posed[:FACE_VERTICES], neutral[:FACE_VERTICES]


def subdivide(vertices, triangles, rng, jitter=0.25):
    """1-to-4 split; new vertices move randomly along their edge so no template vertex pattern
    survives except the original corners."""
    edges = np.sort(np.vstack([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    t = 0.5 + rng.uniform(-jitter, jitter, size=(len(unique), 1))
    mids = vertices[unique[:, 0]] * (1 - t) + vertices[unique[:, 1]] * t
    n, m = len(vertices), len(triangles)
    e = inverse.reshape(3, m).T + n
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    ab, bc, ca = e[:, 0], e[:, 1], e[:, 2]
    tris = np.vstack([np.column_stack([a, ab, ca]), np.column_stack([ab, b, bc]),
                      np.column_stack([ca, bc, c]), np.column_stack([ab, bc, ca])])
    return np.vstack([vertices, mids]), tris


def random_pose(rng, units=10.0, max_angle_deg=20.0):
    """4x4 similarity: cm -> other units (10 = mm), random rotation, random translation."""
    angles = np.radians(rng.uniform(-max_angle_deg, max_angle_deg, 3))
    cx, cy, cz = np.cos(angles)
    sx, sy, sz = np.sin(angles)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    m = np.eye(4)
    m[:3, :3] = units * rz @ ry @ rx
    m[:3, 3] = rng.uniform(-50, 50, 3) * units
    return m


def apply(m, points):
    return points @ m[:3, :3].T + m[:3, 3]


def landmark_clicks(facekit, posed_vertices, rng, noise_fraction=0.01, indices=None):
    """iBUG-68 landmark positions with click noise (fraction of the eye-corner distance)."""
    indices = np.arange(ibug().COUNT) if indices is None else np.asarray(indices)
    eye = np.linalg.norm(posed_vertices[EYE_CORNERS[0]] - posed_vertices[EYE_CORNERS[1]])
    pos = posed_vertices[facekit.landmarks68[indices]]
    return indices, pos + rng.normal(scale=noise_fraction * eye / np.sqrt(3), size=pos.shape)


def neutral_scan(facekit, triangles, rng):
    """The scan of the paper's Table 2: a random neutral face re-triangulated, in a random pose and
    in mm, cm or m, with its iBUG-68 landmarks clicked. Returns a dict: vertices, faces (the
    scan), truth (the posed template vertices), eye (eye-corner distance), indices, landmarks."""
    posed, _neutral = draw_face(facekit, rng)
    verts, faces = subdivide(posed, triangles, rng)
    pose = random_pose(rng, units=float(rng.choice([10.0, 1.0, 0.01])))
    truth = apply(pose, posed)
    eye = np.linalg.norm(truth[EYE_CORNERS[0]] - truth[EYE_CORNERS[1]])
    indices, landmarks = landmark_clicks(facekit, truth, rng)
    return dict(vertices=apply(pose, verts), faces=faces, truth=truth, eye=eye, indices=indices,
                landmarks=landmarks)


def depth_camera(vertices, triangles, rng, view=(0.0, 0.0, 1.0), noise_fraction=0.003, holes=4):
    """Front-view depth-camera-like point cloud: visible side only (normal toward the camera and
    first hit along the view ray on a 2D grid), Gaussian noise, a few holes."""
    view = np.asarray(view, float) / np.linalg.norm(view)
    v0, v1, v2 = (vertices[triangles[:, k]] for k in range(3))
    normals = np.cross(v1 - v0, v2 - v0)
    facing = normals @ view > 0
    # Visibility: per image cell keep the vertex nearest to the camera.
    up = np.array([0.0, 1.0, 0.0]) - view[1] * view
    up /= np.linalg.norm(up)
    right = np.cross(up, view)
    uv = np.column_stack([vertices @ right, vertices @ up])
    depth = vertices @ view
    size = np.ptp(uv, axis=0).max()
    cell = size / 220
    ij = np.floor((uv - uv.min(axis=0)) / cell).astype(int)
    key = ij[:, 0] * 100000 + ij[:, 1]
    order = np.lexsort((-depth, key))
    first = np.ones(len(order), bool)
    first[1:] = key[order[1:]] != key[order[:-1]]
    visible = np.zeros(len(vertices), bool)
    visible[order[first]] = True
    front = np.zeros(len(vertices), bool)
    front[triangles[facing].ravel()] = True
    keep = visible & front
    for _ in range(holes):
        centre = uv[rng.choice(np.flatnonzero(keep))]
        keep &= np.linalg.norm(uv - centre, axis=1) > rng.uniform(0.02, 0.05) * size
    pts = vertices[keep]
    extent = np.linalg.norm(np.ptp(vertices, axis=0))
    return pts + rng.normal(scale=noise_fraction * extent / np.sqrt(3), size=pts.shape)


def cut_lip_hole(facekit, vertices, faces, truth, radius):
    """The scan (vertices, triangles) with a hole of `radius` x the eye-corner distance cut
    between the lips of the true surface (`truth`, template vertices), as scanners leave there."""
    eye = np.linalg.norm(truth[EYE_CORNERS[0]] - truth[EYE_CORNERS[1]])
    lips = truth[facekit.landmarks68[[ibug().INNER_UPPER_LIP, ibug().INNER_LOWER_LIP]]].mean(axis=0)
    kept = np.linalg.norm(vertices - lips, axis=1) > radius * eye
    remap = np.cumsum(kept) - 1
    return vertices[kept], remap[faces[kept[faces].all(axis=1)]]


def smiling_face_with_lip_hole(facekit, seed, radius):
    """A random identity smiling on one side (facekit with mouthSmile_L and _R), re-triangulated,
    in mm and a random pose, with a hole of `radius` x the eye distance cut between the lips.
    Returns (scan vertices, triangles, true surface)."""
    rng = np.random.default_rng(seed)
    smile = {str(rng.choice(["mouthSmile_L", "mouthSmile_R"])): float(rng.uniform(0.4, 0.9))}
    posed, _ = draw_face(facekit, rng, expressions=smile)
    verts, faces = subdivide(posed, face_triangles(facekit), rng)
    pose = random_pose(rng, units=10.0)
    truth = apply(pose, posed)
    return (*cut_lip_hole(facekit, apply(pose, verts), faces, truth, radius), truth)


# The expressions face_area_scan draws from (a facekit read with these).
FACE_AREA_EXPRESSIONS = ["mouthSmile_L", "mouthSmile_R", "jawOpen", "eyeBlink_L", "mouthPucker",
                         "browInnerUp_L"]


def expression_scan(facekit, seed, expressions):
    """A random identity of all 100 modes with `expressions` on, re-triangulated, landmarks
    clicked, in the model's frame and units. Returns (vertices, faces, landmark indices, landmark
    positions, true posed face, true neutral face, eye distance)."""
    rng = np.random.default_rng(seed)
    posed, neutral = draw_face(facekit, rng, expressions=expressions)
    verts, faces = subdivide(posed, face_triangles(facekit), rng)
    idx, lm = landmark_clicks(facekit, posed, rng)
    eye = np.linalg.norm(posed[EYE_CORNERS[0]] - posed[EYE_CORNERS[1]])
    return verts, faces, idx, lm, posed, neutral, eye


def face_area_scan(facekit, seed):
    """Another person's face area only (as face scanners crop it): a random identity of all 100
    modes with two random expressions of `facekit`'s, re-triangulated, in mm in a random pose.
    Returns (scan vertices, triangles, true surface)."""
    rng = np.random.default_rng(seed)
    expressions = {str(n): float(rng.uniform(0.2, 0.9))
                   for n in rng.choice(list(facekit.expression_names), 2, replace=False)}
    posed, _ = draw_face(facekit, rng, expressions=expressions)
    verts, faces = subdivide(posed, face_triangles(facekit), rng)
    pose = random_pose(rng, units=10.0)
    return apply(pose, verts), faces, apply(pose, posed)


def half_face(facekit, rng, units=10.0):
    """A random neutral face with one side cut off beyond the outer eye corner (iBUG 36), in a
    random pose: the scan (vertices, triangles, landmarks on what is left), the complete truth and
    which narrow-area vertices the scan misses."""
    tris = face_triangles(facekit)
    face, _ = draw_face(facekit, rng)
    corner = face[EYE_CORNERS[0], 0]
    keep = face[:, 0] * np.sign(corner) < abs(corner)
    remap = -np.ones(len(face), int)
    remap[keep] = np.arange(keep.sum())
    posed = apply(random_pose(rng, units=units), face)
    idx, lm = landmark_clicks(facekit, posed, rng)
    on = keep[facekit.landmarks68[idx]]
    return dict(vertices=posed[keep], faces=remap[tris[keep[tris].all(axis=1)]], indices=idx[on],
                landmarks=lm[on], truth=posed, truth_faces=tris, hidden=~keep[:NARROW_VERTICES],
                eye=np.linalg.norm(posed[EYE_CORNERS[0]] - posed[EYE_CORNERS[1]]))


def turned_face(facekit, seed, turn, crop=None, expressions=None):
    """A random face (with `expressions`) turned `turn` degrees about the up axis and tipped 5°,
    in mm, re-triangulated; with `crop`, cut to that many eye distances round the nose tip. Returns
    the scan, its axes (up, forward), the true surface and the eye-corner distance."""
    rng = np.random.default_rng(seed)
    posed, _ = draw_face(facekit, rng, expressions=expressions)
    verts, faces = subdivide(posed, face_triangles(facekit), rng)
    a, b = np.radians(turn), np.radians(5)
    rotation = (np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]) @
                np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]]))
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = 10 * rotation, rng.uniform(-50, 50, 3)
    scan, truth = apply(pose, verts), apply(pose, posed)
    eye = np.linalg.norm(truth[EYE_CORNERS[0]] - truth[EYE_CORNERS[1]])
    if crop:
        keep = np.linalg.norm(scan - truth[facekit.landmarks68[ibug().NOSE_TIP]], axis=1) < crop * eye
        remap = -np.ones(len(keep), int)
        remap[keep] = np.arange(keep.sum())
        scan, faces = scan[keep], remap[faces[keep[faces].all(axis=1)]]
    return dict(vertices=scan, faces=faces, up=rotation[:, 1], forward=rotation[:, 2], truth=truth, eye=eye)


class SurfaceDistance:
    """Distance from points to a triangle mesh, via its densely subdivided vertices and the
    tangent plane there (second-order accurate)."""

    def __init__(self, tsm, vertices, triangles, rng=None):
        rng = rng or np.random.default_rng(0)
        v, t = vertices, triangles
        for _ in range(2):
            v, t = subdivide(v, t, rng, jitter=0.0)
        n = np.zeros_like(v)
        fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        for k in range(3):
            np.add.at(n, t[:, k], fn)
        self.normals = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        self.points = v
        self.spacing = np.median(np.linalg.norm(v[t[:, 0]] - v[t[:, 1]], axis=1))
        self.index = tsm.PointCloudIndex(v)

    def __call__(self, queries):
        idx, _ = self.index.nearest(queries)
        d = queries - self.points[idx]
        normal = np.einsum("ij,ij->i", d, self.normals[idx])
        lateral = np.sqrt(np.maximum((d * d).sum(axis=1) - normal ** 2, 0))
        return np.where(lateral < self.spacing, np.abs(normal), np.linalg.norm(d, axis=1))


def scores(tsm, fitted, truth_vertices, truth_triangles, fitted_triangles, eye_distance,
           region=NARROW_VERTICES, mask=None):
    """Paper-style errors in % of the eye-corner distance over the narrow face area: surface
    distance both ways and per-vertex correspondence error. `mask` (booleans over the region's
    vertices) scores only those vertices: the fitted ones to the true surface, the true ones to
    the fitted surface, and their correspondence."""
    keep = np.ones(region, bool) if mask is None else np.asarray(mask, bool)
    to_truth = SurfaceDistance(tsm, truth_vertices, truth_triangles)(fitted[:region][keep])
    narrow_tris = fitted_triangles[(fitted_triangles < region).all(axis=1)]
    from_truth = SurfaceDistance(tsm, fitted, narrow_tris)(truth_vertices[:region][keep])
    correspondence = np.linalg.norm(fitted[:region][keep] - truth_vertices[:region][keep], axis=1)
    pct = 100.0 / eye_distance
    return {
        "surface_pct": pct * 0.5 * (to_truth.mean() + from_truth.mean()),
        "fit_to_truth_pct": pct * to_truth.mean(),
        "truth_to_fit_pct": pct * from_truth.mean(),
        "correspondence_pct": pct * correspondence.mean(),
    }


def sequence(facekit, seed, frames=10, expressions=("jawOpen", "mouthSmile_L"), held_out=(),
             units=10.0, max_turn_deg=10.0):
    """One person's frames (a 4-D capture): a random identity of all 100 modes whose in-model
    `expressions` follow smooth random curves in [0, 0.8] over the frames; each name of
    `held_out` (expressions the fitting model lacks) is on at 0.5 for a run of fewer than half
    of the frames. Every frame is re-triangulated, posed (a random pose, the head turning up to
    `max_turn_deg` from it and moving) and its landmarks clicked. Returns a list of dicts:
    vertices, faces, landmark_indices, landmark_positions, truth (the posed face), neutral (the
    true neutral in the frame's pose), weights ({name: weight}), eye (eye-corner distance)."""
    rng = np.random.default_rng(seed)
    tris = face_triangles(facekit)
    alpha = rng.normal(size=len(facekit.identity_modes))
    neutral = facekit.neutral + np.tensordot(alpha, facekit.identity_modes, axes=1)
    base = random_pose(rng, units=units)
    t = np.arange(frames) / max(frames - 1, 1)
    curves = {}
    for name in expressions:
        phase, speed = rng.uniform(0, 2 * np.pi), rng.uniform(0.3, 1.0)
        curves[name] = 0.4 + 0.4 * np.sin(2 * np.pi * speed * t + phase)
    for name in held_out:
        length = max(1, (frames - 1) // 3)
        start = int(rng.integers(0, frames - length + 1))
        curves[name] = np.where((np.arange(frames) >= start) & (np.arange(frames) < start + length),
                                0.5, 0.0)
    out = []
    for f in range(frames):
        weights = {name: float(curve[f]) for name, curve in curves.items()}
        posed = neutral.copy()
        for name, w in weights.items():
            posed += w * facekit.expression_modes[facekit.expression_names.index(name)]
        posed, face_neutral = posed[:FACE_VERTICES], neutral[:FACE_VERTICES]
        verts, faces = subdivide(posed, tris, rng)
        turn = random_pose(rng, units=1.0, max_angle_deg=max_turn_deg)
        turn[:3, 3] = rng.uniform(-1, 1, 3)  # cm
        pose = base @ turn
        truth = apply(pose, posed)
        idx, lm = landmark_clicks(facekit, truth, rng)
        out.append(dict(vertices=apply(pose, verts), faces=faces, landmark_indices=idx,
                        landmark_positions=lm, truth=truth, neutral=apply(pose, face_neutral),
                        weights={n: w for n, w in weights.items() if n not in held_out},
                        eye=np.linalg.norm(truth[EYE_CORNERS[0]] - truth[EYE_CORNERS[1]])))
    return out
