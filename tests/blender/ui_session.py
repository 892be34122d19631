"""An artist's session in a real Blender window (run under Xvfb by test_ui_xvfb.py):

    blender --factory-startup --enable-event-simulate FILE.blend --python tests/blender/ui_session.py \
        -- --out DIR --model M --scan S

With the event loop running (each step is a timer, so Blender redraws and runs its handlers
between steps, as it does between an artist's clicks): import the MeshMonk scan with Blender's
OBJ importer, Add T-spline Face on it, Place Landmarks (the UI path: front view, snapping), Fit
(the modal operator on its worker thread), move a cage vertex in Edit Mode with the transform
operator and check the surface against a fresh evaluation, Show Influence, Pull Surface Point
by simulated mouse events (Blender runs with --enable-event-simulate), Export Shape Keys, then
Fit Sequence through its file browser: once cancelled with Esc while it runs (the scene must be
unchanged), once to the end (the keys and the head motion keyed on every frame).
A screenshot of the window after each step goes to DIR; DIR/ui_session.json says how it went.
"""
import argparse
import json
import os
import sys
import time
import traceback

import bpy
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(REPO, "blend_samples"))

from make_samples import enable_addon  # noqa: E402

argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
ap = argparse.ArgumentParser(prog="ui_session.py")
ap.add_argument("--out", required=True)
ap.add_argument("--model", required=True)
ap.add_argument("--scan", required=True)
ap.add_argument("--frames", default="", help="a folder of a sequence's frames for Fit Sequence (skipped if empty)")
args = ap.parse_args(argv)
os.makedirs(args.out, exist_ok=True)
result = {"steps": [], "ok": False}


def view3d():
    window = bpy.context.window_manager.windows[0]
    area = max((a for a in window.screen.areas if a.type == "VIEW_3D"), key=lambda a: a.width * a.height)
    region = next(r for r in area.regions if r.type == "WINDOW")
    return dict(window=window, screen=window.screen, area=area, region=region)


_shots = []


def shot(name):
    """A screenshot of the window once Blender has redrawn it (at the next tick)."""
    _shots.append(name)


def take_shots():
    while _shots:
        name = _shots.pop(0)
        with bpy.context.temp_override(**view3d()):
            bpy.ops.screen.screenshot(filepath=os.path.join(args.out, name + ".png"), check_existing=False)
        result["steps"].append(name)


def finish(ok, error=""):
    result["ok"], result["error"] = ok, error
    with open(os.path.join(args.out, "ui_session.json"), "w") as f:
        json.dump(result, f, indent=2)
    print("UI-SESSION " + ("OK" if ok else "FAILED: " + error), flush=True)
    bpy.ops.wm.quit_blender()


def face_and_cage():
    face = next(o for o in bpy.data.objects if o.tsplinemm.role == "FACE")
    return face, face.tsplinemm.cage


def select_only(*objs):
    for o in bpy.context.view_layer.objects:
        o.select_set(o in objs)
    bpy.context.view_layer.objects.active = objs[-1]


def distance_from_cage(face, cage, model):
    """Largest distance of the face as it is (its Scan key, else its vertices) from a fresh
    evaluation of its cage's control points (object-mode data)."""
    points = np.empty(len(cage.data.vertices) * 3, np.float32)
    cage.data.vertices.foreach_get("co", points)
    expected = np.asarray(model.evaluate(points.reshape(-1, 3).astype(np.float64)))
    scan_key = face.data.shape_keys.key_blocks["Scan"] if face.data.shape_keys else None
    shown = np.empty(len(face.data.vertices) * 3, np.float32)
    (scan_key.data if scan_key else face.data.vertices).foreach_get("co", shown)
    return float(np.abs(shown.reshape(-1, 3) - expected).max())


# Each step returns True when it is done (else it is called again on the next tick).

def start():
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    os.environ["TSPLINEMM_MODEL"] = os.path.abspath(args.model)
    enable_addon()
    ctx = view3d()
    ctx["area"].spaces.active.show_region_ui = True
    return True


def import_scan():
    with bpy.context.temp_override(**view3d()):
        assert bpy.ops.wm.obj_import(filepath=args.scan) == {"FINISHED"}
        bpy.ops.view3d.view_selected()
    shot("1_scan")
    return True


def add_face():
    scan = bpy.context.active_object
    result["scan"] = scan.name
    with bpy.context.temp_override(**view3d()):
        assert bpy.ops.tsplinemm.add_face() == {"FINISHED"}
    face, _cage = face_and_cage()
    assert face.tsplinemm.scan == scan and scan.select_get()
    shot("2_face_on_scan")
    return True


def place_landmarks():
    ts = bpy.context.scene.tool_settings
    result["snap_before"] = [ts.use_snap, sorted(ts.snap_elements)]
    with bpy.context.temp_override(**view3d()):
        assert bpy.ops.tsplinemm.place_landmarks("INVOKE_DEFAULT", landmark_set="REQUIRED") == {"FINISHED"}
    assert ts.use_snap and ts.snap_elements == {"FACE"}
    shot("3_landmarks")
    return True


_fit = {}


def fit():
    face, _cage = face_and_cage()
    if not _fit:
        select_only(bpy.data.objects[result["scan"]], face)
        with bpy.context.temp_override(**view3d()):
            assert bpy.ops.tsplinemm.fit_scan("INVOKE_DEFAULT", method="tsmm-ref") == {"RUNNING_MODAL"}
        _fit["start"] = time.time()
        return False
    if not face.tsplinemm.fit_summary:
        assert time.time() - _fit["start"] < 300, "the fit did not finish in 300 s"
        return False
    result["fit_summary"] = face.tsplinemm.fit_summary
    ts = bpy.context.scene.tool_settings
    assert [ts.use_snap, sorted(ts.snap_elements)] == result["snap_before"], "snapping not restored"
    shot("4_fit")
    return True


_edit = {}


def edit_cage():
    face, cage = face_and_cage()
    tsm = sys.modules["_tsplinemm"]
    if not _edit:
        select_only(cage)
        with bpy.context.temp_override(**view3d()):
            bpy.ops.object.mode_set(mode="EDIT")
            bpy.ops.mesh.select_all(action="DESELECT")
        import bmesh
        bm = bmesh.from_edit_mesh(cage.data)
        bm.verts.ensure_lookup_table()
        hidden = np.zeros(len(cage.data.vertices), bool)
        cage.data.vertices.foreach_get("hide", hidden)
        model = tsm.load_model(os.path.abspath(args.model))
        cage.update_from_editmode()
        points = np.empty(len(hidden) * 3, np.float32)
        cage.data.vertices.foreach_get("co", points)
        nose = np.asarray(model.evaluate(points.reshape(-1, 3).astype(np.float64)))[
            model.landmark_vertices[tsm.ibug.NOSE_TIP]]
        distance = np.linalg.norm(points.reshape(-1, 3) - nose, axis=1)
        j = int(np.argmin(np.where(hidden, np.inf, distance)))  # the handle nearest the nose tip
        bpy.data.objects[result["scan"]].hide_set(True)  # the surface's colours seen, not the scan
        bm.verts[j].select = True
        bmesh.update_edit_mesh(cage.data)
        size = max(face.dimensions) * 0.03
        with bpy.context.temp_override(**view3d()):
            assert bpy.ops.transform.translate(value=(0.0, -size, 0.0)) == {"FINISHED"}
        _edit.update(model=model, ticks=0)
        return False
    _edit["ticks"] += 1
    if _edit["ticks"] < 3:
        return False  # let Blender redraw and run its handlers
    cage.update_from_editmode()
    error = result["edit_mode_max_error"] = distance_from_cage(face, cage, _edit["model"])
    assert error < 1e-3, f"the surface does not follow the Edit Mode move ({error})"
    with bpy.context.temp_override(**view3d()):
        assert bpy.ops.tsplinemm.show_influence() == {"FINISHED"}
    shot("5_edit_mode_influence")
    return True


def leave_edit_mode():
    with bpy.context.temp_override(**view3d()):
        bpy.ops.object.mode_set(mode="OBJECT")
    view3d()["area"].spaces.active.shading.color_type = "MATERIAL"
    return True


_pull = {"tick": 0}


def pull_surface():
    """Pull Surface Point driven by simulated mouse events (--enable-event-simulate): the mouse
    goes to the nose tip, the operator grabs the surface there, the mouse moves, a click confirms;
    the nose tip must have followed and the surface must be its cage's."""
    from bpy_extras import view3d_utils

    face, cage = face_and_cage()
    ctx = view3d()
    region, window = ctx["region"], ctx["window"]
    view = ctx["area"].spaces.active.region_3d
    tsm = sys.modules["_tsplinemm"]
    step = _pull["tick"]
    _pull["tick"] += 1
    if step == 0:
        select_only(face)
        model = tsm.load_model(os.path.abspath(args.model))
        nose = int(model.landmark_vertices[tsm.ibug.NOSE_TIP])
        shown = face.evaluated_get(bpy.context.evaluated_depsgraph_get())
        world = shown.matrix_world @ shown.data.vertices[nose].co
        x, y = view3d_utils.location_3d_to_region_2d(region, view, world)
        _pull.update(model=model, nose=nose, world=world, x=int(region.x + x), y=int(region.y + y))
        window.event_simulate(type="MOUSEMOVE", value="NOTHING", x=_pull["x"], y=_pull["y"])
    elif step == 1:
        _pull["before"] = evaluated(face)[_pull["nose"]]
        with bpy.context.temp_override(**ctx):
            assert bpy.ops.tsplinemm.pull_surface("INVOKE_DEFAULT") == {"RUNNING_MODAL"}
    elif step == 2:
        window.event_simulate(type="MOUSEMOVE", value="NOTHING", x=_pull["x"] + 40, y=_pull["y"] + 20)
    elif step == 3:
        window.event_simulate(type="LEFTMOUSE", value="PRESS", x=_pull["x"] + 40, y=_pull["y"] + 20)
        window.event_simulate(type="LEFTMOUSE", value="RELEASE", x=_pull["x"] + 40, y=_pull["y"] + 20)
    elif step == 5:
        after = evaluated(face)
        moved = float(np.linalg.norm(after[_pull["nose"]] - _pull["before"]))
        result["pull_moved"] = moved
        result["pull_max_error"] = distance_from_cage(face, cage, _pull["model"])
        assert moved > 0, "Pull Surface Point did not move the nose tip"
        assert result["pull_max_error"] < 1e-3
        shot("6_pull_surface")
        return True
    return False


def evaluated(face):
    shown = face.evaluated_get(bpy.context.evaluated_depsgraph_get())
    out = np.empty(len(shown.data.vertices) * 3, np.float32)
    shown.data.vertices.foreach_get("co", out)
    return out.reshape(-1, 3)


def export():
    face, _cage = face_and_cage()
    select_only(face)
    with bpy.context.temp_override(**view3d()):
        assert bpy.ops.tsplinemm.export_shape_keys() == {"FINISHED"}
    result["shape_keys"] = len(face.data.shape_keys.key_blocks)
    shot("7_export")
    return True


def file_browser():
    """(window, area, region) of the open file browser, or None."""
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "FILE_BROWSER":
                return window, area, next(r for r in area.regions if r.type == "WINDOW")
    return None


def scene_state(face):
    keys = face.data.shape_keys
    return (len(keys.key_blocks) if keys else 0, keys is not None and keys.animation_data is not None
            and keys.animation_data.action is not None, face.animation_data is not None and
            face.animation_data.action is not None, tuple(round(v, 6) for row in face.matrix_world for v in row),
            bpy.context.scene.frame_end)


_seq = {"tick": 0, "run": 0}


def face_data_package():
    """The add-on's package name (as installed: tsplinemm_blender, or bl_ext.*.tsplinemm_blender)."""
    face, _cage = face_and_cage()
    return type(face.tsplinemm).__module__.rsplit(".", 1)[0]


def fit_sequence():
    """Fit Sequence as an artist runs it: the button opens the file browser, the frames' folder is
    chosen and confirmed, the fit runs modal; the first run is cancelled with Esc once it shows
    progress, the second runs to the end."""
    face, _cage = face_and_cage()
    step = _seq["tick"]
    _seq["tick"] += 1
    if step == 0:
        _seq["before"] = scene_state(face)
        face.tsplinemm.fit_summary = ""
        select_only(face)
        with bpy.context.temp_override(**view3d()):
            assert bpy.ops.tsplinemm.fit_sequence("INVOKE_DEFAULT") == {"RUNNING_MODAL"}  # the browser
        return False
    if step == 1:
        found = file_browser()
        assert found is not None, "Fit Sequence opened no file browser"
        window, area, region = found
        params = area.spaces.active.params
        params.directory = args.frames.encode()
        params.filename = ""
        if _seq["run"] == 0:
            shot("8_sequence_browser")
        return False
    if step == 3:
        window, area, region = file_browser()
        with bpy.context.temp_override(window=window, area=area, region=region):
            assert bpy.ops.file.execute() == {"FINISHED"}
        _seq["start"] = time.time()
        return False
    if step < 4:
        return False
    assert time.time() - _seq["start"] < 300, "the sequence did not finish in 300 s"
    if _seq["run"] == 0:
        fitting = sys.modules[face_data_package() + ".fitting"]
        if "escaped" not in _seq:
            if not _seq.setdefault("progress", []):  # cancel it once it shows progress, as an artist does
                fitting.PROGRESS_HOOKS.append(lambda stage, fraction: _seq["progress"].append(stage) and None)
                _seq["progress"].append(None)
                return False
            if len(_seq["progress"]) < 3:
                return False
            view3d()["window"].event_simulate(type="ESC", value="PRESS")
            view3d()["window"].event_simulate(type="ESC", value="RELEASE")
            _seq["escaped"] = step
            return False
        if not fitting._fit_lock.acquire(blocking=False):
            return False  # the worker has not stopped yet
        fitting._fit_lock.release()
        if step < _seq["escaped"] + 5:
            return False  # the modal's timer sees the job end and reports
        fitting.PROGRESS_HOOKS.clear()
        result["sequence_cancelled_after"] = [stage for stage in _seq["progress"] if stage][-1]
        assert not face.tsplinemm.fit_summary, "the cancelled sequence was applied"
        assert scene_state(face) == _seq["before"], "a cancelled Fit Sequence changed the scene"
        _seq.update(tick=0, run=1)
        return False
    if not face.tsplinemm.fit_summary:
        return False
    result["sequence_summary"] = face.tsplinemm.fit_summary
    keys = face.data.shape_keys
    assert keys.animation_data.action is not None and face.animation_data.action is not None
    result["sequence_frames"] = bpy.context.scene.frame_end - bpy.context.scene.frame_start + 1
    select_only(face)
    with bpy.context.temp_override(**view3d()):
        bpy.ops.view3d.view_selected()  # the frames' scans lie elsewhere: the face went with them
    shot("9_sequence")
    return True


STEPS = [start, import_scan, add_face, place_landmarks, fit, edit_cage, leave_edit_mode, pull_surface, export]
if args.frames:
    STEPS.append(fit_sequence)


def tick():
    try:
        if _shots:
            take_shots()
            return 0.2
        if not STEPS:
            finish(True)
            return None
        if STEPS[0]():
            STEPS.pop(0)
    except Exception as e:
        traceback.print_exc()
        finish(False, f"{STEPS[0].__name__ if STEPS else 'screenshots'}: {type(e).__name__}: {e}")
        return None
    return 0.2


bpy.app.timers.register(tick, first_interval=1.0)
