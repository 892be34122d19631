"""The MeshMonk benchmark's midline landmarks (tests/data/meshmonk_midline_landmarks.txt) are what
scripts/profile_landmarks.py places on the scan, and lie on it between the scan's own landmarks."""
import json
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


def test_the_benchmark_writes_each_fits_landmarks(tsm, cli, small_model, scan_dir, ict_dir, tmp_path):
    # The benchmark with the small model: the figures as JSON, and each fit's landmarks at the 19
    # points placed by eye; the fit given the CLI's five keeps them within 3 mm of where they were
    # given (other rows of the 68 lie centimetres away).
    out = tmp_path / "landmarks"
    run = subprocess.run([sys.executable, str(REPO / "scripts" / "landmark_benchmark.py"), "--model",
                          str(small_model[0]), "--build", str(Path(cli).parent), "--scans", str(scan_dir), "--ict",
                          str(ict_dir), "--json", str(tmp_path / "figures.json"), "--landmarks-out", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    figures = json.loads((tmp_path / "figures.json").read_text())
    assert 0 < figures["means_mm"]["by eye, held out: CLI's five given"] < 10
    hand = REPO / "tests" / "data" / "meshmonk_hand_landmarks"
    first, second = (tsm.read_landmarks(str(hand / f"{p}.txt")) for p in "ab")
    by_eye = dict(zip(first.indices.tolist(), (np.asarray(first.positions) + np.asarray(second.positions)) / 2))
    for stem in ("files_five", "cli_five", "landmark_free"):
        written = tsm.read_landmarks(str(out / f"{stem}.txt"))
        assert sorted(written.indices.tolist()) == sorted(by_eye)
    cli = tsm.read_landmarks(str(out / "cli_five.txt"))
    cli_points = dict(zip(cli.indices.tolist(), cli.positions))
    assert max(np.linalg.norm(cli_points[k] - by_eye[k]) for k in (36, 45, 30, 48, 54)) < 3.0


def test_a_landmarks_folder_that_cannot_be_made_is_a_one_line_error(tmp_path):
    taken = tmp_path / "a file"
    taken.write_text("not a folder")
    run = subprocess.run([sys.executable, str(REPO / "scripts" / "landmark_benchmark.py"), "--landmarks-out",
                          str(taken / "landmarks")], capture_output=True, text=True)
    assert run.returncode != 0
    assert run.stderr.strip().count("\n") == 0 and "cannot make the folder" in run.stderr, run.stderr
    assert taken.read_text() == "not a folder"
