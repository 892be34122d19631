"""Runs the add-on's Blender test suite (run_blender_tests.py) in `blender -b` as a subprocess."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
needs_blender = pytest.mark.skipif(shutil.which("blender") is None,
                                   reason="`blender` is not installed (Debian package blender)")


def run_blender(script, *args):
    """`blender -b` running a Python script from the repository, with Blender's own Python."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)  # Blender's Python must not pick up this interpreter's packages
    return subprocess.run(["blender", "-b", "--factory-startup", "--python-exit-code", "1",
                           "--python", str(script), "--", *args],
                          cwd=HERE.parent.parent, env=env, capture_output=True, text=True, timeout=600)


@needs_blender
def test_addon_suite_passes_inside_blender():
    proc = run_blender(HERE / "run_blender_tests.py")
    output = proc.stdout + proc.stderr
    sys.stdout.write(output[-4000:])
    assert proc.returncode == 0, f"Blender tests failed (exit {proc.returncode}):\n{output[-20000:]}"
    assert " passed" in output and "pytest exit code 0" in output


def run_addon_bench(*args):
    return run_blender(HERE.parent.parent / "scripts" / "bench_addon.py", *args)


@needs_blender
def test_addon_benchmark_reports_the_face_of_the_model_it_is_given(small_model, tmp_path):
    """scripts/bench_addon.py (the README's add-on figures): JSON for the face it built, its keys
    derived from the cage (the script checks the Scan key against S = B·P); a missing or broken
    model file is one line and a non-zero exit."""
    import json

    path, built = small_model
    proc = run_addon_bench("--model", str(path), "--rounds", "2", "--repeats", "1")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    report = json.loads(proc.stdout[proc.stdout.index("{\n"):proc.stdout.rindex("}") + 1])
    assert report["control_points"] == built["control_points"]
    assert report["surface_vertices"] == 9409
    assert report["shape_keys"] == 2 + 2  # Basis, Scan, jawOpen, mouthSmile_L
    for key in ("plain_updates_per_s", "live_keys_updates_per_s", "full_updates_per_s", "catch_up_ms", "export_s",
                "capture_import_s",
                "edit_mode_drag_updates_per_s", "edit_mode_catch_up_ms", "edit_mode_showing_keys_updates_per_s",
                "edit_mode_full_updates_per_s"):
        assert report[key] > 0
    assert report["showing_keys"] == 2  # both expression keys of that model
    assert 0 < report["cage_handles"] < report["control_points"] and 1.0 < report["cage_handle_extent"] < 1.5
    missing = run_addon_bench("--model", str(tmp_path / "none.tsmm"))
    assert missing.returncode != 0 and "none.tsmm not found" in missing.stdout + missing.stderr
    (tmp_path / "junk.tsmm").write_text("not a model\n")
    junk = run_addon_bench("--model", str(tmp_path / "junk.tsmm"))
    output = junk.stdout + junk.stderr
    assert junk.returncode != 0 and "bench_addon.py: " in output and "not a tsplinemm model" in output
    assert "Traceback" not in output
