"""Renders the README's pictures with the Blender add-on: the MeshMonk demo scan, the T-spline face
fitted to it (with its control cage) and its error heat map from the front and the side, grey
where the face goes on past the scan's edge or into the nose (docs/images/fit.png), a few of the
fitted face's shape keys (docs/images/shape_keys.png), and the whole head around it with its
default materials: neutral, jawOpen with a smile, a half blink looking left, and a frame of a
played-back ARKit capture (docs/images/whole_head.png), and the eyes close up looking left, right,
up and down (docs/images/eyes.png), and the control cage whole and per shape unit
(docs/images/cage_units.png).

    blender -b --factory-startup --python scripts/render_docs.py -- \
        [--model out/model.tsmm] [--out docs/images] [--tile 256] [--samples 32] [--only-fit]

It uses the add-on straight from addon/ with the native module of the build folder
($TSPLINEMM_BUILD_DIR, default build/), as blend_samples/make_samples.py does, and drives it
through its operators as a user would: Add T-spline Face, landmark empties on the scan, Fit Scan
(Shape Units + Refinement), Export Shape Keys. The scan is $TSPLINEMM_SCAN_DIR/DemoFace_10K.obj
(default ../shared/scans/meshmonk) with its five landmarks (DemoFaceLandmarks.csv: inner eye
corners, nose tip, mouth corners). Each tile is rendered with Cycles on the CPU at twice the size
and averaged down, which removes most of the noise without a denoiser.
"""
import argparse
import math
import os
import subprocess
import sys
import tempfile

import addon_utils
import bpy
import numpy as np
from mathutils import Matrix, Vector

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
BUILD = os.path.abspath(os.environ.get("TSPLINEMM_BUILD_DIR", os.path.join(REPO, "build")))
ICT = os.path.abspath(os.environ.get("TSPLINEMM_ICT_DIR", os.path.join(REPO, "..", "shared", "ict-facekit", "FaceXModel")))
SCANS = os.path.abspath(os.environ.get("TSPLINEMM_SCAN_DIR", os.path.join(REPO, "..", "shared", "scans", "meshmonk")))
SCAN_LANDMARKS = (39, 42, 30, 48, 54)  # the rows of DemoFaceLandmarks.csv, iBUG-68
HEAT_RED_M = 0.0005  # the heat map's red: 0.5 mm from the scan (Blender units are metres here)
HEAT_SIDE_TURN_DEG = 70.0  # the side view of the heat map: the camera turned toward the left ear
TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # +Y up -> +Z up
# (tile name, caption, shape-key values); every other key is 0, so Basis = the fitted neutral.
HEAD_TILES = [
    ("head_neutral", "neutral", {}),
    ("head_jaw_smile", "jawOpen + smile", {"jawOpen": 0.55, "mouthSmileLeft": 0.8, "mouthSmileRight": 0.8}),
    ("head_blink_look", "half blink, looking left", {"eyeBlinkLeft": 0.45, "eyeBlinkRight": 0.45,
                                                     "eyeLookOutLeft": 0.9, "eyeLookInRight": 0.9}),
]
# The eyes close up (docs/images/eyes.png): the gaze keys at 1, both eyes the same way.
EYE_TILES = [
    ("eyes_left", "looking left", {"eyeLookOutLeft": 1.0, "eyeLookInRight": 1.0}),
    ("eyes_right", "looking right", {"eyeLookInLeft": 1.0, "eyeLookOutRight": 1.0}),
    ("eyes_up", "looking up", {"eyeLookUpLeft": 1.0, "eyeLookUpRight": 1.0}),
    ("eyes_down", "looking down", {"eyeLookDownLeft": 1.0, "eyeLookDownRight": 1.0}),
]
# The cage per shape unit (docs/images/cage_units.png): Show Cage Unit's choice per tile.
CAGE_TILES = ("ALL", "B2", "C", "E")
CAPTURE_FRAME = 40  # the frame of the generated capture shown in the last whole-head tile
KEY_TILES = [
    ("neutral", "Basis (neutral)", {}),
    ("jawOpen", "jawOpen", {"jawOpen": 1.0}),
    ("smile", "mouthSmileLeft + Right", {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0}),
    ("blink", "eyeBlinkLeft + Right", {"eyeBlinkLeft": 1.0, "eyeBlinkRight": 1.0}),
]


def parse():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="render_docs.py")
    ap.add_argument("--model", help="model file (default: build one with `build-model` defaults)")
    ap.add_argument("--scan", default=os.path.join(SCANS, "DemoFace_10K.obj"))
    ap.add_argument("--landmarks", default=os.path.join(SCANS, "DemoFaceLandmarks.csv"),
                    help="CSV of x,y,z rows for iBUG-68 points 39, 42, 30, 48, 54")
    ap.add_argument("--out", default=os.path.join(REPO, "docs", "images"))
    ap.add_argument("--tile", type=int, default=200, help="tile width in pixels (shape keys: 3/4 of it)")
    ap.add_argument("--samples", type=int, default=32, help="Cycles samples per pixel")
    ap.add_argument("--only-fit", action="store_true", help="render docs/images/fit.png only")
    return ap.parse_args(argv)


def enable_addon():
    sys.dont_write_bytecode = True  # nothing is written into the add-on sources
    os.environ["TSPLINEMM_NATIVE_DIR"] = BUILD
    sys.path.insert(0, os.path.join(REPO, "addon"))
    if addon_utils.enable("tsplinemm_blender", default_set=True, handle_error=None) is None:
        raise SystemExit("could not enable the add-on from addon/")
    from tsplinemm_blender import native

    if not native.available():
        raise SystemExit(native.error())
    return native.get()


def material(name, color=None, attribute=None, roughness=0.55):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = roughness
    if attribute:
        node = mat.node_tree.nodes.new("ShaderNodeVertexColor")
        node.layer_name = attribute
        mat.node_tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
    else:
        bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    return mat


def set_material(obj, mat):
    obj.data.materials.clear()
    obj.data.materials.append(mat)


def cage_curve(cage, box, name="cage_lines", radius=0.00012):
    """The control cage's shown edges as thin tubes (Cycles renders no bare edges), those with both
    ends inside box = (low, high) corners and not hidden (Show Cage Unit hides the other units)."""
    m = np.array(cage.matrix_world)
    co = np.empty(len(cage.data.vertices) * 3)
    cage.data.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
    edges = np.empty(len(cage.data.edges) * 2, np.int64)
    cage.data.edges.foreach_get("vertices", edges)
    curve = bpy.data.curves.new(name, "CURVE")
    curve.dimensions = "3D"
    curve.bevel_depth = radius
    curve.bevel_resolution = 0
    hidden = np.zeros(len(cage.data.vertices), bool)
    cage.data.vertices.foreach_get("hide", hidden)
    inside = np.all((co >= box[0]) & (co <= box[1]), axis=1) & ~hidden
    for a, b in edges.reshape(-1, 2):
        if not (inside[a] and inside[b]):
            continue
        spline = curve.splines.new("POLY")
        spline.points.add(1)
        spline.points[0].co = (*co[a], 1.0)
        spline.points[1].co = (*co[b], 1.0)
    obj = bpy.data.objects.new(name, curve)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def frame_camera(scene, points, aspect, turn_deg=18.0, margin=1.08):
    """Orthographic camera looking at the face (which looks toward -Y) from the front, turned
    about the up axis by turn_deg so its relief shows."""
    center = (points.min(axis=0) + points.max(axis=0)) / 2
    turn = math.radians(turn_deg)
    direction = np.array([math.sin(turn), -math.cos(turn), 0.0])  # camera position from the centre
    right = np.array([math.cos(turn), math.sin(turn), 0.0])
    rel = points - center
    width = np.ptp(rel @ right)
    height = np.ptp(rel[:, 2])
    cam = scene.camera
    cam.data.type = "ORTHO"
    # ortho_scale spans the wider side of the frame; aspect = width / height of the frame.
    cam.data.ortho_scale = margin * (max(width, height * aspect) if aspect >= 1 else max(height, width / aspect))
    cam.location = Vector(center + 1.0 * direction)
    cam.rotation_euler = (math.radians(90), 0.0, turn)
    cam.data.clip_start, cam.data.clip_end = 0.01, 5.0


def evaluated_points(obj):
    """World positions of obj's vertices with its shape keys and modifiers applied."""
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    evaluated.to_mesh_clear()
    m = np.array(obj.matrix_world)
    return co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]


def render_tile(scene, path_png, visible):
    for obj in scene.objects:
        if obj.type in {"MESH", "CURVE"} and not obj.name.startswith("inside_"):
            obj.hide_render = obj not in visible
    scene.render.filepath = path_png
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(path_png)
    w, h = img.size
    px = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(px)
    bpy.data.images.remove(img)
    px = px.reshape(h, w, 4)
    return px.reshape(h // 2, 2, w // 2, 2, 4).mean(axis=(1, 3))  # 2x2 box filter


def save_grid(tiles, columns, path):
    rows = [np.concatenate(tiles[i:i + columns], axis=1) for i in range(0, len(tiles), columns)]
    grid = np.concatenate(rows[::-1], axis=0)  # Blender's pixel rows go bottom-up
    h, w = grid.shape[:2]
    img = bpy.data.images.new(os.path.basename(path), w, h, alpha=False)
    img.pixels.foreach_set(np.ascontiguousarray(grid, np.float32).reshape(-1))
    scene = bpy.context.scene
    settings = scene.render.image_settings
    settings.file_format, settings.color_mode, settings.color_depth, settings.compression = "PNG", "RGB", "8", 100
    img.save_render(path, scene=scene)
    bpy.data.images.remove(img)
    print(f"wrote {path} ({w} x {h}, {os.path.getsize(path) / 1024:.0f} KB)")


def main():
    args = parse()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    tsm = enable_addon()
    from tsplinemm_blender import mesh_data

    tmp = tempfile.mkdtemp(prefix="tsplinemm_render_")
    model = args.model
    if not model:
        model = os.path.join(tmp, "default.tsmm")
        subprocess.run([os.path.join(BUILD, "tsplinemm"), "build-model", "--ict", ICT, "--out", model],
                       check=True, stdout=subprocess.DEVNULL)
    os.environ["TSPLINEMM_MODEL"] = os.path.abspath(model)
    scene = bpy.context.scene

    # The scan, as an OBJ import would give it: millimetres to metres, +Y up to Blender's +Z up.
    scan_file = tsm.read_mesh(args.scan)
    verts = np.asarray(scan_file.vertices, np.float64)
    tris = np.asarray(scan_file.faces, np.int64)[:, :3]
    scan = bpy.data.objects.new("Scan", mesh_data.new_polygon_mesh(
        "Scan", verts, np.column_stack([tris, -np.ones(len(tris), np.int64)])))
    scene.collection.objects.link(scan)
    to_world = TO_Z_UP @ np.diag([0.001, 0.001, 0.001, 1.0])
    scan.matrix_world = Matrix(to_world.tolist())

    bpy.ops.tsplinemm.add_face()
    face = bpy.context.active_object
    # The landmarks where a user would place them: the add-on's empties in the face's collection.
    coll = bpy.data.collections.new(face.name + "_landmarks")
    scene.collection.children.link(coll)
    rows = np.loadtxt(args.landmarks, delimiter=",").reshape(-1, 3)
    for i, p in zip(SCAN_LANDMARKS, mesh_data.transform(to_world, rows)):
        e = bpy.data.objects.new(f"LM{i:02d}", None)
        coll.objects.link(e)
        e.location = p
        e.tsplinemm.role, e.tsplinemm.landmark_index, e.tsplinemm.face = "LANDMARK", int(i), face
    face.tsplinemm.landmarks = coll
    bpy.context.view_layer.update()

    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    scan.select_set(True)
    face.select_set(True)
    bpy.context.view_layer.objects.active = face
    if bpy.ops.tsplinemm.fit_scan(method="tsmm-ref", heat_map=True, heat_max=HEAT_RED_M) != {"FINISHED"}:
        raise SystemExit("fit failed")
    print(face.tsplinemm.fit_summary)
    if bpy.ops.tsplinemm.export_shape_keys() != {"FINISHED"}:
        raise SystemExit("shape-key export failed")
    keys = face.data.shape_keys.key_blocks
    face_skin = face.data.materials[0] if face.data.materials else None  # the head's skin (head.py)

    # Look: soft grey studio, a key light from the upper left.
    world = bpy.data.worlds.new("World")
    scene.world = world
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.9, 0.9, 0.9, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.6
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 3.0
    sun.data.angle = math.radians(20)
    sun.rotation_euler = (math.radians(50), 0.0, math.radians(-35))
    scene.collection.objects.link(sun)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = args.samples
    scene.cycles.use_denoising = False  # Debian builds Blender without OpenImageDenoise
    scene.view_settings.view_transform = "Standard"
    settings = scene.render.image_settings
    settings.file_format, settings.color_mode, settings.color_depth = "PNG", "RGB", "16"
    skin = material("skin", color=(0.72, 0.52, 0.42))
    grey = material("scan", color=(0.6, 0.6, 0.62))
    heat = material("heat", attribute="tsm_fit_error", roughness=0.8)
    cage_mat = material("cage", color=(0.05, 0.2, 0.6), roughness=0.9)
    set_material(scan, grey)

    for k in keys:
        k.value = 0.0
    bpy.context.view_layer.update()
    face_points = evaluated_points(face)  # the neutral
    head = face.tsplinemm.head
    tile_w = args.tile
    tile_h = int(round(tile_w * 1.2))
    scene.render.resolution_x, scene.render.resolution_y = 2 * tile_w, 2 * tile_h
    scene.render.resolution_percentage = 100
    frame_camera(scene, face_points, tile_w / tile_h)
    os.makedirs(args.out, exist_ok=True)

    # 1. The fit: scan, fitted face with its control cage, error heat map.
    for k in keys:
        k.value = 0.0
    keys["Scan"].value = 1.0
    bpy.context.view_layer.update()
    pad = 0.05 * np.ptp(face_points, axis=0)
    cage = cage_curve(face.tsplinemm.cage, (face_points.min(axis=0) - pad, face_points.max(axis=0) + pad))
    set_material(cage, cage_mat)
    tiles = [render_tile(scene, os.path.join(tmp, "scan.png"), [scan])]
    set_material(face, skin)
    tiles.append(render_tile(scene, os.path.join(tmp, "fit.png"), [face, cage]))
    set_material(face, heat)
    tiles.append(render_tile(scene, os.path.join(tmp, "heat.png"), [face]))
    # The heat map from the subject's left side too: the ear, the jaw and the neck's edge.
    frame_camera(scene, face_points, tile_w / tile_h, turn_deg=HEAT_SIDE_TURN_DEG)
    tiles.append(render_tile(scene, os.path.join(tmp, "heat_side.png"), [face]))
    frame_camera(scene, face_points, tile_w / tile_h)
    save_grid(tiles, 4, os.path.join(args.out, "fit.png"))
    if args.only_fit:
        return

    # 2. Shape keys on the fitted identity, four smaller tiles in a row.
    tile_w = args.tile * 3 // 4
    tile_h = int(round(tile_w * 1.2))
    scene.render.resolution_x, scene.render.resolution_y = 2 * tile_w, 2 * tile_h
    frame_camera(scene, face_points, tile_w / tile_h)
    set_material(face, face_skin)
    tiles = [render_keys(scene, tmp, name, keys, values, [face, head]) for name, _caption, values in KEY_TILES]
    save_grid(tiles, 4, os.path.join(args.out, "shape_keys.png"))

    # 3. The whole head: three key tiles and a frame of a played-back capture, turned further.
    head_points = np.concatenate([face_points, evaluated_points(head)])
    frame_camera(scene, head_points, tile_w / tile_h, turn_deg=32.0, margin=1.02)
    tiles = [render_keys(scene, tmp, name, keys, values, [face, head]) for name, _caption, values in HEAD_TILES]
    for k in keys:
        k.value = 0.0
    from tsplinemm_blender import capture

    take = os.path.join(tmp, "take.csv")
    write_capture(take, tsm.ARKIT_NAMES, list(capture.HEAD) + list(capture.EYES))
    capture.import_live_link_csv(face, take, start_frame=1)
    scene.frame_set(CAPTURE_FRAME)
    tiles.append(render_tile(scene, os.path.join(tmp, "head_capture.png"), [face, head]))
    save_grid(tiles, 4, os.path.join(args.out, "whole_head.png"))

    # 4. The eyes close up, from the front: each pair of gaze keys at 1 turns the eyeballs.
    for k in keys:
        k.value = 0.0
    scene.frame_set(1)
    face.data.shape_keys.animation_data_clear()  # the capture's keyframes would hold the keys
    balls = evaluated_points(head)[part_vertices(head, "eyeball_left") | part_vertices(head, "eyeball_right")]
    low, high = balls.min(axis=0), balls.max(axis=0)
    pad = np.array([0.35, 0.0, 0.9]) * (high - low)
    box = np.array([[x, y, z] for x in (low[0] - pad[0], high[0] + pad[0]) for y in (low[1], high[1])
                    for z in (low[2] - pad[2], high[2] + pad[2])])
    eye_w = args.tile * 3 // 4
    eye_h = int(round(eye_w * 0.45))
    scene.render.resolution_x, scene.render.resolution_y = 2 * eye_w, 2 * eye_h
    frame_camera(scene, box, eye_w / eye_h, turn_deg=0.0, margin=1.0)
    tiles = [render_keys(scene, tmp, name, keys, values, [face, head]) for name, _caption, values in EYE_TILES]
    save_grid(tiles, 2, os.path.join(args.out, "eyes.png"))

    # 5. The cage as Show Cage Unit shows it: every handle, then the left eye, nose and mouth units,
    # over the fitted face (the cage is the fit's control points, the Scan key its surface).
    for k in keys:
        k.value = 0.0
    keys["Scan"].value = 1.0
    bpy.context.view_layer.update()
    tile_w = args.tile * 3 // 4
    tile_h = int(round(tile_w * 1.2))
    scene.render.resolution_x, scene.render.resolution_y = 2 * tile_w, 2 * tile_h
    frame_camera(scene, face_points, tile_w / tile_h, turn_deg=10.0)
    set_material(face, skin)
    pad = 0.05 * np.ptp(face_points, axis=0)
    box = (face_points.min(axis=0) - pad, face_points.max(axis=0) + pad)
    tiles = []
    for unit in CAGE_TILES:
        bpy.context.view_layer.objects.active = face
        assert bpy.ops.tsplinemm.show_cage_unit(unit=unit) == {"FINISHED"}
        lines = cage_curve(face.tsplinemm.cage, box, name=f"cage_{unit}")
        set_material(lines, cage_mat)
        tiles.append(render_tile(scene, os.path.join(tmp, f"cage_{unit}.png"), [face, lines]))
    bpy.ops.tsplinemm.show_cage_unit(unit="ALL")
    save_grid(tiles, 4, os.path.join(args.out, "cage_units.png"))


def part_vertices(obj, part):
    """(V,) bool: the vertices of the head's polygons in material slot 'TSM <part>'."""
    mesh = obj.data
    slot = [m.name if m else "" for m in mesh.materials].index("TSM " + part)
    material = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("material_index", material)
    sizes = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    corners = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", corners)
    out = np.zeros(len(mesh.vertices), bool)
    out[corners[np.repeat(material == slot, sizes)]] = True
    return out


def render_keys(scene, tmp, name, keys, values, visible):
    """A tile with the given key values (every other key at 0)."""
    for k in keys:
        k.value = 0.0
    for key, value in values.items():
        keys[key].value = value
    bpy.context.view_layer.update()
    return render_tile(scene, os.path.join(tmp, name + ".png"), visible)


def write_capture(path, arkit_names, extra_columns, rows=120):
    """A Live Link Face CSV of a short generated performance (2 s at 60 fps): a smile that opens
    into speech-like jaw motion, brows up, a glance to the right."""
    t = np.arange(rows) / 60.0
    curves = {"jawOpen": 0.25 + 0.2 * np.sin(9.0 * t) ** 2, "mouthSmileLeft": np.minimum(1.0, t),
              "mouthSmileRight": np.minimum(1.0, t), "browInnerUp": 0.6 * np.minimum(1.0, 2 * t),
              "eyeLookOutRight": 0.7 * np.minimum(1.0, t), "eyeLookInLeft": 0.7 * np.minimum(1.0, t),
              "eyeSquintLeft": 0.3 + 0 * t, "eyeSquintRight": 0.3 + 0 * t}
    names = [n[0].upper() + n[1:] for n in arkit_names]  # Live Link Face's spelling
    columns = [curves.get(n, 0 * t) for n in arkit_names] + [0 * t for _ in extra_columns]
    with open(path, "w") as f:
        f.write(",".join(["Timecode", "BlendShapeCount", *names, *extra_columns]) + "\n")
        for r in range(rows):
            f.write(f"00:00:{r // 60:02d}:{r % 60:02d}.000,{len(names)}," +
                    ",".join(f"{c[r]:.5f}" for c in columns) + "\n")


if __name__ == "__main__":
    main()
