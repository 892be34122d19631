"""Export for Engines: the face and its whole head as glTF 2.0 (.glb) or FBX through Blender's own
exporters, with exactly the expression keys (ARKit's 52 by default) as morph targets / blend shapes
on the neutral identity, UVs and the parts' materials.

What is written is a temporary copy of the face and the head (so the scene is never changed by an
export): the copies get the objects' and meshes' names (the originals are renamed for the moment), lose the
keys an engine has no use for (Scan, the Mean / Identity / Expression parts), the heat-map colours
and the drivers, and are removed afterwards. The file is written next to its destination and
renamed into place, so a failed export leaves no partial file.
"""
import contextlib
import operator
import os

import bpy
import numpy as np

from . import face_actions, face_data, face_sync, head, shape_keys
from .constants import HEAT_COLOR, INFLUENCE_COLOR
from .model_cache import FaceError

FORMATS = {"GLB": ".glb", "FBX": ".fbx"}
_NOT_FOR_ENGINES = (shape_keys.SCAN, *shape_keys.PARTS)
# In an FBX, a key's offset below this fraction of the mesh's size (1.5 µm on a 30 cm head) is
# written as no offset: the expression subspace's least-squares residue, which no engine can show.
# FBX stores only a key's moved vertices (a third fewer, the file a third smaller), and Blender's
# FBX exporter, which tests each vertex of each key in Python, takes its fast path for the rest.
NEGLIGIBLE_OFFSET = 5e-6


def export_for_engines(face, path, file_format="GLB", animation=False, key_normals=False):
    """Writes the face and its head to `path` (FaceError for bad input, nothing written). The face
    gets its derived keys first when it has none. key_normals: also each key's normals (glTF morph
    normals). Returns (objects written, keys per object)."""
    if face.mode != "OBJECT":
        raise FaceError(f"switch '{face.name}' to Object Mode first")
    extension = FORMATS.get(file_format)
    if extension is None:
        raise FaceError(f"unknown format {file_format!r} (one of {', '.join(FORMATS)})")
    path = os.path.abspath(bpy.path.abspath(path))
    if not path.lower().endswith(extension):
        raise FaceError(f"{os.path.basename(path)}: a {file_format} file name ends in {extension}")
    folder = os.path.dirname(path)
    if not os.path.isdir(folder):
        raise FaceError(f"cannot write {path}: the folder does not exist")
    if not os.access(folder, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise FaceError(f"cannot write {path}: permission denied")
    if not shape_keys.has_derived(face):
        face_actions.export_shape_keys(face)
    elif face_sync.keys_pending(face):
        face_sync.sync(face, force=True)
    originals = [face] + ([head.head_object(face)] if head.head_object(face) is not None else [])
    temporary = os.path.join(folder, f".{os.path.basename(path)}.tsplinemm-tmp{extension}")
    copies, renamed = [], []
    selection = (list(bpy.context.selected_objects), bpy.context.view_layer.objects.active)
    try:
        with face_data.suspended():
            copies = _engine_copies(originals, renamed, animation, file_format)
            _write(copies, temporary, file_format, animation, key_normals)
        os.replace(temporary, path)
    except (RuntimeError, OSError) as e:
        raise FaceError(f"could not export {os.path.basename(path)}: {str(e).strip().splitlines()[-1]}") from None
    finally:
        with face_data.suspended():
            _remove_copies(copies, renamed)
            _restore_selection(*selection)
        if os.path.exists(temporary):
            os.remove(temporary)
    counts = [len(c) for c in _key_names_of(originals)]
    return len(originals), counts


def _key_names_of(objects):
    return [[b.name for b in o.data.shape_keys.key_blocks[1:] if b.name not in _NOT_FOR_ENGINES]
            if o.data.shape_keys is not None else [] for o in objects]


def _engine_copies(originals, renamed, animation, file_format):
    """Copies of the objects for an engine, linked to the scene and named like the originals."""
    collection = bpy.context.scene.collection
    copies = []
    for obj in originals:
        copy = obj.copy()
        copy.data = obj.data.copy()
        copy.tsplinemm.role = "NONE"  # a plain mesh to the add-on's handlers
        collection.objects.link(copy)
        copies.append(copy)
        for original, duplicate in ((obj, copy), (obj.data, copy.data)):
            name = original.name
            original.name = name + ".tsplinemm-export"
            renamed.append((original, name))
            duplicate.name = name
        mesh = copy.data
        for attribute in (HEAT_COLOR, INFLUENCE_COLOR):
            if mesh.color_attributes.get(attribute) is not None:
                mesh.color_attributes.remove(mesh.color_attributes[attribute])
        keys = mesh.shape_keys
        if keys is not None:
            if not animation or obj is not originals[0]:
                keys.animation_data_clear()  # the head's drivers point at the original face
            for name in _NOT_FOR_ENGINES:
                if keys.key_blocks.get(name) is not None:
                    copy.shape_key_remove(keys.key_blocks[name])
            if not animation:
                for block in keys.key_blocks:
                    block.value = 0.0  # the engine's neutral: the identity
            if file_format == "FBX":  # glTF stores every vertex of a target: nothing to gain
                _drop_negligible_offsets(mesh)
    for copy, obj in zip(copies[1:], originals[1:]):
        copy.parent = copies[0]
        copy.matrix_parent_inverse = obj.matrix_parent_inverse.copy()
    return copies


def _drop_negligible_offsets(mesh):
    """Each key's vertices that move less than NEGLIGIBLE_OFFSET × the mesh's size get the rest
    position's exact coordinates (the exporters compare keys with the mesh's vertices)."""
    rest = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", rest)
    rest = rest.reshape(-1, 3)
    tolerance = NEGLIGIBLE_OFFSET * float(np.ptp(rest, axis=0).max())
    key = np.empty_like(rest)
    for block in mesh.shape_keys.key_blocks[1:]:
        block.data.foreach_get("co", key.reshape(-1))
        still = np.abs(key - rest).max(axis=1) <= tolerance
        if still.any():
            key[still] = rest[still]
            block.data.foreach_set("co", key.reshape(-1))


@contextlib.contextmanager
def _exact_key_comparison():
    """While Blender's FBX exporter runs: its test of whether a key moves a vertex (a Python
    function called for every vertex of every key) as plain equality. The copies' keys hold their
    rest position exactly wherever they move less than NEGLIGIBLE_OFFSET × the size, which is more
    than the exporter's own tolerance (1e-6 of the coordinate) for coordinates within 5 sizes of
    the origin: the same vertices are written, a quarter faster. Without that function (another
    Blender), the exporter runs as it is."""
    try:
        from io_scene_fbx import export_fbx_bin
    except ImportError:
        export_fbx_bin = None
    original = getattr(export_fbx_bin, "similar_values_iter", None)
    if original is None:
        yield
        return
    export_fbx_bin.similar_values_iter = operator.eq
    try:
        yield
    finally:
        export_fbx_bin.similar_values_iter = original


def _write(copies, path, file_format, animation, key_normals):
    for obj in bpy.context.view_layer.objects:
        obj.select_set(False)
    for copy in copies:
        copy.select_set(True)
    bpy.context.view_layer.objects.active = copies[0]
    if file_format == "GLB":
        result = bpy.ops.export_scene.gltf(
            filepath=path, check_existing=False, export_format="GLB", use_selection=True, export_apply=False,
            export_texcoords=True, export_normals=True, export_colors=False, export_materials="EXPORT",
            export_morph=True, export_morph_normal=key_normals, export_animations=animation, export_yup=True)
    else:
        with _exact_key_comparison():
            result = bpy.ops.export_scene.fbx(
                filepath=path, check_existing=False, use_selection=True, object_types={"MESH"},
                use_mesh_modifiers=False, mesh_smooth_type="FACE", add_leaf_bones=False, bake_anim=animation,
                path_mode="AUTO")
    if "FINISHED" not in result or not os.path.exists(path):
        raise RuntimeError(f"Blender's {file_format} exporter did not write the file")


def _remove_copies(copies, renamed):
    for copy in copies:
        mesh = copy.data
        bpy.data.objects.remove(copy)
        if mesh.users == 0:
            bpy.data.meshes.remove(mesh)  # its Key datablock goes with it
    for datablock, name in renamed:
        datablock.name = name


def _restore_selection(selected, active):
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj in selected)
    bpy.context.view_layer.objects.active = active
