"""Nothing lost in Blender (issue 6, part 5), in background mode: fitting twice, undo/redo chains
across add_face -> place_landmarks -> fit_scan -> export_shape_keys, save and reopen, disabling and
re-enabling the add-on with faces in the scene, a .blend whose model file is missing, and Esc
(cancel) at every stage of a fit."""
import os
import shutil
import time

import addon_utils
import bpy
import numpy as np
import pytest

from bl_helpers import *  # noqa: F401,F403
from bl_helpers import ADDON


def scene_inventory():
    """Names of every data-block an operator could leave behind."""
    return {"objects": sorted(bpy.data.objects.keys()), "meshes": sorted(m.name for m in bpy.data.meshes if m.users),
            "collections": sorted(bpy.data.collections.keys()),
            "keys": sorted(k.name for k in bpy.data.shape_keys if k.users)}


def vertex_group_table(obj):
    """(vertex, group, weight) rows of every vertex group membership (test-side loop)."""
    return [(v.index, g.group, round(g.weight, 6)) for v in obj.data.vertices for g in v.groups]


def landmark_table(face):
    return [(o.name, o.tsplinemm.landmark_index, tuple(np.round(o.matrix_world.translation, 9)))
            for o in sub("landmarks").landmark_objects(face)]


def fitted_face_with_keys(scan_data, method="tsmm-su"):
    face, cage = add_face()
    scan = scan_object(scan_data)
    place_clicked_landmarks(face, scan_data)
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.fit_scan(method=method) == {"FINISHED"}
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    return face, face.tsplinemm.cage, scan


def test_fitting_twice_in_a_row(model, scan_data):
    face, cage, scan = fitted_face_with_keys(scan_data)
    select_only(scan, face, active=face)
    bpy.ops.ed.undo_push(message="first fit")
    first, inventory, scan_before = face_state(face), scene_inventory(), fingerprint(scan)
    assert bpy.ops.tsplinemm.fit_scan("EXEC_DEFAULT", True, method="tsmm-su") == {"FINISHED"}
    face = bpy.data.objects[first_name := face.name]
    second = face_state(face)
    # The same scan and landmarks give the same face again; nothing piles up.
    for key in ("cage", "surface", "matrix"):
        np.testing.assert_allclose(second[key], first[key], atol=1e-4 * scan_data["eye"], err_msg=key)
    assert [k[0] for k in second["keys"]] == [k[0] for k in first["keys"]]
    assert second["managed"] and not any(edited for _, _, edited in second["managed"])
    assert second["attributes"] == first["attributes"] and second["groups"] == first["groups"]
    assert scene_inventory() == inventory and fingerprint(scan) == scan_before
    # A second fit with the other method applies cleanly on top as well.
    assert bpy.ops.tsplinemm.fit_scan("EXEC_DEFAULT", True, method="tsmm-ref") == {"FINISHED"}
    face = bpy.data.objects[first_name]
    assert face.tsplinemm.fit_summary.startswith("tsmm-ref") and scene_inventory() == inventory
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(coords(face.tsplinemm.cage)), atol=3e-4)
    # Undo steps go back one fit at a time, exactly.
    bpy.ops.ed.undo()
    assert_same_state(second, face_state(bpy.data.objects[first_name]))
    bpy.ops.ed.undo()
    assert_same_state(first, face_state(bpy.data.objects[first_name]))


def test_undo_redo_chain_add_place_fit_export(model, scan_data):
    scan = scan_object(scan_data)
    select_only(scan)
    bpy.ops.ed.undo_push(message="scan only")
    states = [(scene_inventory(), None)]

    def record():
        face = bpy.data.objects.get("TSplineFace")
        states.append((scene_inventory(), face_state(face) if face is not None else None,
                       landmark_table(face) if face is not None else None))

    states[0] = (scene_inventory(), None, None)
    assert bpy.ops.tsplinemm.add_face("EXEC_DEFAULT", True) == {"FINISHED"}
    record()
    face = bpy.data.objects["TSplineFace"]
    select_only(bpy.data.objects["Scan"], face, active=face)
    assert bpy.ops.tsplinemm.place_landmarks("EXEC_DEFAULT", True, landmark_set="STANDARD") == {"FINISHED"}
    record()
    select_only(bpy.data.objects["Scan"], face, active=face)
    assert bpy.ops.tsplinemm.fit_scan("EXEC_DEFAULT", True, method="tsmm-su") == {"FINISHED"}
    record()
    assert bpy.ops.tsplinemm.export_shape_keys("EXEC_DEFAULT", True) == {"FINISHED"}
    record()
    assert len(states) == 5 and states[4][1]["keys"] and states[2][2]

    def check(i):
        inventory, state, lms = states[i]
        assert scene_inventory() == inventory, i
        face = bpy.data.objects.get("TSplineFace")
        if state is None:
            assert face is None
            return
        assert_same_state(state, face_state(face))
        assert landmark_table(face) == lms

    for i in (3, 2, 1, 0):
        bpy.ops.ed.undo()
        check(i)
    for i in (1, 2, 3, 4):
        bpy.ops.ed.redo()
        check(i)
    # Back two steps, then edit: the restored face works and nothing of the old branch is lost.
    bpy.ops.ed.undo()
    bpy.ops.ed.undo()
    check(2)
    face = bpy.data.objects["TSplineFace"]
    cage = face.tsplinemm.cage
    # A slider change right after the undo moves the cage by exactly the subspace change.
    face_data = sub("face_data")
    alpha, beta = face_data.coefficients(face)
    before = coords(cage)
    face.tsplinemm.identity[2].value += 0.5
    alpha2 = alpha.copy()
    alpha2[2] += 0.5
    expected = before + (np.asarray(model.control_points_for_units(alpha2, beta)) -
                         np.asarray(model.control_points_for_units(alpha, beta)))
    np.testing.assert_allclose(coords(cage), expected, atol=1e-4)
    np.testing.assert_allclose(coords(face), model.evaluate(coords(cage)), atol=2e-4)


def test_save_and_reopen_keeps_the_face(model, scan_data, tmp_path):
    face, cage, scan = fitted_face_with_keys(scan_data)
    select_only(scan, face, active=face)
    assert bpy.ops.tsplinemm.place_landmarks(landmark_set="STANDARD", symmetric=True) == {"FINISHED"}
    face.tsplinemm.expression[0].value = 0.3
    face.keyframe_insert(data_path="tsplinemm.expression[0].value", frame=1)
    name = face.name
    before = face_state(face)
    groups = (vertex_group_table(cage), vertex_group_table(face))
    lms = landmark_table(face)
    plane = sub("landmarks").world_plane(face)
    inventory = scene_inventory()
    path = str(tmp_path / "face.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_homefile(use_empty=True)
    assert bpy.data.objects.get(name) is None
    bpy.ops.wm.open_mainfile(filepath=path)
    face = bpy.data.objects[name]
    cage = face.tsplinemm.cage
    assert_same_state(before, face_state(face))  # control points, coefficients, keys, attributes
    assert (vertex_group_table(cage), vertex_group_table(face)) == groups  # SU groups
    assert landmark_table(face) == lms and face.tsplinemm.landmarks_symmetric
    for a, b in zip(sub("landmarks").world_plane(face), plane):
        np.testing.assert_allclose(a, b, atol=1e-6)
    assert scene_inventory() == inventory
    assert sub("face_sync").live_error(face) == ""
    # ... and it still works: live edits, keyframes, export, fit.
    P = coords(cage)
    P[123] += (0.0, 0.5, 0.0)
    sub("mesh_data").set_coords(cage.data, P)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(P), atol=2e-4)
    bpy.context.scene.frame_set(2)
    assert face.tsplinemm.expression[0].value == pytest.approx(0.3)
    select_only(bpy.data.objects["Scan"], face, active=face)
    assert bpy.ops.tsplinemm.fit_scan(method="tsmm-su") == {"FINISHED"}


def test_disable_and_enable_with_faces_in_the_scene(model, scan_data):
    face, cage, scan = fitted_face_with_keys(scan_data)
    name = face.name
    before = face_state(face)
    groups = vertex_group_table(face)
    # Keys waiting for a full update (as during a live edit in the UI) are finished on disable.
    P = coords(cage)
    P[77] += (0.3, 0.0, 0.0)
    sub("mesh_data").set_coords(cage.data, P)
    face_sync = sub("face_sync")
    face_sync.sync(face, full_keys=False)
    assert face_sync.keys_pending(face)
    addon_utils.disable(ADDON, default_set=True, handle_error=None)
    try:
        assert not hasattr(bpy.types.Object, "tsplinemm")
        face = bpy.data.objects[name]
        assert "tsplinemm" in face.keys()  # the face's data stays on the object as ID properties
        jaw = np.empty(len(face.data.vertices) * 3, np.float32)
        face.data.shape_keys.key_blocks["jawOpen"].data.foreach_get("co", jaw)
        basis = np.empty_like(jaw)
        face.data.shape_keys.key_blocks["Basis"].data.foreach_get("co", basis)
        j = list(model.expression_names).index("jawOpen")
        modes = np.asarray(model.expression_basis).T.reshape(len(model.expression_names), -1, 3)
        np.testing.assert_allclose((jaw - basis).reshape(-1, 3), model.evaluate(modes[j]), atol=2e-4)  # flushed
        # Blender keeps working on the plain mesh meanwhile.
        assert [g.name for g in face.vertex_groups] == before["groups"]
    finally:
        assert addon_utils.enable(ADDON, default_set=True, handle_error=None) is not None
    face = bpy.data.objects[name]
    after = face_state(face)
    for key in ("cage", "identity", "expression", "managed", "groups", "cage_groups", "attributes"):
        if key in ("identity", "expression"):
            for x, y in zip(after[key], before[key]):
                np.testing.assert_array_equal(x, y, err_msg=key)
        elif key == "cage":
            np.testing.assert_allclose(after[key], P, atol=1e-6)
        elif key == "managed":
            assert [m[0] for m in after[key]] == [m[0] for m in before[key]]
        else:
            assert after[key] == before[key], key
    assert vertex_group_table(face) == groups
    # Everything works again.
    face.tsplinemm.expression[1].value = 0.4
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(coords(face.tsplinemm.cage)), atol=3e-4)
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    assert not any(m.edited for m in face.tsplinemm.managed_keys)


def test_a_blend_whose_model_file_is_missing(model, model_path, tmp_path, capsys):
    moved = str(tmp_path / "models" / "face_model.tsmm")
    os.makedirs(os.path.dirname(moved))
    shutil.copyfile(model_path, moved)
    assert bpy.ops.tsplinemm.add_face(model_path=moved) == {"FINISHED"}
    face = bpy.context.active_object
    name = face.name
    face.tsplinemm.identity[0].value = 0.8
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    before = face_state(face)
    path = str(tmp_path / "face.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    os.remove(moved)
    bpy.ops.wm.open_mainfile(filepath=path)
    face = bpy.data.objects[name]
    cage = face.tsplinemm.cage
    # A clear message, in the panel and the console.
    problem = sub("face_sync").live_error(face)
    assert "model file not found" in problem and moved in problem and "usable" in problem, problem
    assert "model file not found" in capsys.readouterr().out
    log = draw(bpy.types.TSPLINEMM_PT_main)
    assert any(kind == "label" and "model file not found" in text for kind, text in log)
    # The mesh is as saved and usable: shape keys mix, Blender edits work.
    assert_same_state(before, face_state(face))
    face.data.shape_keys.key_blocks["jawOpen"].value = 1.0
    shown = evaluated_coords(face)
    np.testing.assert_allclose(shown - coords(face), key_coords(face, "Scan") - key_coords(face, "Basis") +
                               key_coords(face, "jawOpen") - key_coords(face, "Basis"), atol=1e-4)
    face.location.x += 1.0
    bpy.context.view_layer.update()
    # Editing the cage or a slider does not fail and changes nothing until the model is back.
    surface = coords(face)
    keys = keys_state(face)
    P = coords(cage)
    P[10] += 1.0
    sub("mesh_data").set_coords(cage.data, P)
    bpy.context.view_layer.update()
    np.testing.assert_array_equal(coords(face), surface)
    assert [k[1] for k in keys_state(face)] == [k[1] for k in keys]
    # The operators report it instead of failing.
    select_only(face)
    for op in (bpy.ops.tsplinemm.update_surface, bpy.ops.tsplinemm.export_shape_keys):
        with pytest.raises(RuntimeError, match="model file not found") as info:
            op()
        assert "Traceback" not in str(info.value)
    scan = mesh_object("Scan", np.random.default_rng(0).normal(size=(500, 3)))
    select_only(scan, face, active=face)
    with pytest.raises(RuntimeError, match="model file not found"):
        bpy.ops.tsplinemm.fit_scan()
    # Pointing the face at the model again brings it back to life.
    found = str(tmp_path / "elsewhere.tsmm")
    shutil.copyfile(model_path, found)
    face.tsplinemm.model_path = found
    assert sub("face_sync").live_error(face) == ""
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(coords(cage)), atol=2e-4)


def _fit_stages(scan_data):
    """The stages a full fit reports, in order (recorded once)."""
    face, cage = add_face()
    scan = scan_object(scan_data)
    place_clicked_landmarks(face, scan_data)
    select_only(scan, face, active=face)
    seen = []
    sub("fitting").PROGRESS_HOOKS.append(lambda stage, fraction: seen.append(stage))
    assert bpy.ops.tsplinemm.fit_scan(method="tsmm-ref") == {"FINISHED"}
    sub("fitting").PROGRESS_HOOKS.clear()
    return list(dict.fromkeys(seen))


@pytest.fixture(scope="module")
def fit_stages(scan_data):
    stages = _fit_stages(scan_data)
    print(f"\nfit stages: {stages}")
    assert len(stages) >= 5 and stages[-1] == "done"
    return stages


@pytest.mark.parametrize("stage_index", range(6))
def test_cancel_at_each_stage_restores_the_scene_exactly(scan_data, fit_stages, stage_index):
    if stage_index >= len(fit_stages):
        pytest.skip("the fit reports fewer stages")
    stage = fit_stages[stage_index]
    face, cage = add_face()
    scan = scan_object(scan_data)
    place_clicked_landmarks(face, scan_data)
    face.tsplinemm.identity[1].value = 0.6  # a state that differs from any fit result
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    select_only(scan, face, active=face)
    bpy.ops.ed.undo_push(message="before the cancelled fit")
    before, inventory, scan_before = face_state(face), scene_inventory(), fingerprint(scan)
    seen = []

    def esc(s, fraction):
        seen.append(s)
        return s != stage  # False: cancel, as Esc does

    sub("fitting").PROGRESS_HOOKS.append(esc)
    assert bpy.ops.tsplinemm.fit_scan("EXEC_DEFAULT", True, method="tsmm-ref") == {"CANCELLED"}
    assert seen[-1] == stage
    assert_same_state(before, face_state(face))
    assert scene_inventory() == inventory and fingerprint(scan) == scan_before
    # No undo step was made: one undo goes to before the undo_push above... and the face is fine.
    sub("fitting").PROGRESS_HOOKS.clear()
    P = coords(cage)
    P[42] += 0.2
    sub("mesh_data").set_coords(cage.data, P)
    bpy.context.view_layer.update()
    model_cache = sub("model_cache")
    np.testing.assert_allclose(key_coords(face, "Scan"), model_cache.get_model(model_cache.model_path_of(face))
                               .evaluate(P), atol=2e-4)


@pytest.mark.parametrize("stage_index", [1, 2, 3])
def test_cancel_on_the_worker_thread_at_a_stage(tsm, model, scan_data, fit_stages, stage_index):
    """The modal operator's path: the fit runs on a thread, Esc sets cancel from the main thread."""
    stage = fit_stages[stage_index]
    fitting = sub("fitting")
    vertices = syn.apply(scan_data["matrix"], scan_data["local"])
    job = fitting.FitJob(tsm.Fitter(model), vertices=vertices, faces=scan_data["faces"],
                         landmark_indices=scan_data["landmark_indices"], landmark_positions=scan_data["landmarks"],
                         method="tsmm-ref")
    job.start()
    deadline = time.time() + 120
    while not job.done() and time.time() < deadline:
        if job.stage == stage:
            job.cancel()
        time.sleep(0.002)
    assert job.wait(10)
    assert job.cancelled and job.result is None and not job.error, (stage, job.stage, job.error)
    assert job.fraction < 1.0  # stopped before the end
