"""Bake Scan Colours: the scan's colour (a colour attribute, or an image texture through its UV map)
onto the face's ICT UVs, as an image on the face's material; the scan only read, one undo reverts
it (run inside Blender)."""
import bpy
import numpy as np
import pytest
from mathutils import Matrix

from bl_helpers import *  # noqa: F401,F403


def colour_of(points, size):
    """A smooth procedural colour (0-1) of 3-D position: what the scan carries."""
    p = points / size
    return np.clip(np.stack([0.5 + 0.4 * np.sin(3.0 * p[:, 0]), 0.5 + 0.4 * np.cos(2.5 * p[:, 1]),
                             0.5 + 0.3 * np.sin(2.0 * p[:, 2] + p[:, 0])], axis=1), 0, 1)


def srgb(c):
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)


def scan_like_the_face(face, name="ColourScan"):
    """A triangulated copy of the face's surface in world coordinates (the face lies on it)."""
    points = world(face)
    tris = sub("mesh_data").triangles(face.data)
    return mesh_object(name, points, tris), points, tris


def sample(image, uv):
    """Nearest texel of a Blender image at (n, 2) UVs (rows bottom-up, as Blender stores them)."""
    w, h = image.size
    px = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(px)
    px = px.reshape(h, w, 4)
    x = np.clip((uv[:, 0] * w).astype(int), 0, w - 1)
    y = np.clip((uv[:, 1] * h).astype(int), 0, h - 1)
    return px[y, x, :3]


def vertex_uvs(face):
    """One UV per face vertex (its first corner's)."""
    mesh = face.data
    loops = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers.active.data.foreach_get("uv", uv)
    out = np.zeros((len(mesh.vertices), 2))
    out[loops[::-1]] = uv.reshape(-1, 2)[::-1]
    return out


@pytest.mark.parametrize("source", ["colour attribute", "image texture"])
def test_bake_puts_the_scans_colour_on_the_face(model, source):
    face, cage = add_face()
    face.matrix_world = Matrix.Scale(10.0, 4)  # mm-like
    bpy.context.view_layer.update()
    scan, points, tris = scan_like_the_face(face)
    size = np.ptp(points, axis=0).max()
    if source == "colour attribute":
        linear = colour_of(points, size)
        rgba = np.column_stack([np.power(np.clip(linear, 0, 1), 2.2), np.ones(len(points))])  # stored linear
        sub("mesh_data").set_point_colors(scan.data, "Col", rgba)
        expected = srgb(rgba[:, :3])
    else:
        # A planar UV map over the scan and a 256² image of the colour function on that plane.
        lo, hi = points.min(axis=0), points.max(axis=0)
        uv_of = lambda p: (p[:, [0, 2]] - lo[[0, 2]]) / (hi - lo)[[0, 2]]  # noqa: E731
        loops = np.empty(len(scan.data.loops), np.int32)
        scan.data.loops.foreach_get("vertex_index", loops)
        sub("mesh_data").set_loop_uvs(scan.data, "UVMap", uv_of(points)[loops])
        n = 256
        grid = (np.arange(n) + 0.5) / n
        gu, gv = np.meshgrid(grid, grid)  # row 0 = v near 0 (Blender's bottom row)
        plane = np.column_stack([gu.ravel(), gv.ravel()])
        texel_points = np.column_stack([lo[0] + plane[:, 0] * (hi - lo)[0], np.full(n * n, points[:, 1].mean()),
                                        lo[2] + plane[:, 1] * (hi - lo)[2]])
        values = colour_of(texel_points, size)
        image = bpy.data.images.new("scan_texture", n, n)
        image.pixels.foreach_set(np.column_stack([values, np.ones(n * n)]).astype(np.float32).ravel())
        material = bpy.data.materials.new("scan")
        material.use_nodes = True
        node = material.node_tree.nodes.new("ShaderNodeTexImage")
        node.image = image
        bsdf = material.node_tree.nodes["Principled BSDF"]
        material.node_tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
        scan.data.materials.append(material)
        u = np.clip((uv_of(points)[:, 0] * n).astype(int), 0, n - 1)
        v = np.clip((uv_of(points)[:, 1] * n).astype(int), 0, n - 1)
        expected = values.reshape(n, n, 3)[v, u]
    scan_before = fingerprint(scan)
    select_only(scan, face, active=face)
    bpy.ops.ed.undo_push(message="before bake")
    assert bpy.ops.tsplinemm.bake_scan_colours("EXEC_DEFAULT", True, size=256) == {"FINISHED"}
    face = bpy.data.objects[face.name]
    image = bpy.data.images[face.name + "_scan_colour"]
    assert tuple(image.size) == (256, 256) and image.packed_file is not None
    material = face.data.materials[0]
    node = material.node_tree.nodes["tsm_scan_colour"]
    assert node.image == image and node.outputs["Color"].links[0].to_socket.name == "Base Color"
    baked = sample(image, vertex_uvs(face))
    inner = np.linalg.norm(points - points.mean(axis=0), axis=1) < 0.35 * size  # away from the face's border
    error = np.abs(baked - expected)[inner]
    print(f"\nbake from {source}: mean {error.mean():.4f}, 95th {np.percentile(error, 95):.4f}")
    assert error.mean() < 0.02
    assert fingerprint(bpy.data.objects[scan.name]) == scan_before  # the scan only read
    name = face.name
    bpy.ops.ed.undo()
    assert bpy.data.images.get(name + "_scan_colour") is None


def test_bake_without_colour_is_one_line_and_changes_nothing(model):
    face, cage = add_face()
    scan, _, _ = scan_like_the_face(face, "PlainScan")
    select_only(scan, face, active=face)
    materials = [m.name for m in face.data.materials]
    with pytest.raises(RuntimeError, match="has no colour"):
        bpy.ops.tsplinemm.bake_scan_colours(size=64)
    assert [m.name for m in face.data.materials] == materials and not [i for i in bpy.data.images if "_scan_colour" in i.name]
