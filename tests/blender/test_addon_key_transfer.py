"""Transfer Shape Keys: another mesh over the fitted face gets its keys, its own vertices and Basis
kept, far vertices still, values driven by the face's keys (run inside Blender)."""
import bpy
import numpy as np
import pytest
from mathutils import Matrix

from bl_helpers import *  # noqa: F401,F403


def test_a_mesh_over_the_face_gets_its_keys(model):
    face, cage, _, _ = posed_face(model, seed=3)
    select_only(face)
    assert bpy.ops.tsplinemm.export_shape_keys(keep_scan_shape=False) == {"FINISHED"}
    # The target: the face's neutral as another mesh (its own object, triangulated, 10x scale
    # in its own frame), plus a blob far below the chin (hair or shoulders) that must stay still.
    basis = key_coords(face, "Basis")
    tris = sub("mesh_data").triangles(face.data)
    size = np.ptp(basis, axis=0).max()
    blob = basis[:50] + np.array([0.0, -1.5 * size, 0.0])
    vertices = np.concatenate([basis, blob])
    target = mesh_object("Character", vertices / 10.0, tris)
    target.matrix_world = face.matrix_world @ Matrix.Scale(10.0, 4)
    before = coords(target).copy()
    select_only(target, face, active=face)
    bpy.ops.ed.undo_push(message="before transfer")
    assert bpy.ops.tsplinemm.transfer_shape_keys("EXEC_DEFAULT", True) == {"FINISHED"}
    target = bpy.data.objects["Character"]
    face = bpy.data.objects[face.name]
    keys = target.data.shape_keys.key_blocks
    assert keys[0].name == "Basis" and "jawOpen" in keys and "eyeBlinkLeft" in keys
    np.testing.assert_array_equal(key_coords(target, "Basis"), before)  # the Basis untouched
    # jawOpen on the target: the face's own jawOpen offset (in the target's frame: / 10).
    eye = np.linalg.norm(basis[model.landmark_vertices[36]] - basis[model.landmark_vertices[45]])
    offset = (key_coords(target, "jawOpen") - before)[:len(basis)] * 10.0
    truth = key_coords(face, "jawOpen") - basis
    error = np.linalg.norm(offset - truth, axis=1)
    print(f"\njawOpen transfer: mean {error.mean() / eye:.4%}, 99th {np.percentile(error, 99) / eye:.4%} of the eye distance")
    assert error.mean() < 0.01 * eye
    np.testing.assert_array_equal((key_coords(target, "jawOpen") - before)[len(basis):], 0.0)  # far: still
    # The face's key value drives the target's.
    face.data.shape_keys.key_blocks["jawOpen"].value = 0.7
    bpy.context.view_layer.update()
    assert keys["jawOpen"].value == pytest.approx(0.7)
    bpy.ops.ed.undo()
    assert bpy.data.objects["Character"].data.shape_keys is None


def test_a_mesh_far_from_the_face_is_refused_and_unchanged(model):
    face, cage = add_face()
    far = mesh_object("Far", coords(face) + np.array([100.0, 0.0, 0.0]), sub("mesh_data").triangles(face.data))
    select_only(far, face, active=face)
    with pytest.raises(RuntimeError, match="Far"):
        bpy.ops.tsplinemm.transfer_shape_keys()
    assert far.data.shape_keys is None
