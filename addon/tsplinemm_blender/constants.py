"""Names shared by every layer of the add-on: the add-on's id and folder, the shape units and the
mesh attribute names the add-on stores (plain values, no bpy)."""
import os

ADDON_ID = __package__  # "tsplinemm_blender", or "bl_ext.<repo>.tsplinemm_blender" as an extension
ADDON_DIR = os.path.dirname(os.path.abspath(__file__))

SHAPE_UNITS = ("A", "B1", "B2", "C", "D1", "D2", "E", "F", "G")  # == _tsplinemm.SHAPE_UNIT_NAMES
SHAPE_UNIT_LABELS = {
    "A": "forehead", "B1": "right eye", "B2": "left eye", "C": "nose", "D1": "right cheek",
    "D2": "left cheek", "E": "mouth", "F": "chin", "G": "face contour",
}  # the subject's right and left, as ARKit's key names and shape_units.h say

# Point attributes: the fit's expression detail on the cage, the fit's error on the surface.
EXPRESSION_DETAIL = "tsm_expression_detail"
HEAT_COLOR = "tsm_fit_error"
HEAT_DISTANCE = "tsm_fit_distance"
INFLUENCE_COLOR = "tsm_influence"  # the surface weights of the selected control points

# A control point is a handle of the cage (shown and selectable) when it moves some surface vertex by
# at least this fraction of its own move; the others (boundary copies, points the smoothness prior
# puts outside the face) are hidden and left out of the cage's edges.
HANDLE_MIN_WEIGHT = 0.05
