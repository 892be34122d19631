"""T-spline Face: the Parametric T-spline Face Morphable Model (Peng et al., CVPR 2017) in Blender.

Registration never depends on the compiled core: when _tsplinemm cannot be loaded, the add-on
still registers and its panel and preferences say exactly why.
"""
bl_info = {
    "name": "T-spline Face Morphable Model",
    "author": "tsplinemm developers",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "View3D > Sidebar > T-spline Face",
    "description": "T-spline face with control cage and shape units; fit scans; export ARKit shape keys",
    "category": "Mesh",
}

import bpy  # noqa: E402

from . import face, landmarks, native, operators, panels, preferences, properties, shape_keys  # noqa: E402,F401

_classes = preferences.classes + properties.classes + operators.classes + panels.classes


def register():
    for cls in _classes:
        bpy.utils.register_class(cls)
    properties.register()
    face.register()
    native.load()  # after the preferences class, so a folder set there is honoured


def unregister():
    face.unregister()
    properties.unregister()
    for cls in reversed(_classes):
        bpy.utils.unregister_class(cls)
