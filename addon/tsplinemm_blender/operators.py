"""Operators (tsplinemm.*). Every operator works non-interactively through execute(); Fit Scan and
Fit Sequence are modal (worker thread, progress bar, Esc) only when invoked from the UI."""
import functools
import math
import time

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty, StringProperty
from bpy_extras import view3d_utils
from bpy_extras.io_utils import ExportHelper, ImportHelper
from mathutils import Matrix, Vector

from . import (capture, engine_export, face_actions, face_data, face_sync, fitting, head, landmarks, mesh_data,
               key_transfer, model_cache, native, sequence_fit, texture_bake)
from .constants import SHAPE_UNIT_LABELS, SHAPE_UNITS
from .model_cache import FaceError


def _reports_errors(method):
    """An operator method whose FaceError (or a native module that cannot load) becomes the
    operator's one-line error report and CANCELLED, with nothing changed."""
    @functools.wraps(method)
    def run(self, context):  # (self, context) exactly: Blender checks an operator method's arity
        try:
            return method(self, context)
        except (FaceError, native.NativeUnavailable) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
    return run


def _object_mode(cls, context):
    if context.mode != "OBJECT":
        cls.poll_message_set("Switch to Object Mode first")
        return False
    return True


def _face_poll(cls, context):
    if not _object_mode(cls, context):
        return False
    if face_data.active_face(context) is None:
        cls.poll_message_set("Make a T-spline face (its surface or cage) active or selected")
        return False
    return True


def _landmarks_poll(cls, context):
    if not _face_poll(cls, context):
        return False
    if not landmarks.landmark_objects(face_data.active_face(context)):
        cls.poll_message_set("Place landmarks first")
        return False
    return True


class _OnFace:
    """An operator on the active face (Object Mode)."""

    @classmethod
    def poll(cls, context):
        return _face_poll(cls, context)


def _remembered_scan(context, face):
    """The scan the face was last placed on, given landmarks on or fitted to, if still in the scene."""
    pg = face.tsplinemm
    for scan in (pg.scan, pg.landmark_scan):
        if scan is not None and scan.type == "MESH" and context.scene.objects.get(scan.name) == scan:
            return scan
    return None


def _scan_poll(cls, context):
    """A face and a scan: a selected mesh that is not part of a face, or the face's remembered one."""
    if not _face_poll(cls, context):
        return False
    try:
        _find_scan(context, face_data.active_face(context))
    except FaceError as e:
        cls.poll_message_set(str(e)[0].upper() + str(e)[1:])
        return False
    return True


def _find_scan(context, face, name=""):
    """The scan: the named object, else the active/selected mesh that is not part of a face, else
    the scan the face remembers (so the step after Place Landmarks needs no reselecting)."""
    if name:
        scan = bpy.data.objects.get(name)
        if scan is None:
            raise FaceError(f"no object named '{name}'")
        if face_data.is_face_part(scan):
            raise FaceError(f"'{name}' is part of a T-spline face, not a scan")
        return scan
    selected = [o for o in (context.selected_objects or []) if not face_data.is_face_part(o)]
    meshes = [o for o in selected if o.type == "MESH"]
    if not meshes and face is not None and _remembered_scan(context, face) is not None:
        return _remembered_scan(context, face)
    if not meshes:
        if selected:
            raise FaceError(f"the selected object '{selected[0].name}' is a {selected[0].type.lower()}, "
                            "not a mesh: select the scan mesh together with the face")
        raise FaceError("no scan selected: select the scan mesh together with the face (Shift-click it)")
    active = context.active_object
    if active in meshes:
        return active
    if len(meshes) > 1:
        raise FaceError("several meshes are selected (" + ", ".join(o.name for o in meshes[:4]) +
                        "): select only the scan and the face")
    return meshes[0]


class TSPLINEMM_OT_load_native(bpy.types.Operator):
    """Try again to load the compiled core (after fixing the path in the preferences)"""
    bl_idname = "tsplinemm.load_native"
    bl_label = "Retry Loading"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return True

    def execute(self, context):
        if native.load(retry=True) is None:
            self.report({"ERROR"}, native.error())
            return {"CANCELLED"}
        self.report({"INFO"}, f"Loaded {native.source()}")
        return {"FINISHED"}


class TSPLINEMM_OT_add_face(bpy.types.Operator):
    """Add a T-spline face (surface and control cage). With a scan selected it is placed over the
    scan at its size, so it is seen at once; else at the 3D cursor at real size"""
    bl_idname = "tsplinemm.add_face"
    bl_label = "Add T-spline Face"
    bl_options = {"REGISTER", "UNDO"}

    model_path: StringProperty(name="Model", subtype="FILE_PATH",
                               description="Model file (empty: the add-on's default model)")
    on_scan: BoolProperty(name="Place on the Selected Scan", default=True,
                          description="Put the face over the selected scan at its size (a quick landmark-free "
                                      "alignment); off: at the 3D cursor with the scale below")
    scale: FloatProperty(name="Scale", default=0.01, min=1e-6, soft_max=10.0,
                         description="Object scale at the 3D cursor (the model is in centimetres; 0.01 = real "
                                     "size in metres)")
    z_up: BoolProperty(name="Z Up", default=True,
                       description="At the 3D cursor: rotate the model (Y up, looking +Z) to Blender's Z up, "
                                   "looking -Y")
    whole_head: BoolProperty(name="Whole Head", default=True,
                             description="Add the rest of the head around the face (eyes, teeth, gums and tongue, "
                                         "mouth, lashes, head and neck) with UVs and materials, following the face "
                                         "and its keys; off: the face mask alone")

    @classmethod
    def poll(cls, context):
        return _object_mode(cls, context)

    @_reports_errors
    def execute(self, context):
        if not native.available():
            self.report({"ERROR"}, native.error())
            return {"CANCELLED"}
        scans = [o for o in context.selected_objects if o.type == "MESH" and not face_data.is_face_part(o)]
        scan = (context.active_object if context.active_object in scans else scans[0]) \
            if self.on_scan and scans else None
        placed = ""
        entry = model_cache.get_model(model_cache.resolve_model_path(self.model_path))
        if scan is not None:
            matrix, placed = face_actions.placement_on_scan(entry, scan, context.evaluated_depsgraph_get())
        else:
            matrix = Matrix.Translation(context.scene.cursor.location)
            if self.z_up:
                matrix = matrix @ Matrix.Rotation(math.pi / 2, 4, "X")
            matrix = matrix @ Matrix.Scale(self.scale, 4)
        face = face_actions.create_face(context, self.model_path, matrix, whole_head=self.whole_head)
        for obj in context.selected_objects:
            obj.select_set(obj == scan)  # the scan stays selected for the next step
        face.select_set(True)
        context.view_layer.objects.active = face
        if scan is not None:
            face.tsplinemm.scan = scan
        self.report({"INFO"}, f"Added '{face.name}'" + (f" on '{scan.name}' ({placed})" if scan else "") +
                    f": {face.tsplinemm.model_summary}")
        return {"FINISHED"}


class TSPLINEMM_OT_update_surface(bpy.types.Operator):
    """Write the surface and its shape keys again from the cage and the sliders (in Object Mode or
    while the cage is in Edit Mode): what to press when the panel says they are out of step"""
    bl_idname = "tsplinemm.update_surface"
    bl_label = "Update Surface"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if context.mode not in {"OBJECT", "EDIT_MESH"}:
            cls.poll_message_set("Switch to Object Mode or to Edit Mode on the cage")
            return False
        if face_data.active_face(context) is None:
            cls.poll_message_set("Make a T-spline face (its surface or cage) active or selected")
            return False
        return True

    def execute(self, context):
        face = face_data.active_face(context)
        try:
            face_sync.sync(face, force=True)
        except (FaceError, native.NativeUnavailable) as e:
            face_sync.set_live_error(face.name, f"{face_sync.OUT_OF_STEP}: {e}")
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"'{face.name}' follows its cage")
        return {"FINISHED"}


class TSPLINEMM_OT_show_influence(bpy.types.Operator):
    """Colour the surface by how much it follows the selected cage points (blue: not at all, red: the
    most), so you see what a point controls before you move it"""
    bl_idname = "tsplinemm.show_influence"
    bl_label = "Show Influence"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        if context.mode != "EDIT_MESH" or obj is None or obj.tsplinemm.role != "CAGE":
            cls.poll_message_set("Select control points of a cage in Edit Mode first")
            return False
        return True

    @_reports_errors
    def execute(self, context):
        cage = context.active_object
        face = face_data.owner_face(cage)
        entry, _ = face_data.check_face(face)
        selected = face_actions.selected_control_points(cage)
        if len(selected) != entry.n or not selected.any():
            raise FaceError("select one or more control points of the cage first")
        moved = face_actions.show_influence(face, entry, selected)
        space = context.space_data
        if space is not None and space.type == "VIEW_3D" and space.shading.type == "SOLID":
            space.shading.color_type = "VERTEX"  # Viewport Shading > Attribute
        self.report({"INFO"}, f"{int(selected.sum())} control points move {moved} surface vertices")
        return {"FINISHED"}


def _unit_items():
    return [("ALL", "All Shape Units", "Every control point that moves the surface")] + [
        (unit, f"{unit}: {SHAPE_UNIT_LABELS[unit].capitalize()}",
         f"Only the control points of shape unit {unit} ({SHAPE_UNIT_LABELS[unit]}): the rest hidden, "
         "so the points you grab are the ones that shape that region") for unit in SHAPE_UNITS]


class TSPLINEMM_OT_show_cage_unit(bpy.types.Operator):
    """Show the cage of one shape unit only (the T-mesh's points and edges of that region), or all of
    it again; in Edit Mode the hidden points cannot be selected or moved"""
    bl_idname = "tsplinemm.show_cage_unit"
    bl_label = "Show Cage Unit"
    bl_options = {"REGISTER", "UNDO"}

    unit: EnumProperty(name="Shape Unit", items=_unit_items())

    @classmethod
    def poll(cls, context):
        face = face_data.active_face(context)
        if face is None or face.tsplinemm.cage is None:
            cls.poll_message_set("Make a T-spline face or its cage active first")
            return False
        if context.mode not in {"OBJECT", "EDIT_MESH"} or (
                context.mode == "EDIT_MESH" and context.active_object != face.tsplinemm.cage):
            cls.poll_message_set("Use it in Object Mode, or in Edit Mode on the cage")
            return False
        return True

    @_reports_errors
    def execute(self, context):
        face = face_data.active_face(context)
        entry, _ = face_data.check_face(face)
        count = face_actions.show_cage_unit(face, entry, self.unit)
        self.report({"INFO"}, f"'{face.tsplinemm.cage.name}': {count} control points shown")
        return {"FINISHED"}


class TSPLINEMM_OT_pull_surface(bpy.types.Operator):
    """Grab a point on the face's surface and move it: the control points move by the least change
    that takes it there (only those that shape it), and the cage follows. Click to confirm, Esc or
    right-click to cancel"""
    bl_idname = "tsplinemm.pull_surface"
    bl_label = "Pull Surface Point"
    bl_options = {"REGISTER", "UNDO"}

    vertex: IntProperty(name="Surface Vertex", default=-1, min=-1,
                        description="Template vertex to move (-1: the one under the mouse)")
    offset: FloatVectorProperty(name="Offset", size=3, subtype="TRANSLATION",
                                description="Move of the vertex in the face's own frame (model units)")

    @classmethod
    def poll(cls, context):
        return _face_poll(cls, context)

    def _pull(self, face, entry, cage, start):
        if not 0 <= self.vertex < entry.vertex_count:
            raise FaceError(f"surface vertex {self.vertex} is not one of the face's {entry.vertex_count}")
        indices, moves = entry.pull(self.vertex, np.asarray(self.offset, np.float64))
        points = start.copy()
        points[indices] += moves
        mesh_data.set_coords(cage.data, points)
        face_sync.sync(face, full_keys=bpy.app.background)
        return len(indices)

    @_reports_errors
    def execute(self, context):
        face = face_data.active_face(context)
        entry, cage = face_data.check_face(face)
        moved = self._pull(face, entry, cage, mesh_data.coords(cage.data))
        self.report({"INFO"}, f"surface vertex {self.vertex} moved by {moved} control points")
        return {"FINISHED"}

    def invoke(self, context, event):
        area = context.area
        if bpy.app.background or area is None or area.type != "VIEW_3D":
            return self.execute(context)
        face = face_data.active_face(context)
        try:
            self._entry, self._cage = face_data.check_face(face)
        except (FaceError, native.NativeUnavailable) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        # The 3D View's main region (the button may sit in its sidebar): events come in window
        # coordinates and are taken into that region.
        self._region = next(r for r in area.regions if r.type == "WINDOW")
        self._view = area.spaces.active.region_3d
        self._face_name = face.name
        self._start = mesh_data.coords(self._cage.data)
        self._anchor = None
        self.vertex = -1
        context.window_manager.modal_handler_add(self)
        area.header_text_set("Pull Surface Point: click a point of the face, move the mouse, click to confirm; "
                             "Esc cancels")
        if context.region is not None and context.region.type == "WINDOW":
            self._grab(face, event)
        return {"RUNNING_MODAL"}

    def _mouse(self, event):
        return (event.mouse_x - self._region.x, event.mouse_y - self._region.y)

    def _grab(self, face, event):
        """The surface vertex under the mouse (the nearest corner of the polygon hit), or None."""
        origin = view3d_utils.region_2d_to_origin_3d(self._region, self._view, self._mouse(event))
        direction = view3d_utils.region_2d_to_vector_3d(self._region, self._view, self._mouse(event))
        shown = face.evaluated_get(bpy.context.evaluated_depsgraph_get())  # with its shape keys mixed
        inverse = shown.matrix_world.inverted()
        hit, location, _normal, polygon = shown.ray_cast(inverse @ origin, inverse.to_3x3() @ direction)
        if hit:
            vertices = shown.data.vertices
            corners = list(shown.data.polygons[polygon].vertices)  # one polygon's 3-4 corners
            self.vertex = min(corners, key=lambda i: (vertices[i].co - location).length)
            self._anchor = shown.matrix_world @ vertices[self.vertex].co
        return hit

    def _end(self, context, face, cancel):
        if cancel:
            mesh_data.set_coords(self._cage.data, self._start)
        face_sync.sync(face)
        context.area.header_text_set(None)
        return {"CANCELLED"} if cancel else {"FINISHED"}

    def modal(self, context, event):
        face = bpy.data.objects.get(self._face_name)
        if face is None:
            return {"CANCELLED"}
        if event.type in {"ESC", "RIGHTMOUSE"} and event.value == "PRESS":
            return self._end(context, face, cancel=True)
        if event.type == "LEFTMOUSE" and event.value == "PRESS":
            if self._anchor is None:
                self._grab(face, event)
                return {"RUNNING_MODAL"}
            return self._end(context, face, cancel=False)
        if event.type == "RET" and event.value == "PRESS":
            return self._end(context, face, cancel=self._anchor is None)
        if event.type == "MOUSEMOVE" and self._anchor is not None:
            target = view3d_utils.region_2d_to_location_3d(self._region, self._view, self._mouse(event), self._anchor)
            self.offset = face.matrix_world.inverted().to_3x3() @ (target - self._anchor)
            try:
                self._pull(face, self._entry, self._cage, self._start)
            except FaceError as e:
                self.report({"ERROR"}, str(e))
                return self._end(context, face, cancel=True)
            return {"RUNNING_MODAL"}
        return {"PASS_THROUGH"} if event.type in {"MIDDLEMOUSE", "WHEELUPMOUSE", "WHEELDOWNMOUSE"} \
            else {"RUNNING_MODAL"}


class TSPLINEMM_OT_reset_coefficients(bpy.types.Operator):
    """Set identity and/or expression coefficients to zero (cage details are kept)"""
    bl_idname = "tsplinemm.reset_coefficients"
    bl_label = "Reset Coefficients"
    bl_options = {"REGISTER", "UNDO"}

    which: EnumProperty(name="Which", default="ALL",
                        items=[("ALL", "All", ""), ("IDENTITY", "Identity", ""), ("EXPRESSION", "Expression", "")])

    @classmethod
    def poll(cls, context):
        return _face_poll(cls, context)

    @_reports_errors
    def execute(self, context):
        face = face_data.active_face(context)
        pg = face.tsplinemm
        face_data.check_face(face)
        face_actions.set_coefficients(
            face,
            np.zeros((len(pg.identity), 9)) if self.which in {"ALL", "IDENTITY"} else None,
            np.zeros((len(pg.expression), 9)) if self.which in {"ALL", "EXPRESSION"} else None)
        return {"FINISHED"}


class _FitRun:
    """A native fit on a worker: _prepare(context) makes its fitting.FitJob, _finish(context, job)
    applies it. execute() runs it synchronously; invoke() from the UI runs it modal (progress in
    the status bar, Esc cancels and leaves the scene unchanged)."""

    # -- non-interactive ------------------------------------------------------------------

    @_reports_errors
    def execute(self, context):
        job = self._prepare(context)
        wm = context.window_manager
        wm.progress_begin(0, 100)
        job.on_progress = lambda stage, fraction: wm.progress_update(int(100 * fraction))
        try:
            job.run()
        finally:
            wm.progress_end()
        return self._finish(context, job)

    # -- interactive ----------------------------------------------------------------------

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        return self._start_modal(context)

    @_reports_errors
    def _start_modal(self, context):
        self._job = self._prepare(context)
        wm = context.window_manager
        self._job.start()
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        self._status(context, "starting")
        return {"RUNNING_MODAL"}

    def _status(self, context, stage):
        text = f"T-spline fit: {stage} ({100 * self._job.fraction:.0f} %)  Esc: cancel"
        if context.workspace is not None:
            context.workspace.status_text_set(text)
        if context.area is not None:
            context.area.header_text_set(text)

    def _end_modal(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        if context.area is not None:
            context.area.header_text_set(None)

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel()
            self._status(context, "cancelling")
            return {"RUNNING_MODAL"}
        if event.type == "TIMER":
            context.window_manager.progress_update(int(100 * job.fraction))
            if job.done():
                self._end_modal(context)
                return self._finish(context, job)
            self._status(context, "cancelling" if job.cancel_requested else job.stage)
            return {"RUNNING_MODAL"}
        if event.type in {"MIDDLEMOUSE", "WHEELUPMOUSE", "WHEELDOWNMOUSE", "TRACKPADPAN", "TRACKPADZOOM"}:
            return {"PASS_THROUGH"}
        return {"RUNNING_MODAL"}


class TSPLINEMM_OT_fit_scan(_FitRun, bpy.types.Operator):
    """Fit the active T-spline face to the selected scan mesh (the scan is not modified)"""
    bl_idname = "tsplinemm.fit_scan"
    bl_label = "Fit Scan"
    bl_options = {"REGISTER", "UNDO"}

    method: EnumProperty(name="Method", items=fitting.METHODS, default="tsmm-ref")
    identity_only: BoolProperty(name="Neutral Scan", default=False,
                                description="Fit identity only (the scan has no expression)")
    mirror_missing: BoolProperty(name="Complete From Other Side", default=True,
                                 description="Where the scan misses part of the face, follow the other "
                                             "side mirrored (off: strongly asymmetric faces)")
    use_landmarks: BoolProperty(name="Use Landmarks", default=True,
                                description="Start from the face's landmark empties when there are any")
    up: FloatVectorProperty(name="Scan Up", size=3, default=(0.0, 0.0, 1.0), subtype="DIRECTION",
                            description="World direction of the scan's up (used without landmarks)")
    forward: FloatVectorProperty(name="Scan Forward", size=3, default=(0.0, -1.0, 0.0), subtype="DIRECTION",
                                 description="World direction the scanned face looks at (used without landmarks)")
    heat_map: BoolProperty(name="Error Heat Map", default=True,
                           description="Store the per-vertex distance to the scan as a colour attribute")
    heat_max: FloatProperty(name="Heat Map Red At", default=0.0, min=0.0,
                            description="Distance shown red, in scan units (0: 95th percentile)")
    scan: StringProperty(name="Scan", default="", options={"SKIP_SAVE"},
                         description="Name of the scan object (empty: the selected mesh)")

    @classmethod
    def poll(cls, context):
        return _scan_poll(cls, context)

    @classmethod
    def description(cls, context, properties):
        return fitting.METHOD_TOOLTIPS.get(properties.method, cls.__doc__)

    # -- shared ---------------------------------------------------------------------------

    def _prepare(self, context):
        face = face_data.active_face(context)
        entry, cage = face_data.check_face(face)
        scan = _find_scan(context, face, self.scan)
        vertices, tris = fitting.scan_arrays(scan, context.evaluated_depsgraph_get())
        indices, positions = landmarks.landmark_arrays(face) if self.use_landmarks else (None, None)
        kwargs = fitting.fit_arguments(vertices, tris, self.method, self.up, self.forward,
                                       identity_only=self.identity_only, mirror_missing=self.mirror_missing,
                                       landmark_indices=indices, landmark_positions=positions)
        self._face_name, self._scan_name = face.name, scan.name
        self._started = time.perf_counter()
        return fitting.FitJob(entry.fitter, **kwargs)

    def _finish(self, context, job):
        face = bpy.data.objects.get(self._face_name)
        if job.cancelled:
            self.report({"WARNING"}, "Fit cancelled: the face is unchanged")
            return {"CANCELLED"}
        if job.error:
            self.report({"ERROR"}, f"Fit failed: {job.error}")
            return {"CANCELLED"}
        if face is None:
            self.report({"ERROR"}, "the face was deleted during the fit")
            return {"CANCELLED"}
        try:
            entry, cage = face_data.check_face(face)
            snap = face_actions.snapshot(face)
        except FaceError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        try:
            face_actions.apply_fit(face, entry, cage, job.result, self.heat_map, self.heat_max)
        except Exception as e:  # leave the face exactly as it was
            face_actions.restore(face, snap)
            self.report({"ERROR"}, f"could not apply the fit: {e}")
            return {"CANCELLED"}
        pg = face.tsplinemm
        scan = bpy.data.objects.get(self._scan_name)
        pg.scan = scan
        pg.fit_summary, pg.fit_converged = fitting.fit_summary(
            self.method, self._scan_name, job.result, entry, context.scene.unit_settings,
            time.perf_counter() - self._started)
        landmarks.restore_snap(context.scene)
        for obj in context.selected_objects:  # the scan and the face stay selected, the face active
            obj.select_set(False)
        for obj in (scan, face):
            if obj is not None and obj.visible_get():
                obj.select_set(True)
        context.view_layer.objects.active = face
        if not pg.fit_converged:
            self.report({"WARNING"}, "Fitted, but " + fitting.DOUBTFUL_FIT + ": " + pg.fit_summary)
        else:
            self.report({"INFO"}, "Fitted: " + pg.fit_summary)
        return {"FINISHED"}


class TSPLINEMM_OT_fit_sequence(_FitRun, bpy.types.Operator):
    """Fit the face to the frames of one person (a folder of scans, or a fit-sequence list file;
    landmark files beside them): one identity for all, and the face's shape keys keyed once per
    frame with the frames' expressions"""
    bl_idname = "tsplinemm.fit_sequence"
    bl_label = "Fit Sequence"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="Frames", subtype="FILE_PATH", default="",
                             description="A folder of scans (.obj, .ply, .stl by name, <name>_landmarks.txt beside "
                                         "each), or a list file of them ('SCAN [LANDMARKS]' per line; 'cut': a new shot)")
    filter_glob: StringProperty(default="*.txt;*.obj;*.ply;*.stl", options={"HIDDEN"})
    method: EnumProperty(name="Method", items=fitting.METHODS, default="tsmm-ref")
    smooth: FloatProperty(name="Smoothing", default=0.1, min=0.0, max=100.0,
                          description="Weight on the frame-to-frame change of the expressions (0: none)")
    head_motion: BoolProperty(name="Head Motion", default=True,
                              description="Keyframe the face's location, rotation and scale on every frame from "
                                          "its pose in that frame's scan, so the head moves as it did; off: the "
                                          "face stays in the first frame's pose and only the expressions play")

    @classmethod
    def poll(cls, context):
        return _face_poll(cls, context)

    def invoke(self, context, event):
        if not self.filepath and not bpy.app.background and context.window is not None:
            self._browsing = True
            context.window_manager.fileselect_add(self)
            return {"RUNNING_MODAL"}
        return super().invoke(context, event)

    def execute(self, context):
        if getattr(self, "_browsing", False):  # a path chosen in the file browser: run it modal
            self._browsing = False
            return self._start_modal(context)
        return super().execute(context)

    def _prepare(self, context):
        face = face_data.active_face(context)
        entry, _ = face_data.check_face(face)
        frames, cuts = sequence_fit.read_frames(bpy.path.abspath(self.filepath))
        self._face_name = face.name
        self._started = time.perf_counter()
        return fitting.FitJob(entry.fitter, call=sequence_fit.run_fit_sequence,
                              **sequence_fit.fit_arguments(frames, cuts, self.method, self.smooth))

    def _finish(self, context, job):
        face = bpy.data.objects.get(self._face_name)
        if job.cancelled:
            self.report({"WARNING"}, "Fit cancelled: the scene is unchanged")
            return {"CANCELLED"}
        if job.error or face is None:
            self.report({"ERROR"}, f"Fit failed: {job.error}" if job.error else "the face was deleted during the fit")
            return {"CANCELLED"}
        try:
            played = sequence_fit.apply(face, job.result, context.scene, self.head_motion)
            entry, _ = face_data.check_face(face)
        except FaceError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        pg = face.tsplinemm
        pg.fit_summary, pg.fit_converged = sequence_fit.summary(self.method, self.filepath, job.result, entry,
                                                                context.scene.unit_settings,
                                                                time.perf_counter() - self._started)
        self.report({"INFO"} if pg.fit_converged else {"WARNING"},
                    f"Fitted: {pg.fit_summary}; {len(played['keys'])} keys keyed on frames "
                    f"{played['first_frame']:g}-{played['last_frame']:g}")
        return {"FINISHED"}


class TSPLINEMM_OT_export_shape_keys(bpy.types.Operator):
    """Shape keys on the face's surface: Basis = fitted neutral identity, Scan = the fitted face, one
    key per expression (ARKit's names by default, the face's Key Names) applied to the identity; they
    follow later edits"""
    bl_idname = "tsplinemm.export_shape_keys"
    bl_label = "Export Shape Keys"
    bl_options = {"REGISTER", "UNDO"}

    parts: BoolProperty(name="Identity / Expression Parts", default=False,
                        description="Also write Mean, Identity and Expression keys: Identity and Expression "
                                    "are relative to Mean, so they hold exactly the identity-only and the "
                                    "expression-only part of the face")
    keep_scan_shape: BoolProperty(name="Show the Scan Shape", default=True,
                                  description="Set the Scan key to 1 so the face still looks as fitted (0: the "
                                              "neutral Basis, ready for ARKit weights)")
    overwrite_edited: BoolProperty(name="Overwrite Edited Keys", default=False,
                                   description="Re-derive keys that were edited by hand (their edits are lost)")

    @classmethod
    def poll(cls, context):
        return _face_poll(cls, context)

    @_reports_errors
    def execute(self, context):
        face = face_data.active_face(context)
        count = face_actions.export_shape_keys(face, self.parts, self.overwrite_edited,
                                             1.0 if self.keep_scan_shape else 0.0)
        total = len(face.data.shape_keys.key_blocks)
        self.report({"INFO"}, f"'{face.name}': {count} derived shape keys" +
                    (f" ({total - count} of your own kept)" if total > count else ""))
        return {"FINISHED"}


class TSPLINEMM_OT_remove_shape_keys(bpy.types.Operator):
    """Remove the shape keys the add-on derived on the surface (keys of your own and edited keys stay)"""
    bl_idname = "tsplinemm.remove_shape_keys"
    bl_label = "Remove Derived Shape Keys"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not _face_poll(cls, context):
            return False
        if not len(face_data.active_face(context).tsplinemm.managed_keys):
            cls.poll_message_set("The face has no derived shape keys")
            return False
        return True

    @_reports_errors
    def execute(self, context):
        face = face_data.active_face(context)
        removed = face_actions.remove_shape_keys(face)
        self.report({"INFO"}, f"'{face.name}': removed {removed} shape keys")
        return {"FINISHED"}


class TSPLINEMM_OT_export_for_engines(_OnFace, bpy.types.Operator, ExportHelper):
    """Write the face and its whole head for a game engine or another tool: glTF 2.0 binary (.glb)
    or FBX, with UVs, the parts' materials and exactly the expression keys (ARKit's 52 by default) as
    morph targets on the neutral identity. A face without keys gets them first; nothing else changes"""
    bl_idname = "tsplinemm.export_for_engines"
    bl_label = "Export for Engines"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".glb"
    filter_glob: StringProperty(default="*.glb;*.fbx", options={"HIDDEN"})
    file_format: EnumProperty(
        name="Format", default="GLB",
        items=[("GLB", "glTF Binary (.glb)", "glTF 2.0 in one file: Unity, Unreal, Godot, three.js, "
                                             "Babylon; key names in the mesh's extras.targetNames"),
               ("FBX", "FBX (.fbx)", "Autodesk FBX: Unreal, Unity, Maya, MotionBuilder; modifiers not applied")])
    animation: BoolProperty(name="Keyframes", default=False,
                            description="Also write the face's key animation (e.g. an imported capture); off: "
                                        "the keys at 0, the neutral identity")
    key_normals: BoolProperty(name="Key Normals", default=False,
                              description="glTF: also write each key's normals (morph normals), for engines that "
                                          "shade keys with them instead of recomputing normals; about 4x the export "
                                          "time and 2x the file")

    def check(self, context):
        wanted = engine_export.FORMATS[self.file_format]
        self.filename_ext = wanted
        return ExportHelper.check(self, context)

    @_reports_errors
    def execute(self, context):
        face = face_data.active_face(context)
        start = time.perf_counter()
        objects, counts = engine_export.export_for_engines(face, self.filepath, self.file_format, self.animation,
                                                           self.key_normals)
        self.report({"INFO"}, f"'{face.name}': {objects} object(s), {max(counts, default=0)} keys, written to "
                              f"{bpy.path.basename(self.filepath)} in {time.perf_counter() - start:.1f} s")
        return {"FINISHED"}


class TSPLINEMM_OT_bake_scan_colours(bpy.types.Operator):
    """Bake the scan's colour (its colour attribute, or the image texture on its material) onto the
    face's UV layout: an image on the face's skin material. Fit the face to the scan first"""
    bl_idname = "tsplinemm.bake_scan_colours"
    bl_label = "Bake Scan Colours"
    bl_options = {"REGISTER", "UNDO"}

    size: IntProperty(name="Size", default=2048, min=16, max=16384,
                      description="Texels per side of the square image (2048: 2K, what most engines expect)")
    mirror: BoolProperty(name="Mirror", default=True,
                         description="Where the scan misses one side of the face, take its colour at the mirror "
                                     "point on the other side where it was seen (else only a smooth fill)")
    scan_name: StringProperty(name="Scan", default="", description="The scan object (empty: the selected one, "
                                                                   "else the scan the face was fitted to)")

    @classmethod
    def poll(cls, context):
        return _scan_poll(cls, context)

    def _start(self, context):
        self.face = face_data.active_face(context)
        scan = _find_scan(context, self.face, self.scan_name)
        kwargs = texture_bake.prepare(self.face, scan, context.evaluated_depsgraph_get(), self.size, self.mirror)
        return texture_bake.BakeJob(kwargs).start()

    def _finish(self, job):
        if job.error:
            self.report({"ERROR"}, job.error)
            return {"CANCELLED"}
        image_rgb, report = job.result
        texture_bake.apply(self.face, image_rgb, report)
        covered = report["sampled_texels"] / max(report["region_texels"], 1)
        mirrored = report["mirrored_texels"] / max(report["region_texels"], 1)
        self.report({"INFO"}, f"'{self.face.name}': {self.size} x {self.size} texture, {100 * covered:.0f} % of the "
                              f"face from the scan, {100 * mirrored:.0f} % mirrored (the rest filled), "
                              f"{report['ms'] / 1000:.1f} s")
        return {"FINISHED"}

    def execute(self, context):
        try:
            job = self._start(context)
        except (FaceError, native.NativeUnavailable, ValueError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return self._finish(job.wait())

    def invoke(self, context, event):
        try:
            self.job = self._start(context)
        except (FaceError, native.NativeUnavailable, ValueError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        wm = context.window_manager
        self.timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 100)
        self.ticks = 0
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _stop(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self.timer)
        wm.progress_end()

    def modal(self, context, event):
        if event.type == "ESC":
            self._stop(context)
            self.report({"WARNING"}, "bake cancelled: nothing changed")
            return {"CANCELLED"}  # the worker's result is dropped
        if event.type == "TIMER":
            self.ticks += 1
            context.window_manager.progress_update(min(95, self.ticks * 4))  # ~2 s for a 2K bake
            if self.job.done():
                self._stop(context)
                return self._finish(self.job)
        return {"PASS_THROUGH"}


class TSPLINEMM_OT_transfer_shape_keys(bpy.types.Operator):
    """Give the selected mesh (the scan, a sculpt, your character's head in its own topology, placed
    over the fitted face) the face's expression keys: each vertex bound to the face's surface, the
    mouth and eyes kept apart, far vertices (hair, shoulders) still. Its vertices, UVs and Basis stay
    as they are"""
    bl_idname = "tsplinemm.transfer_shape_keys"
    bl_label = "Transfer Shape Keys"
    bl_options = {"REGISTER", "UNDO"}

    follow: BoolProperty(name="Follow the Face's Keys", default=True,
                         description="Drive each key's value by the face's key of the same name, so sliders and "
                                     "capture playback on the face move the mesh too (the face gets its keys first)")
    target_name: StringProperty(name="Mesh", default="", description="The mesh to give the keys (empty: the "
                                                                    "selected mesh that is not part of the face)")

    @classmethod
    def poll(cls, context):
        return _scan_poll(cls, context)

    @_reports_errors
    def execute(self, context):
        face = face_data.active_face(context)
        target = _find_scan(context, face, self.target_name)
        count, report = key_transfer.transfer(face, target, self.follow)
        self.report({"INFO"}, f"'{target.name}': {count} keys from '{face.name}', "
                              f"{100 * report['bound_fraction']:.0f} % of its vertices follow the face")
        return {"FINISHED"}


class TSPLINEMM_OT_add_head(_OnFace, bpy.types.Operator):
    """Add the rest of the head around the face: eyes, teeth, gums and tongue, mouth, lashes, head and
    neck, in ICT-FaceKit's topology with its UVs and a material per part; it follows the face and its
    keys"""
    bl_idname = "tsplinemm.add_head"
    bl_label = "Add Whole Head"
    bl_options = {"REGISTER", "UNDO"}

    @_reports_errors
    def execute(self, context):
        face = face_data.active_face(context)
        obj = face_actions.add_head(face)
        self.report({"INFO"}, f"'{face.name}': head '{obj.name}' ({len(obj.data.vertices)} vertices)")
        return {"FINISHED"}


class TSPLINEMM_OT_remove_head(_OnFace, bpy.types.Operator):
    """Remove the head around the face (the face mask stays)"""
    bl_idname = "tsplinemm.remove_head"
    bl_label = "Remove Whole Head"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not _face_poll(cls, context):
            return False
        if head.head_object(face_data.active_face(context)) is None:
            cls.poll_message_set("The face has no head")
            return False
        return True

    def execute(self, context):
        face_actions.remove_head(face_data.active_face(context))
        return {"FINISHED"}


class TSPLINEMM_OT_import_live_link(_OnFace, bpy.types.Operator, ImportHelper):
    """Play an ARKit capture (a Live Link Face CSV) back on the face's shape keys as keyframes at the
    scene's frame rate; columns the face has no key for are reported"""
    bl_idname = "tsplinemm.import_live_link"
    bl_label = "Import ARKit Capture (Live Link Face CSV)"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".csv"
    filter_glob: StringProperty(default="*.csv", options={"HIDDEN"})
    capture_fps: FloatProperty(name="Capture Frame Rate", default=60.0, min=1.0, max=1000.0,
                               description="Frame rate of the capture's timecodes (the FF of HH:MM:SS:FF); "
                                           "Live Link Face records at 60")
    start_frame: IntProperty(name="Start Frame", default=-1, min=-1,
                             description="Scene frame of the capture's first row (-1: the current frame)")
    head_rotation: BoolProperty(name="Head Rotation", default=False,
                                description="Key the face object's rotation from HeadYaw / HeadPitch / HeadRoll")
    eye_rotation: BoolProperty(name="Eye Rotations", default=True,
                               description="Turn the eyes by the capture's eye yaw and pitch (the eyeLook* keys "
                                           "set to turn the eyeballs that far, the lids following; also kept as "
                                           "custom properties LeftEyeYaw, ...). Off: the eyeLook* columns")

    def execute(self, context):
        face = face_data.active_face(context)
        try:
            result = capture.import_live_link_csv(
                face, self.filepath, self.capture_fps, None if self.start_frame < 0 else self.start_frame,
                self.head_rotation, self.eye_rotation, context.scene)
        except capture.CaptureError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"'{face.name}': {result['frames']} frames onto {len(result['keys'])} shape keys, "
                              f"frames {result['first_frame']:g}-{result['last_frame']:g}")
        if result["eyes"] == "properties":
            self.report({"WARNING"}, "the model has no eyeballs: eye rotations kept as custom properties only")
        for what, names in (("no shape key on the face for", result["missing"]),
                            ("columns of no known meaning, not used:", result["unknown"])):
            if names:
                self.report({"WARNING"}, f"{what} " + ", ".join(names[:8]) + (" ..." if len(names) > 8 else ""))
        return {"FINISHED"}


def draw_import_menu(self, context):
    self.layout.operator(TSPLINEMM_OT_import_live_link.bl_idname, text="ARKit Capture (Live Link Face .csv)")


class TSPLINEMM_OT_place_landmarks(bpy.types.Operator):
    """Place iBUG-68 landmark empties on the selected scan for the fit: at the model's landmark points
    aligned to the scan and projected onto it from the front, so you only adjust them"""
    bl_idname = "tsplinemm.place_landmarks"
    bl_label = "Place Landmarks"
    bl_options = {"REGISTER", "UNDO"}

    landmark_set: EnumProperty(name="Landmarks", items=landmarks.SET_ITEMS, default="REQUIRED")
    symmetric: BoolProperty(name="Symmetric", default=False,
                            description="Mirror left/right partners across the scan's symmetry plane, now and "
                                        "while you move them")
    source: EnumProperty(name="Start From", default="AUTO", items=[
        ("AUTO", "Automatic", "The face's landmarks if the face sits on the scan, else the model aligned to the scan"),
        ("FACE", "Face", "The face's landmark points where the face is now"),
        ("ALIGN", "Align Model", "The model's mean face aligned to the scan (landmark-free alignment, fast)"),
        ("FIT", "Quick Fit", "A landmark-free shape-unit fit of the model to the scan (a few seconds; closer "
         "start, the face itself is not changed)")])
    only_missing: BoolProperty(name="Only Missing", default=False,
                               description="Keep the landmarks already placed; add the others of the set")
    up: FloatVectorProperty(name="Scan Up", size=3, default=(0.0, 0.0, 1.0), subtype="DIRECTION",
                            description="World direction of the scan's up (for the alignment)")
    forward: FloatVectorProperty(name="Scan Forward", size=3, default=(0.0, -1.0, 0.0), subtype="DIRECTION",
                                 description="World direction the scanned face looks at (for the alignment)")
    front_view: BoolProperty(name="Front View", default=True, options={"SKIP_SAVE"},
                             description="From the UI: turn the 3D View to look at the scanned face from the front")
    snap_to_scan: BoolProperty(name="Snap to the Scan", default=True, options={"SKIP_SAVE"},
                               description="From the UI: snap to faces while you move the empties")
    scan: StringProperty(name="Scan", default="", options={"SKIP_SAVE"},
                         description="Name of the scan object (empty: the selected mesh)")

    @classmethod
    def poll(cls, context):
        return _scan_poll(cls, context)

    def execute(self, context):
        face = face_data.active_face(context)
        try:
            entry, _cage = face_data.check_face(face)
            scan = _find_scan(context, face, self.scan)
            if scan.type != "MESH" or len(scan.data.vertices) == 0:
                raise FaceError(f"the scan '{scan.name}' is not a mesh with vertices")
            self._info = landmarks.place(context, face, entry, scan, landmarks.landmark_set(self.landmark_set),
                                         self.symmetric, self.source, tuple(self.up), tuple(self.forward),
                                         self.only_missing)
        except (FaceError, ValueError, native.NativeUnavailable) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        info = self._info
        text = (f"{info['placed']} landmarks on '{scan.name}' in '{info['collection']}' (from the {info['source']})"
                + (", symmetric" if self.symmetric else ""))
        if info["problem"]:
            self.report({"WARNING"}, text + f"; the fit needs more: {info['problem']}")
        else:
            self.report({"INFO"}, text)
        return {"FINISHED"}

    def invoke(self, context, event):
        result = self.execute(context)
        if "FINISHED" not in result or bpy.app.background:
            return result
        face = face_data.active_face(context)
        objs = landmarks.landmark_objects(face)
        for obj in context.selected_objects:
            obj.select_set(False)
        first = next((o for o in objs if o.tsplinemm.landmark_index == landmarks.required()[0]), objs[0] if objs else None)
        if first is not None and first.visible_get():
            first.select_set(True)
            context.view_layer.objects.active = first
        if self.front_view:
            _front_view(context, self._info)
        if self.snap_to_scan:
            landmarks.snap_to_scan(context.scene)
        self.report({"INFO"}, "Adjust the landmarks (G moves the selected one"
                    + (", snapping to the scan until you select something else" if self.snap_to_scan else "")
                    + "); Next Landmark selects the next; then Fit (the scan is remembered)")
        return result


def _front_view(context, info):
    areas = [context.area] if context.area is not None and context.area.type == "VIEW_3D" else \
        [a for a in (context.screen.areas if context.screen else []) if a.type == "VIEW_3D"]
    for area in areas[:1]:
        r3d = area.spaces.active.region_3d
        r3d.view_rotation = landmarks.view_matrix(info["forward"], info["up"]).to_quaternion()
        r3d.view_perspective = "ORTHO"
        r3d.view_location = Vector(info["center"])
        r3d.view_distance = 3.0 * info["eye"]


class TSPLINEMM_OT_select_landmark(bpy.types.Operator):
    """Select a landmark empty of the face (index -1: the next one after the active landmark)"""
    bl_idname = "tsplinemm.select_landmark"
    bl_label = "Next Landmark"
    bl_options = {"REGISTER", "UNDO"}

    index: IntProperty(name="iBUG-68 Index", default=-1, min=-1, max=len(landmarks.NAMES) - 1)

    @classmethod
    def poll(cls, context):
        return _landmarks_poll(cls, context)

    def execute(self, context):
        face = face_data.active_face(context)
        objs = landmarks.landmark_objects(face)
        if self.index >= 0:
            target = next((o for o in objs if o.tsplinemm.landmark_index == self.index), None)
            if target is None:
                self.report({"ERROR"}, f"landmark {self.index} ({landmarks.NAMES[self.index]}) is not placed")
                return {"CANCELLED"}
        else:
            active = context.active_object
            order = [o.name for o in objs]
            at = order.index(active.name) if active is not None and active.name in order else -1
            target = objs[(at + 1) % len(objs)]
        for obj in context.selected_objects:
            obj.select_set(False)
        if not target.visible_get():
            self.report({"ERROR"}, f"'{target.name}' is hidden")
            return {"CANCELLED"}
        target.select_set(True)
        context.view_layer.objects.active = target
        self.report({"INFO"}, f"{target.name}")
        return {"FINISHED"}


class TSPLINEMM_OT_mirror_landmarks(bpy.types.Operator):
    """Mirror landmark empties to their left/right partners across the scan's symmetry plane"""
    bl_idname = "tsplinemm.mirror_landmarks"
    bl_label = "Mirror Landmarks"
    bl_options = {"REGISTER", "UNDO"}

    mode: EnumProperty(name="Mirror", default="ACTIVE", items=[
        ("ACTIVE", "Selected to Partners", "The selected landmarks onto their partners"),
        ("RIGHT_TO_LEFT", "Right to Left", "Every subject's-right landmark onto its left partner"),
        ("LEFT_TO_RIGHT", "Left to Right", "Every subject's-left landmark onto its right partner"),
        ("AVERAGE", "Average Both Sides", "Partners meet halfway; midline landmarks move onto the plane")])

    @classmethod
    def poll(cls, context):
        return _landmarks_poll(cls, context)

    def execute(self, context):
        face = face_data.active_face(context)
        try:
            moved = landmarks.mirror(face, self.mode, list(context.selected_objects or []))
        except (ValueError, native.NativeUnavailable) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        if not moved:
            self.report({"WARNING"}, "nothing to mirror (select landmarks whose partner is placed)")
            return {"CANCELLED"}
        self.report({"INFO"}, f"{moved} landmarks mirrored")
        return {"FINISHED"}


classes = (
    TSPLINEMM_OT_load_native,
    TSPLINEMM_OT_add_face,
    TSPLINEMM_OT_update_surface,
    TSPLINEMM_OT_show_influence,
    TSPLINEMM_OT_show_cage_unit,
    TSPLINEMM_OT_pull_surface,
    TSPLINEMM_OT_reset_coefficients,
    TSPLINEMM_OT_fit_scan,
    TSPLINEMM_OT_fit_sequence,
    TSPLINEMM_OT_export_shape_keys,
    TSPLINEMM_OT_remove_shape_keys,
    TSPLINEMM_OT_export_for_engines,
    TSPLINEMM_OT_bake_scan_colours,
    TSPLINEMM_OT_transfer_shape_keys,
    TSPLINEMM_OT_add_head,
    TSPLINEMM_OT_remove_head,
    TSPLINEMM_OT_import_live_link,
    TSPLINEMM_OT_place_landmarks,
    TSPLINEMM_OT_select_landmark,
    TSPLINEMM_OT_mirror_landmarks,
)
