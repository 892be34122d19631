"""Bakes one generated textured scan onto the fitted face's ICT UVs twice, with the native bake
(_tsplinemm.bake_texture, what Bake Scan Colours runs) and with Cycles' Selected to Active bake
(Diffuse, Color pass only, CPU), and prints JSON: the mean colour error against the known
procedural colour over the face, the error along the face's UV border (the island's edge, with
and without mip-mapping), and the wall time of each bake, per texture size.

    blender -b --factory-startup --python scripts/compare_cycles_bake.py -- --model out/model.tsmm \
        [--sizes 512 2048] [--samples 1] [--source texture|colours]

The scan (~37k vertices, mm, posed; as in scripts/bench_texture.py) carries the colour of
tests/fit/test_texture.py's colour_of either as a 2,048² image on a planar UV map (an OBJ + MTL's
map_Kd) or as vertex colours; `tsplinemm bake-texture` fits it, and both bakes then run on that
fitted face in this Blender, with the same ray distance (the native bake's automatic one).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import bpy
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO / "tests" / "fit"), str(REPO / "tests"), str(REPO / "scripts")]
import data_paths  # noqa: E402

BUILD = data_paths.BUILD_DIR
sys.path.insert(0, str(BUILD))

import _tsplinemm as tsm  # noqa: E402
from bench_texture import write_generated_scan  # noqa: E402
from test_texture import bilinear, border_vertices, colour_of  # noqa: E402


def srgb_to_linear(c):
    return np.where(c <= 0.04045, c / 12.92, np.power((c + 0.055) / 1.055, 2.4))


def generated_scan(folder, ict, model):
    """The textured scan (OBJ + MTL + PNG), its landmarks and the fitted face (tsplinemm
    bake-texture --head-out): (scan vertices, triangles, wavelength, fitted head vertices)."""
    verts, faces, wavelength = write_generated_scan(folder, ict, 2048)
    subprocess.run([str(BUILD / "tsplinemm"), "bake-texture", "--model", model, "--scan", str(folder / "scan.obj"),
                    "--landmarks", str(folder / "scan.lm"), "--size", "64", "--out", str(folder / "fit.png"),
                    "--head-out", str(folder / "fit.obj")], check=True, capture_output=True)
    return verts, faces, wavelength, np.asarray(tsm.read_mesh(str(folder / "fit.obj")).vertices)


def face_points(faces, face_uvs, uvs, vertices, border_vertices, rng, per_triangle=4):
    """Random points over the face's triangles (3-D and UV), whether their triangle touches the
    UV border, and points along the border edges (3-D and UV), slightly inside the island."""
    tris = np.vstack([faces[:, [0, 1, 2]], faces[faces[:, 3] >= 0][:, [0, 2, 3]]])
    tri_uv = np.vstack([face_uvs[:, [0, 1, 2]], face_uvs[faces[:, 3] >= 0][:, [0, 2, 3]]])
    w = rng.dirichlet(np.ones(3), size=(len(tris), per_triangle))
    p3 = np.einsum("tkc,tcd->tkd", w, vertices[tris]).reshape(-1, 3)
    puv = np.einsum("tkc,tcd->tkd", w, uvs[tri_uv]).reshape(-1, 2)
    touches = np.isin(tris, list(border_vertices)).any(axis=1).repeat(per_triangle)
    # Border edges: edges of one face only; points on them moved 1 % toward the third corner.
    count = {}
    for t, row in enumerate(tris):
        for k in range(3):
            e = tuple(sorted((row[k], row[(k + 1) % 3])))
            count.setdefault(e, []).append((t, k))
    b3, buv = [], []
    for e, owners in count.items():
        if len(owners) != 1:
            continue
        t, k = owners[0]
        for f in (0.25, 0.5, 0.75):
            wb = np.zeros(3)
            wb[k], wb[(k + 1) % 3] = 1 - f, f
            wb = 0.99 * wb + 0.01 * np.eye(3)[(k + 2) % 3]
            b3.append(wb @ vertices[tris[t]])
            buv.append(wb @ uvs[tri_uv[t]])
    return p3, puv, touches, np.array(b3), np.array(buv)


def mip(image, level):
    """Box-filtered mip level of an (H, W, 3) image."""
    for _ in range(level):
        h, w = image.shape[0] // 2, image.shape[1] // 2
        image = image[:2 * h, :2 * w].reshape(h, 2, w, 2, 3).mean(axis=(1, 3))
    return image


def scores(image, points, wavelength):
    p3, puv, touches, b3, buv = points
    error = np.abs(bilinear(image, puv) - colour_of(p3, wavelength)).max(axis=1)
    border = np.abs(bilinear(image, buv) - colour_of(b3, wavelength)).max(axis=1)
    border_mip2 = np.abs(bilinear(mip(image, 2), buv) - colour_of(b3, wavelength)).max(axis=1)
    return {"mean_error_face": float(error.mean()), "mean_error_inner": float(error[~touches].mean()),
            "p95_error_inner": float(np.percentile(error[~touches], 95)),
            "mean_error_border": float(border.mean()), "max_error_border": float(border.max()),
            "mean_error_border_mip2": float(border_mip2.mean())}


def new_mesh_object(name, vertices, polygons, loop_uvs=None):
    mesh = bpy.data.meshes.new(name)
    sizes = np.array([len(p) for p in polygons])
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", np.asarray(vertices, np.float32).ravel())
    mesh.loops.add(int(sizes.sum()))
    mesh.loops.foreach_set("vertex_index", np.concatenate(polygons).astype(np.int32))
    mesh.polygons.add(len(polygons))
    mesh.polygons.foreach_set("loop_start", np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int32))
    mesh.polygons.foreach_set("loop_total", sizes.astype(np.int32))
    mesh.polygons.foreach_set("use_smooth", np.ones(len(polygons), bool))
    if loop_uvs is not None:
        layer = mesh.uv_layers.new(name="UVMap")
        layer.data.foreach_set("uv", np.asarray(loop_uvs, np.float32).ravel())
    mesh.update()
    mesh.validate()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def scan_object(verts, faces, folder, source, wavelength):
    """The scan in Blender: a Principled BSDF whose Base Color is the scan's image through its UV
    map, or its colour attribute."""
    obj = new_mesh_object("scan", verts, list(faces))
    material = bpy.data.materials.new("scan")
    material.use_nodes = True
    tree = material.node_tree
    bsdf = tree.nodes["Principled BSDF"]
    if source == "texture":
        lo, hi = verts[:, :2].min(0) - 1, verts[:, :2].max(0) + 1  # write_textured_obj's planar UVs
        uv = (verts[:, :2] - lo) / (hi - lo)
        layer = obj.data.uv_layers.new(name="UVMap")
        layer.data.foreach_set("uv", uv[faces.ravel()].astype(np.float32).ravel())
        node = tree.nodes.new("ShaderNodeTexImage")
        node.image = bpy.data.images.load(str(folder / "skin.png"))
        node.interpolation = "Linear"
        tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
    else:
        attribute = obj.data.color_attributes.new("Col", "FLOAT_COLOR", "POINT")
        linear = srgb_to_linear(np.clip(colour_of(verts, wavelength), 0, 1))
        attribute.data.foreach_set("color", np.column_stack([linear, np.ones(len(verts))]).astype(np.float32).ravel())
        node = tree.nodes.new("ShaderNodeVertexColor")
        node.layer_name = "Col"
        tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
    obj.data.materials.append(material)
    return obj


def face_object(vertices, faces, face_uvs, uvs):
    polygons = [row[row >= 0] for row in faces]
    loop_uvs = np.concatenate([uvs[row[row >= 0]] for row in face_uvs])
    obj = new_mesh_object("face", vertices, polygons, loop_uvs)
    material = bpy.data.materials.new("face")
    material.use_nodes = True
    obj.data.materials.append(material)
    return obj


def cycles_bake(face, scan, size, distance, samples):
    """Selected to Active onto a new size² image on the face's material (the active Image Texture
    node): (H, W, 3) sRGB top row first, wall seconds."""
    image = bpy.data.images.new(f"cycles_{size}", size, size, alpha=False)
    tree = face.data.materials[0].node_tree
    for n in tree.nodes:
        n.select = False
    node = tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    node.select = True
    tree.nodes.active = node
    for o in bpy.context.view_layer.objects:
        o.select_set(o in (face, scan))
    bpy.context.view_layer.objects.active = face
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    # Debian's Blender is built without OpenImageDenoise: with the factory settings' denoising on,
    # Cycles stops with "Build without OpenImageDenoiser" and every bake comes out black.
    scene.cycles.use_denoising = False
    scene.render.bake.margin = 8
    scene.render.bake.margin_type = "EXTEND"
    start = time.perf_counter()
    bpy.ops.object.bake(type="DIFFUSE", pass_filter={"COLOR"}, use_selected_to_active=True,
                        cage_extrusion=distance, max_ray_distance=2 * distance, margin=8, margin_type="EXTEND",
                        target="IMAGE_TEXTURES", use_clear=True)
    seconds = time.perf_counter() - start
    pixels = np.empty(size * size * 4, np.float32)
    image.pixels.foreach_get(pixels)
    return pixels.reshape(size, size, 4)[::-1, :, :3].copy(), seconds


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    data_paths.add_arguments(ap, build=False)
    ap.add_argument("--sizes", type=int, nargs="+", default=[512, 2048])
    ap.add_argument("--samples", type=int, default=1, help="Cycles samples per texel")
    ap.add_argument("--repeats", type=int, default=2, help="native bakes per size (the best is kept)")
    ap.add_argument("--source", choices=["texture", "colours"], default="texture")
    args = ap.parse_args(argv)
    parts = tsm.load_model(args.model).head
    fb = np.asarray(parts.face_begin)
    faces, face_uvs = np.asarray(parts.faces)[fb[0]:fb[1]], np.asarray(parts.face_uvs)[fb[0]:fb[1]]
    uvs = np.asarray(parts.uvs)
    nf = int(np.asarray(parts.vertex_begin)[1])
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        verts, tris, wavelength, fitted = generated_scan(folder, args.ict, args.model)
        mirror = np.full(len(fitted), -1, np.int32)  # the face's vertices come first
        mirror[:nf] = tsm.mirror_vertices(np.asarray(parts.neutral)[:nf])
        scan = tsm.read_mesh(str(folder / "scan.obj"))
        textures = None
        if args.source == "texture":
            textures = tsm.read_textures(str(folder / "scan.obj"), scan)
        else:
            scan = tsm.Mesh(verts, tris)
            scan.colours = colour_of(verts, wavelength)
        points = face_points(faces, face_uvs, uvs, fitted, border_vertices(faces), np.random.default_rng(0))
        blender_scan = scan_object(verts, tris, folder, args.source, wavelength)
        blender_face = face_object(fitted, faces, face_uvs, uvs)
        rows = []
        for size in args.sizes:
            runs = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                image, report = tsm.bake_texture(fitted, faces, face_uvs, uvs, scan, textures=textures, size=size,
                                                 mirror=mirror)
                runs.append(time.perf_counter() - start)
            distance = report["max_distance"]
            rows.append({"method": "native", "size": size, "seconds": min(runs), **scores(image, points, wavelength)})
            image, seconds = cycles_bake(blender_face, blender_scan, size, distance, args.samples)
            rows.append({"method": f"cycles selected-to-active, {args.samples} sample(s)", "size": size,
                         "seconds": seconds, **scores(image, points, wavelength)})
            print(json.dumps(rows[-2]), flush=True)
            print(json.dumps(rows[-1]), flush=True)
    print(json.dumps({"source": args.source, "scan_vertices": len(verts), "blender": bpy.app.version_string,
                      "threads": bpy.context.scene.render.threads, "load_average": os.getloadavg()[0],
                      "rows": rows}))


main()
