"""Guided landmark placement: default positions projected onto the scan, symmetric placement and
live mirroring across the scan's symmetry plane, and fitting with the placed landmarks (run
inside Blender)."""
import bpy
import numpy as np
import pytest
from mathutils import Matrix, Vector

from bl_helpers import *  # noqa: F401,F403


def lm():
    return sub("landmarks")


def placed(face):
    return {o.tsplinemm.landmark_index: np.array(o.matrix_world.translation) for o in lm().landmark_objects(face)}


def truth_landmarks(facekit, scan_data):
    return scan_data["truth"][np.asarray(facekit.landmarks68)]


def surface_distance(scan, p):
    ev = scan.evaluated_get(bpy.context.evaluated_depsgraph_get())
    ok, loc, _, _ = ev.closest_point_on_mesh(ev.matrix_world.inverted() @ Vector(p))
    assert ok
    return (ev.matrix_world @ loc - Vector(p)).length


def symmetric_scan(model, rotation_deg=(8.0, -12.0, 5.0), scale=10.0, offset=(30.0, -400.0, 60.0)):
    """The model's mean face (left/right symmetric) as a scan in mm, posed: returns the object and
    the true symmetry plane (point, normal) in world coordinates."""
    verts = np.asarray(model.evaluate(model.mean))
    faces = np.asarray(model.template_faces)
    m = Matrix.Translation(offset) @ Matrix.Rotation(np.radians(rotation_deg[2]), 4, "Z") @ \
        Matrix.Rotation(np.radians(rotation_deg[1]), 4, "Y") @ Matrix.Rotation(np.radians(rotation_deg[0]), 4, "X") @ \
        Matrix.Rotation(np.pi / 2, 4, "X") @ Matrix.Scale(scale, 4)
    mesh = sub("mesh_data").new_polygon_mesh("SymScan", verts, faces)
    scan = bpy.data.objects.new("SymScan", mesh)
    bpy.context.scene.collection.objects.link(scan)
    scan.matrix_world = m
    normal = np.array((m.to_3x3() @ Vector((1, 0, 0))).normalized())
    return scan, (np.array(m.translation), normal)


def test_names_sides_and_mirror_table(tsm):
    names, mirror = lm().NAMES, [lm().mirror_of(i) for i in range(68)]
    assert len(names) == 68 and len(set(names)) == 68
    np.testing.assert_array_equal(np.asarray(tsm.ibug68_mirror_rows(np.arange(68))).ravel(), mirror)
    swap = {"R": "L", "L": "R"}
    for i in range(68):
        j = mirror[i]
        assert mirror[j] == i
        assert lm().side(j) == swap.get(lm().side(i), ""), (i, names[i], names[j])
        if i != j:
            assert names[j] == "_".join(swap.get(t[0], t[0]) + t[1:] if t[:1] in swap and (len(t) == 1 or t[1:].isdigit())
                                        else t for t in names[i].split("_"))
    assert names[30] == "nose_tip" and names[36] == "eye_R_outer" and names[54] == "mouth_L_corner"
    assert lm().required() == (30, 36, 45, 48, 54)
    assert lm().landmark_set("STANDARD") == (8, 27, 30, 33, 36, 39, 42, 45, 48, 51, 54, 57)
    assert lm().landmark_set("ALL") == tuple(range(68)) and lm().eye_distance(np.eye(68, 3) * 0 + np.arange(68)[:, None]) == \
        pytest.approx(np.sqrt(3) * 9)
    assert lm().fit_problem(lm().required()) == "" and lm().fit_problem((30, 39, 42, 48, 54)) == ""
    assert "54" in lm().fit_problem((30, 36, 45, 48)) and "36+45 or 39+42" in lm().fit_problem((30, 36, 48, 54))
    # The front view looks along -forward with up on screen.
    f, u = np.array([0.2, -0.9, 0.1]), np.array([0.0, 0.1, 1.0])
    r = np.array(lm().view_matrix(f, u))
    np.testing.assert_allclose(r @ [0, 0, 1], f / np.linalg.norm(f), atol=1e-6)
    assert (r @ [0, 1, 0]) @ u > 0.99 * np.linalg.norm(u) * 0.99
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-6)


def test_required_landmarks_from_the_aligned_model_then_fit(tsm, model, facekit, scan_data):
    face, cage = add_face()  # at the 3D cursor, nowhere near the scan
    scan = scan_object(scan_data)
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.place_landmarks() == {"FINISHED"}
    objs = lm().landmark_objects(face)
    assert [o.tsplinemm.landmark_index for o in objs] == [30, 36, 45, 48, 54]
    assert [o.name for o in objs] == [f"{face.name}_LM30_nose_tip", f"{face.name}_LM36_eye_R_outer",
                                      f"{face.name}_LM45_eye_L_outer", f"{face.name}_LM48_mouth_R_corner",
                                      f"{face.name}_LM54_mouth_L_corner"]
    assert all(o.type == "EMPTY" and o.tsplinemm.face == face for o in objs)
    assert face.tsplinemm.landmark_scan == scan
    eye = scan_data["eye"]
    truth = truth_landmarks(facekit, scan_data)

    def errors():
        return {i: np.linalg.norm(p - truth[i]) / eye for i, p in placed(face).items()}

    aligned = errors()
    assert max(aligned.values()) < 0.12  # the mean face aligned: a start to adjust
    for p in placed(face).values():
        assert surface_distance(scan, p) < 1e-4 * eye  # on the scan surface
    # A quick landmark-free fit gives a closer start, without touching the face.
    state = face_state(face)
    assert bpy.ops.tsplinemm.place_landmarks(source="FIT") == {"FINISHED"}
    assert_same_state(state, face_state(face))
    quick = errors()
    print("\nplaced landmarks, error % eye: aligned model", {i: round(100 * e, 1) for i, e in aligned.items()},
          "quick fit", {i: round(100 * e, 1) for i, e in quick.items()})
    assert max(quick.values()) < 0.05 and np.mean(list(quick.values())) < np.mean(list(aligned.values()))
    # Fitting from them (unadjusted) is as good as a landmark-free fit; clicked ones are the reference.
    assert bpy.ops.tsplinemm.fit_scan(method="tsmm-su") == {"FINISHED"}
    placed_score = score(tsm, facekit, world(face), scan_data)
    vertices, tris = sub("fitting").scan_arrays(scan, bpy.context.evaluated_depsgraph_get())
    five = np.isin(scan_data["landmark_indices"], lm().required())
    fitter = tsm.Fitter(model)
    clicked = fitter.fit(vertices, tris, scan_data["landmark_indices"][five], scan_data["landmarks"][five],
                         method="tsmm-su")
    clicked_score = score(tsm, facekit, clicked["fitted"], scan_data)
    free = fitter.fit(vertices, tris, method="tsmm-su", up=(0, 0, 1), forward=(0, -1, 0))
    free_score = score(tsm, facekit, free["fitted"], scan_data)
    print(f"fit, surface % eye: placed 5 {placed_score['surface_pct']:.3f}, clicked 5 "
          f"{clicked_score['surface_pct']:.3f}, no landmarks {free_score['surface_pct']:.3f}")
    assert placed_score["surface_pct"] < 1.1 * free_score["surface_pct"] + 0.05


def test_landmarks_from_a_fitted_face_are_close_to_the_truth(tsm, model, facekit, scan_data):
    face, cage = add_face()
    scan = scan_object(scan_data)
    place_clicked_landmarks(face, scan_data)
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.fit_scan(method="tsmm-su") == {"FINISHED"}
    for obj in list(face.tsplinemm.landmarks.objects):
        bpy.data.objects.remove(obj)
    bpy.context.view_layer.update()
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.place_landmarks(landmark_set="STANDARD") == {"FINISHED"}
    got = placed(face)
    assert sorted(got) == list(lm().landmark_set("STANDARD"))
    truth = truth_landmarks(facekit, scan_data)
    worst = max(np.linalg.norm(p - truth[i]) for i, p in got.items()) / scan_data["eye"]
    print(f"\nplaced from the fitted face: worst {100 * worst:.1f} % eye")
    assert worst < 0.05
    # Only Missing keeps what the user adjusted.
    obj30 = next(o for o in lm().landmark_objects(face) if o.tsplinemm.landmark_index == 30)
    obj30.location = obj30.location + Vector((0.5, 0.0, 0.0))
    bpy.context.view_layer.update()
    kept = np.array(obj30.matrix_world.translation)
    assert bpy.ops.tsplinemm.place_landmarks(landmark_set="ALL", only_missing=True) == {"FINISHED"}
    assert len(lm().landmark_objects(face)) == 68
    np.testing.assert_allclose(np.array(obj30.matrix_world.translation), kept, atol=1e-9)


def test_symmetric_placement_finds_the_symmetry_plane(model):
    face, cage = add_face()
    scan, (true_point, true_normal) = symmetric_scan(model)
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.place_landmarks(landmark_set="ALL", symmetric=True) == {"FINISHED"}
    assert face.tsplinemm.landmarks_symmetric
    point, normal = lm().world_plane(face)
    angle = np.degrees(np.arccos(min(1.0, abs(normal @ true_normal))))
    got = placed(face)
    eye = np.linalg.norm(got[36] - got[45])
    print(f"\nsymmetry plane: {angle:.2e} deg, offset {abs((point - true_point) @ true_normal) / eye * 100:.2e} % eye, "
          f"refined: {lm().refine_plane is not None}")
    assert normal @ true_normal > 0  # subject's right to left
    assert angle < 1.0 and abs((point - true_point) @ true_normal) < 0.005 * eye
    # Partners are mirror images (to within the snapping), midline landmarks on the plane.
    for i, p in got.items():
        j = lm().mirror_of(i)
        mirrored = lm().reflect(got[j], point, normal)
        assert np.linalg.norm(mirrored - p) < 0.01 * eye, (i, lm().NAMES[i])
        if i == j:
            assert abs((p - point) @ normal) < 0.01 * eye
    # The plane is saved in the scan's frame: moving the scan moves it.
    scan.location.x += 100.0
    bpy.context.view_layer.update()
    moved_point, moved_normal = lm().world_plane(face)
    np.testing.assert_allclose(moved_point - point, (100.0, 0.0, 0.0), atol=1e-4)
    np.testing.assert_allclose(moved_normal, normal, atol=1e-6)


def test_symmetric_mirrors_a_moved_landmark_live(model, scan_data):
    face, cage = add_face()
    scan = scan_object(scan_data)
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.place_landmarks(landmark_set="STANDARD", symmetric=True) == {"FINISHED"}
    objs = {o.tsplinemm.landmark_index: o for o in lm().landmark_objects(face)}
    point, normal = lm().world_plane(face)
    eye = scan_data["eye"]
    # Partners mirror each other right after placement (asymmetric scan: within the snapping).
    got = placed(face)
    assert np.linalg.norm(lm().reflect(got[45], point, normal) - got[36]) < 0.03 * eye
    # The user moves the right eye corner: the left one follows to the mirror position on the scan.
    before_30 = got[30].copy()
    objs[36].location = objs[36].location + Vector((0.04, 0.0, 0.03)) * eye
    bpy.context.view_layer.update()
    bpy.context.view_layer.update()
    p36, p45 = np.array(objs[36].matrix_world.translation), np.array(objs[45].matrix_world.translation)
    expected = lm().ScanSurface(scan, bpy.context.evaluated_depsgraph_get()).snap(lm().reflect(p36, point, normal))
    np.testing.assert_allclose(p45, expected, atol=1e-5 * eye)
    assert np.linalg.norm(p45 - got[45]) > 0.01 * eye  # it really moved
    np.testing.assert_allclose(p36, got[36] + np.array((0.04, 0.0, 0.03)) * eye, atol=1e-6 * eye)  # the user's move stays
    np.testing.assert_allclose(placed(face)[30], before_30, atol=1e-9)  # others untouched
    # Both partners moved together: the add-on leaves them alone.
    objs[48].location = objs[48].location + Vector((0.0, 0.0, 0.02)) * eye
    objs[54].location = objs[54].location + Vector((0.0, 0.0, -0.02)) * eye
    bpy.context.view_layer.update()
    np.testing.assert_allclose(placed(face)[48], got[48] + np.array((0, 0, 0.02)) * eye, atol=1e-6 * eye)
    np.testing.assert_allclose(placed(face)[54], got[54] + np.array((0, 0, -0.02)) * eye, atol=1e-6 * eye)
    # Symmetric off: no mirroring.
    face.tsplinemm.landmarks_symmetric = False
    p45_now = placed(face)[45]
    objs[36].location = objs[36].location + Vector((0.0, 0.0, 0.05)) * eye
    bpy.context.view_layer.update()
    np.testing.assert_allclose(placed(face)[45], p45_now, atol=1e-9)


def test_mirror_operator(model):
    face, cage = add_face()
    scan, (true_point, true_normal) = symmetric_scan(model)
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.place_landmarks(landmark_set="STANDARD") == {"FINISHED"}
    assert not face.tsplinemm.landmarks_symmetric
    objs = {o.tsplinemm.landmark_index: o for o in lm().landmark_objects(face)}
    eye = np.linalg.norm(placed(face)[36] - placed(face)[45])
    objs[36].location = objs[36].location + Vector((0.0, 0.0, 0.05)) * eye
    bpy.context.view_layer.update()
    point, normal = lm().world_plane(face)
    select_only(face)
    assert bpy.ops.tsplinemm.mirror_landmarks(mode="RIGHT_TO_LEFT") == {"FINISHED"}
    got = placed(face)
    surface = lm().ScanSurface(scan, bpy.context.evaluated_depsgraph_get())
    np.testing.assert_allclose(got[45], surface.snap(lm().reflect(got[36], point, normal)), atol=1e-5 * eye)
    # Selected to partners.
    objs[48].location = objs[48].location + Vector((0.0, 0.0, 0.03)) * eye
    bpy.context.view_layer.update()
    select_only(objs[48], face, active=face)
    assert bpy.ops.tsplinemm.mirror_landmarks(mode="ACTIVE") == {"FINISHED"}
    got = placed(face)
    np.testing.assert_allclose(got[54], surface.snap(lm().reflect(got[48], point, normal)), atol=1e-5 * eye)
    # Next Landmark steps through them.
    select_only(objs[30], active=objs[30])
    assert bpy.ops.tsplinemm.select_landmark(index=-1) == {"FINISHED"}
    assert bpy.context.active_object == objs[33]
    assert bpy.ops.tsplinemm.select_landmark(index=54) == {"FINISHED"}
    assert bpy.context.active_object == objs[54] and objs[54].select_get() and not objs[30].select_get()


def test_point_cloud_scan_and_bad_inputs(model, scan_data):
    face, cage = add_face()
    cloud = mesh_object("Cloud", syn.apply(scan_data["matrix"], scan_data["local"]))  # vertices only
    select_only(cloud, face, active=face)
    assert bpy.ops.tsplinemm.place_landmarks() == {"FINISHED"}
    pts = sub("mesh_data").world_coords(cloud)
    for p in placed(face).values():
        assert np.min(np.linalg.norm(pts - p, axis=1)) < 1e-6 * scan_data["eye"]  # on a scan point
    empty = mesh_object("Nothing", np.zeros((0, 3)))
    select_only(empty, face, active=face)
    with pytest.raises(RuntimeError, match="not a mesh with vertices"):
        bpy.ops.tsplinemm.place_landmarks()
    select_only(face)  # the face remembers the cloud its landmarks sit on
    assert bpy.ops.tsplinemm.place_landmarks() == {"FINISHED"}
    bpy.data.objects.remove(cloud)
    with pytest.raises(RuntimeError, match="(?i)no scan selected"):
        bpy.ops.tsplinemm.place_landmarks()
