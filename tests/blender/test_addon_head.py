"""The whole head around the face in Blender: ICT's parts in ICT's topology and UVs, meeting the
face exactly, following cage edits, sliders, fits and every key, with a material per part (run
inside Blender)."""
import os
import sys

import bpy
import numpy as np
import pytest
from mathutils import Matrix
from mathutils.kdtree import KDTree

from bl_helpers import *  # noqa: F401,F403


@pytest.fixture(scope="module")
def rig(tsm, model):
    return tsm.HeadRig(model)


def head_of(face):
    head = face.tsplinemm.head
    assert head is not None and head.tsplinemm.role == "HEAD" and head.parent == face
    return head


def seam_gap(face):
    entry = sub("model_cache").get_model(sub("model_cache").model_path_of(face))
    return sub("head").evaluated_seam_gap(face, entry, bpy.context.evaluated_depsgraph_get())


def whole_head_rows(rig):
    entry_head = sub("model_cache").HeadTopology(rig)
    return entry_head.rows, entry_head


def test_new_face_has_the_whole_head_in_icts_topology_uvs_and_materials(tsm, model, rig):
    face, cage = add_face()
    head = head_of(face)
    parts = rig.parts
    rows, topology = whole_head_rows(rig)
    face_vertices = parts.face_vertices
    # Every part vertex once, plus a copy of each face vertex a part's faces use.
    assert len(head.data.vertices) == parts.vertex_begin[-1] - face_vertices + len(topology.seam)
    assert len(head.data.polygons) == parts.face_begin[-1] - parts.face_begin[1]
    # Head, face and the mean: the head is the mean head, the seam on the face.
    expected = np.asarray(rig.whole_head(coords(face), model_to_face=tsm.Similarity()).vertices)[rows]
    np.testing.assert_allclose(coords(head), expected, atol=1e-5)
    assert seam_gap(face) < 1e-5
    # UVs are ICT's vt, corner by corner.
    uv = np.empty(len(head.data.loops) * 2, np.float32)
    head.data.uv_layers.active.data.foreach_get("uv", uv)
    faces = np.asarray(parts.faces)[parts.face_begin[1]:]
    face_uvs = np.asarray(parts.face_uvs)[parts.face_begin[1]:]
    np.testing.assert_allclose(uv.reshape(-1, 2), np.asarray(parts.uvs)[face_uvs[faces >= 0]], atol=1e-6)
    # The face has ICT's face UVs too (its polygons are ICT's face part's, in order).
    face_uv = np.empty(len(face.data.loops) * 2, np.float32)
    face.data.uv_layers.active.data.foreach_get("uv", face_uv)
    part0 = slice(0, parts.face_begin[1])
    np.testing.assert_allclose(face_uv.reshape(-1, 2),
                               np.asarray(parts.uvs)[np.asarray(parts.face_uvs)[part0][np.asarray(parts.faces)[part0] >= 0]],
                               atol=1e-6)
    # One material per part, each polygon in its part's slot.
    assert [m.name for m in head.data.materials] == ["TSM " + n for n in parts.names[1:]]
    index = np.empty(len(head.data.polygons), np.int32)
    head.data.polygons.foreach_get("material_index", index)
    np.testing.assert_array_equal(np.bincount(index), np.diff(parts.face_begin[1:]))
    lashes = bpy.data.materials["TSM eyelashes_left"]
    teeth = bpy.data.materials["TSM teeth"]
    assert lashes.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value[0] < 0.1
    assert teeth.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value[0] > 0.8
    assert bpy.data.materials["TSM lacrimal_fluid_left"].blend_method == "BLEND"


def test_face_without_head_when_asked():
    assert bpy.ops.tsplinemm.add_face(whole_head=False) == {"FINISHED"}
    assert bpy.context.active_object.tsplinemm.head is None


def test_head_follows_cage_edits_and_sliders(tsm, model, rig):
    face, cage = add_face()
    head = head_of(face)
    rows, _ = whole_head_rows(rig)
    P = coords(cage)
    P[300] += (0.4, -0.3, 0.5)
    sub("mesh_data").set_coords(cage.data, P)
    bpy.context.view_layer.update()
    assert seam_gap(face) < 1e-5
    expected = np.asarray(rig.whole_head(coords(face), model_to_face=tsm.Similarity()).vertices)[rows]
    np.testing.assert_allclose(coords(head), expected, atol=1e-4)
    # An expression slider poses the parts: jawOpen lowers the lower teeth, not the upper ones.
    before = coords(head).copy()
    jaw = list(model.expression_names).index("jawOpen")
    face.tsplinemm.expression[jaw].value = 1.0
    bpy.context.view_layer.update()
    moved = np.linalg.norm(coords(head) - before, axis=1)
    lower, upper = teeth_rows(rig, rows)
    assert moved[lower].min() > 0.1 and moved[upper].max() < 1e-3
    assert seam_gap(face) < 1e-5


def teeth_rows(rig, rows):
    """Head-mesh rows of the lower and upper teeth (ICT's rigid ranges: the lower set moves with
    jawOpen)."""
    ranges = np.asarray(rig.parts.rigid_ranges)
    teeth = [r for r in ranges if rig.parts.names[np.searchsorted(rig.parts.vertex_begin, r[0], "right") - 1] == "teeth"]
    sets = [np.flatnonzero((rows >= b) & (rows < e)) for b, e in teeth]
    heights = [np.asarray(rig.parts.neutral)[rows[s], 1].mean() for s in sets]
    return (sets[0], sets[1]) if heights[0] < heights[1] else (sets[1], sets[0])


def test_keys_on_the_head_follow_the_face_keys(tsm, model, rig):
    face, cage = add_face()
    head = head_of(face)
    rows, _ = whole_head_rows(rig)
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    face_names = [b.name for b in face.data.shape_keys.key_blocks]
    head_names = [b.name for b in head.data.shape_keys.key_blocks]
    assert head_names == [n for n in face_names if n not in ("Mean", "Identity", "Expression")]
    assert "jawOpen" in head_names and "eyeBlinkLeft" in head_names
    # Each head key: the parts' own deltas on the head's Basis.
    whole = rig.whole_head(key_coords(face, "Basis"), model_to_face=tsm.Similarity())
    jaw = list(model.expression_names).index("jawOpen")
    np.testing.assert_allclose(key_coords(head, "jawOpen") - key_coords(head, "Basis"),
                               np.asarray(whole.expression_deltas[jaw])[rows], atol=1e-4)
    # The face's key value drives the head's (a driver): the evaluated meshes meet at the seam.
    face.data.shape_keys.key_blocks["Scan"].value = 0.0
    face.data.shape_keys.key_blocks["jawOpen"].value = 1.0
    bpy.context.view_layer.update()
    assert head.data.shape_keys.key_blocks["jawOpen"].value == pytest.approx(1.0)
    assert seam_gap(face) < 1e-4
    lower, upper = teeth_rows(rig, rows)
    opened = evaluated_coords(head)
    assert np.linalg.norm(opened - key_coords(head, "Basis"), axis=1)[lower].min() > 0.1
    # A cage edit moves the head's keys too, still meeting the face.
    P = coords(cage)
    P[300] += (0.4, -0.3, 0.5)
    sub("mesh_data").set_coords(cage.data, P)
    bpy.context.view_layer.update()
    sub("live_edit").flush() if hasattr(sub("live_edit"), "flush") else None
    assert seam_gap(face) < 1e-4
    # Removing the face's keys removes the head's.
    select_only(face)
    assert bpy.ops.tsplinemm.remove_shape_keys() == {"FINISHED"}
    assert head.data.shape_keys is None
    assert seam_gap(face) < 1e-5


# --------------------------------------------------------------------------------------------
# Export for Engines: Blender's own exporters, re-imported by Blender's own importers

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir))
from gltf_check import validate_glb  # noqa: E402


def fitted_looking_face(model):
    face, cage, _, _ = posed_face(model, seed=5)
    face.matrix_world = Matrix.Translation((1.0, 2.0, 3.0)) @ Matrix.Scale(10.0, 4)  # mm-like
    bpy.context.view_layer.update()
    select_only(face)
    return face, cage


def world_keys(obj):
    """{key name: (V, 3) world coordinates} of a mesh object's shape keys."""
    m = np.array(obj.matrix_world)
    return {b.name: key_coords(obj, b.name) @ m[:3, :3].T + m[:3, 3] for b in obj.data.shape_keys.key_blocks}


def matched_vertices(original, imported):
    """For each imported vertex, the original vertex at the same place (glTF splits vertices at UV
    seams; both in world coordinates)."""
    tree = KDTree(len(original))
    for i, p in enumerate(original):
        tree.insert(p, i)
    tree.balance()
    found = [tree.find(p) for p in imported]
    index = np.array([f[1] for f in found])
    distance = np.array([f[2] for f in found])
    return index, distance


def engine_keys(obj):
    return [b.name for b in obj.data.shape_keys.key_blocks[1:] if b.name not in ("Scan", "Mean", "Identity", "Expression")]


def imported_objects(before):
    return [o for o in bpy.context.scene.objects if o not in before and o.type == "MESH"]


@pytest.mark.parametrize("file_format", ["GLB", "FBX"])
def test_export_for_engines_round_trip_keeps_keys_uvs_and_parts(model, tmp_path, file_format, monkeypatch):
    # Blender 3.4's glTF importer still uses np.bool, which NumPy 1.24 (Debian 12's) removed.
    monkeypatch.setattr(np, "bool", bool, raising=False)
    face, cage = fitted_looking_face(model)
    head = head_of(face)
    state = face_state(face)
    objects_before = sorted(o.name for o in bpy.data.objects)
    path = tmp_path / ("head." + file_format.lower())
    assert bpy.ops.tsplinemm.export_for_engines(filepath=str(path), file_format=file_format) == {"FINISHED"}
    assert path.exists() and sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary left
    # The scene is as it was (apart from the keys the face needed: it had none).
    assert sorted(o.name for o in bpy.data.objects) == objects_before
    assert face.tsplinemm.head == head and head.name.endswith("_head")
    np.testing.assert_array_equal(coords(cage), state["cage"])
    names = engine_keys(face)
    assert "jawOpen" in names and "browInnerUp" in names and "Scan" not in names
    if file_format == "GLB":
        issues = validate_glb(path)
        assert issues["numErrors"] == 0, issues["messages"][:5]
    before = set(bpy.context.scene.objects)
    if file_format == "GLB":
        assert bpy.ops.import_scene.gltf(filepath=str(path)) == {"FINISHED"}
    else:
        assert bpy.ops.import_scene.fbx(filepath=str(path)) == {"FINISHED"}
    new = imported_objects(before)
    assert len(new) == 2
    face_in = min(new, key=lambda o: len(o.data.vertices))  # the face has fewer vertices than the head
    head_in = next(o for o in new if o is not face_in)
    # Exactly the engine keys, named as on the face, on both objects.
    assert engine_keys(face_in) == names
    assert engine_keys(head_in) == engine_keys(head)
    for original, imported in ((face, face_in), (head, head_in)):
        ours, theirs = world_keys(original), world_keys(imported)
        index, distance = matched_vertices(ours["Basis"], theirs[imported.data.shape_keys.key_blocks[0].name])
        size = np.ptp(ours["Basis"], axis=0).max()
        assert distance.max() < 1e-5 * size  # the neutral identity, vertex for vertex
        _, back = matched_vertices(theirs[imported.data.shape_keys.key_blocks[0].name], ours["Basis"])
        assert back.max() < 1e-5 * size  # every vertex there (some of ICT's parts touch: matched by place)
        for key in ("jawOpen", "eyeBlinkLeft"):
            offset = theirs[key] - theirs[imported.data.shape_keys.key_blocks[0].name]
            np.testing.assert_allclose(offset, (ours[key] - ours["Basis"])[index], atol=1e-5 * size)
    # UVs and the parts' materials came along.
    assert len(face_in.data.uv_layers) == 1  # the face's UVs came along too
    materials = {m.name.rsplit(".", 1)[0] for m in head_in.data.materials}  # the importer adds .001
    assert materials == {m.name for m in head.data.materials}
    uv = np.empty(len(head_in.data.loops) * 2, np.float32)
    head_in.data.uv_layers.active.data.foreach_get("uv", uv)
    ours_uv = np.empty(len(head.data.loops) * 2, np.float32)
    head.data.uv_layers.active.data.foreach_get("uv", ours_uv)
    assert np.allclose(np.sort(np.unique(uv.reshape(-1, 2).round(4), axis=0), axis=0),
                       np.sort(np.unique(ours_uv.reshape(-1, 2).round(4), axis=0), axis=0), atol=2e-4)


def test_export_for_engines_bad_path_is_one_line_and_writes_nothing(model, tmp_path):
    face, cage = fitted_looking_face(model)
    for bad, message in ((tmp_path / "missing" / "head.glb", "folder does not exist"),
                         (tmp_path / "head.obj", "ends in .glb")):
        with pytest.raises(RuntimeError, match=message):
            bpy.ops.tsplinemm.export_for_engines(filepath=str(bad), file_format="GLB")
    assert list(tmp_path.iterdir()) == []


def test_one_undo_brings_a_removed_head_back_and_it_still_follows(model):
    face, cage = add_face()
    name = face.name
    select_only(face)
    bpy.ops.ed.undo_push(message="with head")
    assert bpy.ops.tsplinemm.remove_head("EXEC_DEFAULT", True) == {"FINISHED"}
    assert face.tsplinemm.head is None and not [o for o in bpy.data.objects if o.tsplinemm.role == "HEAD"]
    assert bpy.ops.tsplinemm.add_head.poll() and not bpy.ops.tsplinemm.remove_head.poll()
    bpy.ops.ed.undo()
    face = bpy.data.objects[name]
    head_of(face)
    P = coords(face.tsplinemm.cage)
    P[300] += (0.4, -0.3, 0.5)
    sub("mesh_data").set_coords(face.tsplinemm.cage.data, P)
    bpy.context.view_layer.update()
    assert seam_gap(face) < 1e-5


def test_add_head_to_a_face_without_one(model):
    assert bpy.ops.tsplinemm.add_face(whole_head=False) == {"FINISHED"}
    face = bpy.context.active_object
    assert bpy.ops.tsplinemm.add_head() == {"FINISHED"}
    head_of(face)
    assert seam_gap(face) < 1e-5
