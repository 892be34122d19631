"""3D View sidebar tab "T-spline Face"."""
import bpy

from . import face_data, face_sync, fitting, head, key_names, landmarks, model_cache, native, preferences
from .constants import SHAPE_UNIT_LABELS, SHAPE_UNITS

CATEGORY = "T-spline Face"
WIDTH = 34  # characters of a label that fit the sidebar at its default width
WORKFLOW = ("1 Import a scan and select it", "2 Add T-spline Face (on the scan)", "3 Landmarks: place, adjust",
            "4 Fit, then edit cage or sliders", "5 Export Shape Keys")


class TSPLINEMM_UL_coefficients(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.label(text=_label(data, index) if active_propname == "expression_index" else item.name)
        row.prop(item, "value", text="")


def _label(pg, index):
    """An expression slider named in the face's naming style."""
    try:
        return key_names.labels(tuple(c.name for c in pg.expression), pg.key_names)[index]
    except native.NativeUnavailable:
        return pg.expression[index].name


class _Panel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY


class _FacePanel(_Panel):
    @classmethod
    def poll(cls, context):
        return native.available() and face_data.active_face(context) is not None


class TSPLINEMM_PT_main(_Panel, bpy.types.Panel):
    bl_label = "T-spline Face"

    @classmethod
    def poll(cls, context):
        return True

    def draw(self, context):
        layout = self.layout
        if not native.available():
            preferences.draw_native_status(layout)
            return
        face = face_data.active_face(context)
        if face is None:
            col = layout.column(align=True)
            for line in WORKFLOW:
                col.label(text=line)
        layout.operator("tsplinemm.add_face", icon="ADD")
        layout.prop(context.scene.tsplinemm, "live_update")
        if face is None:
            return
        pg = face.tsplinemm
        col = layout.column(align=True)
        col.label(text=f"Face: {face.name}", icon="MESH_MONKEY")
        col.prop(pg, "model_path")
        summary = pg.model_summary or model_cache.model_path_of(face)
        for part in summary.split(": ", 1):
            for line in preferences.wrap(part, WIDTH):
                col.label(text=line)
        if pg.cage is not None:
            col.label(text=f"Cage: {pg.cage.name}" + (" (Edit Mode)" if pg.cage.mode == "EDIT" else ""))
            unit = pg.cage_unit
            shown = "All Units" if unit in {"", "ALL"} else f"{unit}: {SHAPE_UNIT_LABELS.get(unit, unit).capitalize()}"
            layout.operator_menu_enum("tsplinemm.show_cage_unit", "unit", text=f"Show: {shown}", icon="MOD_MASK")
            if pg.cage.mode == "EDIT":
                row = layout.row(align=True)
                row.operator("tsplinemm.show_influence", icon="MOD_VERTEX_WEIGHT")
                row.prop(context.scene.tsplinemm, "show_influence", text="Follow")
        problem = face_sync.live_error(face)
        if problem:
            box = layout.box()
            box.alert = True
            for line in preferences.wrap(problem, WIDTH):
                box.label(text=line)
        layout.operator("tsplinemm.pull_surface", icon="VIEW_PAN")
        layout.operator("tsplinemm.update_surface", icon="FILE_REFRESH")


def _scan_shown(context, face):
    """The scan the Fit and Landmarks steps would use (the operators' own rule)."""
    scans = [o for o in context.selected_objects if o.type == "MESH" and not face_data.is_face_part(o)]
    if len(scans) == 1:
        return scans[0]
    if scans:
        return context.active_object if context.active_object in scans else None
    for scan in (face.tsplinemm.scan, face.tsplinemm.landmark_scan):
        if scan is not None and context.scene.objects.get(scan.name) == scan:
            return scan
    return None


class TSPLINEMM_PT_fit(_FacePanel, bpy.types.Panel):
    bl_label = "Fit Scan"
    bl_parent_id = "TSPLINEMM_PT_main"

    def draw(self, context):
        layout = self.layout
        face = face_data.active_face(context)
        pg = face.tsplinemm
        scan = _scan_shown(context, face)
        layout.label(text=f"Scan: {scan.name}" if scan else "Select the scan too", icon="CHECKMARK" if scan else "INFO")
        n_landmarks = len(landmarks.landmark_objects(face))
        row = layout.row()
        row.prop(pg, "use_landmarks", text=f"Use Landmarks ({n_landmarks})")
        layout.prop(pg, "mirror_missing", text="Complete Other Side")
        for method, _label, _ in fitting.METHODS:
            op = layout.operator("tsplinemm.fit_scan", text=fitting.BUTTON_LABELS[method], icon="MOD_SHRINKWRAP")
            op.method = method
            op.use_landmarks = pg.use_landmarks
            op.mirror_missing = pg.mirror_missing
        layout.operator("tsplinemm.fit_sequence", text="Fit Sequence of Scans...", icon="SEQUENCE")
        if pg.fit_summary:
            col = layout.column(align=True)
            if not pg.fit_converged:
                col.alert = True
                for line in preferences.wrap(fitting.DOUBTFUL_FIT[0].upper() + fitting.DOUBTFUL_FIT[1:], WIDTH):
                    col.label(text=line, icon="ERROR" if line.startswith("The fit") else "NONE")
            for line in preferences.wrap(pg.fit_summary, WIDTH):
                col.label(text=line)


class TSPLINEMM_PT_landmarks(_FacePanel, bpy.types.Panel):
    bl_label = "Landmarks"
    bl_parent_id = "TSPLINEMM_PT_main"

    def draw(self, context):
        layout = self.layout
        face = face_data.active_face(context)
        pg = face.tsplinemm
        objs = landmarks.landmark_objects(face)
        col = layout.column(align=True)
        for key, label, _ in landmarks.SET_ITEMS:
            op = col.operator("tsplinemm.place_landmarks", text=f"Place {label}", icon="EMPTY_AXIS")
            op.landmark_set = key
            op.symmetric = pg.landmarks_symmetric
        op = col.operator("tsplinemm.place_landmarks", text="Place Required from a Quick Fit", icon="SHADERFX")
        op.source = "FIT"
        op.symmetric = pg.landmarks_symmetric
        if not objs:
            for line in preferences.wrap("With the scan selected (or the face on it), place them", WIDTH):
                layout.label(text=line)
            return
        if pg.landmark_scan is not None:
            layout.label(text=f"On '{pg.landmark_scan.name}': {len(objs)} placed")
        problem = landmarks.fit_problem([o.tsplinemm.landmark_index for o in objs])
        if problem:
            for line in preferences.wrap("Fit needs: " + problem, WIDTH):
                layout.label(text=line, icon="ERROR" if line.startswith("Fit needs") else "NONE")
        row = layout.row(align=True)
        row.prop(pg, "landmarks_symmetric")
        row.operator("tsplinemm.mirror_landmarks", text="Mirror", icon="MOD_MIRROR")
        layout.operator("tsplinemm.select_landmark", text="Next Landmark", icon="FORWARD").index = -1
        grid = layout.column(align=True)
        for obj in objs[:12]:
            i = obj.tsplinemm.landmark_index
            row = grid.row(align=True)
            op = row.operator("tsplinemm.select_landmark", text=f"{i:02d} {landmarks.NAMES[i]}",
                              icon="RESTRICT_SELECT_OFF" if obj.select_get() else "DOT",
                              depress=context.active_object == obj)
            op.index = i
        if len(objs) > 12:
            grid.label(text=f"... and {len(objs) - 12} more")


def _draw_coefficients(layout, context, face, prop, index_prop):
    pg = face.tsplinemm
    coll = getattr(pg, prop)
    if pg.cage is not None and pg.cage.mode == "EDIT":
        layout.label(text="Leave Edit Mode to use sliders", icon="INFO")
    problem = face_sync.live_error(face)
    if problem:
        layout.label(text="Cannot edit now: see above", icon="ERROR")
    col = layout.column()
    col.enabled = (pg.cage is None or pg.cage.mode != "EDIT") and not problem
    col.template_list("TSPLINEMM_UL_coefficients", prop, pg, prop, pg, index_prop, rows=4)
    index = getattr(pg, index_prop)
    show = context.scene.tsplinemm.show_unit_sliders
    col.prop(context.scene.tsplinemm, "show_unit_sliders")
    if show and 0 <= index < len(coll):
        item = coll[index]
        box = col.box()
        box.label(text=f"{_label(pg, index) if prop == 'expression' else item.name} per shape unit")
        sliders = box.column(align=True)
        for k, unit in enumerate(SHAPE_UNITS):
            sliders.prop(item, "units", index=k, text=f"{unit} {SHAPE_UNIT_LABELS[unit]}")
    op = col.operator("tsplinemm.reset_coefficients", text="Reset", icon="LOOP_BACK")
    op.which = "IDENTITY" if prop == "identity" else "EXPRESSION"


class TSPLINEMM_PT_identity(_FacePanel, bpy.types.Panel):
    bl_label = "Identity (α)"
    bl_parent_id = "TSPLINEMM_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        _draw_coefficients(self.layout, context, face_data.active_face(context), "identity", "identity_index")


class TSPLINEMM_PT_expression(_FacePanel, bpy.types.Panel):
    bl_label = "Expression (β)"
    bl_parent_id = "TSPLINEMM_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        _draw_coefficients(self.layout, context, face_data.active_face(context), "expression", "expression_index")


class TSPLINEMM_PT_export(_FacePanel, bpy.types.Panel):
    bl_label = "Export"
    bl_parent_id = "TSPLINEMM_PT_main"

    def draw(self, context):
        layout = self.layout
        face = face_data.active_face(context)
        pg = face.tsplinemm
        layout.prop(pg, "key_names")
        layout.operator("tsplinemm.export_shape_keys", icon="SHAPEKEY_DATA")
        layout.operator("tsplinemm.export_for_engines", icon="EXPORT")
        layout.operator("tsplinemm.bake_scan_colours", icon="TEXTURE")
        layout.operator("tsplinemm.transfer_shape_keys", icon="MOD_DATA_TRANSFER")
        layout.operator("tsplinemm.import_live_link", text="Import ARKit Capture", icon="ANIM")
        if head.head_object(face) is None:
            layout.operator("tsplinemm.add_head", icon="USER")
        else:
            layout.operator("tsplinemm.remove_head", icon="X")
        derived = len(pg.managed_keys)
        keys = face.data.shape_keys
        if not derived:
            layout.label(text="No shape keys yet", icon="INFO")
            return
        own = len(keys.key_blocks) - derived if keys is not None else 0
        layout.label(text=f"{derived} derived keys" + (f", {own} of your own" if own > 0 else ""))
        layout.prop(pg, "shape_keys_live")
        if face_sync.keys_pending(face):
            layout.label(text="Other keys follow when you pause", icon="TIME")
        edited = [item.name for item in pg.managed_keys if item.edited]
        if edited:
            text = "Edited by hand (kept): " + ", ".join(edited[:4]) + (" ..." if len(edited) > 4 else "")
            for line in preferences.wrap(text, WIDTH):
                layout.label(text=line, icon="ERROR" if line.startswith("Edited") else "NONE")
        if pg.shape_key_notice:
            box = layout.box()
            for line in preferences.wrap(pg.shape_key_notice, WIDTH):
                box.label(text=line)
        layout.operator("tsplinemm.remove_shape_keys", icon="X")


classes = (  # in the order of the workflow: the panels show in this order
    TSPLINEMM_UL_coefficients,
    TSPLINEMM_PT_main,
    TSPLINEMM_PT_landmarks,
    TSPLINEMM_PT_fit,
    TSPLINEMM_PT_identity,
    TSPLINEMM_PT_expression,
    TSPLINEMM_PT_export,
)
