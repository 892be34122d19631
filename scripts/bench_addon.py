"""Add-on benchmark in background Blender: how fast the face follows its control cage, with and
without its derived ARKit shape keys, and how long a shape-key export takes. Prints JSON.

    blender -b --factory-startup --python scripts/bench_addon.py -- [--model out/model.tsmm] [--rounds 40]

The cage: cage_handles, the control points it shows (those that move the surface), and
cage_handle_extent, their bounding box over the surface's (the largest of the three axes).
Measured (each the median of --repeats runs of --rounds cage edits of one control point):
- plain_updates_per_s: cage edit -> depsgraph handler -> S = B·P -> surface written, no keys;
- export_s: Export Shape Keys (Basis, Scan and one key per expression) on a posed face;
- live_keys_updates_per_s: with the keys, what a drag in the UI rewrites (Basis and Scan);
- catch_up_ms: the re-derivation of the other keys when the edits pause;
- full_updates_per_s: every key re-derived on each edit (background mode, scripts, renders);
- engine_export_s: Export for Engines of the face and its whole head with the keys, as .glb
  (engine_export_bytes its size) and as .fbx (engine_export_fbx_s);
- capture_import_s: a generated 60 s, 60 fps Live Link Face CSV (3600 rows, 52 blend shapes,
  head and eye rotations) played back onto the keys (capture.import_live_link_csv).
- edit_mode_drag_updates_per_s: the cage in Edit Mode, one selected control point moved by the
  transform operator (what G runs on each mouse move), then the depsgraph evaluation a redraw
  runs, whose handler writes the surface and the keys that show, as in the UI (the other keys
  catch up when the drag pauses: edit_mode_catch_up_ms);
- edit_mode_showing_keys_updates_per_s: the same drag with --showing-keys expression keys at a
  weight (each key that shows is rewritten on every update);
- edit_mode_full_updates_per_s: the same drag with every key rewritten on each update.
The face is added with its whole head (head_vertices; --no-head: the face alone), which follows
every update. The add-on is used from addon/ with build/'s native module, as in blend_samples/make_samples.py.
"""
import argparse
import json
import os
import statistics
import sys
import tempfile
import time

import bmesh
import bpy
import numpy as np
from mathutils import Vector

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(REPO, "blend_samples"))

from make_samples import enable_addon  # noqa: E402


def parse():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="bench_addon.py")
    ap.add_argument("--model", default=os.path.join(REPO, "out", "model.tsmm"),
                    help="model file (default: out/model.tsmm from scripts/setup.sh)")
    ap.add_argument("--rounds", type=int, default=40, help="cage edits per run (default 40)")
    ap.add_argument("--repeats", type=int, default=5, help="runs per figure; the median is reported")
    ap.add_argument("--showing-keys", type=int, default=10,
                    help="expression keys given a weight for edit_mode_showing_keys_updates_per_s (default 10)")
    ap.add_argument("--no-head", action="store_true", help="the face alone, without its whole head")
    return ap.parse_args(argv)


def median_seconds(repeats, run):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main():
    args = parse()
    if not os.path.isfile(args.model):
        raise SystemExit(f"bench_addon.py: model file {args.model} not found (run scripts/setup.sh or pass --model)")
    if args.rounds < 1 or args.repeats < 1:
        raise SystemExit("bench_addon.py: --rounds and --repeats must be >= 1")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    enable_addon()
    os.environ["TSPLINEMM_MODEL"] = os.path.abspath(args.model)
    from tsplinemm_blender import face_sync, live_edit, mesh_data, model_cache

    try:  # the operator reports a bad model file as a RuntimeError with the add-on's message
        added = bpy.ops.tsplinemm.add_face(whole_head=not args.no_head)
    except RuntimeError as e:
        raise SystemExit(f"bench_addon.py: {str(e).strip().removeprefix('Error: ')}")
    if added != {"FINISHED"}:
        raise SystemExit("bench_addon.py: Add T-spline Face did not finish")
    face = bpy.context.active_object
    cage = face.tsplinemm.cage
    points = mesh_data.coords(cage.data)
    handles = ~mesh_data.vertex_flags(cage.data, "hide")
    handle_extent = float((np.ptp(points[handles], axis=0) / np.ptp(mesh_data.coords(face.data), axis=0)).max())
    step = 1e-4 * np.ptp(points, axis=0).max()  # a small drag of one control point

    def edit(then):
        def run():
            for _ in range(args.rounds):
                points[100, 0] += step
                mesh_data.set_coords(cage.data, points)
                then()
        return run

    # Cage -> surface through the depsgraph handler (no keys yet).
    plain = median_seconds(args.repeats, edit(bpy.context.view_layer.update))

    # A posed face (an expression coefficient set), then its ARKit shape keys.
    face.tsplinemm.expression[0].value = 0.5
    bpy.context.view_layer.update()
    for o in bpy.context.view_layer.objects:
        o.select_set(o == face)
    bpy.context.view_layer.objects.active = face
    export = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        if bpy.ops.tsplinemm.export_shape_keys() != {"FINISHED"}:
            raise SystemExit("bench_addon.py: the shape-key export failed")
        export.append(time.perf_counter() - start)
    keys = len(face.data.shape_keys.key_blocks)

    # With the keys: a drag rewrites Basis and Scan; the others catch up when it pauses.
    live = median_seconds(args.repeats, edit(lambda: face_sync.sync(face, full_keys=False)))
    if not face_sync.keys_pending(face):
        raise SystemExit("bench_addon.py: the live edits left no keys to catch up")
    catch_up = []
    for _ in range(args.repeats):
        edit(lambda: face_sync.sync(face, full_keys=False))()
        start = time.perf_counter()
        live_edit.flush_keys()
        catch_up.append(time.perf_counter() - start)
        if face_sync.keys_pending(face):
            raise SystemExit("bench_addon.py: keys still pending after the catch-up")
    full = median_seconds(args.repeats, edit(bpy.context.view_layer.update))
    check_scan_key(face, mesh_data.coords(cage.data), model_cache)

    # Edit Mode drags through the transform operator and the depsgraph handler.
    for o in bpy.context.view_layer.objects:
        o.select_set(o == cage)
    bpy.context.view_layer.objects.active = cage
    bpy.ops.object.mode_set(mode="EDIT")
    bm = bmesh.from_edit_mesh(cage.data)
    bm.verts.ensure_lookup_table()
    for v in bm.verts:
        v.select = False
    bm.verts[100].select = True
    bmesh.update_edit_mesh(cage.data)
    world_step = tuple(cage.matrix_world.to_3x3() @ Vector((step, 0.0, 0.0)))

    def drag():
        for _ in range(args.rounds):
            if bpy.ops.transform.translate(value=world_step) != {"FINISHED"}:
                raise SystemExit("bench_addon.py: the transform operator did not run")
            bpy.context.view_layer.update()

    def timed_drag():
        before = live_edit.stats["updates"]
        seconds = median_seconds(args.repeats, drag)
        if live_edit.stats["updates"] - before != args.rounds * args.repeats:
            raise SystemExit("bench_addon.py: not every Edit Mode step updated the surface")
        return seconds

    live_edit.FULL_KEYS_IN_BACKGROUND = False  # what a drag in the UI writes
    edit_live = timed_drag()
    if not face_sync.keys_pending(face):
        raise SystemExit("bench_addon.py: the Edit Mode drag left no keys to catch up")
    start = time.perf_counter()
    live_edit.flush_keys()
    edit_catch_up = time.perf_counter() - start
    blocks = face.data.shape_keys.key_blocks
    shown = [b for b in blocks if b.name not in ("Basis", "Scan")][:args.showing_keys]
    for b in shown:
        b.value = 0.2
    edit_showing = timed_drag()
    for b in shown:
        b.value = 0.0
    live_edit.FULL_KEYS_IN_BACKGROUND = True
    edit_full = timed_drag()
    cage.update_from_editmode()
    check_scan_key(face, mesh_data.coords(cage.data), model_cache)
    bpy.ops.object.mode_set(mode="OBJECT")

    capture_s = capture_import_seconds(face, args.repeats)
    engine = {}
    with tempfile.TemporaryDirectory() as folder:
        for file_format in ("GLB", "FBX"):
            path = os.path.join(folder, "head." + file_format.lower())
            for o in bpy.context.view_layer.objects:
                o.select_set(o == face)
            engine[file_format] = median_seconds(args.repeats, lambda: bpy.ops.tsplinemm.export_for_engines(
                filepath=path, file_format=file_format))
            engine[file_format + "_bytes"] = os.path.getsize(path)
    head = face.tsplinemm.head

    print(json.dumps({
        "control_points": len(cage.data.vertices),
        "cage_handles": int(handles.sum()),
        "cage_handle_extent": handle_extent,
        "surface_vertices": len(face.data.vertices),
        "head_vertices": len(head.data.vertices) if head is not None else 0,
        "shape_keys": keys,
        "rounds": args.rounds,
        "repeats": args.repeats,
        "plain_updates_per_s": args.rounds / plain,
        "export_s": statistics.median(export),
        "live_keys_updates_per_s": args.rounds / live,
        "catch_up_ms": 1000 * statistics.median(catch_up),
        "full_updates_per_s": args.rounds / full,
        "edit_mode_drag_updates_per_s": args.rounds / edit_live,
        "edit_mode_catch_up_ms": 1000 * edit_catch_up,
        "showing_keys": len(shown),
        "edit_mode_showing_keys_updates_per_s": args.rounds / edit_showing,
        "edit_mode_full_updates_per_s": args.rounds / edit_full,
        "capture_import_s": capture_s,
        "engine_export_s": engine["GLB"],
        "engine_export_bytes": engine["GLB_bytes"],
        "engine_export_fbx_s": engine["FBX"],
    }, indent=2))


def capture_import_seconds(face, repeats, rows=3600):
    """Median time of playing a generated 60 s take back onto the face's keys."""
    from tsplinemm_blender import capture, native

    tsm = native.get()
    names = [n[0].upper() + n[1:] for n in tsm.ARKIT_NAMES] + list(capture.HEAD) + list(capture.EYES)
    values = 0.5 + 0.4 * np.sin(0.05 * np.arange(rows)[:, None] + np.arange(len(names))[None, :])
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "take.csv")
        with open(path, "w") as f:
            f.write(",".join(["Timecode", "BlendShapeCount", *names]) + "\n")
            for r in range(rows):
                f.write(f"00:00:{r // 60:02d}:{r % 60:02d}.000,61," + ",".join(f"{v:.5f}" for v in values[r]) + "\n")
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            result = capture.import_live_link_csv(face, path, head_rotation=True)
            times.append(time.perf_counter() - start)
    # It measured what it says: every row keyed on a driven key.
    curve = face.data.shape_keys.animation_data.action.fcurves.find('key_blocks["jawOpen"].value')
    if result["frames"] != rows or curve is None or len(curve.keyframe_points) != rows:
        raise SystemExit("bench_addon.py: the capture was not played back onto jawOpen")
    return statistics.median(times)



def check_scan_key(face, cage_points, model_cache):
    """The benchmark checks that it measured what it says: the keys are derived from the cage."""
    surface = model_cache.get_model(model_cache.model_path_of(face)).evaluate(cage_points)
    scan_key = face.data.shape_keys.key_blocks["Scan"]
    scan_coords = np.empty(len(scan_key.data) * 3, np.float32)
    scan_key.data.foreach_get("co", scan_coords)
    if not np.allclose(scan_coords.reshape(-1, 3), surface, atol=1e-3 * np.ptp(surface)):
        raise SystemExit("bench_addon.py: the Scan key does not follow the cage")


main()
