"""T-spline Face: the Parametric T-spline Face Morphable Model (Peng et al., CVPR 2017) in Blender.

Registration never depends on the compiled core: when _tsplinemm cannot be loaded, the add-on
still registers and its panel and preferences say exactly why.

Modules import downward only: a module imports the modules of lower layers and those listed after
it in its own layer (tests/blender/test_import_graph.py checks it).

  register  __init__       register / unregister
  UI        operators      the tsplinemm.* operators
            panels         the sidebar tab
            properties     the per-face data on objects; its update callbacks call the logic
            preferences    the add-on preferences and the native-core status box
  logic     sequence_fit   Fit Sequence: frames of one person, one identity, the keys keyed per frame
            live_edit      throttled syncs, deferred shape keys, the bpy.app handlers
            capture        ARKit capture playback: a Live Link Face CSV onto the keys as keyframes
            engine_export  Export for Engines: the face and its head as .glb / .fbx (Blender's exporters)
            texture_bake   Bake Scan Colours: the scan's colour onto the face's UVs (native bake)
            key_transfer   Transfer Shape Keys: the face's keys onto any mesh over it (native binding)
            face_actions   create a face, set coefficients, apply a fit, snapshots, key export
            landmarks      iBUG-68 landmark empties, the scan's symmetry plane
            fitting        scan arrays, the one call of the native fit, FitJob (worker thread)
            face_sync      the surface (or its shape keys) from the cage and the coefficients
            face_data      which face an object belongs to, coefficients, cage points
            head           the whole head around a face (ICT's other parts), its keys and materials
            shape_keys     the derived shape keys on the surface
            model_cache    loaded models (S = B·P, Eq. 3 in numpy), FaceError
            key_names      the keys' and sliders' names by naming style (ARKit, ICT, capitalised)
  base      mesh_data      bpy <-> numpy (foreach_get / foreach_set)
            native         loads the compiled core _tsplinemm
            settings       the values of the add-on preferences
            constants      add-on id and folder, shape-unit names, attribute names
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

from . import live_edit, native, operators, panels, preferences, properties  # noqa: E402

_classes = preferences.classes + properties.classes + operators.classes + panels.classes


def register():
    for cls in _classes:
        bpy.utils.register_class(cls)
    properties.register()
    bpy.types.TOPBAR_MT_file_import.append(operators.draw_import_menu)
    live_edit.register()
    native.load()  # after the preferences class, so a folder set there is honoured


def unregister():
    live_edit.unregister()
    bpy.types.TOPBAR_MT_file_import.remove(operators.draw_import_menu)
    properties.unregister()
    for cls in reversed(_classes):
        bpy.utils.unregister_class(cls)
