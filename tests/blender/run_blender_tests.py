"""Runs the add-on tests inside Blender:

    blender -b --factory-startup --python-exit-code 1 --python tests/blender/run_blender_tests.py [-- PYTEST ARGS]

Builds a fresh add-on zip (build_addon.write_zip: the add-on sources, the compiled module from the
build folder, and a small model built from ICT-FaceKit), installs it with Blender's own
preferences.addon_install into a temporary user scripts folder (BLENDER_USER_SCRIPTS), then runs
pytest on tests/blender/test_addon*.py in this Blender. TSPLINEMM_ADDON_ZIP=path tests a given zip
instead (e.g. dist/...zip); TSPLINEMM_BUILD_DIR / TSPLINEMM_ICT_DIR move the build and data folders.
"""
import glob
import os
import shutil
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
BUILD_DIR = os.path.abspath(os.environ.get("TSPLINEMM_BUILD_DIR", os.path.join(REPO, "build")))
ICT_DIR = os.path.abspath(os.environ.get("TSPLINEMM_ICT_DIR", os.path.join(REPO, "..", "shared", "ict-facekit",
                                                                             "FaceXModel")))
# A model small enough to build in seconds: 10 identity modes, the expressions the tests use (the
# browInnerUp halves make one ARKit key; the left eye's four gaze keys and one of the right's).
TEST_MODEL_ARGS = ["--identity-modes", "10", "--expressions",
                   "jawOpen,mouthSmile_L,mouthSmile_R,eyeBlink_L,eyeBlink_R,browInnerUp_L,browInnerUp_R,"
                   "eyeLookIn_L,eyeLookOut_L,eyeLookUp_L,eyeLookDown_L,eyeLookIn_R"]


def log(text):
    print(f"[run_blender_tests] {text}", flush=True)


def make_zip(tmp):
    sys.path.insert(0, REPO)
    import build_addon

    for attempt in range(60):  # another build may be relinking the module right now
        try:
            module = build_addon.find_module(BUILD_DIR)
            break
        except SystemExit as e:
            if attempt == 59:
                raise
            log(f"{e}; waiting")
            time.sleep(2)
    model = build_addon.build_model(BUILD_DIR, ICT_DIR, os.path.join(tmp, "test_model.tsmm"), TEST_MODEL_ARGS)
    return build_addon.write_zip(os.path.join(tmp, "tsplinemm_blender-test.zip"), module, model,
                                 build_addon.ict_notice(ICT_DIR))


def install(zip_path, tmp):
    import addon_utils
    import bpy

    scripts = os.path.join(tmp, "scripts")
    os.makedirs(scripts)
    os.environ["BLENDER_USER_SCRIPTS"] = scripts
    target = bpy.utils.user_resource("SCRIPTS", path="addons")
    if not os.path.abspath(target).startswith(os.path.abspath(scripts)):
        raise SystemExit(f"BLENDER_USER_SCRIPTS was not honoured ({target}); refusing to install there")
    result = bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
    if "FINISHED" not in result:
        raise SystemExit(f"addon_install failed: {result}")
    bpy.utils.refresh_script_paths()
    addon_utils.modules_refresh()
    folder = os.path.join(target, "tsplinemm_blender")
    if not os.path.isdir(folder):
        raise SystemExit(f"the zip did not install {folder}")
    return folder


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    start = time.time()
    tmp = tempfile.mkdtemp(prefix="tsplinemm_blender_tests_")
    try:
        zip_path = os.environ.get("TSPLINEMM_ADDON_ZIP") or make_zip(tmp)
        log(f"add-on zip {zip_path} ({time.time() - start:.1f} s)")
        folder = install(zip_path, tmp)
        log(f"installed into {folder}")
        os.environ["TSPLINEMM_TEST_ADDON_DIR"] = folder
        os.environ["TSPLINEMM_ICT_DIR"] = ICT_DIR
        import pytest

        tests = sorted(glob.glob(os.path.join(HERE, "test_addon*.py")))
        code = pytest.main([*tests, "-p", "no:cacheprovider", "--rootdir", REPO, "-q", "-rs", *argv])
    finally:
        if not os.environ.get("TSPLINEMM_KEEP_TMP"):
            shutil.rmtree(tmp, ignore_errors=True)
    log(f"pytest exit code {int(code)} after {time.time() - start:.1f} s")
    if int(code) != 0:
        sys.exit(1)


main()
