"""Tests of the Blender add-on, run inside Blender by run_blender_tests.py (which installs the add-on
zip into a temporary user scripts folder first)."""
import importlib
import importlib.machinery
import os
import sys

import addon_utils
import bmesh
import bpy
import numpy as np
import pytest

from bl_helpers import *  # noqa: F401,F403  (sub, add_face, scan_object, face_state, ...)
from bl_helpers import ADDON, ADDON_DIR, REPO, SU, syn

# ----------------------------------------------------------------------------------------------


def test_native_module_is_loaded_from_the_installed_addon(addon):
    native = sub("native")
    assert native.available(), native.error()
    assert os.path.dirname(native.source()) == os.path.join(ADDON_DIR, "native")
    assert os.path.exists(os.path.join(ADDON_DIR, "models", "ICT-FaceKit-LICENSE.txt"))


def test_register_unregister_twice(addon):
    handlers = bpy.app.handlers.depsgraph_update_post
    for _ in range(2):
        addon_utils.disable(ADDON, default_set=True, handle_error=None)
        assert not hasattr(bpy.types.Object, "tsplinemm")
        assert not hasattr(bpy.types, "TSPLINEMM_PT_main")
        assert "add_face" not in dir(bpy.ops.tsplinemm)
        assert not [h for h in handlers if h.__name__ == "on_depsgraph_update"]
        assert addon_utils.enable(ADDON, default_set=True, handle_error=None) is not None
        assert hasattr(bpy.types.Object, "tsplinemm")
        assert hasattr(bpy.types, "TSPLINEMM_PT_main")
        assert bpy.ops.tsplinemm.add_face.poll()
        assert len([h for h in handlers if h.__name__ == "on_depsgraph_update"]) == 1
    face, cage = add_face()  # still works after the cycles
    assert cage.parent == face


def test_add_face_creates_surface_cage_and_shape_unit_groups(tsm, model, basis):
    assert tuple(tsm.SHAPE_UNIT_NAMES) == SU == sub("properties").SHAPE_UNITS
    face, cage = add_face()
    V = model.template_params.shape[0]
    assert face.tsplinemm.role == "FACE" and cage.tsplinemm.role == "CAGE"
    assert cage.parent == face and cage.tsplinemm.face == face
    # Surface: T-spline at the template vertices (ICT order), template faces.
    assert len(face.data.vertices) == V
    np.testing.assert_allclose(coords(face), model.evaluate(model.mean), atol=1e-4)
    faces = np.asarray(model.template_faces)
    assert len(face.data.polygons) == len(faces)
    loops = np.empty(len(face.data.loops), np.int32)
    face.data.loops.foreach_get("vertex_index", loops)
    np.testing.assert_array_equal(loops, faces[faces >= 0])
    # Cage: control points and T-mesh edges.
    np.testing.assert_allclose(coords(cage), model.mean, atol=1e-4)
    loose = np.zeros(len(cage.data.edges), bool)
    cage.data.edges.foreach_get("is_loose", loose)
    assert loose.all()  # face-less edges must be flagged loose to be drawn (Blender 3.4)
    edges = sub("mesh_data").edges(cage.data)
    shown = ~sub("mesh_data").vertex_flags(cage.data, "hide")  # the handles (test_addon_live_edit.py)
    tmesh_edges = np.asarray(model.tmesh.edges)
    tmesh_edges = tmesh_edges[shown[tmesh_edges].all(axis=1)]
    assert {tuple(sorted(e)) for e in edges.tolist()} == {tuple(sorted(e)) for e in tmesh_edges.tolist()}
    # The 9 SU groups.
    assert [g.name for g in cage.vertex_groups] == [f"SU_{u}" for u in SU]
    assert [g.name for g in face.vertex_groups] == [f"SU_{u}" for u in SU]
    su = np.asarray(model.shape_unit)
    cage_groups = [[g.group for g in v.groups] for v in cage.data.vertices]  # test-side loop
    assert all(len(g) == 1 for g in cage_groups)
    np.testing.assert_array_equal([g[0] for g in cage_groups], su)
    weights = np.zeros((V, 9))
    for v in face.data.vertices:
        for g in v.groups:
            weights[v.index, g.group] = g.weight
    rows = np.repeat(np.arange(V), np.diff(basis["indptr"]))
    expected = np.zeros((V, 9))
    np.add.at(expected, (rows, su[basis["indices"]]), basis["data"])
    np.testing.assert_allclose(weights, expected, atol=1e-6)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-5)  # partition of unity
    assert ((weights > 0) & (weights < 1)).any()  # smooth, not a hard split


def test_moving_one_cage_vertex_changes_only_its_support(model, basis):
    face, cage = add_face()
    copy_of = np.asarray(model.tmesh.copy_of)
    support_size = [np.count_nonzero(basis["column"](j)) if copy_of[j] < 0 else 0 for j in range(0, model.mean.shape[0], 97)]
    j = 97 * int(np.argmax(support_size))
    col = basis["column"](j)
    before = coords(face)
    P = coords(cage)
    P[j] += (1.0, 2.0, -1.5)
    sub("mesh_data").set_coords(cage.data, P)
    bpy.context.view_layer.update()  # depsgraph_update_post -> live update
    after = coords(face)
    changed = np.flatnonzero(np.abs(after - before).max(axis=1) > 0)
    support = np.flatnonzero(col)
    assert len(changed) > 0
    assert set(changed) <= set(support)
    assert set(np.flatnonzero(np.abs(col) * 1.0 > 1e-4)) <= set(changed)
    np.testing.assert_allclose(after, model.evaluate(P), atol=1e-4)

    # The same through Edit Mode and bmesh, as a user grabbing the vertex does.
    select_only(cage)
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        bm = bmesh.from_edit_mesh(cage.data)
        bm.verts.ensure_lookup_table()
        bm.verts[j].co.z += 2.0
        bmesh.update_edit_mesh(cage.data)
        bpy.context.view_layer.update()
        P[j, 2] += 2.0
        np.testing.assert_allclose(coords(face), model.evaluate(P), atol=1e-4)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    np.testing.assert_allclose(coords(cage), P, atol=1e-5)


def test_cage_edits_update_the_surface_with_the_bundled_model(model):
    """Cage edit -> depsgraph handler -> S = B·P -> surface written, edit after edit (the rate is
    measured by scripts/bench_addon.py)."""
    face, cage = add_face()
    P = coords(cage)
    mesh_data = sub("mesh_data")
    for k in range(5):
        P[100 + k] += 0.01
        mesh_data.set_coords(cage.data, P)
        bpy.context.view_layer.update()
        np.testing.assert_allclose(coords(face), model.evaluate(P), atol=1e-4)


def test_coefficient_sliders_and_keyframes_update_the_surface(model):
    face, cage = add_face()
    pg = face.tsplinemm
    n_id, n_ex = len(model.identity_names), len(model.expression_names)
    assert [c.name for c in pg.identity] == list(model.identity_names)
    assert [c.name for c in pg.expression] == list(model.expression_names)
    pg.identity[0].value = 1.5  # global slider
    alpha = np.zeros((n_id, 9))
    alpha[0] = 1.5
    expected = np.asarray(model.control_points_for_units(alpha, np.zeros((n_ex, 9))))
    np.testing.assert_allclose(coords(cage), expected, atol=1e-4)
    np.testing.assert_allclose(coords(face), model.evaluate(expected), atol=1e-4)
    # Per-SU slider: jawOpen in the mouth unit (E) only.
    jaw = list(model.expression_names).index("jawOpen")
    pg.expression[jaw].units[SU.index("E")] = 0.8
    beta = np.zeros((n_ex, 9))
    beta[jaw, SU.index("E")] = 0.8
    expected = np.asarray(model.control_points_for_units(alpha, beta))
    np.testing.assert_allclose(coords(cage), expected, atol=1e-4)
    moved = np.abs(coords(cage) - np.asarray(model.control_points_for_units(alpha, np.zeros((n_ex, 9))))).max(axis=1) > 1e-3
    assert set(np.asarray(model.shape_unit)[moved]) == {SU.index("E")}
    # A hand edit of the cage survives slider changes (it is kept as detail).
    P = coords(cage)
    P[5] += (0.5, 0.5, 0.5)
    sub("mesh_data").set_coords(cage.data, P)
    bpy.context.view_layer.update()
    pg.identity[0].value = 0.0
    alpha[0] = 0.0
    expected = np.asarray(model.control_points_for_units(alpha, beta))
    expected[5] += 0.5
    np.testing.assert_allclose(coords(cage), expected, atol=1e-4)
    np.testing.assert_allclose(coords(face), model.evaluate(coords(cage)), atol=1e-4)
    # Keyframed coefficients drive the face on frame changes.
    item = pg.expression[jaw]
    item.value = 0.0
    face.keyframe_insert(data_path=f"tsplinemm.expression[{jaw}].value", frame=1)
    item.value = 1.0
    face.keyframe_insert(data_path=f"tsplinemm.expression[{jaw}].value", frame=11)
    bpy.context.scene.frame_set(11)
    assert item.value == pytest.approx(1.0)
    beta[jaw] += 1.0
    expected = np.asarray(model.control_points_for_units(alpha, beta))
    expected[5] += 0.5
    np.testing.assert_allclose(coords(cage), expected, atol=1e-4)
    bpy.context.scene.frame_set(1)
    beta[jaw] -= 1.0
    expected = np.asarray(model.control_points_for_units(alpha, beta))
    expected[5] += 0.5
    np.testing.assert_allclose(coords(cage), expected, atol=1e-4)
    np.testing.assert_allclose(coords(face), model.evaluate(coords(cage)), atol=1e-4)


def test_export_shape_keys_of_an_edited_face(model):
    face, cage = add_face()
    pg = face.tsplinemm
    rng = np.random.default_rng(1)
    n_id, n_ex = len(model.identity_names), len(model.expression_names)
    alpha, beta = rng.normal(size=(n_id, 9)) * 0.5, rng.uniform(0, 0.5, size=(n_ex, 9))
    sub("face_actions").set_coefficients(face, alpha, beta)
    detail = rng.normal(size=(model.mean.shape[0], 3)) * 0.05  # as a fit's expression detail
    sub("mesh_data").set_point_attribute(cage.data, "tsm_expression_detail", detail)
    P = coords(cage) + detail
    sub("mesh_data").set_coords(cage.data, P)
    bpy.context.view_layer.update()
    objects_before = set(bpy.data.objects.keys())
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    assert set(bpy.data.objects.keys()) == objects_before  # on the surface itself, no new object
    keys = face.data.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis", "Scan", *expression_keys(model)]
    assert face.data.shape_keys.reference_key.name == "Basis" and face.data.shape_keys.use_relative
    assert all(k.relative_key.name == "Basis" for k in keys)
    assert keys["Scan"].value == 1.0 and all(k.value == 0.0 for k in keys if k.name not in ("Basis", "Scan"))

    neutral = np.asarray(model.control_points_for_units(alpha, np.zeros_like(beta)))
    np.testing.assert_allclose(key_coords(face, "Basis"), model.evaluate(neutral), atol=2e-4)
    np.testing.assert_allclose(coords(face), model.evaluate(neutral), atol=2e-4)  # vertices = Basis
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(P), atol=2e-4)
    modes = np.asarray(model.expression_basis).T.reshape(n_ex, -1, 3)
    for name, indices in expression_key_modes(model):
        np.testing.assert_allclose(key_coords(face, name), model.evaluate(neutral + modes[indices].sum(0)), atol=2e-4)
    # With Scan at 1 the face still looks as before the export.
    np.testing.assert_allclose(evaluated_coords(face), model.evaluate(P), atol=2e-4)
    # Driving an ARKit key adds that expression to what is shown.
    jaw = list(model.expression_names).index("jawOpen")
    keys["jawOpen"].value = 1.0
    np.testing.assert_allclose(evaluated_coords(face), model.evaluate(P + modes[jaw]), atol=3e-4)
    # A second export reuses the keys.
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    assert [k.name for k in face.data.shape_keys.key_blocks] == ["Basis", "Scan", *expression_keys(model)]
    assert face.data.shape_keys.key_blocks["jawOpen"].value == 1.0  # weights the user set are kept
    assert [m.name for m in pg.managed_keys] == ["Basis", "Scan", *expression_keys(model)]


def test_fit_scan_matches_the_fitter_then_exports_and_undoes(tsm, model, facekit, scan_data):
    face, cage = add_face()
    scan = scan_object(scan_data)
    place_clicked_landmarks(face, scan_data)
    bpy.context.view_layer.update()
    scan_before = fingerprint(scan)
    state_before = face_state(face)
    # The Python Fitter directly, on the same inputs the operator reads.
    vertices, tris = sub("fitting").scan_arrays(scan, bpy.context.evaluated_depsgraph_get())
    np.testing.assert_allclose(vertices, syn.apply(scan_data["matrix"], scan_data["local"]), atol=1e-3)
    indices, positions = sub("landmarks").landmark_arrays(face)
    direct = tsm.Fitter(model).fit(vertices, tris, indices, positions, method="tsmm-ref")
    direct_score = score(tsm, facekit, direct["fitted"], scan_data)

    select_only(scan, face, active=face)
    bpy.ops.ed.undo_push(message="before fit")
    # undo=True: push an undo step as a call from the UI does (Python calls do not by default).
    assert bpy.ops.tsplinemm.fit_scan("EXEC_DEFAULT", True, method="tsmm-ref", heat_map=True) == {"FINISHED"}
    face = bpy.data.objects[face.name]
    fitted = world(face)
    op_score = score(tsm, facekit, fitted, scan_data)
    print(f"\nfit: operator {op_score}, Fitter {direct_score}")
    assert op_score["surface_pct"] <= direct_score["surface_pct"] * 1.02 + 0.01
    assert op_score["correspondence_pct"] <= direct_score["correspondence_pct"] * 1.02 + 0.05
    assert op_score["surface_pct"] < 1.0
    np.testing.assert_allclose(fitted, direct["fitted"], atol=0.01 * scan_data["eye"])
    np.testing.assert_allclose(world(face.tsplinemm.cage), syn.apply(np.asarray(direct["model_to_scan"]), direct["control_points"]),
                               atol=0.01 * scan_data["eye"])
    assert "tsm_fit_error" in face.data.color_attributes and "tsm_fit_distance" in face.data.attributes
    # The heat map greys the vertices past the scan's own edge and the model's nose interior (no
    # data there; the colour map never has all three channels below 1 otherwise).
    colors = np.empty(len(face.data.vertices) * 4, np.float32)
    face.data.color_attributes["tsm_fit_error"].data.foreach_get("color", colors)
    grey = np.all(np.abs(colors.reshape(-1, 4) - sub("face_actions").NO_DATA_GREY) < 1e-6, axis=1)
    interior = np.asarray(model.interior_vertices)
    no_data = np.asarray(direct["vertex_past_scan_edge"], bool).copy()
    no_data[interior] = True
    assert len(interior) > 100 and grey[interior].all()
    assert 50 < grey.sum() and (grey == no_data).mean() > 0.99, grey.sum()
    assert face.tsplinemm.fit_summary.startswith("tsmm-ref")
    assert fingerprint(scan) == scan_before  # the scan is never modified
    entry = sub("model_cache").get_model(sub("model_cache").model_path_of(face))
    assert sub("head").evaluated_seam_gap(face, entry, bpy.context.evaluated_depsgraph_get()) < 1e-5  # the head too

    # Shape keys of the fit: Basis = fitted neutral, Scan = fitted, expressions on the identity.
    assert bpy.ops.tsplinemm.export_shape_keys("EXEC_DEFAULT", True) == {"FINISHED"}
    keys = face.data.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis", "Scan", *expression_keys(model)]
    m = np.array(face.matrix_world)

    def key_world(name):
        return syn.apply(m, key_coords(face, name))

    tol = 0.01 * scan_data["eye"]
    np.testing.assert_allclose(key_world("Basis"), direct["neutral"], atol=tol)
    np.testing.assert_allclose(key_world("Scan"), direct["fitted"], atol=tol)
    modes = np.asarray(model.expression_basis).T.reshape(len(model.expression_names), -1, 3)
    jaw = list(model.expression_names).index("jawOpen")
    expected = syn.apply(np.asarray(direct["model_to_scan"]), model.evaluate(direct["identity_control_points"] + modes[jaw]))
    np.testing.assert_allclose(key_world("jawOpen"), expected, atol=tol)

    # One undo step reverts the export, one more the fit.
    face_name = face.name
    bpy.ops.ed.undo()
    assert bpy.data.objects[face_name].data.shape_keys is None
    assert len(bpy.data.objects[face_name].tsplinemm.managed_keys) == 0
    bpy.ops.ed.undo()
    face = bpy.data.objects[face_name]
    assert_same_state(state_before, face_state(face))
    assert face.data.shape_keys is None
    assert fingerprint(bpy.data.objects["Scan"]) == scan_before
    # ... and the restored face still edits live.
    P = coords(face.tsplinemm.cage)
    P[200] += 1.0
    sub("mesh_data").set_coords(face.tsplinemm.cage.data, P)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(coords(face), model.evaluate(P), atol=1e-4)


def test_cancelled_fit_leaves_everything_unchanged(scan_data):
    face, cage = add_face()
    face.tsplinemm.identity[1].value = 0.7
    scan = scan_object(scan_data)
    place_clicked_landmarks(face, scan_data)
    select_only(scan, face, active=face)
    before, scan_before = face_state(face), fingerprint(scan)
    stages = []
    sub("fitting").PROGRESS_HOOKS.append(lambda stage, fraction: stages.append(stage) or fraction < 0.1)
    assert bpy.ops.tsplinemm.fit_scan(method="tsmm-su") == {"CANCELLED"}
    assert stages and len(stages) < 6
    assert_same_state(before, face_state(face))
    assert fingerprint(scan) == scan_before


def test_complete_from_other_side_reaches_the_fitter(tsm, scan_data, monkeypatch):
    """The panel's "Complete From Other Side" switch turns the fit's mirrored targets off."""
    fitting = sub("fitting")
    calls = []

    class RecordingJob(fitting.FitJob):
        def __init__(self, fitter, **kwargs):
            calls.append(kwargs)
            super().__init__(fitter, **kwargs)

    monkeypatch.setattr(fitting, "FitJob", RecordingJob)
    face, cage = add_face()
    scan = scan_object(scan_data)
    select_only(scan, face, active=face)
    fitting.PROGRESS_HOOKS.append(lambda stage, fraction: False)  # stop at once
    for mirror in (True, False):
        assert bpy.ops.tsplinemm.fit_scan(method="tsmm-su", mirror_missing=mirror) == {"CANCELLED"}
    defaults = tsm.FitOptions().to_dict()
    assert calls[0]["options"].to_dict() == defaults
    assert calls[1]["options"].targets.mirror_weight == 0.0
    assert calls[1]["options"].to_dict() == {**defaults, "targets": {**defaults["targets"], "mirror_weight": 0.0}}


def test_fit_job_on_a_worker_thread_cancels(tsm, model, scan_data):
    """The modal operator's path: the fit runs on a thread while the main thread polls."""
    import time

    fitting = sub("fitting")
    vertices = syn.apply(scan_data["matrix"], scan_data["local"])
    job = fitting.FitJob(tsm.Fitter(model), vertices=vertices, faces=scan_data["faces"],
                         landmark_indices=scan_data["landmark_indices"], landmark_positions=scan_data["landmarks"],
                         method="tsmm-su")
    job.start()
    seen = []
    deadline = time.time() + 60
    while not job.done() and time.time() < deadline:
        seen.append(job.fraction)
        if job.fraction > 0.0:
            job.cancel()
        time.sleep(0.01)
    assert job.wait(5)
    assert job.cancelled and job.result is None and not job.error
    assert len(seen) > 1  # the main thread ran while the fit worked


def test_failed_apply_restores_the_face(model, scan_data, monkeypatch):
    """The operator's own restore path: a failure half-way through applying a result."""
    face, cage = add_face()
    scan = scan_object(scan_data)
    select_only(scan, face, active=face)
    before = face_state(face)
    face_actions, fitting = sub("face_actions"), sub("fitting")
    n_id, n_ex = len(model.identity_names), len(model.expression_names)
    fake = {"identity": np.ones((n_id, 9)), "expression": np.ones((n_ex, 9)),
            "control_points": np.asarray(model.mean) + 1.0, "expression_detail": np.zeros((model.mean.shape[0], 3)),
            "model_to_scan": np.diag([10.0, 10.0, 10.0, 1.0]), "vertex_distance": np.zeros(len(face.data.vertices)),
            "report": {"mean_distance": 0.0}}

    def fake_run(self):
        self.result = fake

    real_apply = face_actions.apply_fit

    def broken_apply(*args, **kwargs):
        real_apply(*args, **kwargs)
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(fitting.FitJob, "run", fake_run)
    monkeypatch.setattr(face_actions, "apply_fit", broken_apply)
    with pytest.raises(RuntimeError, match="simulated failure") as info:
        bpy.ops.tsplinemm.fit_scan()
    assert "Traceback" not in str(info.value)
    assert_same_state(before, face_state(face))


@pytest.mark.parametrize("case", ["no scan", "camera", "empty mesh", "cube", "sphere", "edit mode"])
def test_bad_inputs_report_clearly(case):
    face, cage = add_face()
    expected = {"no scan": "no scan selected", "camera": "not a mesh", "empty mesh": "no vertices",
                "cube": "too few", "sphere": "does not look like a face", "edit mode": "poll"}[case]
    if case == "no scan":
        select_only(face)
    elif case == "camera":
        cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
        bpy.context.scene.collection.objects.link(cam)
        select_only(cam, face, active=face)
    elif case == "empty mesh":
        select_only(mesh_object("Empty", np.zeros((0, 3))), face, active=face)
    elif case == "cube":
        bpy.ops.mesh.primitive_cube_add()
        select_only(bpy.context.active_object, face, active=face)
    elif case == "sphere":
        bpy.ops.mesh.primitive_uv_sphere_add(radius=10.0, segments=64, ring_count=32)
        select_only(bpy.context.active_object, face, active=face)
    elif case == "edit mode":
        select_only(face)
        bpy.ops.object.mode_set(mode="EDIT")
    before = face_state(face) if case != "edit mode" else None
    try:
        with pytest.raises(RuntimeError) as info:
            bpy.ops.tsplinemm.fit_scan(method="tsmm-su")
    finally:
        if case == "edit mode":
            bpy.ops.object.mode_set(mode="OBJECT")
    message = str(info.value)
    assert expected in message.lower(), message
    assert "Traceback" not in message
    if before is not None:
        assert_same_state(before, face_state(face))
    # The other operators report too instead of failing.
    if case == "no scan":
        with pytest.raises(RuntimeError, match="(?i)no scan selected"):
            bpy.ops.tsplinemm.place_landmarks()


def test_operators_need_a_face():
    bpy.ops.mesh.primitive_cube_add()
    for op in (bpy.ops.tsplinemm.fit_scan, bpy.ops.tsplinemm.export_shape_keys, bpy.ops.tsplinemm.place_landmarks,
               bpy.ops.tsplinemm.update_surface, bpy.ops.tsplinemm.reset_coefficients):
        assert not op.poll()


def test_a_face_whose_cage_lost_vertices_reports_it():
    face, cage = add_face()
    select_only(cage)
    bpy.ops.object.mode_set(mode="EDIT")
    bm = bmesh.from_edit_mesh(cage.data)
    bm.verts.ensure_lookup_table()
    bmesh.ops.delete(bm, geom=[bm.verts[0]], context="VERTS")
    bmesh.update_edit_mesh(cage.data)
    bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.view_layer.update()
    assert "vertices were added or deleted" in sub("face_sync").live_error(face)
    select_only(face)
    with pytest.raises(RuntimeError, match="vertices were added or deleted"):
        bpy.ops.tsplinemm.export_shape_keys()


def test_place_landmarks_snaps_to_the_scan(model, scan_data):
    face, cage = add_face()
    scan = scan_object(scan_data)
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.place_landmarks(landmark_set="ALL") == {"FINISHED"}
    empties = sub("landmarks").landmark_objects(face)
    assert [e.tsplinemm.landmark_index for e in empties] == list(range(68))
    scan_eval = scan.evaluated_get(bpy.context.evaluated_depsgraph_get())
    inv = scan_eval.matrix_world.inverted()
    for e in empties[::7]:
        ok, loc, _, _ = scan_eval.closest_point_on_mesh(inv @ e.matrix_world.translation)
        assert ok and (scan_eval.matrix_world @ loc - e.matrix_world.translation).length < 1e-3
    # Placing again moves the same empties.
    assert bpy.ops.tsplinemm.place_landmarks(landmark_set="ALL") == {"FINISHED"}
    assert len(sub("landmarks").landmark_objects(face)) == 68
    assert len([o for o in bpy.data.objects if o.tsplinemm.role == "LANDMARK"]) == 68


# ----------------------------------------------------------------------------------------------
# UI drawing (background mode draws nothing, so panels are drawn into a recording layout that
# checks every property, operator, operator property and icon name against Blender's RNA).

PANELS = ("TSPLINEMM_PT_main", "TSPLINEMM_PT_fit", "TSPLINEMM_PT_landmarks", "TSPLINEMM_PT_identity",
          "TSPLINEMM_PT_expression", "TSPLINEMM_PT_export")


def test_panels_draw_without_a_face():
    log = draw(bpy.types.TSPLINEMM_PT_main)
    assert ("operator", "tsplinemm.add_face") in log
    for name in PANELS[1:]:
        assert not getattr(bpy.types, name).poll(bpy.context)


def test_panels_and_preferences_draw_with_a_face(scan_data):
    face, cage = add_face()
    scan = scan_object(scan_data)
    select_only(scan, face, active=face)
    bpy.context.scene.tsplinemm.show_unit_sliders = True
    logs = {}
    for name in PANELS:
        cls = getattr(bpy.types, name)
        assert cls.poll(bpy.context), name
        assert cls.bl_category == "T-spline Face" and cls.bl_space_type == "VIEW_3D" and cls.bl_region_type == "UI"
        logs[name] = draw(cls)
    assert ("label", "Scan: Scan") in logs["TSPLINEMM_PT_fit"]
    assert logs["TSPLINEMM_PT_fit"].count(("operator", "tsplinemm.fit_scan")) == 2
    assert ("prop", "mirror_missing") in logs["TSPLINEMM_PT_fit"]
    assert ("list", "identity") in logs["TSPLINEMM_PT_identity"]
    assert sum(1 for k, v in logs["TSPLINEMM_PT_expression"] if v == "units") == 9  # the SU sliders
    assert ("operator", "tsplinemm.export_shape_keys") in logs["TSPLINEMM_PT_export"]
    assert ("operator", "tsplinemm.show_cage_unit") in logs["TSPLINEMM_PT_main"]
    # The coefficient list rows.
    log = []
    bpy.types.TSPLINEMM_UL_coefficients.draw_item(None, bpy.context, RecordingLayout(log), face.tsplinemm,
                                                  face.tsplinemm.identity[0], 0, face.tsplinemm, "identity_index", 0)
    assert ("prop", "value") in log
    # Preferences: status of the native module and the model in use.
    prefs = bpy.context.preferences.addons[ADDON].preferences
    log = []

    class PrefsSelf:  # the preferences with a recording layout
        layout = RecordingLayout(log)

        def __getattr__(self, name):
            return getattr(prefs, name)

    type(prefs).draw(PrefsSelf(), bpy.context)
    assert ("label", "Native core loaded") in log
    # Cage in Edit Mode: the sliders explain why they are disabled.
    select_only(cage)
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        log = draw(bpy.types.TSPLINEMM_PT_identity)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    assert ("label", "Leave Edit Mode to use sliders") in log


def test_native_loader_says_why_it_failed(tmp_path):
    native = sub("native")
    empty, wrong_abi, corrupt = (tmp_path / n for n in ("empty", "abi", "corrupt"))
    for d in (empty, wrong_abi, corrupt):
        d.mkdir()
    (wrong_abi / "_tsplinemm.cpython-39-x86_64-linux-gnu.so").write_bytes(b"")
    (corrupt / f"_tsplinemm{importlib.machinery.EXTENSION_SUFFIXES[0]}").write_bytes(b"not an ELF file")
    module, path, error = native.load_from([("a", str(tmp_path / "missing")), ("b", str(empty)),
                                            ("c", str(wrong_abi)), ("d", str(corrupt))])
    assert module is None and path == ""
    assert "a (" in error and "folder does not exist" in error
    assert "no _tsplinemm" in error
    assert "cpython-39" in error and f"Python {sys.version_info.major}.{sys.version_info.minor}" in error
    assert "d (" in error and "ImportError" in error


def test_addon_registers_without_the_native_module(tmp_path):
    """A separate Blender with the add-on sources (no native/ folder) and no module anywhere."""
    import subprocess

    script = tmp_path / "check.py"
    script.write_text(f"""
import sys, addon_utils, bpy
sys.dont_write_bytecode = True  # nothing is written into the add-on sources
sys.path.insert(0, {os.path.join(REPO, 'addon')!r})
assert addon_utils.enable("tsplinemm_blender", default_set=True, handle_error=None) is not None
from tsplinemm_blender import native
assert not native.available()
assert "could not be loaded" in native.error() and "TSPLINEMM_NATIVE_DIR" in native.error(), native.error()
assert hasattr(bpy.types, "TSPLINEMM_PT_main") and bpy.types.TSPLINEMM_PT_main.poll(bpy.context)
try:
    bpy.ops.tsplinemm.add_face()
    raise SystemExit("add_face should have failed")
except RuntimeError as e:
    assert "could not be loaded" in str(e) and "Traceback" not in str(e), str(e)
addon_utils.disable("tsplinemm_blender", default_set=True, handle_error=None)
print("NATIVE-LESS OK")
""")
    env = dict(os.environ, TSPLINEMM_NATIVE_DIR=str(tmp_path), BLENDER_USER_SCRIPTS=str(tmp_path / "scripts"))
    proc = subprocess.run([bpy.app.binary_path, "-b", "--factory-startup", "--python-exit-code", "1",
                           "--python", str(script)], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "NATIVE-LESS OK" in proc.stdout, proc.stdout[-3000:] + proc.stderr[-3000:]
