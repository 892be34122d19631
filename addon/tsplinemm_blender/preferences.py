"""Add-on preferences (UI): where the native module and the default model are, live-edit rate,
and the native-core status box the panels share. The rest of the add-on reads the values through
settings.py."""
import os

import bpy
from bpy.props import FloatProperty, StringProperty

from . import native, settings
from .constants import ADDON_ID


def draw_native_status(layout):
    """Shared by the preferences and the panels: what is loaded, or exactly why not."""
    if native.available():
        layout.label(text="Native core loaded", icon="CHECKMARK")
        layout.label(text=native.source())
        return
    box = layout.box()
    box.alert = True
    box.label(text="Native core not loaded", icon="ERROR")
    for chunk in wrap(native.error(), 70):
        box.label(text=chunk)
    box.operator("tsplinemm.load_native", icon="FILE_REFRESH")


def wrap(text, width):
    lines, line = [], ""
    for word in text.split(" "):
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return lines + ([line] if line else [])


class TSPLINEMM_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_ID

    native_dir: StringProperty(
        name="Native Module Folder", subtype="DIR_PATH",
        description="Folder holding _tsplinemm*.so (empty: $TSPLINEMM_NATIVE_DIR, then the add-on's "
                    "native/ folder). A change takes effect after Retry Loading or a restart")
    model_path: StringProperty(
        name="Default Model", subtype="FILE_PATH",
        description="Model (.tsmm) for new faces (empty: $TSPLINEMM_MODEL, then the model baked "
                    "into the add-on)")
    live_update_rate: FloatProperty(
        name="Live Updates per Second", default=60.0, min=1.0, max=500.0,
        description="Upper bound on surface re-evaluations per second while the cage is edited")

    def draw(self, context):
        layout = self.layout
        draw_native_status(layout)
        layout.prop(self, "native_dir")
        layout.prop(self, "model_path")
        path = settings.default_model_path(context)
        layout.label(text=f"Model in use for new faces: {path or 'none found'}",
                     icon="CHECKMARK" if path and os.path.exists(path) else "ERROR")
        layout.prop(self, "live_update_rate")
        layout.label(text="The baked default model is built from ICT-FaceKit "
                          "(MIT, (c) 2020 USC Institute for Creative Technologies).")


classes = (TSPLINEMM_AddonPreferences,)
