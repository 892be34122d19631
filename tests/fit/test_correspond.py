"""Correspondence blocks of Peng et al. 2017, Sec. 3.3.3: Laplacian surface editing (Sorkine et
al. 2004), optimal-step nonrigid ICP (Amberg et al. 2007) and the closest-point T(u_j), w(u_j)
with missing data (epsilon, scan boundary, normals).

The template is the ICT-FaceKit face area (vertices 0..9408, cm, mean edge ~0.3 cm); targets are
known smooth deformations of it, so every template vertex has a true corresponding point.
"""
import numpy as np
import pytest

# iBUG-68 -> ICT vertex (ICT-FaceKit README, "Multi-PIE 68 point facial landmarks indices").
ICT_LANDMARKS = np.array([
    1225, 1888, 1052, 367, 1719, 1722, 2199, 1447, 966, 3661, 4390, 3927, 3924, 2608, 3272, 4088,
    3443, 268, 493, 1914, 2044, 1401, 3615, 4240, 4114, 2734, 2509, 978, 4527, 4942, 4857, 1140,
    2075, 1147, 4269, 3360, 1507, 1542, 1537, 1528, 1518, 1511, 3742, 3751, 3756, 3721, 3725,
    3732, 5708, 5695, 2081, 0, 4275, 6200, 6213, 6346, 6461, 5518, 5957, 5841, 5702, 5711, 5533,
    6216, 6207, 6470, 5517, 5966,
])
EDGE = 0.28  # median edge length of the ICT face area, cm


@pytest.fixture(scope="module")
def ict_face(tsm, ict_dir):
    mesh = tsm.read_mesh(ict_dir / "generic_neutral_mesh.obj")
    vertices = np.asarray(mesh.vertices)[:9409].copy()
    faces = np.asarray(mesh.faces)
    return vertices, faces[(faces < 9409).all(axis=1)]


def smooth_deformation(points):
    """A puffed cheek, a flatter wider face and a slightly longer chin (up to ~1 cm)."""
    x, y, z = points.T
    bump = 0.8 * np.exp(-((x - 3) ** 2 + (y + 1) ** 2) / 8)
    chin = np.where(y < -3, -0.01 * (y + 3) ** 2, 0.0)
    return points + np.stack([0.04 * x, 0.02 * y + chin, bump - 0.012 * x**2 + 0.5 * chin], 1)


def submesh(vertices, faces, keep):
    """The vertices with keep[i] and the faces among them, reindexed."""
    new_index = -np.ones(len(vertices), int)
    new_index[keep] = np.arange(keep.sum())
    sub = new_index[faces]
    return vertices[keep], sub[(sub >= 0).all(axis=1)]


@pytest.fixture(scope="module")
def deformed_target(tsm, ict_face):
    vertices, faces = ict_face
    target = smooth_deformation(vertices)
    return target, faces, tsm.PointCloudIndex(target), tsm.vertex_normals(target, faces)


# ---------------------------------------------------------------------------------------------
# Mesh helpers


def test_boundary_and_edges_of_a_square(tsm):
    """Two triangles of a square: 5 edges, all four corners on the boundary."""
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    np.testing.assert_array_equal(tsm.mesh_edges(faces, 4), [[0, 1], [0, 2], [0, 3], [1, 2],
                                                             [2, 3]])
    assert tsm.boundary_vertex_mask(faces, 5).tolist() == [True] * 4 + [False]


def test_edges_and_boundary_of_a_scrambled_mesh_match_a_sort(tsm, ict_face):
    """On ICT's face with its vertices renumbered at random, degenerate and repeated faces added:
    the unique sorted edges and the boundary (edges of one face) that numpy's sort gives."""
    _vertices, faces = ict_face
    rng = np.random.default_rng(3)
    n = faces.max() + 1
    faces = rng.permutation(n)[faces]
    faces = np.vstack([faces, faces[:5], [[7, 7, 9]], [[n - 1, 2, n - 1]]])
    sides = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    sides = sides[sides[:, 0] != sides[:, 1]]
    unique, count = np.unique(sides, axis=0, return_counts=True)
    np.testing.assert_array_equal(tsm.mesh_edges(faces, n), unique)
    once = np.zeros(n, bool)
    once[unique[count == 1].ravel()] = True
    np.testing.assert_array_equal(tsm.boundary_vertex_mask(faces, n), once)


def test_normals(tsm, ict_face):
    vertices, faces = ict_face
    normals = tsm.vertex_normals(vertices, faces)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    assert normals[ICT_LANDMARKS[30], 2] > 0.9  # the nose tip faces +Z
    pca = tsm.point_cloud_normals(tsm.PointCloudIndex(vertices), 12, [0, 0, 1])
    front = vertices[:, 2] > 5
    assert np.median(np.abs((pca * normals).sum(1))[front]) > 0.99
    assert np.all((pca @ [0, 0, 1]) >= 0)
    with pytest.raises(ValueError, match="outside"):
        tsm.vertex_normals(vertices[:10], faces)


# ---------------------------------------------------------------------------------------------
# Laplacian surface editing


def jaw_drop(vertices, amount=0.8):
    """All 68 landmarks as handles; jaw line and lower lip moved down by `amount` cm."""
    targets = vertices[ICT_LANDMARKS].copy()
    moved = np.r_[5:12, 55:60, 65:68]
    targets[moved, 1] -= amount
    return ICT_LANDMARKS, targets, moved


def test_laplacian_edit_moves_handles_and_stays_smooth(tsm, ict_face):
    vertices, faces = ict_face
    handles, targets, moved = jaw_drop(vertices)
    options = tsm.LaplacianEditOptions(boundary_weight=1.0)
    edited, report = tsm.laplacian_edit(vertices, faces, handles, targets, options)
    assert report.handle_max < 0.01 * 0.8 and report.solves == 3
    np.testing.assert_allclose(edited[handles], targets, atol=0.01 * 0.8)

    displacement = np.linalg.norm(edited - vertices, axis=1)
    assert displacement.max() < 1.1 * 0.8  # no overshoot beyond the handles' motion
    boundary = tsm.boundary_vertex_mask(faces, len(vertices))
    assert displacement[boundary].max() < 0.01
    # Far from the moved handles (the forehead), the surface barely moves.
    far = vertices[:, 1] > 6
    assert displacement[far].max() < 0.1

    # Smooth: the uniform Laplacian of the displacement field is tiny everywhere, unlike moving
    # the handle vertices alone.
    edges = tsm.mesh_edges(faces, len(vertices))

    def roughness(positions):
        d = positions - vertices
        total = np.zeros_like(d)
        count = np.zeros(len(d))
        np.add.at(total, edges[:, 0], d[edges[:, 1]])
        np.add.at(total, edges[:, 1], d[edges[:, 0]])
        np.add.at(count, edges.ravel(), 1)
        used = count > 0
        return np.linalg.norm(d[used] - total[used] / count[used, None], axis=1).max()

    spiky = vertices.copy()
    spiky[handles] = targets
    assert roughness(edited) < 0.1 * roughness(spiky)


def test_laplacian_edit_reproduces_rigid_motion(tsm, ict_face):
    vertices, faces = ict_face
    shift = np.array([1.0, -2.0, 3.0])
    translated, _ = tsm.laplacian_edit(vertices, faces, ICT_LANDMARKS,
                                       vertices[ICT_LANDMARKS] + shift)
    np.testing.assert_allclose(translated, vertices + shift, atol=1e-5)

    # A rotation of the handles: re-orienting the differential coordinates brings the surface
    # between the handles closer to the rotated face than fixed differential coordinates do.
    angle = np.radians(10)
    rotation = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0],
                         [-np.sin(angle), 0, np.cos(angle)]])
    expected = vertices @ rotation.T
    inside = np.all((vertices >= vertices[ICT_LANDMARKS].min(0)) &
                    (vertices <= vertices[ICT_LANDMARKS].max(0)), axis=1)
    errors = []
    for iterations in (0, 2):
        rotated, _ = tsm.laplacian_edit(
            vertices, faces, ICT_LANDMARKS, expected[ICT_LANDMARKS],
            tsm.LaplacianEditOptions(rotation_iterations=iterations))
        errors.append(np.linalg.norm(rotated - expected, axis=1)[inside].max())
    assert errors[1] < 0.85 * errors[0]


def test_laplacian_edit_translation_of_a_scan_template(tsm, scan_dir):
    """Sparse handles on the MeshMonk template (mm, irregular triangles, flat and degenerate
    rings): a translation stays exact with the rotation re-orientation on."""
    mesh = tsm.read_mesh(scan_dir / "Template_10K.obj")
    vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    handles = np.arange(0, len(vertices), 150)
    shift = np.array([10.0, 20.0, 30.0])
    for weighting in (tsm.LaplacianWeighting.cotangent, tsm.LaplacianWeighting.uniform):
        moved, _ = tsm.laplacian_edit(vertices, faces, handles, vertices[handles] + shift,
                                      tsm.LaplacianEditOptions(weighting=weighting))
        np.testing.assert_allclose(moved, vertices + shift, atol=1e-3)


def test_laplacian_editor_reuses_the_pattern(tsm, ict_face):
    vertices, faces = ict_face
    handles, targets, _ = jaw_drop(vertices)
    editor = tsm.LaplacianEditor(faces, len(vertices))
    assert editor.vertex_count == len(vertices)
    first, _ = editor.edit(vertices, handles, targets)
    again, _ = editor.edit(vertices, handles, targets)
    one_shot, _ = tsm.laplacian_edit(vertices, faces, handles, targets)
    np.testing.assert_allclose(first, one_shot, atol=1e-9)
    np.testing.assert_allclose(again, first, atol=1e-12)
    # New rest positions and another handle subset with the same editor.
    moved, report = editor.edit(vertices * 2, handles[:20], targets[:20] * 2)
    assert report.handle_max < 0.05


def test_laplacian_edit_uniform_weights(tsm, ict_face):
    vertices, faces = ict_face
    handles, targets, _ = jaw_drop(vertices, 0.5)
    options = tsm.LaplacianEditOptions(weighting=tsm.LaplacianWeighting.uniform,
                                       boundary_weight=1.0)
    edited, report = tsm.laplacian_edit(vertices, faces, handles, targets, options)
    assert report.handle_max < 0.01
    assert np.linalg.norm(edited - vertices, axis=1).max() < 0.6


@pytest.mark.parametrize(
    "handles, targets, message",
    [
        ([], np.zeros((0, 3)), "no handles"),
        ([1, 1], np.zeros((2, 3)), "twice"),
        ([99999], np.zeros((1, 3)), "outside"),
        ([1, 2], np.zeros((3, 3)), "targets"),
        ([1], np.zeros((1, 2)), "shape"),
        ([1], [[np.nan, 0, 0]], "finite"),
    ],
)
def test_laplacian_edit_rejects_bad_input(tsm, ict_face, handles, targets, message):
    vertices, faces = ict_face
    with pytest.raises(ValueError, match=message):
        tsm.laplacian_edit(vertices, faces, np.asarray(handles, dtype=int), targets)


def test_laplacian_edit_rejects_bad_faces(tsm, ict_face):
    vertices, faces = ict_face
    with pytest.raises(ValueError, match="shape"):
        tsm.laplacian_edit(vertices, np.zeros((3, 4), int), [0], vertices[:1])
    with pytest.raises(ValueError, match="empty"):
        tsm.laplacian_edit(vertices, np.zeros((0, 3), int), [0], vertices[:1])
    with pytest.raises(ValueError, match="refers to vertex"):
        tsm.laplacian_edit(vertices[:100], faces, [0], vertices[:1])


# ---------------------------------------------------------------------------------------------
# Nonrigid ICP


def test_nicp_recovers_a_known_deformation(tsm, ict_face, deformed_target):
    vertices, faces = ict_face
    target, target_faces, index, normals = deformed_target
    boundary = tsm.boundary_vertex_mask(target_faces, len(target))
    start = np.linalg.norm(vertices - target, axis=1)
    result, report = tsm.nonrigid_icp(vertices, faces, index, target_normals=normals,
                                      target_boundary=boundary,
                                      landmark_vertices=ICT_LANDMARKS,
                                      landmark_targets=target[ICT_LANDMARKS])
    valid = result.weights > 0
    assert set(np.unique(result.weights)) <= {0.0, 1.0}
    assert valid.mean() > 0.9
    assert not valid[boundary[result.target_indices]].any()  # no pairs at the scan boundary
    # Small residual: the deformed template lies on the target.
    assert report.rms < 0.05 and np.median(result.distances[valid]) < 0.02
    # Correct correspondences: T(u_j) lands near the true point (tangential sliding on smooth,
    # featureless regions is unobservable, so the bound is in edge lengths).
    error = np.linalg.norm(result.points - target, axis=1)[valid]
    assert np.median(error) < 0.5 * EDGE and np.percentile(error, 90) < 1.5 * EDGE
    assert np.median(error) < 0.3 * np.median(start)
    # One factorisation per stiffness step by default, one transform per graph node.
    assert report.factorizations == len(tsm.NicpOptions().stiffness)
    assert report.nodes == tsm.NicpOptions().max_nodes
    assert len(report.iterations) == len(tsm.NicpOptions().stiffness)


def test_nicp_per_vertex_transforms(tsm, ict_face):
    """max_nodes >= V: Amberg's original per-vertex affine transforms (on a small patch)."""
    vertices, faces = ict_face
    keep = (np.abs(vertices[:, 0]) < 3) & (np.abs(vertices[:, 1] - 1) < 3) & (vertices[:, 2] > 8)
    patch, patch_faces = submesh(vertices, faces, keep)
    target = smooth_deformation(patch)
    options = tsm.NicpOptions(max_nodes=len(patch))
    result, report = tsm.nonrigid_icp(patch, patch_faces, tsm.PointCloudIndex(target),
                                      target_normals=tsm.vertex_normals(target, patch_faces),
                                      options=options)
    assert report.nodes == len(patch)
    valid = result.weights > 0
    assert valid.mean() > 0.9 and report.rms < 0.03


def test_nicp_hole_and_distance_give_zero_weight(tsm, ict_face, deformed_target):
    vertices, faces = ict_face
    target, target_faces, _, _ = deformed_target
    # A hole of radius 2 cm in the cheek of the scan (a mesh: its rim is boundary).
    hole = np.linalg.norm(target - target[2500], axis=1) < 2.0
    scan, scan_faces = submesh(target, target_faces, ~hole)
    index = tsm.PointCloudIndex(scan)
    result, report = tsm.nonrigid_icp(
        vertices, faces, index, target_normals=tsm.vertex_normals(scan, scan_faces),
        target_boundary=tsm.boundary_vertex_mask(scan_faces, len(scan)))
    assert not result.weights[hole].any()
    inner = np.linalg.norm(target - target[2500], axis=1) > 3.0
    assert result.weights[inner].mean() > 0.9
    # The template bridges the hole smoothly instead of collapsing onto its rim.
    assert np.linalg.norm(result.deformed[hole] - target[hole], axis=1).max() < 0.5

    # As a point cloud (no boundary, no normals) the forehead cut off: vertices farther than
    # epsilon from every scan point get w = 0.
    cut = target[:, 1] < 5
    cloud = tsm.PointCloudIndex(target[cut])
    options = tsm.NicpOptions(max_distance=0.5)
    result, report = tsm.nonrigid_icp(vertices, faces, cloud, options=options)
    assert report.max_distance == 0.5
    gap = np.sqrt(cloud.nearest(result.deformed)[1])
    np.testing.assert_array_equal(result.weights > 0, gap <= 0.5)
    assert not result.weights[vertices[:, 1] > 7.5].any()
    assert result.weights[cut].mean() > 0.9


def test_nicp_relative_epsilon(tsm, ict_face, deformed_target):
    vertices, faces = ict_face
    target, _, index, _ = deformed_target
    diagonal = np.linalg.norm(vertices.max(0) - vertices.min(0))
    _, report = tsm.nonrigid_icp(vertices, faces, index,
                                 options=tsm.NicpOptions(max_distance_relative=0.02))
    assert report.max_distance == pytest.approx(0.02 * diagonal)


def test_nicp_normals_and_prior_weights(tsm, ict_face, deformed_target):
    vertices, faces = ict_face
    target, _, index, normals = deformed_target
    prior = np.ones(len(vertices))
    prior[vertices[:, 0] > 4] = 0  # exclude one side of the face
    result, report = tsm.nonrigid_icp(vertices, faces, index, target_normals=-normals,
                                      vertex_weights=prior)
    assert report.target_normals_flipped  # inward normals are recognised
    assert not result.weights[prior == 0].any()
    assert result.weights[prior > 0].mean() > 0.9


def test_find_correspondences_with_expression(tsm, ict_face):
    """Sec. 3.3.3 pipeline: a jaw-drop 'expression' in the scan is first reached by Laplacian
    editing with the landmarks, then refined by nonrigid ICP."""
    vertices, faces = ict_face
    handles, targets, _ = jaw_drop(vertices, 1.0)
    opened, _ = tsm.laplacian_edit(vertices, faces, handles, targets,
                                   tsm.LaplacianEditOptions(boundary_weight=1.0))
    scan = smooth_deformation(opened)
    index = tsm.PointCloudIndex(scan)
    normals = tsm.vertex_normals(scan, faces)
    boundary = tsm.boundary_vertex_mask(faces, len(scan))
    result, report = tsm.find_correspondences(
        vertices, faces, index, target_normals=normals, target_boundary=boundary,
        landmark_vertices=ICT_LANDMARKS, landmark_targets=scan[ICT_LANDMARKS])
    assert report.laplacian_used and report.total_ms > 0
    valid = result.weights > 0
    assert valid.mean() > 0.9
    error = np.linalg.norm(result.points - scan, axis=1)[valid]
    assert np.median(error) < 0.5 * EDGE

    # Without the expression step the jaw region starts 1 cm off; the pipeline must not be worse.
    plain, _ = tsm.find_correspondences(vertices, faces, index, target_normals=normals,
                                        target_boundary=boundary,
                                        options=tsm.CorrespondOptions(laplacian_edit=False))
    plain_error = np.linalg.norm(plain.points - scan, axis=1)[plain.weights > 0]
    assert np.median(error) <= np.median(plain_error) + 1e-9


def test_closest_correspondences(tsm, ict_face, deformed_target):
    vertices, faces = ict_face
    target, _, index, normals = deformed_target
    result = tsm.closest_correspondences(target, faces, index, target_normals=normals)
    assert result.weights.min() == 1.0
    np.testing.assert_allclose(result.points, target, atol=1e-9)
    np.testing.assert_array_equal(result.target_indices, np.arange(len(target)))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(target_normals=np.zeros((5, 3))), "target_normals"),
        (dict(target_boundary=np.zeros(5, bool)), "target_boundary"),
        (dict(target_boundary=np.zeros(9409)), "booleans"),
        (dict(landmark_vertices=[1, 2], landmark_targets=np.zeros((1, 3))), "landmark"),
        (dict(landmark_vertices=[10**6], landmark_targets=np.zeros((1, 3))), "outside"),
        (dict(vertex_weights=np.ones(3)), "vertex_weights"),
        (dict(vertex_weights=-np.ones(9409)), "negative"),
        (dict(options="fast"), ""),
    ],
)
def test_nicp_rejects_bad_input(tsm, ict_face, deformed_target, kwargs, message):
    vertices, faces = ict_face
    _, _, index, _ = deformed_target
    with pytest.raises((ValueError, TypeError), match=message):
        tsm.nonrigid_icp(vertices, faces, index, **kwargs)


def test_nicp_rejects_bad_options(tsm, ict_face, deformed_target):
    vertices, faces = ict_face
    _, _, index, _ = deformed_target
    for options, message in [
        (tsm.NicpOptions(stiffness=[]), "stiffness"),
        (tsm.NicpOptions(stiffness=[1, -1]), "stiffness"),
        (tsm.NicpOptions(max_nodes=0), "max_nodes"),
        (tsm.NicpOptions(max_distance=-1), "max_distance"),
    ]:
        with pytest.raises(ValueError, match=message):
            tsm.nonrigid_icp(vertices, faces, index, options=options)
    with pytest.raises(ValueError, match="empty"):
        tsm.nonrigid_icp(vertices, np.zeros((0, 3), int), index)
    with pytest.raises(ValueError, match="shape"):
        tsm.nonrigid_icp(vertices[:, :2], faces, index)


def test_closest_compatible_point_at_a_concave_crease(tsm):
    """A floor (normal +y, x <= 0) meets a wall (normal -x, y >= 0) at a right-angled crease. A
    template plate 0.03 above the floor runs across the crease (z rows -0.18..0.18, its outer
    boundary at the first and last rows). Its vertices just before the wall have their closest
    points on the wall, whose normal is 90° off: without the compatible-point search they get
    w = 0; with it those within 3 rings of the plate's boundary are paired with the floor below
    them, the ones farther inside keep w = 0 (the search is for the template's edge), unless the
    rings are unlimited. Vertices past the wall (inside the solid), whose only compatible points
    lie beside them, not under them, stay at w = 0."""
    s = np.arange(-1.0, 1e-9, 0.02)
    a, b = np.meshgrid(s, np.arange(-0.2, 0.2001, 0.02))
    floor = np.column_stack([a.ravel(), np.zeros(a.size), b.ravel()])
    wall = np.column_stack([np.zeros(a.size), -a.ravel() + 0.02, b.ravel()])
    points = np.vstack([floor, wall])
    normals = np.vstack([np.tile([0.0, 1, 0], (len(floor), 1)), np.tile([-1.0, 0, 0], (len(wall), 1))])
    index = tsm.PointCloudIndex(points)
    xs, zs = np.arange(-0.5, 0.3, 0.03), np.linspace(-0.18, 0.18, 13)
    plate = np.array([[x, 0.03, z] for x in xs for z in zs])
    at = lambda i, j: i * len(zs) + j
    faces = np.array([f for i in range(len(xs) - 1) for j in range(len(zs) - 1) for f in
                      ([at(i, j), at(i, j + 1), at(i + 1, j)], [at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)])])
    ring = np.tile(np.minimum(np.arange(13), 12 - np.arange(13)), len(xs))  # from the z edges
    near_wall = (plate[:, 0] > -0.035) & (plate[:, 0] < 0)
    away, past = plate[:, 0] < -0.035, plate[:, 0] > 0.1
    def pairs(k, rings=3):
        return tsm.closest_correspondences(plate, faces, index, target_normals=normals, options=tsm.NicpOptions(
            max_distance=0.5, compatible_neighbors=k, compatible_boundary_rings=rings, auto_flip_normals=False))
    plain, searched, everywhere = pairs(0), pairs(16), pairs(16, -1)
    edge, inside = near_wall & (ring <= 3), near_wall & (ring > 3)
    assert edge.sum() >= 8 and inside.sum() >= 5 and not plain.weights[near_wall].any()
    assert searched.weights[edge].min() == 1 and not searched.weights[inside].any()
    assert everywhere.weights[near_wall].min() == 1
    np.testing.assert_allclose(searched.points[edge][:, 1], 0, atol=1e-12)  # on the floor
    assert searched.weights[away].min() == 1
    np.testing.assert_array_equal(searched.target_indices, plain.target_indices)  # still the closest
    assert not everywhere.weights[past].any()


def test_no_compatible_point_past_the_scans_edge(tsm):
    """A floor (normal +y) cropped at x = 0, its edge row's normals turned 56° back (-x), as a
    crop edge's one-sided normals on a coarse scan can be. A template strip just past the edge
    (x = 0.02, 0.03 up, its normal 55° toward +x) has its closest points on the edge, in their
    tangent plane (beside the scan, not over it), and fails the normal test there; the floor
    inside passes it and lies under the strip. With the compatible point searched by every vertex
    the strip keeps w = 0 rather than being pulled back onto the floor; the same points with the
    edge not flagged (a scan going on, seen this far) are paired with the floor."""
    a, b = np.meshgrid(np.arange(-0.4, 1e-9, 0.02), np.arange(-0.2, 0.2001, 0.02))
    points = np.column_stack([a.ravel(), np.zeros(a.size), b.ravel()])
    edge = points[:, 0] > -1e-9
    normals = np.tile([0.0, 1, 0], (len(points), 1))
    normals[edge] = [-np.sin(np.radians(56)), np.cos(np.radians(56)), 0]
    index = tsm.PointCloudIndex(points)
    along = np.array([np.cos(np.radians(55)), -np.sin(np.radians(55)), 0])  # in the strip's plane
    strip = np.array([[0.02, 0.03, 0] + s * along + [0, 0, z] for s in (-0.002, 0, 0.002)
                      for z in np.linspace(-0.04, 0.04, 5)])
    at = lambda i, j: i * 5 + j  # noqa: E731
    faces = np.array([f for i in range(2) for j in range(4) for f in
                      ([at(i, j), at(i, j + 1), at(i + 1, j)], [at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)])])
    options = tsm.NicpOptions(max_distance=0.5, compatible_neighbors=16, compatible_boundary_rings=-1,
                              auto_flip_normals=False)
    def pairs(boundary):
        return tsm.closest_correspondences(strip, faces, index, target_normals=normals, target_boundary=boundary,
                                           options=options)
    cropped, going_on = pairs(edge), pairs(np.zeros(len(points), bool))
    assert edge[cropped.target_indices].all() and not cropped.weights.any()
    assert going_on.weights.min() == 1
    np.testing.assert_allclose(going_on.points[:, 1], 0, atol=1e-12)  # on the floor


def test_edge_normal_angle_holds_only_at_the_templates_edge(tsm):
    """A template plate over a floor whose normals are turned 75° from the plate's (as the
    normals at the neck, where the template ends, can be while it is still off the scan): the
    default normal test (60°) drops every pair; `edge_normal_angle_degrees` 90 keeps the pairs of
    the vertices within `edge_normal_rings` of the plate's outer boundary and only those."""
    a, b = np.meshgrid(np.arange(-0.5, 0.5001, 0.02), np.arange(-0.5, 0.5001, 0.02))
    points = np.column_stack([a.ravel(), np.zeros(a.size), b.ravel()])
    normals = np.tile([np.sin(np.radians(75)), np.cos(np.radians(75)), 0], (len(points), 1))
    index = tsm.PointCloudIndex(points)
    s = np.linspace(-0.3, 0.3, 13)
    plate = np.array([[x, 0.02, z] for x in s for z in s])
    at = lambda i, j: i * 13 + j  # noqa: E731
    faces = np.array([f for i in range(12) for j in range(12) for f in
                      ([at(i, j), at(i, j + 1), at(i + 1, j)], [at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)])])
    i, j = np.divmod(np.arange(len(plate)), 13)
    ring = np.minimum.reduce([i, j, 12 - i, 12 - j])
    def weights(**kw):
        return tsm.closest_correspondences(plate, faces, index, target_normals=normals, options=tsm.NicpOptions(
            max_distance=0.5, auto_flip_normals=False, **kw)).weights
    assert not weights().any()
    edge = weights(edge_normal_angle_degrees=90)
    np.testing.assert_array_equal(edge > 0, ring <= 2)
    np.testing.assert_array_equal(weights(edge_normal_angle_degrees=90, edge_normal_rings=0) > 0, ring == 0)
    assert not weights(edge_normal_angle_degrees=70).any()  # 75° off fails a 70° test there too
    with pytest.raises(ValueError, match="edge_normal_angle_degrees must be in"):
        weights(edge_normal_angle_degrees=-1)
