"""Per-face data, stored on the Object (never the WindowManager) so it is saved, undone and
animated with the face. A face is its surface object; its cage, landmark empties and shape-key
exports point back at it."""
import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       FloatVectorProperty, IntProperty, PointerProperty, StringProperty)

from . import landmarks, live_edit
from .constants import SHAPE_UNITS


def _coefficient_changed(self, context):
    live_edit.coefficients_changed(self.id_data)


def _face_setting_changed(self, context):
    """Model path or 'keys follow the face' changed: bring the face up to date."""
    live_edit.face_setting_changed(self.id_data)


def _key_names_changed(self, context):
    live_edit.key_names_changed(self.id_data)


def _symmetry_changed(self, context):
    landmarks.symmetry_setting_changed(self.id_data)


class TSPLINEMM_PG_shape_key(bpy.types.PropertyGroup):
    """A shape key of the surface that the add-on derives from the face (name = the key's name).
    crc is the CRC-32 of the coordinates the add-on last wrote: a key whose data no longer has it
    was edited by hand and is never overwritten silently."""
    crc: StringProperty(name="CRC-32", default="")
    edited: BoolProperty(name="Edited by Hand", default=False,
                         description="The key was changed outside the add-on; it is kept as it is")


class TSPLINEMM_PG_coefficient(bpy.types.PropertyGroup):
    """One identity or expression mode: a global weight plus a per-shape-unit weight (paper Eq. 3:
    the coefficient of the mode in unit k is value + units[k]). All keyframable."""
    # `name` (the mode's name, e.g. identity003 or jawOpen) comes from PropertyGroup.
    value: FloatProperty(name="All Units", default=0.0, soft_min=-3.0, soft_max=3.0,
                         description="Weight of this mode in every shape unit",
                         update=_coefficient_changed)
    units: FloatVectorProperty(name="Shape Units", size=len(SHAPE_UNITS), default=(0.0,) * len(SHAPE_UNITS),
                               soft_min=-3.0, soft_max=3.0,
                               description="Extra weight of this mode per shape unit "
                                           "(A, B1, B2, C, D1, D2, E, F, G)",
                               update=_coefficient_changed)
    # The effective per-unit coefficients the cage reflects (not animatable, saved and undone with
    # the face): a change of value/units moves the cage by the subspace difference from these, so
    # no change is lost after an undo, a file load or while the cage was in Edit Mode.
    synced: FloatVectorProperty(name="Coefficients of the Cage", size=len(SHAPE_UNITS),
                                default=(0.0,) * len(SHAPE_UNITS), options={"HIDDEN"})


class TSPLINEMM_PG_object(bpy.types.PropertyGroup):
    role: EnumProperty(
        name="Role", default="NONE",
        items=[("NONE", "None", "Not part of a T-spline face"),
               ("FACE", "Face", "T-spline face surface (holds the coefficients)"),
               ("CAGE", "Control Cage", "Control points of a face"),
               ("LANDMARK", "Landmark", "iBUG-68 landmark on a scan"),
               ("HEAD", "Head", "The whole head around a face (ICT-FaceKit's other parts), following it"),
               # Files made by 0.1.0 before the keys moved onto the surface.
               ("SHAPE_KEYS", "Shape-key Export (old)", "Mesh with shape keys exported by an older version")])
    model_path: StringProperty(
        name="Model", subtype="FILE_PATH",
        description="T-spline model (.tsmm) of this face (empty: the add-on's default model)",
        update=_face_setting_changed)
    cage: PointerProperty(name="Cage", type=bpy.types.Object, description="Control cage of this face")
    head: PointerProperty(name="Head", type=bpy.types.Object,
                          description="The whole head around this face (eyes, teeth, mouth, lashes, head and neck)")
    face: PointerProperty(name="Face", type=bpy.types.Object, description="Face this object belongs to")
    identity: CollectionProperty(type=TSPLINEMM_PG_coefficient, name="Identity (α)")
    expression: CollectionProperty(type=TSPLINEMM_PG_coefficient, name="Expression (β)")
    identity_index: IntProperty(name="Active Identity Mode", min=0)
    expression_index: IntProperty(name="Active Expression", min=0)
    landmarks: PointerProperty(name="Landmarks", type=bpy.types.Collection,
                               description="Collection of landmark empties used by Fit Scan")
    use_landmarks: BoolProperty(name="Use Landmarks", default=True,
                                description="Start the fit from the placed landmarks")
    mirror_missing: BoolProperty(
        name="Complete From Other Side", default=True,
        description="Where the scan misses part of the face, the fit follows the other side mirrored "
                    "(off: strongly asymmetric faces)")
    landmark_index: IntProperty(name="iBUG-68 Index", default=-1, min=-1, max=len(landmarks.NAMES) - 1)
    landmark_scan: PointerProperty(name="Landmark Scan", type=bpy.types.Object,
                                   description="Scan the landmark empties sit on")
    landmarks_symmetric: BoolProperty(
        name="Symmetric", default=False, update=_symmetry_changed,
        description="Moving a landmark moves its left/right partner to the mirror position across "
                    "the scan's symmetry plane (snapped to the scan)")
    symmetry_point: FloatVectorProperty(name="Symmetry Plane Point", size=3, subtype="XYZ",
                                        description="A point of the scan's symmetry plane (scan's local frame)")
    symmetry_normal: FloatVectorProperty(name="Symmetry Plane Normal", size=3, default=(0.0, 0.0, 0.0),
                                         description="Normal of the scan's symmetry plane (scan's local "
                                                     "frame, subject's right to left); zero: not estimated")
    managed_keys: CollectionProperty(type=TSPLINEMM_PG_shape_key, name="Derived Shape Keys")
    shape_keys_live: BoolProperty(
        name="Keys Follow the Face", default=True, update=_face_setting_changed,
        description="Cage edits, sliders and fits re-derive the surface's shape keys (Basis, Scan, "
                    "expressions); off: the keys and the surface stay as they are")
    key_names: EnumProperty(
        name="Key Names", default="ARKIT", update=_key_names_changed,
        items=[("ARKIT", "ARKit", "Apple ARKit's 52 blend shapes (eyeBlinkLeft, browInnerUp, cheekPuff, ...); "
                                  "tongueOut is an empty key (face and head): ICT-FaceKit has no tongue-out "
                                  "shape"),
               ("ICT", "ICT-FaceKit", "ICT-FaceKit's expressions with _L / _R sides (eyeBlink_L, "
                                      "browInnerUp_L + browInnerUp_R); no tongueOut"),
               ("CAPITALISED", "Capitalised", "ARKit's names capitalised, as Live Link Face and some engines "
                                              "name curves (EyeBlinkLeft); TongueOut empty")],
        description="Names of the derived expression keys and the Expression (β) sliders; changing it renames "
                    "the keys in place, keyframes kept")
    shape_key_notice: StringProperty(name="Shape-key Notice", default="")
    synced_valid: BoolProperty(name="Cage Coefficients Known", default=False, options={"HIDDEN"},
                               description="The coefficients' 'synced' values describe the cage")
    fit_summary: StringProperty(name="Last Fit", default="")
    fit_converged: BoolProperty(name="Last Fit Converged", default=True,
                                description="False: the last fit did not converge or its report calls it doubtful (the panel warns)")
    scan: PointerProperty(name="Scan", type=bpy.types.Object,
                          description="The scan this face was placed on or fitted to (used when no scan is "
                                      "selected)")
    model_summary: StringProperty(name="Model", default="")
    cage_unit: StringProperty(name="Cage Shape Unit", default="ALL",
                              description="The shape unit whose control points the cage shows ('ALL': every handle)")


class TSPLINEMM_PG_scene(bpy.types.PropertyGroup):
    live_update: BoolProperty(name="Live Update", default=True,
                              description="Re-evaluate the surface while the cage is edited")
    show_unit_sliders: BoolProperty(name="Per Shape Unit", default=False,
                                    description="Show the 9 shape-unit weights of the active mode")
    show_influence: BoolProperty(name="Influence Follows Selection", default=False,
                                 description="While the cage is in Edit Mode, colour the surface by what the "
                                             "selected control points move, each time the selection changes")
    # The snapping settings Place Landmarks replaced (landmarks.snap_to_scan / restore_snap).
    snap_saved: BoolProperty(name="Snapping Saved", default=False, options={"HIDDEN"})
    saved_use_snap: BoolProperty(name="Saved Snap", default=False, options={"HIDDEN"})
    saved_snap_elements: StringProperty(name="Saved Snap Elements", default="", options={"HIDDEN"})


classes = (TSPLINEMM_PG_coefficient, TSPLINEMM_PG_shape_key, TSPLINEMM_PG_object, TSPLINEMM_PG_scene)


def register():
    bpy.types.Object.tsplinemm = PointerProperty(type=TSPLINEMM_PG_object)
    bpy.types.Scene.tsplinemm = PointerProperty(type=TSPLINEMM_PG_scene)


def unregister():
    del bpy.types.Scene.tsplinemm
    del bpy.types.Object.tsplinemm
