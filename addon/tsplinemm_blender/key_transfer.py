"""Transfer Shape Keys: any mesh placed over the fitted face (the scan, a sculpt, a character's own
head in its own topology and scale) gets the face's expression keys. The native transfer
(_tsplinemm.key_surface / transfer_keys, docs/key_transfer.md) binds each vertex to the fitted
head's skin (a surface point and an offset along its normal, on the right side of the mouth and
eye openings, fading to no motion far from the face) and writes each key's displacement there.
The mesh's vertices, order, UVs and Basis stay as they were; each key can follow the face's key of
the same name (a driver), so capture playback on the face moves it too.
"""
import numpy as np

from . import face_actions, face_data, head, mesh_data, native, shape_keys
from .model_cache import FaceError


def transfer(face, target, follow=True):
    """Writes the face's expression keys on `target` (a mesh object). Returns (key count, the
    native binding report)."""
    tsm = native.get()
    entry, cage = face_data.check_face(face)
    topology = entry.head
    if topology is None:
        raise FaceError(f"the model of '{face.name}' has no head parts (rebuild it with build-model)")
    if target.type != "MESH" or not len(target.data.polygons):
        raise FaceError(f"'{target.name}' is not a mesh with faces")
    if face.mode != "OBJECT" or target.mode != "OBJECT":
        raise FaceError("switch to Object Mode first")
    if follow and not shape_keys.has_derived(face):
        face_actions.export_shape_keys(face)  # the keys the target's keys follow
    alpha, beta = face_data.coefficients(face)
    cage_points, detail = face_data.read_cage(cage, entry.n)
    current = entry.evaluate(cage_points)
    neutral = entry.evaluate(face_data.neutral_points(entry, cage_points, detail, beta))
    rig = topology.rig
    whole = rig.whole_head(neutral, model_to_face=tsm.Similarity())
    posed = rig.pose_head(whole, current, np.asarray(beta, np.float64).mean(axis=1))
    surface = tsm.key_surface(entry.model, rig, whole, posed_head=posed, names=face.tsplinemm.key_names.lower())
    # The target in the face's frame (the model's), where the surface and its keys are.
    to_face = np.linalg.inv(np.array(face.matrix_world)) @ np.array(target.matrix_world)
    mesh = target.data
    basis = mesh_data.coords(mesh) if mesh.shape_keys is None else \
        shape_keys.read(mesh.shape_keys.reference_key, len(mesh.vertices)).reshape(-1, 3).astype(np.float64)
    eye = surface["eye_distance"]
    try:
        result = tsm.transfer_keys(surface["vertices"], surface["faces"], surface["deltas"],
                                   mesh_data.transform(to_face, basis), mesh_data.triangles(mesh),
                                   surface_sides=surface["sides"], full_distance=0.2 * eye, zero_distance=0.6 * eye)
    except ValueError as e:
        raise FaceError(f"'{target.name}': {e}") from None
    if result["report"]["bound_fraction"] < 0.05:  # the CLI's rule (batch/key_transfer.h)
        raise FaceError(f"'{target.name}' is not over the face: {100 * result['report']['bound_fraction']:.1f} % "
                        "of its vertices are near it (place it over the fitted face first)")
    back = np.linalg.inv(to_face[:3, :3])  # deltas are directions: the linear part only
    with face_data.suspended():
        if mesh.shape_keys is None:
            target.shape_key_add(name=shape_keys.BASIS, from_mix=False)
        blocks = mesh.shape_keys.key_blocks
        face_keys = face.data.shape_keys
        for name, delta in zip(surface["names"], result["deltas"]):
            block = blocks.get(name)
            if block is None:
                block = target.shape_key_add(name=name, from_mix=False)
                block.value = 0.0
            block.relative_key = mesh.shape_keys.reference_key
            values = basis + np.asarray(delta) @ back.T
            block.data.foreach_set("co", np.ascontiguousarray(values, np.float32).reshape(-1))
            if follow and face_keys is not None and face_keys.key_blocks.get(name) is not None:
                if mesh.shape_keys.animation_data is None or \
                        mesh.shape_keys.animation_data.drivers.find(f'key_blocks["{name}"].value') is None:
                    head.drive_from(block, face_keys, name)
        mesh.update()
    return len(surface["names"]), result["report"]
