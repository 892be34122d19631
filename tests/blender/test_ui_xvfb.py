"""The add-on through a real Blender window (Xvfb, software OpenGL): ui_session.py imports the
MeshMonk scan, adds a face on it, places landmarks, fits, moves a cage vertex in Edit Mode, pulls
the surface by simulated mouse events, exports the keys and runs Fit Sequence through its file
browser (cancelled with Esc once, then to the end), with Blender's event loop running between the steps. Any Python error in the
console fails the test; the screenshots of each step go to out/ui/."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import synthetic as syn  # noqa: E402
OUT = REPO / "out" / "ui"


@pytest.mark.skipif(shutil.which("blender") is None or shutil.which("xvfb-run") is None,
                    reason="needs `blender` and `xvfb-run` (Debian packages blender, xvfb)")
def test_a_session_in_a_real_window_has_no_errors(tsm, small_model, scan_dir, ict_dir, tmp_path):
    model, _built = small_model
    frames = tmp_path / "frames"  # four frames of one person for Fit Sequence
    frames.mkdir()
    facekit = tsm.read_facekit(ict_dir, identity_modes=100, expressions=["jawOpen", "mouthSmile_L"])
    for k, f in enumerate(syn.sequence(facekit, 3, frames=4)):
        tsm.write_ply(str(frames / f"f{k}.ply"), tsm.Mesh(f["vertices"], f["faces"]))
        tsm.write_landmarks(str(frames / f"f{k}_landmarks.txt"), f["landmark_indices"], f["landmark_positions"])
    OUT.mkdir(parents=True, exist_ok=True)
    for old in OUT.glob("*"):
        old.unlink()
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    # A file given on the command line: no splash screen over the window.
    start = OUT / "start.blend"
    subprocess.run(["blender", "-b", "--factory-startup", "--python-expr",
                    f"import bpy; bpy.ops.wm.save_as_mainfile(filepath={str(start)!r})"],
                   env=env, capture_output=True, check=True, timeout=120)
    proc = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1600x1000x24", "blender", "--factory-startup",
                           "--enable-event-simulate", str(start), "--python", str(HERE / "ui_session.py"), "--", "--out", str(OUT), "--model", str(model),
                           "--scan", str(scan_dir / "DemoFace_10K.obj"), "--frames", str(frames)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    console = proc.stdout + proc.stderr
    errors = [line for line in console.splitlines()
              if "Traceback" in line or line.startswith(("Error", "ERROR")) or "Exception" in line]
    assert "UI-SESSION OK" in console, console[-6000:]
    assert not errors, "\n".join(errors) + "\n" + console[-6000:]
    report = json.loads((OUT / "ui_session.json").read_text())
    assert report["ok"] and report["edit_mode_max_error"] < 1e-3
    assert "% of the eye distance" in report["fit_summary"] and " mm " in report["fit_summary"]
    for step in report["steps"]:
        assert (OUT / f"{step}.png").stat().st_size > 10000, step  # a real picture of the window
    assert len(report["steps"]) == 9
    assert report["sequence_frames"] == 4 and "% of the eye distance" in report["sequence_summary"]
    assert report["sequence_cancelled_after"].startswith("frame ")  # Esc while it ran: nothing changed
    assert report["pull_moved"] > 0 and report["pull_max_error"] < 1e-3  # the modal pull, by mouse events
