"""The values set in the add-on preferences, read for every layer: the native module folder, the
model for new faces, the live-edit rate. Only reads bpy.context.preferences (the preferences
class and its drawing are UI: preferences.py)."""
import os

import bpy

from .constants import ADDON_DIR, ADDON_ID

BUNDLED_MODEL = os.path.join(ADDON_DIR, "models", "default.tsmm")


def get(context=None):
    """The add-on preferences, or None when the add-on is not enabled through the preferences."""
    context = context or bpy.context
    entry = context.preferences.addons.get(ADDON_ID)
    return entry.preferences if entry else None


def native_dir(context=None):
    """The preferences' native module folder as an absolute path ('' when not set)."""
    prefs = get(context)
    return os.path.abspath(bpy.path.abspath(prefs.native_dir)) if prefs and prefs.native_dir else ""


def default_model_path(context=None):
    """Preferences path, else $TSPLINEMM_MODEL, else the model baked into the add-on ('' if none)."""
    prefs = get(context)
    if prefs and prefs.model_path:
        return os.path.abspath(bpy.path.abspath(prefs.model_path))
    if os.environ.get("TSPLINEMM_MODEL"):
        return os.path.abspath(os.environ["TSPLINEMM_MODEL"])
    return BUNDLED_MODEL if os.path.exists(BUNDLED_MODEL) else ""


def max_update_rate(context=None):
    prefs = get(context)
    return prefs.live_update_rate if prefs else 60.0
