"""Bake Scan Colours: the scan's colour onto the face's ICT UV layout, as an image texture on the
face's material. The native bake (_tsplinemm.bake_texture, docs/texture.md) runs on the face as it
is (it lies on the scan) and reads the scan's colour from its active colour attribute (e.g. a PLY's
vertex colours) or from the image textures of its materials (e.g. an OBJ's MTL map_Kd, sampled
through its active UV map). The scan is only read.

prepare() gathers everything from Blender (main thread), BakeJob runs the native bake (a worker
thread: the UI stays responsive and Esc drops the result), apply() puts the image on the face.
"""
import threading

import bpy
import numpy as np

from . import face_data, fitting, head, mesh_data, native
from .model_cache import FaceError

IMAGE_SUFFIX = "_scan_colour"


def _linear_to_srgb(c):
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def _scan_colours(mesh):
    """(n, 3) sRGB vertex colours of the active colour attribute (corner colours averaged per
    vertex), or None."""
    attribute = mesh.color_attributes.active_color
    if attribute is None:
        return None
    values = np.empty(len(attribute.data) * 4, np.float32)
    attribute.data.foreach_get("color", values)  # linear, whatever the storage
    rgb = values.reshape(-1, 4)[:, :3].astype(np.float64)
    if attribute.domain == "CORNER":
        corners = np.empty(len(mesh.loops), np.int32)
        mesh.loops.foreach_get("vertex_index", corners)
        count = np.maximum(np.bincount(corners, minlength=len(mesh.vertices)), 1)
        rgb = np.stack([np.bincount(corners, rgb[:, c], len(mesh.vertices)) for c in range(3)], axis=1) / count[:, None]
    elif attribute.domain != "POINT":
        return None
    return _linear_to_srgb(rgb)


def _base_colour_image(material):
    """The image texture feeding the material's Principled BSDF Base Color (directly or through
    other nodes), or None."""
    if material is None or not material.use_nodes:
        return None
    tree = material.node_tree
    bsdf = next((n for n in tree.nodes if n.type == "BSDF_PRINCIPLED"), None)
    if bsdf is None:
        return None
    stack, seen = [bsdf.inputs["Base Color"]], set()
    while stack:
        socket = stack.pop()
        for link in socket.links:
            node = link.from_node
            if node.name in seen:
                continue
            seen.add(node.name)
            if node.type == "TEX_IMAGE" and node.image is not None and node.image.size[0] > 0:
                return node.image
            stack.extend(node.inputs)
    return None


def _image_array(image):
    """(H, W, 3) uint8, top row first (as a PNG), of a Blender image's display values."""
    w, h = image.size
    pixels = np.empty(w * h * image.channels, np.float32)
    image.pixels.foreach_get(pixels)
    rgb = pixels.reshape(h, w, image.channels)[::-1, :, :3]
    if image.is_float:
        rgb = _linear_to_srgb(rgb)
    return np.ascontiguousarray(np.clip(np.round(rgb * 255.0), 0, 255).astype(np.uint8))


def _scan_mesh(scan, depsgraph):
    """The scan as a native Mesh (world frame) with its colour: vertex colours, or texture
    coordinates and one image per material slot."""
    tsm = native.get()
    vertices, _ = fitting.scan_arrays(scan, depsgraph)
    evaluated = scan.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        mesh.calc_loop_triangles()
        tris = np.empty(len(mesh.loop_triangles) * 3, np.int32)
        mesh.loop_triangles.foreach_get("vertices", tris)
        tris = tris.reshape(-1, 3)
        if not len(tris):
            raise FaceError(f"the scan '{scan.name}' has no faces: a point cloud has no colour to bake here")
        out = tsm.Mesh(vertices, tris)
        colours = _scan_colours(mesh)
        images = [_base_colour_image(slot.material) for slot in evaluated.material_slots]
        textures = None
        if any(i is not None for i in images) and mesh.uv_layers.active is not None:
            loops = np.empty(len(mesh.loop_triangles) * 3, np.int32)
            mesh.loop_triangles.foreach_get("loops", loops)
            uv = np.empty(len(mesh.loops) * 2, np.float32)
            mesh.uv_layers.active.data.foreach_get("uv", uv)
            material = np.empty(len(mesh.loop_triangles), np.int32)
            mesh.loop_triangles.foreach_get("material_index", material)
            material = np.minimum(material, len(images) - 1)
            out.set_texture_coordinates(uv.reshape(-1, 2)[loops], np.arange(len(loops)).reshape(-1, 3),
                                        material[:, None], [f"slot{k}" for k in range(len(images))])
            textures = [None if i is None else _image_array(i) for i in images]
        elif colours is not None:
            out.colours = colours
        else:
            raise FaceError(f"the scan '{scan.name}' has no colour: no colour attribute and no image "
                            "texture on its material's Base Color")
        return out, textures
    finally:
        evaluated.to_mesh_clear()


def prepare(face, scan, depsgraph, size, mirror=True):
    """Everything the bake needs, read from the scene now: (kwargs of bake_texture); `mirror`: the
    texels the scan misses take the colour at their mirror point (the template's symmetry)."""
    entry, cage = face_data.check_face(face)
    parts = entry.model.head
    if parts is None:
        raise FaceError(f"the model of '{face.name}' has no UV layout (rebuild it with build-model)")
    if face.mode != "OBJECT" or scan.mode != "OBJECT":
        raise FaceError("switch to Object Mode first")
    cage_points, _ = face_data.read_cage(cage, entry.n)
    surface = mesh_data.transform(face.matrix_world, entry.evaluate(cage_points))  # on the scan
    scan_mesh, textures = _scan_mesh(scan, depsgraph)
    end = parts.face_begin[1]
    kwargs = dict(vertices=surface, faces=np.asarray(parts.faces)[:end], face_uvs=np.asarray(parts.face_uvs)[:end],
                  uvs=np.asarray(parts.uvs), scan=scan_mesh, textures=textures, size=int(size))
    if mirror:
        kwargs["mirror"] = native.get().mirror_vertices(np.asarray(parts.neutral)[:len(surface)])
    return kwargs


class BakeJob:
    """The native bake in a worker thread (it releases the GIL)."""

    def __init__(self, kwargs):
        self.kwargs = kwargs
        self.result = None
        self.error = ""
        self.thread = threading.Thread(target=self._run, name="tsplinemm-bake", daemon=True)

    def _run(self):
        try:
            self.result = native.get().bake_texture(**self.kwargs)
        except Exception as e:  # ValueError for bad input; anything else is reported too
            self.error = str(e) or type(e).__name__

    def start(self):
        self.thread.start()
        return self

    def done(self):
        return not self.thread.is_alive()

    def wait(self):
        self.thread.join()
        return self


def apply(face, image_rgb, report):
    """Puts the baked (H, W, 3) sRGB image on the face: a packed image `<face>_scan_colour` on a
    copy of the face's skin material with an Image Texture on its Base Color. Returns the image."""
    h, w = image_rgb.shape[:2]
    name = face.name + IMAGE_SUFFIX
    image = bpy.data.images.get(name)
    if image is not None and tuple(image.size) != (w, h):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, w, h, alpha=False)
    rgba = np.ones((h, w, 4), np.float32)
    rgba[:, :, :3] = image_rgb[::-1]  # Blender's rows go bottom-up
    image.pixels.foreach_set(rgba.reshape(-1))
    image.pack()
    material = _textured_material(face, image)
    if face.data.materials:
        face.data.materials[0] = material
    else:
        face.data.materials.append(material)
    return image


def _textured_material(face, image):
    name = face.name + " skin"
    material = bpy.data.materials.get(name)
    if material is None:
        base = face.data.materials[0] if face.data.materials and face.data.materials[0] else None
        material = base.copy() if base is not None else bpy.data.materials.new(name)
        material.name = name
        material.use_nodes = True
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    node = tree.nodes.get("tsm_scan_colour") or tree.nodes.new("ShaderNodeTexImage")
    node.name = node.label = "tsm_scan_colour"
    node.image = image
    node.location = (bsdf.location.x - 320, bsdf.location.y)
    uv = tree.nodes.get("tsm_uv") or tree.nodes.new("ShaderNodeUVMap")
    uv.name, uv.uv_map = "tsm_uv", head.UV_MAP
    uv.location = (node.location.x - 220, node.location.y)
    tree.links.new(uv.outputs["UV"], node.inputs["Vector"])
    tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
    return material
