"""Operators (tsplinemm.*). Every operator works non-interactively through execute(); Fit Scan is
modal (worker thread, progress bar, Esc) only when invoked from the UI."""
import math
import time

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, StringProperty
from mathutils import Matrix, Vector

from . import face as face_logic
from . import fitting, mesh_data, native
from .face import FaceError



def _object_mode(cls, context):
    if context.mode != "OBJECT":
        cls.poll_message_set("Switch to Object Mode first")
        return False
    return True


def _face_poll(cls, context):
    if not _object_mode(cls, context):
        return False
    if face_logic.active_face(context) is None:
        cls.poll_message_set("Make a T-spline face (its surface or cage) active or selected")
        return False
    return True


def _find_scan(context, face, name=""):
    """The scan: the named object, else the active/selected mesh that is not part of a face."""
    if name:
        scan = bpy.data.objects.get(name)
        if scan is None:
            raise FaceError(f"no object named '{name}'")
        if face_logic.is_face_part(scan):
            raise FaceError(f"'{name}' is part of a T-spline face, not a scan")
        return scan
    selected = [o for o in (context.selected_objects or []) if not face_logic.is_face_part(o)]
    meshes = [o for o in selected if o.type == "MESH"]
    if not meshes:
        if selected:
            raise FaceError(f"the selected object '{selected[0].name}' is a {selected[0].type.lower()}, "
                            "not a mesh: select the scan mesh together with the face")
        raise FaceError("no scan selected: select the scan mesh object together with the face")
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
    """Add a T-spline face: the surface (template topology, ICT vertex order) and its control cage"""
    bl_idname = "tsplinemm.add_face"
    bl_label = "Add T-spline Face"
    bl_options = {"REGISTER", "UNDO"}

    model_path: StringProperty(name="Model", subtype="FILE_PATH",
                               description="Model file (empty: the add-on's default model)")
    scale: FloatProperty(name="Scale", default=0.01, min=1e-6, soft_max=10.0,
                         description="Object scale (the model is in centimetres; 0.01 = real size in metres)")
    z_up: BoolProperty(name="Z Up", default=True,
                       description="Rotate the model (Y up, looking +Z) to Blender's Z up, looking -Y")

    @classmethod
    def poll(cls, context):
        return _object_mode(cls, context)

    def execute(self, context):
        if not native.available():
            self.report({"ERROR"}, native.error())
            return {"CANCELLED"}
        matrix = Matrix.Translation(context.scene.cursor.location)
        if self.z_up:
            matrix = matrix @ Matrix.Rotation(math.pi / 2, 4, "X")
        matrix = matrix @ Matrix.Scale(self.scale, 4)
        try:
            face = face_logic.create_face(context, self.model_path, matrix)
        except FaceError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        for obj in context.selected_objects:
            obj.select_set(False)
        face.select_set(True)
        context.view_layer.objects.active = face
        self.report({"INFO"}, f"Added '{face.name}' ({face.tsplinemm.model_summary})")
        return {"FINISHED"}


class TSPLINEMM_OT_update_surface(bpy.types.Operator):
    """Re-evaluate the face's surface from its cage and coefficients"""
    bl_idname = "tsplinemm.update_surface"
    bl_label = "Update Surface"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _face_poll(cls, context)

    def execute(self, context):
        face = face_logic.active_face(context)
        try:
            face_logic.sync(face, force=True)
        except (FaceError, native.NativeUnavailable) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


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

    def execute(self, context):
        face = face_logic.active_face(context)
        pg = face.tsplinemm
        try:
            face_logic.check_face(face)
            face_logic.set_coefficients(
                face,
                np.zeros((len(pg.identity), 9)) if self.which in {"ALL", "IDENTITY"} else None,
                np.zeros((len(pg.expression), 9)) if self.which in {"ALL", "EXPRESSION"} else None)
        except (FaceError, native.NativeUnavailable) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class TSPLINEMM_OT_fit_scan(bpy.types.Operator):
    """Fit the active T-spline face to the selected scan mesh (the scan is not modified)"""
    bl_idname = "tsplinemm.fit_scan"
    bl_label = "Fit Scan"
    bl_options = {"REGISTER", "UNDO"}

    method: EnumProperty(name="Method", items=fitting.METHODS, default="tsmm-ref")
    identity_only: BoolProperty(name="Neutral Scan", default=False,
                                description="Fit identity only (the scan has no expression)")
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
        return _face_poll(cls, context)

    # -- shared ---------------------------------------------------------------------------

    def _prepare(self, context):
        face = face_logic.active_face(context)
        entry, cage = face_logic.check_face(face)
        scan = _find_scan(context, face, self.scan)
        vertices, tris = fitting.scan_arrays(scan, context.evaluated_depsgraph_get())
        kwargs = dict(vertices=vertices, faces=tris if len(tris) else None, method=self.method,
                      up=np.array(self.up, np.float64), forward=np.array(self.forward, np.float64),
                      identity_only=self.identity_only)
        if self.use_landmarks:
            indices, positions = fitting.landmark_arrays(face)
            if indices is not None:
                kwargs.update(landmark_indices=indices, landmark_positions=positions)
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
            entry, cage = face_logic.check_face(face)
            snap = face_logic.snapshot(face)
        except FaceError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        try:
            face_logic.apply_fit(face, entry, cage, job.result, self.heat_map, self.heat_max)
        except Exception as e:  # leave the face exactly as it was
            face_logic.restore(face, snap)
            self.report({"ERROR"}, f"could not apply the fit: {e}")
            return {"CANCELLED"}
        report = job.result.get("report", {})
        seconds = time.perf_counter() - self._started
        face.tsplinemm.fit_summary = (f"{self.method} on '{self._scan_name}': mean distance "
                                      f"{report.get('mean_distance', float('nan')):.4g} (scan units), "
                                      f"{seconds:.1f} s")
        self.report({"INFO"}, "Fitted: " + face.tsplinemm.fit_summary)
        return {"FINISHED"}

    # -- non-interactive ------------------------------------------------------------------

    def execute(self, context):
        try:
            job = self._prepare(context)
        except (FaceError, native.NativeUnavailable) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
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
        try:
            self._job = self._prepare(context)
        except (FaceError, native.NativeUnavailable) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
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


class TSPLINEMM_OT_export_shape_keys(bpy.types.Operator):
    """Shape keys on the face's surface: Basis = fitted neutral identity, Scan = the fitted face, one
    key per model expression (ARKit names) applied to the identity; they follow later edits"""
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

    def execute(self, context):
        face = face_logic.active_face(context)
        try:
            count = face_logic.export_shape_keys(face, self.parts, self.overwrite_edited,
                                                 1.0 if self.keep_scan_shape else 0.0)
        except (FaceError, native.NativeUnavailable) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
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
        if not len(face_logic.active_face(context).tsplinemm.managed_keys):
            cls.poll_message_set("The face has no derived shape keys")
            return False
        return True

    def execute(self, context):
        face = face_logic.active_face(context)
        try:
            removed = face_logic.remove_shape_keys(face)
        except (FaceError, native.NativeUnavailable) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"'{face.name}': removed {removed} shape keys")
        return {"FINISHED"}


class TSPLINEMM_OT_place_landmarks(bpy.types.Operator):
    """Place the 68 iBUG landmarks as empties at the face's landmark points, snapped to the scan
    surface (fit once without landmarks first, or move the face onto the scan)"""
    bl_idname = "tsplinemm.place_landmarks"
    bl_label = "Place Landmarks"
    bl_options = {"REGISTER", "UNDO"}

    scan: StringProperty(name="Scan", default="", options={"SKIP_SAVE"},
                         description="Name of the scan object (empty: the selected mesh)")

    @classmethod
    def poll(cls, context):
        return _face_poll(cls, context)

    def execute(self, context):
        face = face_logic.active_face(context)
        try:
            entry, _cage = face_logic.check_face(face)
            scan = _find_scan(context, face, self.scan)
            if scan.type != "MESH" or len(scan.data.vertices) == 0:
                raise FaceError(f"the scan '{scan.name}' is not a mesh with vertices")
        except (FaceError, native.NativeUnavailable) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        surface = mesh_data.world_coords(face)
        points = surface[entry.landmark_vertices]
        scan_eval = scan.evaluated_get(context.evaluated_depsgraph_get())
        to_local = scan_eval.matrix_world.inverted()
        coll = face.tsplinemm.landmarks
        if coll is None or coll.name not in bpy.data.collections:
            coll = bpy.data.collections.new(face.name + "_landmarks")
            context.scene.collection.children.link(coll)
            face.tsplinemm.landmarks = coll
        existing = {o.tsplinemm.landmark_index: o for o in fitting.landmark_objects(face)}
        size = 0.03 * float(np.linalg.norm(points[36] - points[45])) if len(points) > 45 else 0.01
        snapped = 0
        for index, point in enumerate(points):  # 68 landmarks, not a per-vertex loop
            local = to_local @ Vector(point)
            hit, location, _normal, _face_index = scan_eval.closest_point_on_mesh(local)
            world = scan_eval.matrix_world @ location if hit else Vector(point)
            snapped += bool(hit)
            empty = existing.get(index)
            if empty is None:
                empty = bpy.data.objects.new(f"{face.name}_LM{index:02d}", None)
                empty.empty_display_type = "SPHERE"
                coll.objects.link(empty)
                empty.tsplinemm.role = "LANDMARK"
                empty.tsplinemm.landmark_index = index
                empty.tsplinemm.face = face
            empty.empty_display_size = max(size, 1e-4)
            empty.matrix_world = Matrix.Translation(world)
        self.report({"INFO"}, f"{len(points)} landmarks in '{coll.name}', {snapped} snapped to '{scan.name}'")
        return {"FINISHED"}


classes = (
    TSPLINEMM_OT_load_native,
    TSPLINEMM_OT_add_face,
    TSPLINEMM_OT_update_surface,
    TSPLINEMM_OT_reset_coefficients,
    TSPLINEMM_OT_fit_scan,
    TSPLINEMM_OT_export_shape_keys,
    TSPLINEMM_OT_remove_shape_keys,
    TSPLINEMM_OT_place_landmarks,
)
