"""Loads the compiled core `_tsplinemm` without ever failing the add-on's registration.

Search order: the directory set in the add-on preferences (read through settings.py: the
preferences module is UI and imports this one), $TSPLINEMM_NATIVE_DIR, then the add-on's own
``native/`` folder. The first directory holding a module built for this Python
(``_tsplinemm`` + one of importlib's extension suffixes) is loaded; every directory tried and why
it failed is kept so the panels and preferences can show exactly what went wrong.
"""
import importlib.machinery
import importlib.util
import os
import sys

from . import settings
from .constants import ADDON_DIR

BUNDLED_DIR = os.path.join(ADDON_DIR, "native")
MODULE_NAME = "_tsplinemm"

_module = None
_source = ""
_error = "not loaded yet"


class NativeUnavailable(RuntimeError):
    """The compiled module could not be loaded; str() says why."""


def _preference_dir():
    try:
        return settings.native_dir()
    except Exception:  # preferences not registered yet (or bpy.context restricted at start-up)
        return ""


def candidate_dirs():
    """(label, directory) pairs in search order, without duplicates or empty entries."""
    out, seen = [], set()
    for label, d in (("preferences", _preference_dir()),
                     ("TSPLINEMM_NATIVE_DIR", os.environ.get("TSPLINEMM_NATIVE_DIR", "")),
                     ("add-on folder", BUNDLED_DIR)):
        if d and os.path.normcase(os.path.abspath(d)) not in seen:
            seen.add(os.path.normcase(os.path.abspath(d)))
            out.append((label, os.path.abspath(d)))
    return out


def _find_in(directory):
    """Path of a loadable-looking module file in directory, or raise with the reason."""
    if not os.path.isdir(directory):
        raise FileNotFoundError("folder does not exist")
    names = sorted(os.listdir(directory))
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        if MODULE_NAME + suffix in names:
            return os.path.join(directory, MODULE_NAME + suffix)
    others = [n for n in names if n.startswith(MODULE_NAME + ".") or n.startswith(MODULE_NAME + "-")]
    if others:
        raise FileNotFoundError(
            f"found {', '.join(others)} but this Blender runs Python "
            f"{sys.version_info.major}.{sys.version_info.minor}, which needs "
            f"{MODULE_NAME}{importlib.machinery.EXTENSION_SUFFIXES[0]}")
    raise FileNotFoundError(f"no {MODULE_NAME}{importlib.machinery.EXTENSION_SUFFIXES[0]} in it")


def load_from(candidates):
    """(module, path, error) from the first (label, directory) that loads; no global state."""
    reasons = []
    # The fit's OpenMP threads sleep between parallel regions rather than spin beside Blender's own
    # threads (libgomp reads the policy once, when the module loads it); the user's setting wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    for label, directory in candidates:
        try:
            path = _find_in(directory)
        except OSError as e:
            reasons.append(f"{label} ({directory}): {e}")
            continue
        try:
            spec = importlib.util.spec_from_file_location(MODULE_NAME, path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
        except Exception as e:  # ImportError: missing libraries, wrong ABI, undefined symbols
            reasons.append(f"{label} ({path}): {type(e).__name__}: {e}")
            continue
        return module, path, ""
    if not reasons:
        reasons.append("no folder to search")
    return None, "", "the compiled module _tsplinemm could not be loaded. Tried: " + "; ".join(reasons)


def load(retry=False):
    """Loads the module (once); returns it or None. retry=True tries again after a failure."""
    global _module, _source, _error
    if _module is not None or (not retry and _error != "not loaded yet"):
        return _module
    already = sys.modules.get(MODULE_NAME)
    if already is not None and hasattr(already, "load_model"):
        # An extension module cannot be loaded twice in one process: reuse it (e.g. after the
        # add-on was disabled and enabled again).
        _module, _source, _error = already, getattr(already, "__file__", "?"), ""
        return _module
    module, path, error_text = load_from(candidate_dirs())
    if module is not None:
        sys.modules[MODULE_NAME] = module
    _module, _source, _error = module, path, error_text
    return module


def get():
    """The loaded module; raises NativeUnavailable with the reason otherwise."""
    module = load()
    if module is None:
        raise NativeUnavailable(_error)
    return module


def available():
    return load() is not None


def error():
    """Why loading failed ('' when loaded)."""
    load()
    return _error


def source():
    """Path of the loaded module file ('' when not loaded)."""
    return _source
