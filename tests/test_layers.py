"""The native layers include only downward (scripts/check_layers.py, run by every build)."""
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CHECK = REPO / "scripts" / "check_layers.py"


def run(native):
    return subprocess.run([sys.executable, str(CHECK), str(native)], capture_output=True, text=True)


def test_the_source_tree_keeps_its_layers():
    r = run(REPO / "native")
    assert r.returncode == 0, r.stderr


def write(root, rel, text):
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_an_include_that_goes_up_a_layer_fails(tmp_path):
    write(tmp_path, "include/tsplinemm/geometry/kdtree.h", '#include "tsplinemm/core/error.h"\n')
    write(tmp_path, "src/geometry/kdtree.cpp", '#include "tsplinemm/geometry/kdtree.h"\n')
    assert run(tmp_path).returncode == 0
    write(tmp_path, "src/geometry/normals.cpp", '#include "tsplinemm/fit/fit_problem.h"\n')
    r = run(tmp_path)
    assert r.returncode == 1
    assert "src/geometry/normals.cpp: includes tsplinemm/fit/ (layer geometry may use core)" in r.stderr


def test_a_folder_that_is_no_layer_fails(tmp_path):
    write(tmp_path, "src/misc/helpers.cpp", "int x;\n")
    r = run(tmp_path)
    assert r.returncode == 1 and "misc/: a folder that is no layer" in r.stderr
