"""scripts/bench_one_shot.py: one-shot `tsplinemm fit` calls and, in the same turns, another
program's runs (--other), so that a ratio compares calls that share the machine's state."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent.parent
SCRIPT = REPO / "scripts" / "bench_one_shot.py"


def run_bench(cli, model, scan_dir, tmp_path, *extra):
    landmarks = tmp_path / "five.txt"
    rows = np.loadtxt(scan_dir / "DemoFaceLandmarks.csv", delimiter=",")
    landmarks.write_text("".join(f"{i} {x} {y} {z}\n" for i, (x, y, z) in zip((39, 42, 30, 48, 54), rows)))
    return subprocess.run([sys.executable, str(SCRIPT), "--model", str(model), "--scan",
                           str(scan_dir / "DemoFace_10K.obj"), "--landmarks", str(landmarks),
                           "--variant", f"tsplinemm:BIN={cli}", *extra],
                          capture_output=True, text=True)


def test_another_program_is_timed_in_the_same_turns(cli, small_model, scan_dir, tmp_path):
    calls = tmp_path / "calls.txt"
    other = f"{sys.executable} -c \"open('{calls}', 'a').write('call\\n')\""
    run = run_bench(cli, small_model[0], scan_dir, tmp_path, "--runs", "2", "--other", f"marker={other}")
    assert run.returncode == 0, run.stderr
    figures = json.loads(run.stdout)["variants"]
    assert list(figures) == ["tsplinemm", "marker"]
    assert calls.read_text() == "call\ncall\n"  # once per turn
    for label in figures:
        assert 0 < figures[label]["wall_best_s"] <= figures[label]["wall_median_s"]


def test_another_program_that_fails_or_is_missing_is_a_one_line_error(cli, small_model, scan_dir, tmp_path):
    failing = run_bench(cli, small_model[0], scan_dir, tmp_path, "--runs", "1", "--other",
                        f"broken={sys.executable} -c \"import sys; sys.exit('no scan here')\"")
    assert failing.returncode != 0 and failing.stdout == ""
    assert failing.stderr.strip() == "bench_one_shot.py: variant 'broken' failed: no scan here"
    missing = run_bench(cli, small_model[0], scan_dir, tmp_path, "--runs", "1", "--other",
                        f"gone={tmp_path / 'no_such_program'}")
    assert missing.returncode != 0 and len(missing.stderr.strip().splitlines()) == 1
    assert "variant 'gone' could not start" in missing.stderr
    for spec in ("no-command", "=true", "tsplinemm=true"):
        bad = run_bench(cli, small_model[0], scan_dir, tmp_path, "--runs", "1", "--other", spec)
        assert bad.returncode != 0 and len(bad.stderr.strip().splitlines()) == 1, spec
