"""Where the scripts and experiments find the build and the shared data: a flag, else the
environment variable, else the folder beside the clone (the README's table of variables)."""
import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BUILD_DIR = Path(os.environ.get("TSPLINEMM_BUILD_DIR", REPO / "build"))
ICT_DIR = Path(os.environ.get("TSPLINEMM_ICT_DIR", REPO.parent / "shared" / "ict-facekit" / "FaceXModel"))
SCAN_DIR = Path(os.environ.get("TSPLINEMM_SCAN_DIR", REPO.parent / "shared" / "scans" / "meshmonk"))


def add_arguments(parser, build=True, ict=True, scans=False):
    """Adds --build, --ict and (with scans) --scans, with the defaults above."""
    if build:
        parser.add_argument("--build", default=str(BUILD_DIR),
                            help="the build folder with tsplinemm and _tsplinemm ($TSPLINEMM_BUILD_DIR)")
    if ict:
        parser.add_argument("--ict", default=str(ICT_DIR), help="ICT-FaceKit's FaceXModel folder ($TSPLINEMM_ICT_DIR)")
    if scans:
        parser.add_argument("--scans", default=str(SCAN_DIR),
                            help="the MeshMonk demo scan's folder ($TSPLINEMM_SCAN_DIR)")


def add_evaluation_model(parser, options=True):
    """Adds --model, the evaluation's model (scripts/evaluate.py builds it), and with options
    --options, JSON fit options for every fit."""
    parser.add_argument("--model", default=str(REPO / "out" / "evaluation" / "model_id10.tsmm"),
                        help="the evaluation's model (scripts/evaluate.py builds it)")
    if options:
        parser.add_argument("--options", default="{}", help="JSON fit options for every fit, by name (FitOptions)")
