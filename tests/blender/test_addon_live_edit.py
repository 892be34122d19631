"""Live editing of the control cage in Edit Mode, as an artist does it (run inside Blender): bmesh
edits, the transform operators on single vertices and selections, proportional editing,
snapping, undo and redo inside Edit Mode; after each the surface and its derived shape keys are
compared with a fresh evaluation of the cage. A failing update is shown and repaired."""
import bmesh
import bpy
import numpy as np
import pytest
from mathutils import Vector

from bl_helpers import *  # noqa: F401,F403

DETAIL = "tsm_expression_detail"


def fitted_like_face(model):
    """A face as a fit leaves it: coefficients, expression detail on the cage, derived keys."""
    face, cage = add_face()
    rng = np.random.default_rng(5)
    n_id, n_ex = len(model.identity_names), len(model.expression_names)
    alpha, beta = rng.normal(size=(n_id, 9)) * 0.5, rng.uniform(0, 0.4, size=(n_ex, 9))
    sub("face_actions").set_coefficients(face, alpha, beta)
    detail = rng.normal(size=(model.mean.shape[0], 3)) * 0.05
    sub("mesh_data").set_point_attribute(cage.data, DETAIL, detail)
    sub("mesh_data").set_coords(cage.data, coords(cage) + detail)
    bpy.context.view_layer.update()
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    return face, cage, alpha, beta, detail


def cage_now(cage):
    """The cage's control points as the test reads them (not through the add-on)."""
    if cage.mode == "EDIT":
        cage.update_from_editmode()
    return coords(cage)


def assert_follows(model, face, cage, alpha, beta, detail):
    """Surface, Basis, Scan and an expression key equal a fresh evaluation of the cage now."""
    P = cage_now(cage)
    zero = np.zeros_like(beta)
    neutral = P - (np.asarray(model.control_points_for_units(alpha, beta)) -
                   np.asarray(model.control_points_for_units(alpha, zero))) - detail
    basis = model.evaluate(neutral)
    assert sub("face_sync").live_error(face) == ""
    np.testing.assert_allclose(key_coords(face, "Basis"), basis, atol=2e-4)
    np.testing.assert_allclose(coords(face), basis, atol=2e-4)
    np.testing.assert_allclose(key_coords(face, "Scan"), model.evaluate(P), atol=2e-4)
    jaw = list(model.expression_names).index("jawOpen")
    mode = np.asarray(model.expression_basis)[:, jaw].reshape(-1, 3)
    np.testing.assert_allclose(key_coords(face, "jawOpen"), model.evaluate(neutral + mode), atol=2e-4)
    return P


def select_vertices(cage, indices):
    bm = bmesh.from_edit_mesh(cage.data)
    bm.verts.ensure_lookup_table()
    for v in bm.verts:
        v.select = False
    for i in indices:
        bm.verts[int(i)].select = True
    bm.select_flush(True)
    bmesh.update_edit_mesh(cage.data)


def world_step(cage, local):
    """A local (model-unit) offset of the cage as the world offset the transform operators take."""
    return tuple(cage.matrix_world.to_3x3() @ Vector(local))


def central_point(model, basis):
    """A control point with a large influence on the surface (a point an artist would grab)."""
    sums = np.bincount(basis["indices"], weights=basis["data"], minlength=model.mean.shape[0])
    return int(np.argmax(sums))


@pytest.fixture
def cage_in_edit_mode(model):
    face, cage, alpha, beta, detail = fitted_like_face(model)
    select_only(cage)
    bpy.ops.object.mode_set(mode="EDIT")
    yield face, cage, alpha, beta, detail
    if bpy.context.object is not None and bpy.context.object.mode == "EDIT":
        bpy.ops.object.mode_set(mode="OBJECT")


def test_edit_mode_edits_keep_surface_and_keys_in_step(model, basis, cage_in_edit_mode):
    face, cage, alpha, beta, detail = cage_in_edit_mode
    follows = lambda: assert_follows(model, face, cage, alpha, beta, detail)  # noqa: E731
    P0 = follows()
    surface0 = coords(face)
    j = central_point(model, basis)

    # One vertex through bmesh, as an add-on or script edits the edit mesh.
    bm = bmesh.from_edit_mesh(cage.data)
    bm.verts.ensure_lookup_table()
    bm.verts[j].co += Vector((0.4, -0.2, 0.3))
    bmesh.update_edit_mesh(cage.data)
    bpy.context.view_layer.update()
    P1 = follows()
    assert np.flatnonzero(np.abs(P1 - P0).max(axis=1) > 0).tolist() == [j]
    assert np.abs(coords(face) - surface0).max() > 1e-3  # the surface moved with it

    # One selected vertex moved by the transform operator (G in the viewport).
    select_vertices(cage, [j])
    assert bpy.ops.transform.translate(value=world_step(cage, (0.0, 0.3, 0.0))) == {"FINISHED"}
    bpy.context.view_layer.update()
    P2 = follows()
    np.testing.assert_allclose(P2[j] - P1[j], (0.0, 0.3, 0.0), atol=1e-4)

    # A box of vertices (the nose region: every point within 1.5 cm of the grabbed one).
    shown = ~sub("mesh_data").vertex_flags(cage.data, "hide")  # hidden points are not selectable
    box = np.flatnonzero((np.abs(P2 - P2[j]).max(axis=1) < 1.5) & shown)
    assert len(box) > 5
    select_vertices(cage, box)
    assert bpy.ops.transform.translate(value=world_step(cage, (0.0, 0.0, 0.5))) == {"FINISHED"}
    bpy.context.view_layer.update()
    P3 = follows()
    assert set(np.flatnonzero(np.abs(P3 - P2).max(axis=1) > 1e-6)) == set(box.tolist())

    # Proportional editing: one selected vertex drags its neighbourhood along.
    select_vertices(cage, [j])
    assert bpy.ops.transform.translate(value=world_step(cage, (0.5, 0.0, 0.0)), use_proportional_edit=True,
                                       proportional_edit_falloff="SMOOTH",
                                       proportional_size=0.03) == {"FINISHED"}
    bpy.context.view_layer.update()
    P4 = follows()
    assert np.count_nonzero(np.abs(P4 - P3).max(axis=1) > 1e-6) > 3

    # Snapping on (increments), as the tool settings may leave it.
    assert bpy.ops.transform.translate(value=world_step(cage, (0.0, 0.37, 0.0)), snap=True,
                                       snap_elements={"INCREMENT"}) == {"FINISHED"}
    bpy.context.view_layer.update()
    P5 = follows()
    assert np.abs(P5[j] - P4[j]).max() > 1e-3

    # Undo and redo inside Edit Mode restore the cage, not the surface: it must follow.
    bpy.ops.ed.undo_push(message="snapped move")
    assert bpy.ops.transform.translate(value=world_step(cage, (0.0, 0.0, -0.8))) == {"FINISHED"}
    bpy.ops.ed.undo_push(message="last move")
    bpy.context.view_layer.update()
    P6 = follows()
    assert bpy.ops.ed.undo() == {"FINISHED"}
    assert cage.mode == "EDIT"
    bpy.context.view_layer.update()
    np.testing.assert_allclose(follows(), P5, atol=1e-5)
    assert bpy.ops.ed.redo() == {"FINISHED"}
    bpy.context.view_layer.update()
    np.testing.assert_allclose(follows(), P6, atol=1e-5)

    # Back in Object Mode everything still matches, and the cage kept every edit.
    bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.view_layer.update()
    np.testing.assert_allclose(follows(), P6, atol=1e-5)


def test_a_failed_update_is_shown_and_then_repaired(model, cage_in_edit_mode, monkeypatch):
    face, cage, alpha, beta, detail = cage_in_edit_mode
    face_sync = sub("face_sync")
    stale_surface = coords(face)

    def broken_update(*args, **kwargs):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(sub("shape_keys"), "update", broken_update)
    bm = bmesh.from_edit_mesh(cage.data)
    bm.verts.ensure_lookup_table()
    bm.verts[100].co.z += 0.5
    bmesh.update_edit_mesh(cage.data)
    bpy.context.view_layer.update()  # the handler catches the failure
    problem = face_sync.live_error(face)
    assert "out of step" in problem and "Update Surface" in problem and "simulated failure" in problem
    np.testing.assert_array_equal(coords(face), stale_surface)
    shown = [text for kind, text in draw(bpy.types.TSPLINEMM_PT_main) if kind == "label"]
    assert any("out of step" in line for line in shown)

    # The next edit retries everything (the failed one included) once the cause is gone.
    monkeypatch.undo()
    bm = bmesh.from_edit_mesh(cage.data)
    bm.verts.ensure_lookup_table()
    bm.verts[200].co.x += 0.5
    bmesh.update_edit_mesh(cage.data)
    bpy.context.view_layer.update()
    assert_follows(model, face, cage, alpha, beta, detail)

    # Update Surface works from Edit Mode too and clears the message.
    monkeypatch.setattr(sub("shape_keys"), "update", broken_update)
    bm.verts[300].co.y += 0.5
    bmesh.update_edit_mesh(cage.data)
    bpy.context.view_layer.update()
    assert face_sync.live_error(face)
    monkeypatch.undo()
    assert bpy.ops.tsplinemm.update_surface() == {"FINISHED"}
    assert_follows(model, face, cage, alpha, beta, detail)


def test_deleting_cage_vertices_is_reported_and_undo_repairs_it(model, cage_in_edit_mode):
    face, cage, alpha, beta, detail = cage_in_edit_mode
    bpy.ops.ed.undo_push(message="before delete")
    select_vertices(cage, np.flatnonzero(~sub("mesh_data").vertex_flags(cage.data, "hide"))[:2])
    assert bpy.ops.mesh.delete(type="VERT") == {"FINISHED"}
    bpy.ops.ed.undo_push(message="delete")
    bpy.context.view_layer.update()
    problem = sub("face_sync").live_error(face)
    assert "out of step" in problem and "undo" in problem.lower()
    assert bpy.ops.ed.undo() == {"FINISHED"}
    bpy.context.view_layer.update()
    assert len(cage_now(cage)) == model.mean.shape[0]
    assert_follows(model, face, cage, alpha, beta, detail)


def test_the_cage_shows_only_points_that_move_the_surface(model, basis):
    face, cage = add_face()
    n = model.mean.shape[0]
    peak = np.zeros(n)
    np.maximum.at(peak, basis["indices"], basis["data"])
    hidden = sub("mesh_data").vertex_flags(cage.data, "hide")
    np.testing.assert_array_equal(hidden, peak < sub("constants").HANDLE_MIN_WEIGHT)
    assert 0 < hidden.sum() < 0.1 * n
    edges = sub("mesh_data").edges(cage.data)
    assert len(edges) > 0 and not hidden[edges].any()  # no edge runs to a hidden point
    shown, surface = coords(cage)[~hidden], coords(face)
    assert (np.ptp(shown, axis=0) <= 1.5 * np.ptp(surface, axis=0)).all()  # none far off the face
    # In Edit Mode the hidden points cannot be selected.
    select_only(cage)
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        bpy.ops.mesh.select_all(action="SELECT")
        cage.update_from_editmode()
        selected = sub("mesh_data").vertex_flags(cage.data, "select")
        np.testing.assert_array_equal(selected, ~hidden)
        # Show Influence: the surface coloured by the selected point's weights.
        j = central_point(model, basis)
        select_vertices(cage, [j])
        assert bpy.ops.tsplinemm.show_influence() == {"FINISHED"}
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    colors = np.empty(len(face.data.vertices) * 4, np.float32)
    face.data.color_attributes["tsm_influence"].data.foreach_get("color", colors)
    colors = colors.reshape(-1, 4)
    column = basis["column"](j)
    blue = (colors[:, 0] == 0) & (colors[:, 1] == 0) & (colors[:, 2] == 1)
    np.testing.assert_array_equal(blue, column <= 0)  # coloured exactly where the point pulls
    assert colors[np.argmax(column), 0] == 1.0  # red at its largest weight
    assert face.data.color_attributes.active_color.name == "tsm_influence"


def test_the_cage_shows_one_shape_unit_at_a_time(model, basis):
    face, cage, alpha, beta, detail = fitted_like_face(model)
    units = sub("constants").SHAPE_UNITS
    handles = ~sub("mesh_data").vertex_flags(cage.data, "hide")
    nose = np.asarray(model.shape_unit) == units.index("C")
    select_only(cage)
    assert bpy.ops.tsplinemm.show_cage_unit(unit="C") == {"FINISHED"}
    hidden = sub("mesh_data").vertex_flags(cage.data, "hide")
    np.testing.assert_array_equal(~hidden, handles & nose)
    edges = sub("mesh_data").edges(cage.data)
    edge_hidden = sub("mesh_data").item_flags(cage.data.edges, "hide")
    np.testing.assert_array_equal(edge_hidden, hidden[edges].any(axis=1))
    # Object Mode draws only the unit's wire: the evaluated cage keeps the nose's points alone.
    assert len(evaluated_coords(cage)) == int(nose.sum())
    assert face.tsplinemm.cage_unit == "C"
    # In Edit Mode only the unit can be selected and moved, and the surface still follows.
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        before = cage_now(cage)
        bpy.ops.mesh.select_all(action="SELECT")
        assert bpy.ops.transform.translate(value=world_step(cage, (0.0, 0.0, 0.3))) == {"FINISHED"}
        bpy.context.view_layer.update()
        P = assert_follows(model, face, cage, alpha, beta, detail)
        np.testing.assert_array_equal(np.abs(P - before).max(axis=1) > 1e-6, handles & nose)
        # Back to every handle without leaving Edit Mode.
        assert bpy.ops.tsplinemm.show_cage_unit(unit="ALL") == {"FINISHED"}
        assert cage.mode == "EDIT"
        np.testing.assert_allclose(assert_follows(model, face, cage, alpha, beta, detail), P, atol=1e-6)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    P0 = coords(cage)
    np.testing.assert_array_equal(~sub("mesh_data").vertex_flags(cage.data, "hide"), handles)
    assert sub("face_actions").CAGE_UNIT_MASK not in cage.modifiers
    assert len(evaluated_coords(cage)) == len(P0)
    # The menu names each unit by the subject's side: the "left eye" unit holds what eyeBlink_L moves.
    labels = sub("constants").SHAPE_UNIT_LABELS
    blink = np.asarray(model.expression_basis)[:, list(model.expression_names).index("eyeBlink_L")]
    moved = np.bincount(np.asarray(model.shape_unit), weights=np.linalg.norm(blink.reshape(-1, 3), axis=1),
                        minlength=9)
    eyes = [k for k, unit in enumerate(units) if labels[unit].endswith(" eye")]
    assert labels[units[max(eyes, key=lambda k: moved[k])]] == "left eye"


def test_influence_follows_the_selection_when_asked(model, basis):
    face, cage = add_face()
    bpy.context.scene.tsplinemm.show_influence = True
    select_only(cage)
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        shown = np.flatnonzero(~sub("mesh_data").vertex_flags(cage.data, "hide"))
        for j in (central_point(model, basis), int(shown[len(shown) // 3])):
            select_vertices(cage, [j])
            bpy.context.view_layer.update()  # the depsgraph handler sees the selection change
            colors = np.empty(len(face.data.vertices) * 4, np.float32)
            face.data.color_attributes["tsm_influence"].data.foreach_get("color", colors)
            colors = colors.reshape(-1, 4)
            blue = (colors[:, 0] == 0) & (colors[:, 1] == 0) & (colors[:, 2] == 1)
            np.testing.assert_array_equal(blue, basis["column"](j) <= 0)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        bpy.context.scene.tsplinemm.show_influence = False


def test_pulling_a_surface_point_moves_it_by_the_least_cage_change(model, basis):
    face, cage = add_face()
    P0, S0 = coords(cage), coords(face)
    v = int(np.argmax(S0[:, 2]))  # the nose tip region: the most forward vertex
    offset = np.array([0.2, -0.1, 0.3])
    select_only(face)
    assert bpy.ops.tsplinemm.pull_surface(vertex=v, offset=offset) == {"FINISHED"}
    P1, S1 = coords(cage), coords(face)
    np.testing.assert_allclose(S1[v] - S0[v], offset, atol=1e-4)  # the point went where it was pulled
    np.testing.assert_allclose(S1, model.evaluate(P1), atol=1e-4)  # and the surface is the cage's
    row = slice(basis["indptr"][v], basis["indptr"][v + 1])
    support, weights = basis["indices"][row], basis["data"][row]
    moved = np.flatnonzero(np.abs(P1 - P0).max(axis=1) > 0)
    assert set(moved) <= set(support.tolist())  # local: only the points that shape it
    # The least change: the minimum-norm solution of b(u_v)·ΔP = offset.
    np.testing.assert_allclose((P1 - P0)[support], np.outer(weights, offset) / (weights @ weights), atol=1e-5)
    with pytest.raises(RuntimeError, match="not one of the face's"):
        bpy.ops.tsplinemm.pull_surface(vertex=10 ** 6, offset=offset)
