"""Live editing: property changes and cage edits schedule syncs at the preferences' rate (timers),
expression keys catch up when the edits pause (KEYS_IDLE), before a save or a render, and at once
in background mode; the depsgraph, frame, undo/redo, load, save and render handlers.

While the cage is dragged in the UI only Basis and Scan follow at the live rate; the other derived
shape keys are re-derived when the edits pause.
"""
import time
import traceback

import bpy
from bpy.app.handlers import persistent

from . import face_actions, face_data, face_sync, key_names, landmarks, native, settings, shape_keys
from .model_cache import FaceError


def coefficients_changed(face):
    if face_data.is_suspended() or face is None or face.tsplinemm.role != "FACE":
        return
    request_sync(face)


def face_setting_changed(face):
    """The face's model file or 'Keys Follow the Face' changed: start afresh and sync (all keys)."""
    if face_data.is_suspended() or face is None or face.tsplinemm.role != "FACE":
        return
    face_sync.reset_state(face)
    request_sync(face, full=True)


def key_names_changed(face):
    """The face's naming style changed: rename its derived keys in place; when that is refused
    (halves animated differently, a name taken), the style goes back and the panel says why."""
    if face_data.is_suspended() or face is None or face.tsplinemm.role != "FACE":
        return
    pg = face.tsplinemm
    before = None
    try:
        entry, _ = face_data.check_face(face)
        before = shape_keys.keys_style(face, entry)
        face_actions.rename_shape_keys(face)
        pg.shape_key_notice = ""
    except (FaceError, native.NativeUnavailable) as e:
        pg.shape_key_notice = f"the keys keep their names: {e}"
        if before is not None:
            with face_data.suspended():
                pg.key_names = before


def adopt_key_names(face):
    """A face from a file whose naming style was never set (an older add-on: ICT names): the
    style of its keys, so nothing is renamed behind the user's back."""
    pg = face.tsplinemm
    if pg.is_property_set("key_names") or not len(pg.managed_keys):
        return
    names = [item.name for item in pg.expression]
    derived = [n for n in shape_keys.expression_key_names(face) if not pg.managed_keys[n].edited]
    style = key_names.style_of_names(names, derived) if derived else None
    with face_data.suspended():
        pg.key_names = style or "ICT"


# --------------------------------------------------------------------------------------------
# Throttled syncs and deferred keys


_pending = {}  # face name -> rewrite every shape key now (True) or only Basis and Scan (False)
_last_flush = 0.0
_timer_registered = False
_keys_timer_registered = False
KEYS_IDLE = 0.25  # seconds without edits before the expression keys are re-derived
stats = {"updates": 0, "seconds": 0.0}


# In background mode every sync runs at once and rewrites every key (scripts see finished
# results); False makes it write only the keys that show, as a drag in the UI does (the
# benchmark, scripts/bench_addon.py, times that).
FULL_KEYS_IN_BACKGROUND = True


def request_sync(face, full=None):
    """Schedules a sync of the face at the preferences' rate. full: also rewrite every shape key
    (default: in background mode; in the UI the keys that show follow at once, the others when
    the edits pause)."""
    global _timer_registered
    full = (bpy.app.background and FULL_KEYS_IN_BACKGROUND) if full is None else full
    _pending[face.name] = _pending.get(face.name, False) or full
    if bpy.app.background:
        flush()
        return
    interval = 1.0 / max(settings.max_update_rate(), 1e-3)
    wait = interval - (time.perf_counter() - _last_flush)
    if wait <= 0:
        flush()
    elif not _timer_registered:
        _timer_registered = True
        bpy.app.timers.register(_on_timer, first_interval=wait)


def _on_timer():
    global _timer_registered
    _timer_registered = False
    flush()
    return None


def flush():
    """Syncs every face with a pending change now."""
    global _last_flush
    pending = dict(_pending)
    _pending.clear()
    _last_flush = time.perf_counter()
    for name, full in pending.items():
        face = bpy.data.objects.get(name)
        if face is None or face.tsplinemm.role != "FACE":
            continue
        start = time.perf_counter()
        if not _sync_reporting(face, force=full and face_sync.keys_pending(face), full_keys=full):
            continue
        stats["updates"] += 1
        stats["seconds"] += time.perf_counter() - start
        if not full and face_sync.keys_pending(face):
            _schedule_keys()  # only the keys that show followed: the rest when the edits pause


def _sync_reporting(face, **kwargs):
    """face_sync.sync from a handler or timer: nothing may escape (Blender would print it and go
    on with a stale surface). A failure is kept for the panel, which says what to do; the
    sync state does not move on, so the next edit or Update Surface writes everything again.
    Returns True when the surface was rewritten."""
    try:
        return face_sync.sync(face, **kwargs)
    except (FaceError, native.NativeUnavailable) as e:
        text = f"{face_sync.OUT_OF_STEP}: {e}"
    except Exception as e:  # a bug: say so, with the traceback in the console
        traceback.print_exc()
        text = (f"{face_sync.OUT_OF_STEP}: its update failed ({type(e).__name__}: {e}). Press Update Surface; if that "
                "fails too, save, restart Blender and report the console's traceback")
    if text != face_sync.live_error(face):
        print(f"T-spline Face '{face.name}': {text}")
    face_sync.set_live_error(face.name, text)
    return False


def _schedule_keys():
    global _keys_timer_registered
    if bpy.app.background:
        return  # no event loop: request_sync asks for full updates there; saves flush the rest
    if not _keys_timer_registered:
        _keys_timer_registered = True
        bpy.app.timers.register(_on_keys_timer, first_interval=KEYS_IDLE)


def _on_keys_timer():
    global _keys_timer_registered
    idle = time.perf_counter() - _last_flush
    if idle < KEYS_IDLE:
        return KEYS_IDLE - idle  # still editing: look again later
    _keys_timer_registered = False
    flush_keys()
    return None


def flush_keys():
    """Brings every face's shape keys fully up to date (after live edits, before saves/renders)."""
    flush()
    for name in face_sync.take_keys_pending():
        face = bpy.data.objects.get(name)
        if face is None or face.tsplinemm.role != "FACE" or face.mode == "EDIT":
            continue
        _sync_reporting(face, force=True)


def _animation_playing():
    try:
        return any(w.screen is not None and w.screen.is_animation_playing
                   for w in bpy.context.window_manager.windows)
    except Exception:
        return False


@persistent
def on_depsgraph_update(scene, depsgraph):
    if face_data.is_suspended():
        return
    try:
        _depsgraph_updated(scene, depsgraph)
    except Exception:  # never out of a handler; the syncs report their own failures
        traceback.print_exc()


def _depsgraph_updated(scene, depsgraph):
    """Cage edits (Object or Edit Mode: transforms, bmesh, undo steps) schedule a sync of their
    face; so does a surface leaving Edit Mode with a cage edit waiting; moved landmarks mirror."""
    faces, meshes, moved = set(), set(), []
    for update in depsgraph.updates:
        idb = update.id
        if isinstance(idb, bpy.types.Object):
            obj = idb.original
            role = obj.tsplinemm.role
            if role == "CAGE" and update.is_updated_geometry:
                face = face_data.owner_face(obj)
                if face is not None:
                    faces.add(face)
            elif role == "FACE" and face_sync.deferred(obj) and obj.mode != "EDIT":
                faces.add(obj)
            elif role == "LANDMARK" and update.is_updated_transform:
                moved.append(obj)
        elif isinstance(idb, bpy.types.Mesh):
            meshes.add(idb.original.name)
    if moved:
        landmarks.landmarks_moved(moved)
    if scene.tsplinemm.snap_saved:  # landmark placing is over once something else is active
        active = bpy.context.view_layer.objects.active
        if active is None or active.tsplinemm.role != "LANDMARK":
            landmarks.restore_snap(scene)
    if not scene.tsplinemm.live_update:
        return
    if meshes:
        for obj in scene.objects:
            if obj.type == "MESH" and obj.tsplinemm.role == "CAGE" and obj.data.name in meshes:
                face = face_data.owner_face(obj)
                if face is not None:
                    faces.add(face)
    for face in faces:
        request_sync(face)
        if scene.tsplinemm.show_influence and face.tsplinemm.cage.mode == "EDIT":
            _influence_follows_selection(face)


_influence_shown = {}  # face name -> the selection its influence colours show


def _influence_follows_selection(face):
    """Recolours the surface by the selected control points' weights when the selection changed."""
    try:
        entry, cage = face_data.check_face(face)
        selected = face_actions.selected_control_points(cage)
    except (FaceError, native.NativeUnavailable):
        return  # the sync reports what is wrong with the face
    key = selected.tobytes()
    if _influence_shown.get(face.name) != key and len(selected) == entry.n:
        _influence_shown[face.name] = key
        with face_data.suspended():
            face_actions.show_influence(face, entry, selected)


@persistent
def on_frame_change(scene, depsgraph=None):
    """Keyframed or driven coefficients: fcurves set values without update callbacks. Every shape
    key follows at once, except during playback in the UI (they catch up when it stops)."""
    if face_data.is_suspended():
        return
    full = bpy.app.background or not _animation_playing()
    for obj in scene.objects:
        if obj.tsplinemm.role == "FACE" and obj.animation_data is not None:
            request_sync(obj, full=full)


@persistent
def on_save_or_render(*_args):
    """Nothing half-updated is saved or rendered."""
    if _pending or face_sync.any_keys_pending():
        flush_keys()


def check_faces_after_load():
    """After a file load: a face whose model file is missing (or does not fit) keeps its mesh as
    saved; say so once, in the console and in the panel."""
    for obj in bpy.data.objects:
        if obj.tsplinemm.role != "FACE":
            continue
        try:
            adopt_key_names(obj)
        except native.NativeUnavailable:
            pass
        try:
            face_data.check_face(obj)
        except (FaceError, native.NativeUnavailable) as e:
            face_sync.set_live_error(obj.name, f"{e}. The surface, its shape keys and groups stay as saved and "
                                               "usable; set the face's Model to a valid .tsmm to edit it again")
            print(f"T-spline Face '{obj.name}': {face_sync.live_error(obj)}")


def _resync_derived_keys():
    """After undo/redo/load in the UI: re-derive keys a snapshot may hold half-updated."""
    for obj in bpy.data.objects:
        if obj.tsplinemm.role == "FACE" and shape_keys.has_derived(obj) and obj.tsplinemm.shape_keys_live:
            face_sync.mark_keys_pending(obj.name)
    if face_sync.any_keys_pending():
        _schedule_keys()


@persistent
def on_reload(*_args):
    """Undo, redo and file loads replace the data: runtime states start afresh."""
    face_sync.reset_runtime()
    _pending.clear()
    _influence_shown.clear()
    if not bpy.app.background:
        _resync_derived_keys()
    for obj in bpy.data.objects:  # an undo step in Edit Mode restores the cage, not the surface
        cage = obj.tsplinemm.cage if obj.tsplinemm.role == "FACE" else None
        if cage is not None and cage.mode == "EDIT":
            request_sync(obj)


@persistent
def on_load(*_args):
    on_reload()
    check_faces_after_load()


HANDLERS = (
    (bpy.app.handlers.depsgraph_update_post, on_depsgraph_update),
    (bpy.app.handlers.frame_change_post, on_frame_change),
    (bpy.app.handlers.undo_post, on_reload),
    (bpy.app.handlers.redo_post, on_reload),
    (bpy.app.handlers.load_post, on_load),
    (bpy.app.handlers.save_pre, on_save_or_render),
    (bpy.app.handlers.render_init, on_save_or_render),
)


def register():
    for handlers, fn in HANDLERS:
        if fn not in handlers:
            handlers.append(fn)
    try:
        check_faces_after_load()  # enabled with faces in the scene
    except AttributeError:  # bpy.data is restricted while Blender starts up (load_post follows)
        pass


def unregister():
    global _timer_registered, _keys_timer_registered
    try:
        flush_keys()  # leave no face half-updated behind
    except Exception as e:  # never block disabling the add-on
        print(f"T-spline Face: {e}")
    for handlers, fn in HANDLERS:
        # Compare by name too: a reloaded module's function is a different object.
        for h in list(handlers):
            if h is fn or (getattr(h, "__module__", None) == fn.__module__ and h.__name__ == fn.__name__):
                handlers.remove(h)
    for timer in (_on_timer, _on_keys_timer):
        if bpy.app.timers.is_registered(timer):
            bpy.app.timers.unregister(timer)
    _timer_registered = _keys_timer_registered = False
    face_sync.reset_runtime()
    _pending.clear()
