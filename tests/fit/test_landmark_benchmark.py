"""The MeshMonk benchmark's midline landmarks (tests/data/meshmonk_midline_landmarks.txt) are what
scripts/profile_landmarks.py places on the scan, and lie on it between the scan's own landmarks."""
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent.parent
DATA = REPO / "tests" / "data" / "meshmonk_midline_landmarks.txt"


def test_the_stored_midline_landmarks_are_what_the_script_places(tsm, scan_dir, tmp_path):
    out = tmp_path / "midline.txt"
    subprocess.run([sys.executable, str(REPO / "scripts" / "profile_landmarks.py"), "--scan",
                    str(scan_dir / "DemoFace_10K.obj"), "--landmarks", str(scan_dir / "DemoFaceLandmarks.csv"),
                    "--out", str(out)], check=True, capture_output=True)
    assert out.read_text() == DATA.read_text()
    stored = tsm.read_landmarks(str(DATA))
    points = dict(zip(stored.indices.tolist(), stored.positions))
    five = dict(zip((39, 42, 30, 48, 54), np.loadtxt(scan_dir / "DemoFaceLandmarks.csv", delimiter=",")))
    # The profile's nose tip is the landmark file's, within 1.5 mm.
    assert np.linalg.norm(points[30] - five[30]) < 1.5
    # Top to bottom: nose bridge above the eye corners' midpoint minus 12 mm, then the nose tip,
    # subnasale, upper lip, stomion, lower lip; the lips about the mouth corners' height.
    heights = [points[k][1] for k in (27, 30, 33, 51, 62, 57)]
    assert heights == sorted(heights, reverse=True)
    assert abs(points[62][1] - (five[48][1] + five[54][1]) / 2) < 10
    # On the scan: each within 3 mm of a scan vertex (the scan's vertices are ~2-3 mm apart).
    mesh = tsm.read_mesh(str(scan_dir / "DemoFace_10K.obj"))
    index = tsm.PointCloudIndex(mesh.vertices)
    _, squared = index.nearest(np.array(list(points.values())))
    assert np.sqrt(squared).max() < 3.0
