"""Scans made the way a single-view structured-light scanner makes them, from ICT-FaceKit faces.

The whole head is sampled (face, head and neck, eyeballs, mouth socket; optionally a generated
hair cap and shoulders), turned in front of the scanner, and seen from one view: per camera pixel
(anisotropic pixels) the front-most sample, kept only where the projector, a few degrees to the
side, sees it too, and thinned where the surface turns away (uneven sampling). What is left is
re-triangulated as a 2.5-D Delaunay mesh in the view plane, so triangles bridge what the scanner
cannot see into: the nostrils, the eye openings, the gap between the lips. Then depth noise,
holes, an optional face-only crop (just below the chin, above the brows, at the temples), and a
similarity into mm, cm or m. Landmarks are clicked on the true surface with 0.5 % of the eye
distance of noise.

scanner_scan(facekit, rng, case) returns the scan and its truth; CASES names the cases that
scripts/evaluate.py fits; seen_vertices(tsm, scan) the true vertices the scan covers, over which
it also scores the fits; compare_rule(...) a rule's figures on and off over a few scans;
check_bridge_rule(...) that a rule on a scan's bridges leaves a fit without them alone.
"""
import numpy as np
from scipy.spatial import Delaunay

import synthetic as syn

HEAD_AND_NECK = (9409, 11248)
MOUTH_SOCKET = (11248, 13294)
EYEBALLS = (21451, 24591)
REQUIRED_FIVE = (36, 45, 30, 48, 54)  # the landmarks the CLI needs: outer eye corners, nose tip, mouth corners
# Landmarks scored per landmark (iBUG-68): eye corners, nasion, nose tip, nostrils, mouth corners,
# lip midpoints (outer and inner), chin.
SCORED = (36, 39, 42, 45, 27, 30, 31, 35, 48, 51, 54, 57, 62, 66, 8)
HELD_OUT = (39, 42, 51, 57)  # the held-out four (inner eye corners, lip midpoints)

# Each case: surroundings, eyes, head turn about the up axis (degrees, either side), tip (degrees),
# units (cm -> unit), pixel size (fraction of the eye distance) and aspect, crop; optional
# switches (experiments/scanner_effects.py): eyeballs, projector (its shadows), noise (scale).
CASES = {
    "neck+hair, eyes open, turned 30-40°, mm": dict(
        hair=True, shoulders=False, blink=0.0, turn=(30, 40), tip=5, units=10.0, pixel=0.012, aspect=1.6,
        crop=False),
    "neck+shoulders, eyes closed, turned <15°, cm": dict(
        hair=False, shoulders=True, blink=1.0, turn=(0, 15), tip=5, units=1.0, pixel=0.015, aspect=1.3,
        crop=False),
    "face-only crop, low resolution, eyes closed, turned 30-40°, m": dict(
        hair=False, shoulders=False, blink=1.0, turn=(30, 40), tip=5, units=0.01, pixel=0.035, aspect=1.4,
        crop=True),
    "hair+shoulders, eyes open, frontal, mm": dict(
        hair=True, shoulders=True, blink=0.0, turn=(0, 8), tip=3, units=10.0, pixel=0.01, aspect=2.0,
        crop=False),
}


def part_triangles(facekit, first, stop):
    """Triangles of the ICT parts whose vertices lie in [first, stop) (quads split in two)."""
    f = facekit.faces
    inside = lambda c: (c >= first) & (c < stop)  # noqa: E731
    tri = inside(f[:, :3]).all(axis=1) & (f[:, 3] == -1)
    quad = inside(f).all(axis=1)
    return np.vstack([f[tri | quad][:, [0, 1, 2]], f[quad][:, [0, 2, 3]]])


def vertex_normals(vertices, triangles):
    n = np.zeros_like(vertices)
    fn = np.cross(vertices[triangles[:, 1]] - vertices[triangles[:, 0]],
                  vertices[triangles[:, 2]] - vertices[triangles[:, 0]])
    for k in range(3):
        np.add.at(n, triangles[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def rotation(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.radians(degrees)
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


def shoulders(neck_bottom_y, eye):
    """A generated torso top below the neck: the front half of an elliptic cylinder with sloping
    shoulders (grid mesh, cm, the head's frame)."""
    u, v = np.meshgrid(np.linspace(-1, 1, 61), np.linspace(0, 1, 25))
    x = 2.3 * eye * u
    y = neck_bottom_y + 0.2 * eye - 0.9 * eye * u ** 2 - 1.6 * eye * v
    z = -0.3 * eye + 1.1 * eye * np.sqrt(np.maximum(1 - u ** 2, 0.0))
    vertices = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    rows, cols = u.shape
    i = (np.arange(rows - 1)[:, None] * cols + np.arange(cols - 1)[None, :]).ravel()
    tris = np.vstack([np.column_stack([i, i + cols, i + 1]), np.column_stack([i + 1, i + cols, i + cols + 1])])
    return vertices, tris


def hair_cap(vertices, triangles, rng, eye, brow_y, forehead_z):
    """The head-and-neck part with a generated hair cap: vertices above the brows and behind the
    forehead pushed out along their normals by 0.1-0.25 x the eye distance, with a smooth random
    thickness (lumps)."""
    normals = vertex_normals(vertices, triangles)
    height = np.clip((vertices[:, 1] - brow_y - 0.3 * eye) / (0.4 * eye), 0, 1)
    behind = np.clip((forehead_z - vertices[:, 2]) / (0.3 * eye), 0, 1)
    waves = rng.normal(size=(3, 3))
    phase = rng.uniform(0, 2 * np.pi, 3)
    lumps = sum(np.sin(vertices @ w / eye * 2.5 + p) for w, p in zip(waves, phase)) / 3
    thickness = eye * (0.17 + 0.08 * lumps) * height ** 2 * (3 - 2 * height) * behind
    return vertices + normals * thickness[:, None]


def sample_surface(vertices, triangles, rng, count):
    """`count` points on the triangles, uniform by area, with their triangle's normal."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    area = np.linalg.norm(cross, axis=1)
    which = rng.choice(len(triangles), size=count, p=area / area.sum())
    r1, r2 = rng.random((2, count, 1))
    s = np.sqrt(r1)
    points = a[which] * (1 - s) + b[which] * (s * (1 - r2)) + c[which] * (s * r2)
    return points, cross[which] / np.maximum(area[which, None], 1e-300)


def front_most(uv, depth, cell):
    """Index of the front-most point (largest depth toward the viewer) in each view-plane cell
    (`cell` = (du, dv)), and for every point the front-most depth of its cell."""
    ij = np.floor((uv - uv.min(axis=0)) / np.asarray(cell)).astype(np.int64)
    key = ij[:, 0] * (ij[:, 1].max() + 1) + ij[:, 1]
    order = np.lexsort((-depth, key))
    first = np.ones(len(order), bool)
    first[1:] = key[order[1:]] != key[order[:-1]]
    winners = order[first]
    cell_of = np.searchsorted(key[winners], key)
    return winners, depth[winners][cell_of]


def scanner_scan(facekit, rng, case):
    """A scan of a random identity (all 100 modes) made like a single-view scanner, `case` one of
    CASES' values. Returns a dict: vertices, faces (the scan), indices / landmarks (the five the CLI
    needs, clicked with 0.5 % noise), truth (the face area's true surface, template vertices, in the
    scan's frame), up / forward (the head's axes in the scan's frame), eye (eye-corner distance in
    scan units), head_frame (4x4 from the scan's frame back to the head's, cm) and turn (degrees
    about the up axis)."""
    expressions = {"eyeBlink_L": case["blink"], "eyeBlink_R": case["blink"]} if case["blink"] else {}
    alpha = rng.normal(size=len(facekit.identity_modes))
    head = facekit.neutral.copy()
    for a, mode in zip(alpha, facekit.identity_modes):
        head += a * mode
    for name, weight in expressions.items():
        head += weight * facekit.expression_modes[facekit.expression_names.index(name)]
    eye = np.linalg.norm(head[syn.EYE_CORNERS[0]] - head[syn.EYE_CORNERS[1]])
    lm68 = facekit.landmarks68
    brow_y = head[lm68[[19, 24]], 1].mean()

    # The scene: face, head and neck (with hair), mouth socket, eyeballs, shoulders.
    parts = []
    face_tris = syn.face_triangles(facekit)
    parts.append((head, face_tris))
    neck_tris = part_triangles(facekit, *HEAD_AND_NECK)
    neck_vertices = hair_cap(head, neck_tris, rng, eye, brow_y, head[lm68[27], 2]) if case["hair"] else head
    parts.append((neck_vertices, neck_tris))
    parts.append((head, part_triangles(facekit, *MOUTH_SOCKET)))
    if case.get("eyeballs", True):
        parts.append((head, part_triangles(facekit, *EYEBALLS)))
    if case["shoulders"]:
        parts.append(shoulders(head[HEAD_AND_NECK[0]:HEAD_AND_NECK[1], 1].min(), eye))

    # The head in front of the scanner (view +Z, up +Y): turned about its up axis, tipped.
    turn = rng.uniform(*case["turn"]) * rng.choice([-1, 1])
    tip = rng.uniform(-case["tip"], case["tip"])
    head_to_scanner = rotation([1, 0, 0], tip) @ rotation([0, 1, 0], turn)
    view = np.array([0.0, 0.0, 1.0])
    pixel = case["pixel"] * eye
    cell = np.array([pixel, pixel * case["aspect"]])
    samples, normals = [], []
    for vertices, tris in parts:
        v = vertices @ head_to_scanner.T
        fn = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
        front = tris[fn @ view > 0]  # the camera sees only the side facing it
        area = 0.5 * np.linalg.norm(np.cross(v[front[:, 1]] - v[front[:, 0]], v[front[:, 2]] - v[front[:, 0]]),
                                    axis=1).sum()
        p, n = sample_surface(v, front, rng, int(8 * area / (pixel * pixel)) + 1)
        samples.append(p)
        normals.append(n)
    points, normals = np.vstack(samples), np.vstack(normals)
    # Camera: the front-most sample per (anisotropic) pixel.
    winners, _ = front_most(points[:, :2], points[:, 2], cell)
    # Projector, 12° off to the side and above or below: a point it does not light (inside a
    # cavity, vertical or horizontal like the lips) is lost.
    projector = rotation([rng.choice([-1, 1]), 1, 0], 12.0 * rng.choice([-1, 1]))
    lit_view = points @ projector.T
    _, lit_depth = front_most(lit_view[:, :2], lit_view[:, 2], (pixel, pixel))
    lit = lit_view[:, 2] >= lit_depth - 1.5 * pixel
    keep = winners[lit[winners]] if case.get("projector", True) else winners
    # Uneven sampling: points where the surface turns away are lost more often, and density
    # varies smoothly over the view plane.
    facing = normals[keep] @ view
    wave = np.sin(points[keep, 0] / eye * 3 + rng.uniform(0, 6)) * np.sin(points[keep, 1] / eye * 2 + rng.uniform(0, 6))
    keep = keep[rng.random(len(keep)) < np.clip(facing / 0.35, 0, 1) * (0.75 + 0.2 * wave)]
    scan = points[keep]

    # Holes (view-plane discs), then the face-only crop in the head's frame.
    extent = np.ptp(scan[:, :2], axis=0).max()
    kept = np.ones(len(scan), bool)
    for _ in range(4):
        centre = scan[rng.choice(len(scan)), :2]
        kept &= np.linalg.norm(scan[:, :2] - centre, axis=1) > rng.uniform(0.01, 0.025) * extent
    if case["crop"]:
        in_head = scan @ head_to_scanner  # back to the head's frame
        chin = head[lm68[8]]
        kept &= in_head[:, 1] > chin[1] - 0.05 * eye
        kept &= in_head[:, 1] < brow_y + 0.45 * eye
        kept &= np.abs(in_head[:, 0]) < 0.85 * eye
    scan = scan[kept]

    # 2.5-D Delaunay in the view plane; triangles with a long 3D edge (silhouettes) dropped, as
    # scanners' meshing does, so short bridges over cavities stay.
    tris = Delaunay(scan[:, :2]).simplices
    edges = np.stack([scan[tris[:, k]] - scan[tris[:, (k + 1) % 3]] for k in range(3)])
    tris = tris[np.linalg.norm(edges, axis=2).max(axis=0) < max(0.12 * eye, 4 * pixel * case["aspect"])]
    used = np.zeros(len(scan), bool)
    used[tris.ravel()] = True
    remap = np.cumsum(used) - 1
    scan, tris = scan[used], remap[tris]

    # Depth noise (along the view) plus a little in-plane noise.
    noise = case.get("noise", 1.0)
    scan = scan + np.outer(rng.normal(scale=0.002 * noise * eye, size=len(scan)), view)
    scan = scan + rng.normal(scale=0.0005 * noise * eye, size=scan.shape)

    # Into the file's frame: a random rotation of the scanner's frame, units, translation.
    world = syn.random_pose(rng, units=case["units"], max_angle_deg=180.0)
    head_to_file = world.copy()
    head_to_file[:3, :3] = world[:3, :3] @ head_to_scanner
    truth = syn.apply(head_to_file, head[:syn.FACE_VERTICES])
    idx = np.array(REQUIRED_FIVE)
    idx, clicks = syn.landmark_clicks(facekit, truth, rng, noise_fraction=0.005, indices=idx)
    rot = head_to_file[:3, :3] / case["units"]
    return dict(vertices=syn.apply(world, scan), faces=tris, indices=idx, landmarks=clicks, truth=truth,
                up=rot @ [0.0, 1.0, 0.0], forward=rot @ [0.0, 0.0, 1.0], eye=eye * case["units"],
                head_frame=np.linalg.inv(head_to_file), turn=turn)


# A true vertex counts as seen when the scan's surface passes within this (% of the eye
# distance, 2.5 times the scanner's depth noise) of it.
SEEN_WITHIN_PCT = 0.5


def scan_surface(tsm, scan):
    """Distances to the scan's surface (syn.SurfaceDistance), for seen_vertices and covered_clicks."""
    return syn.SurfaceDistance(tsm, scan["vertices"], scan["faces"])


def seen_vertices(tsm, scan, surface=None):
    """The narrow face area's true vertices the scan's surface passes near: what the scanner saw,
    not the insides of the nostrils, lips and eyelids it bridges, the far side of a turned head,
    what lies under hair or outside a crop. There the fit has only the model's prior to go by."""
    distance = (surface or scan_surface(tsm, scan))(scan["truth"][:syn.NARROW_VERTICES])
    return distance < SEEN_WITHIN_PCT / 100 * scan["eye"]


def covered_clicks(tsm, facekit, scan, rng, within_pct=3.0, surface=None):
    """More landmarks, as a user who clicks all they can see would give: the five the CLI needs
    and every inner iBUG point (17-67: brows, nose, eyes, mouth) whose true position the scan's
    surface passes within `within_pct` % of the eye distance of, clicked with 0.5 % noise.
    Returns (indices, positions)."""
    distance = (surface or scan_surface(tsm, scan))(scan["truth"][facekit.landmarks68])
    covered = np.flatnonzero(distance < within_pct / 100 * scan["eye"])
    idx = np.union1d(covered[covered >= 17], REQUIRED_FIVE)
    return syn.landmark_clicks(facekit, scan["truth"], rng, noise_fraction=0.005, indices=idx)


def check_bridge_rule(fitter, scan, inert, off):
    """A rule on a scan's bridges (its long triangles) leaves the fit alone where there are none:
    with the `inert` options (no edge long enough) and on the scan's points alone (a point cloud)
    the fit equals the one with the rule `off`, while on the mesh by default it moves it."""
    for faces, options in ((scan["faces"], inert), (None, {})):
        ruled = fitter.fit(scan["vertices"], faces, scan["indices"], scan["landmarks"], options=options)
        free = fitter.fit(scan["vertices"], faces, scan["indices"], scan["landmarks"], options=off)
        np.testing.assert_array_equal(np.asarray(ruled["fitted"]), np.asarray(free["fitted"]))
    ruled = fitter.fit(scan["vertices"], scan["faces"], scan["indices"], scan["landmarks"])
    free = fitter.fit(scan["vertices"], scan["faces"], scan["indices"], scan["landmarks"], options=off)
    assert np.abs(np.asarray(ruled["fitted"]) - np.asarray(free["fitted"])).max() > 1e-3 * scan["eye"]


# Three of the cases with the face whole (no crop), to compare a rule over a few scans.
WHOLE_FACE_CASES = ("hair+shoulders, eyes open, frontal, mm", "neck+hair, eyes open, turned 30-40°, mm",
                    "neck+shoulders, eyes closed, turned <15°, cm")


def compare_rule(fitter, facekit, rng, off, figures):
    """figures(fit, scan) (a tuple of numbers) averaged over one scan of each of WHOLE_FACE_CASES,
    fitted by default and with the rule `off` (fit options): (the default's means, off's)."""
    runs = {True: [], False: []}
    for case in WHOLE_FACE_CASES:
        scan = scanner_scan(facekit, rng, CASES[case])
        for on in (True, False):
            fit = fitter.fit(scan["vertices"], scan["faces"], scan["indices"], scan["landmarks"],
                             options={} if on else off)
            runs[on].append(figures(fit, scan))
    return np.mean(runs[True], axis=0), np.mean(runs[False], axis=0)
