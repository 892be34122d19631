"""Makes blend_samples/tsplinemm_sample.blend: a synthetic ICT-FaceKit scan with an expression, the
T-spline face fitted to it (control cage, SU vertex groups, error heat map, landmarks) with its
ARKit shape keys on the surface (Basis = fitted neutral, Scan = fitted expression, one key per
expression), a keyframed jawOpen coefficient (frames 1-48) and a keyframed blink on the
eyeBlinkLeft/Right shape keys.

    blender -b --factory-startup --python blend_samples/make_samples.py [-- --out FILE --model FILE --ict DIR]

The add-on is used straight from addon/ with the native module of build/ (TSPLINEMM_NATIVE_DIR),
so nothing is written into the add-on folder. The face stores no model path: opened with the
add-on zip installed it uses the model baked into the add-on, which is the default `build-model`
output this script builds too (--model gives another one, e.g. dist's).
"""
import argparse
import math
import os
import shutil
import subprocess
import sys
import tempfile

import addon_utils
import bpy
import numpy as np
from mathutils import Matrix

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
BUILD = os.path.abspath(os.environ.get("TSPLINEMM_BUILD_DIR", os.path.join(REPO, "build")))
ICT = os.path.abspath(os.environ.get("TSPLINEMM_ICT_DIR", os.path.join(REPO, "..", "shared", "ict-facekit", "FaceXModel")))
TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


def parse():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="make_samples.py")
    ap.add_argument("--out", default=os.path.join(HERE, "tsplinemm_sample.blend"))
    ap.add_argument("--model", help="model file (default: build one with `build-model` defaults)")
    ap.add_argument("--ict", default=ICT)
    ap.add_argument("--method", default="tsmm-ref", choices=["tsmm-ref", "tsmm-su"])
    ap.add_argument("--render", help="also render the scene to this PNG (Cycles on the CPU)")
    return ap.parse_args(argv)


def enable_addon():
    sys.dont_write_bytecode = True  # nothing is written into the add-on sources
    os.environ["TSPLINEMM_NATIVE_DIR"] = BUILD
    sys.path.insert(0, os.path.join(REPO, "addon"))
    sys.path.insert(0, os.path.join(REPO, "tests", "fit"))  # synthetic.py
    if addon_utils.enable("tsplinemm_blender", default_set=True, handle_error=None) is None:
        raise SystemExit("could not enable the add-on from addon/")
    from tsplinemm_blender import native

    if not native.available():
        raise SystemExit(native.error())
    return native.get()


def main():
    args = parse()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    tsm = enable_addon()
    import synthetic as syn
    from tsplinemm_blender import mesh_data

    tmp = tempfile.mkdtemp(prefix="tsplinemm_sample_")
    model = args.model
    if not model:
        model = os.path.join(tmp, "default.tsmm")
        subprocess.run([os.path.join(BUILD, "tsplinemm"), "build-model", "--ict", args.ict, "--out", model],
                       check=True, stdout=subprocess.DEVNULL)
    os.environ["TSPLINEMM_MODEL"] = os.path.abspath(model)  # the face itself stores no path

    # The scan: an ICT identity with an expression, in millimetres, Z up (as imported from an OBJ).
    kit = tsm.read_facekit(args.ict, identity_modes=100, expressions=["jawOpen", "mouthSmile_L", "mouthSmile_R"])
    rng = np.random.default_rng(2017)
    tris = syn.face_triangles(kit)
    posed, _ = syn.draw_face(kit, rng, expressions={"jawOpen": 0.35, "mouthSmile_L": 0.6, "mouthSmile_R": 0.5})
    idx, clicks = syn.landmark_clicks(kit, posed, rng, noise_fraction=0.005)
    scan_mesh = mesh_data.new_polygon_mesh("Scan", posed * 10.0, np.column_stack([tris, -np.ones(len(tris), int)]))
    scan = bpy.data.objects.new("Scan", scan_mesh)
    bpy.context.scene.collection.objects.link(scan)
    scan.matrix_world = Matrix((TO_Z_UP @ np.diag([0.001, 0.001, 0.001, 1.0])).tolist())  # mm -> m, Z up

    bpy.ops.tsplinemm.add_face()
    face = bpy.context.active_object
    # Landmarks where a user would click them (the synthetic clicks), as the add-on's empties.
    coll = bpy.data.collections.new("Face_landmarks")
    bpy.context.scene.collection.children.link(coll)
    world_clicks = mesh_data.transform(np.array(scan.matrix_world), clicks * 10.0)
    for i, p in zip(idx, world_clicks):
        e = bpy.data.objects.new(f"LM{i:02d}", None)
        e.empty_display_type = "SPHERE"
        e.empty_display_size = 0.0015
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
    result = bpy.ops.tsplinemm.fit_scan(method=args.method, heat_map=True)
    if result != {"FINISHED"}:
        raise SystemExit(f"fit failed: {result}")
    print(face.tsplinemm.fit_summary)
    if bpy.ops.tsplinemm.export_shape_keys() != {"FINISHED"}:
        raise SystemExit("shape-key export failed")
    keys = face.data.shape_keys.key_blocks
    print(f"{len(keys)} shape keys on '{face.name}': {', '.join(k.name for k in keys[:6])}, ...")
    face.tsplinemm.cage.hide_set(True)
    scan.hide_set(True)
    coll.hide_viewport = True

    # Keyframed coefficient: the mouth opens and closes on the fitted face (frames 1-48).
    jaw = [c.name for c in face.tsplinemm.expression].index("jawOpen")
    item = face.tsplinemm.expression[jaw]
    fitted = item.value  # the slider starts at what the fit found
    for frame, value in ((1, fitted), (24, fitted + 0.6), (48, fitted)):
        item.value = value
        face.keyframe_insert(data_path=f"tsplinemm.expression[{jaw}].value", frame=frame)
    # ARKit-style shape-key animation on top: a blink (the keys follow the jawOpen coefficient).
    for name in ("eyeBlinkLeft", "eyeBlinkRight"):
        if name in keys:
            for frame, value in ((10, 0.0), (13, 1.0), (16, 0.0)):
                keys[name].value = value
                keys[name].keyframe_insert("value", frame=frame)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, 48
    bpy.context.scene.frame_set(1)

    # A camera and a light so the file renders as is.
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    bpy.context.scene.collection.objects.link(cam)
    cam.location = (0.0, -0.5, -0.02)
    cam.rotation_euler = (math.radians(90), 0, 0)
    bpy.context.scene.camera = cam
    light = bpy.data.objects.new("Light", bpy.data.lights.new("Light", "SUN"))
    bpy.context.scene.collection.objects.link(light)
    light.rotation_euler = (math.radians(60), 0, math.radians(20))

    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(args.out), compress=True, copy=False)
    shutil.rmtree(tmp, ignore_errors=True)
    print(f"wrote {args.out} ({os.path.getsize(args.out) / 1e6:.2f} MB)")
    if args.render:
        # Cycles on the CPU renders in background mode without a GPU context.
        scene = bpy.context.scene
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = 16
        scene.cycles.use_denoising = False  # Debian builds Blender without OpenImageDenoise
        scene.render.resolution_x = scene.render.resolution_y = 512
        scene.render.filepath = os.path.abspath(args.render)
        bpy.ops.render.render(write_still=True)
        print(f"wrote {args.render}")


if __name__ == "__main__":  # scripts/bench_addon.py imports enable_addon
    main()
