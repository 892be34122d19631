"""Fitting-layer alignment blocks: KD-tree queries, Umeyama similarity, robust similarity ICP,
landmark alignment with mirror detection, and the landmark-free automatic initial alignment.

Geometry checks use the ICT-FaceKit neutral face area (vertices 0..9408, cm) posed by known
similarities, resampled (random points on its triangles, so no scan point coincides with a model
vertex), with noise, outliers and extra geometry (a shoulder-like box) added, and the MeshMonk demo
scan (mm) checked against its own five landmarks.
"""
import numpy as np
import pytest
import synthetic as syn

# ICT-FaceKit README, "Multi-PIE 68 point facial landmarks indices" (0-based iBUG -> ICT vertex).
ICT_NOSE_TIP = 4857  # iBUG 30
ICT_INNER_EYE_CORNERS = (1528, 3742)  # iBUG 39 (subject's right), 42 (left)
ICT_MOUTH_CORNERS = (5708, 6213)  # iBUG 48 (subject's right), 54 (left)

# ---------------------------------------------------------------------------------------------
# Helpers


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def euler(yaw=0.0, pitch=0.0, roll=0.0):
    """Rotation about y (yaw), then x (pitch), then z (roll), degrees."""
    y, p, r = np.radians([yaw, pitch, roll])
    ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    rz = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
    return ry @ rx @ rz


def rotation_angle_degrees(a, b):
    return np.degrees(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1)))


def sample_surface(vertices, faces, count, rng, noise=0.0):
    """Uniform-by-triangle random points on a mesh (not its vertices), with Gaussian noise."""
    tri = faces[rng.integers(0, len(faces), count)]
    bary = rng.dirichlet([1, 1, 1], count)
    points = np.einsum("nk,nkd->nd", bary, vertices[tri])
    return points + rng.normal(0, noise, points.shape) if noise else points


def box_surface(low, high, count, rng):
    """Random points on the surface of an axis-aligned box."""
    low, high = np.asarray(low, float), np.asarray(high, float)
    points = rng.uniform(low, high, (count, 3))
    axis = rng.integers(0, 3, count)
    side = rng.integers(0, 2, count).astype(bool)
    points[np.arange(count), axis] = np.where(side, high[axis], low[axis])
    return points


@pytest.fixture(scope="module")
def ict_face(tsm, ict_dir):
    """(vertices (9409, 3) cm, triangles) of the ICT face area."""
    mesh = tsm.read_mesh(ict_dir / "generic_neutral_mesh.obj")
    vertices = np.asarray(mesh.vertices)[:9409].copy()
    faces = np.asarray(mesh.faces)
    return vertices, faces[(faces < 9409).all(axis=1)]


def face_scene(tsm, ict_face, seed, units_per_cm=10.0):
    """The ICT face in a random, roughly frontal pose (units_per_cm: 10 = mm), resampled with
    noise, above a shoulder-like box, with scattered outliers. Returns (scan points, truth)."""
    vertices, faces = ict_face
    rng = np.random.default_rng(seed)
    truth = tsm.Similarity(
        scale=units_per_cm * rng.uniform(0.9, 1.1),
        rotation=euler(rng.uniform(-15, 15), rng.uniform(-12, 12), rng.uniform(-6, 6)),
        translation=rng.uniform(-30, 30, 3) * units_per_cm,
    )
    face = truth.apply(vertices)
    u = units_per_cm
    surface = sample_surface(face, faces, 15000, rng, noise=0.03 * u)
    chin = face[np.argmin(face[:, 1])]
    body = box_surface([-21 * u, -18 * u, -11 * u], [21 * u, 0, 11 * u], 20000, rng)
    body += chin + np.array([0, -4 * u, -6 * u])
    outliers = rng.uniform(face.min(0) - 20 * u, face.max(0) + 20 * u, (2000, 3))
    return np.vstack([surface, body, outliers]), truth


# ---------------------------------------------------------------------------------------------
# PointCloudIndex


def test_index_matches_brute_force(tsm):
    rng = np.random.default_rng(0)
    points = rng.normal(size=(2000, 3))
    queries = rng.normal(size=(700, 3)) * 1.5
    index = tsm.PointCloudIndex(points)
    assert len(index) == 2000
    d2_all = ((queries[:, None, :] - points[None, :, :]) ** 2).sum(-1)

    indices, d2 = index.nearest(queries)
    np.testing.assert_array_equal(indices, d2_all.argmin(1))
    np.testing.assert_allclose(d2, d2_all.min(1), rtol=1e-12, atol=1e-14)

    k_indices, k_d2 = index.k_nearest(queries, 5)
    np.testing.assert_allclose(k_d2, np.sort(d2_all, axis=1)[:, :5], rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(k_indices[:, 0], d2_all.argmin(1))

    ids, within = index.within_radius(queries[0], 0.8)
    expected = np.flatnonzero(d2_all[0] <= 0.64)
    np.testing.assert_array_equal(np.sort(ids), expected)
    assert np.all(np.diff(within) >= 0)  # nearest first


def test_index_k_larger_than_set(tsm):
    index = tsm.PointCloudIndex(np.eye(3))
    indices, d2 = index.k_nearest(np.zeros((1, 3)), 5)
    assert indices.shape == (1, 3) and sorted(indices[0]) == [0, 1, 2]
    np.testing.assert_allclose(d2, 1.0)


@pytest.mark.parametrize(
    "points",
    [np.zeros((0, 3)), np.zeros((5, 2)), np.array([[0.0, np.nan, 1.0]]), np.zeros(3), "abc"],
)
def test_index_rejects_bad_points(tsm, points):
    with pytest.raises(ValueError):
        tsm.PointCloudIndex(points)


def test_index_rejects_bad_queries(tsm):
    index = tsm.PointCloudIndex(np.random.default_rng(1).normal(size=(10, 3)))
    with pytest.raises(ValueError):
        index.nearest(np.zeros((4, 2)))
    with pytest.raises(ValueError):
        index.nearest(np.array([[np.inf, 0, 0]]))
    with pytest.raises(ValueError):
        index.k_nearest(np.zeros((1, 3)), 0)
    with pytest.raises(ValueError):
        index.within_radius(np.zeros(3), -1.0)


# ---------------------------------------------------------------------------------------------
# Similarity and Umeyama


def test_umeyama_recovers_random_similarity(tsm):
    rng = np.random.default_rng(2)
    source = rng.normal(size=(200, 3)) * [3, 2, 1]
    rotation, scale, translation = random_rotation(rng), 2.7, np.array([10.0, -4.0, 7.5])
    target = scale * source @ rotation.T + translation
    found = tsm.umeyama(source, target)
    assert abs(found.scale - scale) < 1e-10
    np.testing.assert_allclose(found.rotation, rotation, atol=1e-10)
    np.testing.assert_allclose(found.translation, translation, atol=1e-10)
    np.testing.assert_allclose(found.apply(source), target, atol=1e-10)

    rigid = tsm.umeyama(source, source @ rotation.T + translation, with_scale=False)
    assert rigid.scale == 1.0
    np.testing.assert_allclose(rigid.rotation, rotation, atol=1e-10)


def test_umeyama_weights_ignore_outliers(tsm):
    rng = np.random.default_rng(3)
    source = rng.normal(size=(50, 3))
    truth = tsm.Similarity(scale=0.5, rotation=random_rotation(rng), translation=[1.0, 2.0, 3.0])
    target = truth.apply(source)
    target[:10] += rng.normal(size=(10, 3)) * 5  # corrupted pairs
    weights = np.ones(50)
    weights[:10] = 0
    found, report = tsm.umeyama(source, target, weights=weights, return_report=True)
    assert report.used == 40 and report.rms < 1e-12
    np.testing.assert_allclose(found.matrix(), truth.matrix(), atol=1e-10)
    assert np.abs(tsm.umeyama(source, target).matrix() - truth.matrix()).max() > 1e-2


def test_umeyama_minimal_sets(tsm):
    """Three non-collinear points determine a similarity exactly."""
    rng = np.random.default_rng(4)
    source = rng.normal(size=(3, 3))
    truth = tsm.Similarity(scale=1.3, rotation=random_rotation(rng), translation=[0.0, 1.0, 0.0])
    np.testing.assert_allclose(tsm.umeyama(source, truth.apply(source)).matrix(), truth.matrix(),
                               atol=1e-10)


def test_umeyama_never_returns_a_reflection(tsm):
    rng = np.random.default_rng(5)
    source = rng.normal(size=(30, 3))
    mirrored = source * [-1, 1, 1]
    found, report = tsm.umeyama(source, mirrored, return_report=True)
    assert np.linalg.det(found.rotation) == pytest.approx(1.0)
    assert report.reflection_corrected
    assert not tsm.umeyama(source, source, return_report=True)[1].reflection_corrected


@pytest.mark.parametrize(
    "source, target, message",
    [
        (np.zeros((2, 3)), np.zeros((2, 3)), "at least 3"),
        (np.outer(np.arange(5.0), [1, 2, 3]), np.outer(np.arange(5.0), [3, 2, 1]), "collinear"),
        (np.ones((4, 3)), np.random.default_rng(0).normal(size=(4, 3)), "collinear"),
        (np.eye(3), np.eye(4)[:, :3], "points but target has"),
        (np.eye(3), np.eye(3)[:, :2], "shape"),
    ],
)
def test_umeyama_rejects_bad_input(tsm, source, target, message):
    with pytest.raises(ValueError, match=message):
        tsm.umeyama(source, target)


def test_umeyama_rejects_bad_weights(tsm):
    source = np.random.default_rng(6).normal(size=(5, 3))
    with pytest.raises(ValueError, match="negative"):
        tsm.umeyama(source, source, weights=[1, 1, 1, 1, -1])
    with pytest.raises(ValueError, match="weights"):
        tsm.umeyama(source, source, weights=[1, 1])
    with pytest.raises(ValueError, match="at least 3"):
        tsm.umeyama(source, source, weights=[1, 1, 0, 0, 0])


def test_similarity_algebra(tsm):
    rng = np.random.default_rng(7)
    a = tsm.Similarity(scale=2.0, rotation=random_rotation(rng), translation=[1.0, 2.0, 3.0])
    b = tsm.Similarity(scale=0.3, rotation=random_rotation(rng), translation=[-1.0, 0.5, 9.0])
    points = rng.normal(size=(10, 3))
    np.testing.assert_allclose(a.compose(b).apply(points), a.apply(b.apply(points)), atol=1e-12)
    np.testing.assert_allclose((a @ b).matrix(), a.matrix() @ b.matrix(), atol=1e-12)
    np.testing.assert_allclose(a.inverse().apply(a.apply(points)), points, atol=1e-12)
    np.testing.assert_allclose(a.apply(points[0]), a.apply(points)[0], atol=1e-12)
    np.testing.assert_allclose(a.apply_to_directions(points), points @ a.rotation.T, atol=1e-12)


def test_similarity_validation(tsm):
    with pytest.raises(ValueError, match="scale"):
        tsm.Similarity(scale=0.0)
    with pytest.raises(ValueError, match="orthonormal"):
        tsm.Similarity(rotation=np.diag([1.0, 2.0, 1.0]))
    with pytest.raises(ValueError, match="reflection"):
        tsm.Similarity(rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="shape"):
        tsm.Similarity(translation=[1.0, 2.0])
    s = tsm.Similarity()
    with pytest.raises(ValueError):
        s.scale = -1.0


# ---------------------------------------------------------------------------------------------
# Robust similarity ICP


def icp_case(tsm, ict_face, seed):
    """Target: the ICT face in mm under a known similarity, resampled with noise, plus a box
    and outliers. Start: the truth perturbed by ~8 degrees, 3% scale and ~1.5 cm."""
    vertices, faces = ict_face
    rng = np.random.default_rng(seed)
    truth = tsm.Similarity(scale=10.0, rotation=random_rotation(rng), translation=[50.0, -20, 300])
    face = truth.apply(vertices)
    target = np.vstack([
        sample_surface(face, faces, 20000, rng, noise=0.2),
        truth.apply(box_surface([-12, -30, -10], [12, -17, 2], 8000, rng)),  # "shoulders"
        rng.uniform(face.min(0) - 100, face.max(0) + 100, (1500, 3)),  # outliers
    ])
    axis = rng.normal(size=3)
    perturb = tsm.Similarity(scale=1.03, rotation=_axis_angle(axis, np.radians(8)),
                             translation=rng.normal(size=3) * 0.9)  # model units (cm)
    initial = truth.compose(perturb)
    return vertices, faces, target, truth, initial


def _axis_angle(axis, angle):
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("metric", ["point_to_point", "point_to_plane"])
def test_icp_recovers_perturbed_similarity(tsm, ict_face, seed, metric):
    """Target without normals; point_to_plane then uses the source (model) normals."""
    vertices, faces, target, truth, initial = icp_case(tsm, ict_face, seed)
    index = tsm.PointCloudIndex(target)
    start_error = np.linalg.norm(initial.apply(vertices) - truth.apply(vertices), axis=1).max()
    assert start_error > 15  # mm: a moderate, not trivial, start
    options = tsm.IcpOptions(metric=getattr(tsm.IcpMetric, metric))
    normals = tsm.vertex_normals(vertices, faces) if metric == "point_to_plane" else None
    found, report = tsm.icp_similarity(vertices, index, source_normals=normals, initial=initial,
                                       options=options)
    assert report.converged and report.inlier_fraction > 0.8
    if metric == "point_to_plane":
        assert report.iterations < 40
    assert rotation_angle_degrees(found.rotation, truth.rotation) < 0.3
    assert found.scale == pytest.approx(truth.scale, rel=5e-3)
    error = np.linalg.norm(found.apply(vertices) - truth.apply(vertices), axis=1)
    assert error.max() < 1.0  # mm, for a 0.2 mm noise, 20k-point target
    assert report.rms < 1.0


def test_icp_scale_bound_keeps_a_model_turned_away_from_shrinking(tsm, ict_face):
    """A point cloud facing -z whose normals were turned toward +z (the default forward axis),
    met by a model facing +z: with a free scale the ICP shrinks the model toward a point, whose
    small residual in scan units could pass for a fit; max_scale_change (the fit uses 2) holds it."""
    vertices, faces = ict_face
    camera = np.diag([1.0, -1.0, -1.0])
    target = (10.0 * vertices) @ camera.T
    target_normals = tsm.vertex_normals(target, faces)
    target_normals[target_normals[:, 2] < 0] *= -1
    initial = tsm.Similarity(scale=10.0, rotation=np.eye(3),
                             translation=target.mean(0) - 10.0 * vertices.mean(0))
    scales = {}
    for bound in [0.0, 2.0]:
        found, _ = tsm.icp_similarity(vertices, tsm.PointCloudIndex(target), tsm.vertex_normals(vertices, faces),
                                      target_normals, initial=initial,
                                      options=tsm.IcpOptions(metric=tsm.IcpMetric.point_to_plane,
                                                             max_scale_change=bound))
        scales[bound] = found.scale
    assert scales[0.0] < 0.1  # collapsed: the case the bound is for
    assert 5.0 - 1e-9 <= scales[2.0] <= 20.0 + 1e-9


def test_icp_point_to_plane_with_normals(tsm, ict_face):
    vertices, faces = ict_face
    rng = np.random.default_rng(11)
    truth = tsm.Similarity(scale=1.0, rotation=_axis_angle([0, 1, 0.2], 0.5), translation=[1, 2, 3])
    target = truth.apply(vertices)
    target_normals = tsm.vertex_normals(target, faces)
    source_normals = tsm.vertex_normals(vertices, faces)
    initial = truth.compose(tsm.Similarity(rotation=_axis_angle([1, 0, 0], np.radians(6)),
                                           translation=[0.5, -0.3, 0.4]))
    options = tsm.IcpOptions(metric=tsm.IcpMetric.point_to_plane, with_scale=False)
    found, report = tsm.icp_similarity(vertices, tsm.PointCloudIndex(target), source_normals,
                                       target_normals, initial, options)
    assert report.converged and not report.target_normals_flipped
    np.testing.assert_allclose(found.matrix(), truth.matrix(), atol=1e-6)
    # Flipped target normals are detected and turned over.
    _, flipped = tsm.icp_similarity(vertices, tsm.PointCloudIndex(target), source_normals,
                                    -target_normals, initial, options)
    assert flipped.target_normals_flipped and flipped.converged


def test_icp_rejects_bad_input(tsm, ict_face):
    vertices, _ = ict_face
    index = tsm.PointCloudIndex(vertices)
    with pytest.raises(ValueError, match="point_to_plane needs target normals"):
        tsm.icp_similarity(vertices, index,
                           options=tsm.IcpOptions(metric=tsm.IcpMetric.point_to_plane))
    with pytest.raises(ValueError, match="source_normals"):
        tsm.icp_similarity(vertices, index, source_normals=np.zeros((5, 3)))
    with pytest.raises(ValueError, match="at least 3"):
        tsm.icp_similarity(vertices[:2], index)
    with pytest.raises(ValueError, match="trim_factor"):
        tsm.icp_similarity(vertices, index, options=tsm.IcpOptions(trim_factor=0))
    with pytest.raises(ValueError, match="unknown option"):
        tsm.IcpOptions(max_iteration=3)


# ---------------------------------------------------------------------------------------------
# Landmark alignment


def test_landmark_similarity_exact_and_mirror_detection(tsm, ict_face):
    vertices, _ = ict_face
    n = tsm.ibug
    ibug = np.array([n.NOSE_TIP, n.RIGHT_EYE_OUTER, n.RIGHT_EYE_INNER, n.LEFT_EYE_INNER, n.LEFT_EYE_OUTER,
                     n.MOUTH_RIGHT, n.MOUTH_LEFT, n.CHIN])
    ict = np.array([ICT_NOSE_TIP, 1507, 1528, 3742, 3721, 5708, 6213, 966])
    model = vertices[ict]
    rng = np.random.default_rng(12)
    truth = tsm.Similarity(scale=9.5, rotation=random_rotation(rng), translation=[3.0, 1.0, 2.0])
    scan = truth.apply(model)
    options = tsm.LandmarkAlignOptions(mirror_rows=tsm.ibug68_mirror_rows(ibug))
    found, report = tsm.landmark_similarity(model, scan, options)
    np.testing.assert_allclose(found.matrix(), truth.matrix(), atol=1e-9)
    assert report.count == 8 and report.rms < 1e-9 and not report.mirrored

    # Left and right swapped in the scan labelling: both tests notice.
    rows = options.mirror_rows
    swapped_scan = scan[rows]
    _, bad = tsm.landmark_similarity(model, swapped_scan, options)
    assert bad.mirrored and bad.swap_test and bad.reflection_test
    assert bad.swapped_rms < 1e-9 < bad.direct_rms
    # ... and the swap policy repairs it, the fail policy refuses it.
    fixed, repaired = tsm.landmark_similarity(
        model, swapped_scan,
        tsm.LandmarkAlignOptions(mirror_rows=rows, on_mirrored=tsm.MirrorPolicy.swap))
    assert repaired.swapped and repaired.rms < 1e-9
    np.testing.assert_allclose(fixed.matrix(), truth.matrix(), atol=1e-9)
    with pytest.raises(ValueError, match="mirrored"):
        tsm.landmark_similarity(
            model, swapped_scan,
            tsm.LandmarkAlignOptions(mirror_rows=rows, on_mirrored=tsm.MirrorPolicy.fail))
    # Without mirror rows the reflection test alone still flags a mirrored scan.
    _, reflected = tsm.landmark_similarity(model, truth.apply(model * [-1, 1, 1]))
    assert reflected.reflection_test and reflected.mirrored


def test_landmark_similarity_meshmonk_scan(tsm, ict_face, scan_dir):
    """ICT landmarks -> the demo scan's five landmarks (inner eye corners, nose tip, mouth
    corners, subject's right first): a plausible fit in mm, not mirrored."""
    vertices, _ = ict_face
    scan = np.loadtxt(scan_dir / "DemoFaceLandmarks.csv", delimiter=",")
    model = vertices[[ICT_INNER_EYE_CORNERS[0], ICT_INNER_EYE_CORNERS[1], ICT_NOSE_TIP,
                      ICT_MOUTH_CORNERS[0], ICT_MOUTH_CORNERS[1]]]
    ibug = np.array(tsm.ibug.FIVE_POINTS)
    options = tsm.LandmarkAlignOptions(mirror_rows=tsm.ibug68_mirror_rows(ibug))
    found, report = tsm.landmark_similarity(model, scan, options)
    assert 8 < found.scale < 13  # cm -> mm for an adult face
    assert report.rms < 5 and not report.mirrored
    _, swapped = tsm.landmark_similarity(model, scan[[1, 0, 2, 4, 3]], options)
    assert swapped.mirrored


def test_landmark_similarity_rejects_bad_sets(tsm):
    with pytest.raises(ValueError, match="at least 3"):
        tsm.landmark_similarity(np.eye(3)[:2], np.eye(3)[:2])
    with pytest.raises(ValueError, match="collinear"):
        line = np.outer(np.arange(4.0), [1, 1, 0])
        tsm.landmark_similarity(line, line)
    with pytest.raises(ValueError, match="same set"):
        tsm.landmark_similarity(np.eye(3), np.eye(4)[:, :3])
    with pytest.raises(ValueError, match="not symmetric"):
        tsm.landmark_similarity(np.eye(3), np.eye(3),
                                tsm.LandmarkAlignOptions(mirror_rows=[1, 2, 0]))
    with pytest.raises(ValueError, match="0..67"):
        tsm.ibug68_mirror_rows([70])


def test_ibug68_mirror_is_an_involution(tsm):
    rows = tsm.ibug68_mirror_rows(np.arange(68))
    np.testing.assert_array_equal(rows[rows], np.arange(68))
    n = tsm.ibug
    assert rows[n.RIGHT_EYE_OUTER] == n.LEFT_EYE_OUTER and rows[n.MOUTH_RIGHT] == n.MOUTH_LEFT
    assert rows[n.NOSE_TIP] == n.NOSE_TIP and rows[n.JAW_FIRST] == n.JAW_LAST


def test_ibug_names_are_the_multipie_numbers(tsm):
    """_tsplinemm.ibug (core/ibug.h) against the iBUG-68 / Multi-PIE markup, 0-based."""
    n = tsm.ibug
    assert n.COUNT == 68 and (n.JAW_FIRST, n.CHIN, n.JAW_LAST) == (0, 8, 16)
    assert (n.RIGHT_BROW_FIRST, n.RIGHT_BROW_INNER, n.LEFT_BROW_INNER, n.LEFT_BROW_LAST) == (17, 21, 22, 26)
    assert (n.NOSE_BRIDGE_TOP, n.NOSE_TIP, n.RIGHT_NOSTRIL, n.NOSE_BOTTOM, n.LEFT_NOSTRIL) == (27, 30, 31, 33, 35)
    assert (n.RIGHT_EYE_OUTER, n.RIGHT_EYE_INNER, n.LEFT_EYE_INNER, n.LEFT_EYE_OUTER) == (36, 39, 42, 45)
    assert (n.RIGHT_EYE_FIRST, n.RIGHT_EYE_LAST, n.LEFT_EYE_FIRST, n.LEFT_EYE_LAST) == (36, 41, 42, 47)
    assert (n.RIGHT_LOWER_LID_FIRST, n.RIGHT_LOWER_LID_LAST) == (40, 41)
    assert (n.LEFT_LOWER_LID_FIRST, n.LEFT_LOWER_LID_LAST) == (46, 47)
    assert (n.MOUTH_RIGHT, n.UPPER_LIP_TOP, n.MOUTH_LEFT, n.LOWER_LIP_BOTTOM) == (48, 51, 54, 57)
    assert (n.OUTER_LIP_FIRST, n.OUTER_LIP_LAST, n.INNER_LIP_FIRST, n.INNER_LIP_LAST) == (48, 59, 60, 67)
    assert (n.INNER_UPPER_LIP, n.INNER_LOWER_LIP) == (62, 66)
    assert n.EYE_CORNERS == (36, 45) and n.FIVE_POINTS == (39, 42, 30, 48, 54)


# ---------------------------------------------------------------------------------------------
# Automatic initial alignment


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_auto_alignment_synthetic_scene(tsm, ict_face, seed):
    vertices, _ = ict_face
    scan, truth = face_scene(tsm, ict_face, seed)
    found, report = tsm.auto_initial_alignment(vertices, scan)
    assert report.converged and report.inlier_fraction > 0.7
    assert rotation_angle_degrees(found.rotation, truth.rotation) < 1.0
    assert found.scale == pytest.approx(truth.scale, rel=0.01)
    error = np.linalg.norm(found.apply(vertices) - truth.apply(vertices), axis=1)
    assert error[ICT_NOSE_TIP] < 1.5 and np.median(error) < 1.5  # mm
    assert report.scan_units_per_meter == pytest.approx(100 * truth.scale, rel=0.01)


@pytest.mark.parametrize("units_per_cm", [1.0, 1 / 2.54, 0.01])
def test_auto_alignment_other_units(tsm, ict_face, units_per_cm):
    """The same scene in cm, inches and m: the unit hypothesis changes, the fit does not."""
    vertices, _ = ict_face
    scan, truth = face_scene(tsm, ict_face, 5, units_per_cm=units_per_cm)
    found, report = tsm.auto_initial_alignment(vertices, tsm.PointCloudIndex(scan))
    assert report.converged
    error = np.linalg.norm(found.apply(vertices) - truth.apply(vertices), axis=1) / units_per_cm
    assert np.median(error) < 0.15  # cm


@pytest.mark.parametrize("yaw, pitch", [(0, 0), (30, 0), (-45, 0), (60, 0), (-60, 0), (0, 40),
                                        (0, -40), (30, 25), (-30, -25)])
def test_auto_alignment_meshmonk_demo_scan(tsm, ict_face, scan_dir, yaw, pitch):
    """The demo scan (mm, ~550 mm wide with shoulders and hair), also turned and tilted so that a
    shoulder or the chest comes further forward than the nose: the model's landmarks land within
    10 mm of the scan's."""
    vertices, _ = ict_face
    scan = np.asarray(tsm.read_mesh(scan_dir / "DemoFace_10K.obj").vertices)
    landmarks = np.loadtxt(scan_dir / "DemoFaceLandmarks.csv", delimiter=",")
    turn = tsm.Similarity(rotation=euler(yaw=yaw, pitch=pitch))
    centre = scan.mean(axis=0)
    scan, landmarks = (turn.apply(p - centre) + centre for p in (scan, landmarks))
    if abs(yaw) >= 40:  # the scene really has something in front of the nose
        assert scan[:, 2].max() > landmarks[2, 2] + 10
    found, report = tsm.auto_initial_alignment(vertices, scan, scan_up=[0, 1, 0],
                                               scan_forward=[0, 0, 1])
    assert report.converged and report.inlier_fraction > 0.6
    assert report.scan_units_per_meter == pytest.approx(1000, rel=0.2)
    model = vertices[[ICT_INNER_EYE_CORNERS[0], ICT_INNER_EYE_CORNERS[1], ICT_NOSE_TIP,
                      ICT_MOUTH_CORNERS[0], ICT_MOUTH_CORNERS[1]]]
    errors = np.linalg.norm(found.apply(model) - landmarks, axis=1)
    assert errors[2] < 5.0  # nose tip
    assert errors.max() < 10.0


def test_auto_alignment_ignores_stray_points_far_away(tsm, ict_face, scan_dir):
    """Scanner noise: three points 100-400 m from the demo scan (mm) took the depth map's extents
    with them, its cells outgrew the face and no start was found ("no start produced an
    alignment"); now the model's landmarks land on the scan's as without them."""
    vertices, _ = ict_face
    scan = np.asarray(tsm.read_mesh(scan_dir / "DemoFace_10K.obj").vertices)
    stray = np.vstack([scan, [[1e5, 1e5, 1e5], [-4e5, 2e5, 0], [3e5, -1e5, -2e5]]])
    landmarks = np.loadtxt(scan_dir / "DemoFaceLandmarks.csv", delimiter=",")
    found, report = tsm.auto_initial_alignment(vertices, stray, scan_up=[0, 1, 0], scan_forward=[0, 0, 1])
    assert report.inlier_fraction > 0.6
    assert report.scan_units_per_meter == pytest.approx(1000, rel=0.2)
    model = vertices[[ICT_INNER_EYE_CORNERS[0], ICT_INNER_EYE_CORNERS[1], ICT_NOSE_TIP,
                      ICT_MOUTH_CORNERS[0], ICT_MOUTH_CORNERS[1]]]
    errors = np.linalg.norm(found.apply(model) - landmarks, axis=1)
    assert errors[2] < 5.0 and errors.max() < 10.0


@pytest.mark.parametrize("radius", [90, 110])
def test_auto_alignment_face_only_crop(tsm, ict_face, scan_dir, radius):
    """A face-only crop of the demo scan (90 or 110 mm around the nose tip: no ears, no top of the
    forehead, as face scanners often deliver): most of the model lies beyond the scan's edge and
    is left out of the pairs and of the score instead of dragging the model onto the crop (which
    shrank it by ~20 % and put its nose 5 cm off)."""
    vertices, _ = ict_face
    scan = np.asarray(tsm.read_mesh(scan_dir / "DemoFace_10K.obj").vertices)
    landmarks = np.loadtxt(scan_dir / "DemoFaceLandmarks.csv", delimiter=",")
    crop = scan[np.linalg.norm(scan - landmarks[2], axis=1) < radius]
    found, report = tsm.auto_initial_alignment(vertices, crop)
    assert report.converged and report.scan_units_per_meter == pytest.approx(1000, rel=0.1)
    model = vertices[[ICT_INNER_EYE_CORNERS[0], ICT_INNER_EYE_CORNERS[1], ICT_NOSE_TIP,
                      ICT_MOUTH_CORNERS[0], ICT_MOUTH_CORNERS[1]]]
    errors = np.linalg.norm(found.apply(model) - landmarks, axis=1)
    assert errors[2] < 5.0 and errors.max() < 10.0


@pytest.fixture(scope="module")
def expressive_facekit(tsm, ict_dir):
    return tsm.read_facekit(ict_dir, identity_modes=100, expressions=syn.FACE_AREA_EXPRESSIONS)


@pytest.mark.parametrize("seed", [1, 3, 21, 30, 33, 37])
def test_auto_alignment_face_area_scans_of_other_people(tsm, ict_face, expressive_facekit, seed):
    """On a scan that is only the face the depth-map search has nothing around the face to rule
    out a model turned 50 degrees on one cheek, which matched about as well as the face itself.
    11 of 120 such scans (seeds 0-119; these among them) started 10-58 mm off, and a fit then
    put the face on a cheek; 1 of 120 (15 mm) with a start that centres the model on the scan
    (AutoAlignOptions.face_crop_extent_ratio)."""
    vertices, _ = ict_face
    scan, _, truth = syn.face_area_scan(expressive_facekit, seed)
    found, report = tsm.auto_initial_alignment(vertices, scan)
    assert report.scan_units_per_meter == pytest.approx(1000, rel=0.2)
    # (the generic neutral on another person with expressions: 3-6 mm is a good start)
    assert np.median(np.linalg.norm(found.apply(vertices) - truth, axis=1)) < 8.0  # mm
    if seed == 1:  # the worst of them, with the depth-map search alone
        options = tsm.AutoAlignOptions()
        options.face_crop_extent_ratio = 0.0
        found, _ = tsm.auto_initial_alignment(vertices, scan, options=options)
        assert np.median(np.linalg.norm(found.apply(vertices) - truth, axis=1)) > 20.0


@pytest.fixture(scope="module")
def smiling_facekit(tsm, ict_dir):
    return tsm.read_facekit(ict_dir, identity_modes=100, expressions=["mouthSmile_L", "mouthSmile_R"])


@pytest.mark.parametrize("seed", [13, 23, 25])
def test_auto_alignment_smiling_face_with_a_hole_between_the_lips(tsm, ict_face, smiling_facekit, seed):
    """A face-sized scan in mm also fits a model at a tenth of its size (cm) somewhere on its
    surface. The coarse stage ranked that wrong unit first on these smiling faces with a hole
    between the lips: 64-137 scan units per metre instead of ~1000 (such a start made the fit
    collapse: test_fit_scan.py's lip-hole test). Every unit's best starts are now refined, and the
    larger unit wins a near tie."""
    vertices, _ = ict_face
    scan, _, truth = syn.smiling_face_with_lip_hole(smiling_facekit, seed, 0.35)
    found, report = tsm.auto_initial_alignment(vertices, scan)
    assert report.scan_units_per_meter == pytest.approx(1000, rel=0.25)
    # (a start for the fit: the generic neutral on another identity, smiling; ~5 mm measured,
    # 70-76 mm with the wrong unit)
    assert np.median(np.linalg.norm(found.apply(vertices) - truth, axis=1)) < 10.0  # mm


def test_auto_alignment_uses_the_given_axes(tsm, ict_face):
    """A scan turned by 90 degrees about x (up is -Z, the face looks along +Y) aligns when told
    its axes."""
    vertices, _ = ict_face
    scan, truth = face_scene(tsm, ict_face, 6)
    to_lying = euler(pitch=-90)
    lying = scan @ to_lying.T
    up, forward = to_lying @ [0, 1, 0], to_lying @ [0, 0, 1]
    found, report = tsm.auto_initial_alignment(vertices, lying, scan_up=up, scan_forward=forward)
    assert report.converged
    expected = truth.apply(vertices) @ to_lying.T
    assert np.median(np.linalg.norm(found.apply(vertices) - expected, axis=1)) < 1.5


def test_auto_alignment_rejects_bad_input(tsm, ict_face):
    vertices, _ = ict_face
    scan = vertices * 10
    with pytest.raises(ValueError, match="parallel"):
        tsm.auto_initial_alignment(vertices, scan, scan_up=[0, 1, 0], scan_forward=[0, 2, 0])
    with pytest.raises(ValueError, match="non-zero"):
        tsm.auto_initial_alignment(vertices, scan, scan_up=[0, 0, 0])
    with pytest.raises(ValueError, match="no candidate unit"):
        tsm.auto_initial_alignment(vertices, scan * 1e4)
    with pytest.raises(ValueError, match="shape"):
        tsm.auto_initial_alignment(vertices[:, :2], scan)
    with pytest.raises(ValueError, match="at least 10"):
        tsm.auto_initial_alignment(vertices[:5], scan)
    for field, angles, message in [("search_yaw_degrees", [], ">= 1 entry"),
                                   ("yaw_degrees", [], ">= 1 entry"),
                                   ("search_pitch_degrees", [0.0, float("nan")], "finite")]:
        options = tsm.AutoAlignOptions()
        setattr(options, field, angles)
        with pytest.raises(ValueError, match=message):
            tsm.auto_initial_alignment(vertices, scan, options=options)
    options = tsm.AutoAlignOptions()
    options.face_crop_extent_ratio = -1.0
    with pytest.raises(ValueError, match="face_crop_extent_ratio"):
        tsm.auto_initial_alignment(vertices, scan, options=options)
