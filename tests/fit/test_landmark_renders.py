"""scripts/landmark_renders.py: a pixel picked on a render maps back to the scan point seen there,
and the stored hand-placed landmarks of the MeshMonk benchmark are what their picks place."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent.parent
SCRIPT = REPO / "scripts" / "landmark_renders.py"
HAND = REPO / "tests" / "data" / "meshmonk_hand_landmarks"
sys.path.insert(0, str(REPO / "scripts"))
import landmark_renders  # noqa: E402


def run(*arguments):
    return subprocess.run([sys.executable, str(SCRIPT), *arguments], capture_output=True, text=True)


@pytest.mark.parametrize("yaw, pitch", [(0.0, 0.0), (25.0, -10.0)])
def test_a_picked_pixel_is_the_scan_point_drawn_there(tsm, scan_dir, tmp_path, yaw, pitch):
    scan = scan_dir / "DemoFace_10K.obj"
    mesh = tsm.read_mesh(str(scan))
    vertices = np.asarray(mesh.vertices)
    nose = vertices[np.argmax(vertices[:, 2])]  # the front-most vertex: seen from every such view
    render = tmp_path / "nose.png"
    done = run("render", "--scan", str(scan), "--centre", *map(str, nose), "--width", "80", "--yaw", str(yaw),
               "--pitch", str(pitch), "--pixels", "400", "--out", str(render))
    assert done.returncode == 0, done.stderr
    view = json.loads(Path(str(render) + ".view.json").read_text())
    assert view["pixels"] == 400 and view["yaw_degrees"] == yaw
    # Picks at the centre and 40 px right of it: the centre pixel shows the nose vertex (within a
    # pixel, 0.2 mm, across the view and the surface's slope along it); the other lies 8 mm
    # (40 px) to the side of it across the view.
    (tmp_path / "picks.txt").write_text("# two picks\n30 nose.png 200 200\n35 nose.png 240 200\n")
    done = run("place", "--scan", str(scan), "--picks", str(tmp_path / "picks.txt"), "--out", str(tmp_path / "lm.txt"))
    assert done.returncode == 0, done.stderr
    placed = tsm.read_landmarks(str(tmp_path / "lm.txt"))
    points = dict(zip(placed.indices.tolist(), placed.positions))
    assert set(points) == {30, 35}
    rotation = landmark_renders.view_rotation(yaw, pitch)
    across = (points[30] - nose) @ rotation.T
    assert np.hypot(across[0], across[1]) < 0.3 and abs(across[2]) < 1.0
    side = (points[35] - points[30]) @ rotation.T
    assert abs(side[0] - 8.0) < 0.3 and abs(side[1]) < 0.3
    # Both on the scan's surface: within the scan's vertex spacing of a vertex.
    _, squared = tsm.PointCloudIndex(vertices).nearest(np.array([points[30], points[35]]))
    assert np.sqrt(squared).max() < 3.0


def test_bad_picks_are_refused_in_one_line(scan_dir, tmp_path):
    scan = str(scan_dir / "DemoFace_10K.obj")
    (tmp_path / "short.txt").write_text("30 nose.png 200\n")
    done = run("place", "--scan", scan, "--picks", str(tmp_path / "short.txt"), "--out", str(tmp_path / "a.txt"))
    assert done.returncode != 0 and "expected INDEX RENDER.png PX PY" in done.stderr
    (tmp_path / "unrendered.txt").write_text("30 missing.png 10 10\n")
    done = run("place", "--scan", scan, "--picks", str(tmp_path / "unrendered.txt"), "--out", str(tmp_path / "b.txt"))
    assert done.returncode != 0 and "render it first" in done.stderr
    assert not (tmp_path / "a.txt").exists() and not (tmp_path / "b.txt").exists()
    done = run("render", "--scan", scan, "--centre", "0", "0", "0", "--width", "-1", "--out", str(tmp_path / "c.png"))
    assert done.returncode != 0 and "--width must be positive" in done.stderr
    for flag, what in (("--view", "--view: cannot read"), ("--mark", "--mark:")):
        arguments = ["--centre", "0", "0", "0", "--width", "10"] if flag == "--mark" else []
        done = run("render", "--scan", scan, flag, str(tmp_path / "missing.txt"), *arguments, "--out", str(tmp_path / "d.png"))
        assert done.returncode != 0 and what in done.stderr and len(done.stderr.strip().splitlines()) == 1
    done = run("render", "--scan", str(tmp_path / "missing.obj"), "--centre", "0", "0", "0", "--width", "10",
               "--out", str(tmp_path / "e.png"))
    assert done.returncode != 0 and len(done.stderr.strip().splitlines()) == 1
    assert not any(tmp_path.glob("*.png"))


@pytest.mark.parametrize("placement", ["a", "b"])
def test_the_stored_hand_landmarks_are_what_their_picks_place(tsm, scan_dir, tmp_path, placement):
    out = tmp_path / f"{placement}.txt"
    done = run("place", "--scan", str(scan_dir / "DemoFace_10K.obj"), "--picks", str(HAND / placement / "picks.txt"),
               "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert out.read_text() == (HAND / f"{placement}.txt").read_text()


def test_the_two_placements_are_the_same_nineteen_landmarks_and_agree(tsm):
    first, second = (tsm.read_landmarks(str(HAND / f"{p}.txt")) for p in "ab")
    expected = [8, 27, 30, 31, 32, 33, 34, 35, 36, 39, 42, 45, 48, 50, 51, 52, 54, 57, 62]
    assert first.indices.tolist() == expected and second.indices.tolist() == expected
    spread = np.linalg.norm(np.asarray(first.positions) - np.asarray(second.positions), axis=1)
    # Independent placements of the same definitions: within a few mm each (the scan's vertex
    # spacing is 2-3 mm), and the subject's right / left in the right order on both.
    assert spread.max() < 6.0 and spread.mean() < 2.5
    for positions in (np.asarray(first.positions), np.asarray(second.positions)):
        x = dict(zip(expected, positions[:, 0]))
        assert x[36] < x[39] < x[42] < x[45] and x[31] < x[33] < x[35] and x[48] < x[62] < x[54]


def test_a_view_renders_again_from_its_file(scan_dir, tmp_path):
    view = HAND / "a" / "mouth60.png.view.json"
    done = run("render", "--scan", str(scan_dir / "DemoFace_10K.obj"), "--view", str(view), "--out", str(tmp_path / "m.png"))
    assert done.returncode == 0, done.stderr
    assert json.loads(Path(str(tmp_path / "m.png") + ".view.json").read_text()) == json.loads(view.read_text())
