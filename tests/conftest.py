"""Shared pytest fixtures: the built native module, the CLI, and the shared data folders.

The build folder defaults to ./build (the README's build) and can be moved with
TSPLINEMM_BUILD_DIR; the data folders default to ../shared next to the repository and can be
moved with TSPLINEMM_ICT_DIR / TSPLINEMM_SCAN_DIR.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
BUILD_DIR = Path(os.environ.get("TSPLINEMM_BUILD_DIR", REPO / "build")).resolve()
ICT_DIR = Path(os.environ.get("TSPLINEMM_ICT_DIR", REPO.parent / "shared" / "ict-facekit" / "FaceXModel"))
SCAN_DIR = Path(os.environ.get("TSPLINEMM_SCAN_DIR", REPO.parent / "shared" / "scans" / "meshmonk"))

sys.path.insert(0, str(BUILD_DIR))
sys.path.insert(0, str(REPO / "tests"))  # gltf_check.py


@pytest.fixture(scope="session")
def tsm():
    """The compiled _tsplinemm module from the build folder."""
    import _tsplinemm

    return _tsplinemm


@pytest.fixture(scope="session")
def cli():
    """Path of the tsplinemm executable."""
    path = BUILD_DIR / "tsplinemm"
    if not path.exists():
        pytest.fail(f"{path} is missing: build first (see README)")
    return str(path)


@pytest.fixture(scope="session")
def ict_dir():
    if not (ICT_DIR / "generic_neutral_mesh.obj").exists():
        pytest.skip(f"ICT-FaceKit folder not found at {ICT_DIR} (set TSPLINEMM_ICT_DIR)")
    return ICT_DIR


@pytest.fixture(scope="session")
def scan_dir():
    if not (SCAN_DIR / "DemoFace_10K.obj").exists():
        pytest.skip(f"MeshMonk scan folder not found at {SCAN_DIR} (set TSPLINEMM_SCAN_DIR)")
    return SCAN_DIR


@pytest.fixture(scope="session")
def small_model(cli, ict_dir, tmp_path_factory):
    """The limited subspace of the paper's Table 2 (10 identity modes, two expressions), built
    once per run by the CLI: (path, the build's JSON report). The model and fit tests share it;
    under the sanitizers a build takes ~40 s."""
    out = tmp_path_factory.mktemp("model") / "small.tsmm"
    run = subprocess.run([cli, "build-model", "--ict", str(ict_dir), "--out", str(out),
                          "--identity-modes", "10", "--expressions", "jawOpen,mouthSmile_L"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return out, json.loads(run.stdout)
