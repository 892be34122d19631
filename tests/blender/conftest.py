# The add-on tests (test_addon*.py) run inside Blender (see run_blender_tests.py); a plain pytest
# run only collects test_in_blender.py, which launches Blender, and test_build_addon.py.
import glob
import os

try:
    import bpy  # noqa: F401
except ImportError:
    collect_ignore = [os.path.basename(p) for p in glob.glob(os.path.join(os.path.dirname(__file__), "test_addon*.py"))]
    collect_ignore += ["run_blender_tests.py", "bl_helpers.py", "bl_fixtures.py"]
else:
    from bl_fixtures import *  # noqa: F401,F403  (the fixtures)
