"""The scanner-like generator (scanner.py) makes what it says: triangles bridge the lips and the
nostrils, open eyes show the eyeballs, the crop ends at the chin, the pixels are anisotropic, the
units and the head's axes are what it returns, and the clicks carry 0.5 % of noise."""
import numpy as np
import pytest

import scanner
import synthetic as syn

FRONTAL = scanner.CASES["hair+shoulders, eyes open, frontal, mm"]
CROP = scanner.CASES["face-only crop, low resolution, eyes closed, turned 30-40°, m"]


@pytest.fixture(scope="module")
def facekit(tsm, ict_dir):
    return tsm.read_facekit(ict_dir, identity_modes=100, expressions=["eyeBlink_L", "eyeBlink_R"])


def off_surface(tsm, facekit, scan, case):
    """Each scan triangle's centre: its distance to the true face surface (% of the eye distance)
    and its position in the head's frame (cm), with the true face there."""
    centres = scan["vertices"][scan["faces"]].mean(axis=1)
    gap = syn.SurfaceDistance(tsm, scan["truth"], syn.face_triangles(facekit))(centres) / scan["eye"] * 100
    return gap, syn.apply(scan["head_frame"], centres), syn.apply(scan["head_frame"], scan["truth"])


def near(points, centre, radius):
    return np.linalg.norm(points[:, :2] - centre[:2], axis=1) < radius


def test_triangles_bridge_the_lips_and_nostrils_not_the_forehead(tsm, facekit):
    scan = scanner.scanner_scan(facekit, np.random.default_rng(1), FRONTAL)
    gap, centres, truth = off_surface(tsm, facekit, scan, FRONTAL)
    eye = scan["eye"] / FRONTAL["units"]
    lm = facekit.landmarks68
    forehead = gap[near(centres, truth[lm[27]] + [0, 0.3 * eye, 0], 0.15 * eye)]
    lips = gap[near(centres, truth[lm[[62, 66]]].mean(axis=0), 0.08 * eye)]
    nostrils = gap[near(centres, truth[lm[[31, 35]]].mean(axis=0), 0.12 * eye)]
    assert len(forehead) > 100 and forehead.max() < 0.6  # on the surface, within the noise
    assert lips.max() > 2 * forehead.max()  # a bridge over the gap between the lips
    assert nostrils.max() > 3 * forehead.max()
    # Open eyes: the scanner sees the eyeballs, which the face surface does not hold.
    for k in (37, 44):
        assert gap[near(centres, truth[lm[k]], 0.06 * eye)].max() > 3.0


def test_closed_eyes_are_covered_and_the_crop_ends_at_the_chin(tsm, facekit):
    scan = scanner.scanner_scan(facekit, np.random.default_rng(2), CROP)
    gap, centres, truth = off_surface(tsm, facekit, scan, CROP)
    eye = scan["eye"] / CROP["units"]
    lm = facekit.landmarks68
    for k in (37, 44):
        lid = gap[near(centres, truth[lm[k]], 0.06 * eye)]
        assert len(lid) and lid.max() < 2.0
    head = syn.apply(scan["head_frame"], scan["vertices"])
    below_chin = (truth[lm[8], 1] - head[:, 1].min()) / eye
    assert 0.0 < below_chin < 0.07  # cut 5 % of the eye distance below the chin, nothing further
    brows = truth[lm[[19, 24]], 1].mean()
    assert head[:, 1].max() < brows + 0.47 * eye  # and above the brows
    assert np.abs(head[:, 0]).max() < 0.87 * eye  # and at the temples
    assert abs(scan["turn"]) >= 30 and 500 < len(scan["vertices"]) < 5000


def test_units_axes_pixels_and_clicks(tsm, facekit):
    rng = np.random.default_rng(3)
    scan = scanner.scanner_scan(facekit, rng, FRONTAL)
    # The head's axes, as returned, map the head frame's +Y / +Z into the file.
    to_file = np.linalg.inv(scan["head_frame"])
    rot = to_file[:3, :3] / FRONTAL["units"]
    assert np.allclose(rot @ [0, 1, 0], scan["up"]) and np.allclose(rot @ [0, 0, 1], scan["forward"])
    assert np.allclose(rot.T @ rot, np.eye(3), atol=1e-9)
    # mm: the eye-corner distance of an adult (ICT's ~9 cm), 10 x the head frame's.
    assert 70 < scan["eye"] < 110
    # Clicks: the five the CLI needs, 0.5 % of the eye distance of noise (3-D rms).
    assert tuple(scan["indices"]) == scanner.REQUIRED_FIVE
    clicks = np.linalg.norm(scan["landmarks"] - scan["truth"][facekit.landmarks68[scan["indices"]]], axis=1)
    assert 0.0005 * scan["eye"] < np.sqrt((clicks ** 2).mean()) < 0.012 * scan["eye"]
    # Anisotropic pixels: the scan's points, seen along the scanner's view, lie on a grid whose
    # rows are `aspect` x further apart than its columns (nearest neighbour spacing per axis).
    head = syn.apply(scan["head_frame"], scan["vertices"])
    edges = head[scan["faces"][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)]
    step = np.abs(edges[:, 0] - edges[:, 1])
    frontal_edges = step[:, 2] < 0.2 * np.linalg.norm(step[:, :2], axis=1)
    horizontal = step[frontal_edges & (step[:, 1] < 0.3 * step[:, 0]), 0]
    vertical = step[frontal_edges & (step[:, 0] < 0.3 * step[:, 1]), 1]
    ratio = np.median(vertical) / np.median(horizontal)
    assert 0.6 * FRONTAL["aspect"] < ratio < 1.4 * FRONTAL["aspect"]


def test_seen_vertices_are_what_the_view_covers_and_scores_keep_to_them(tsm, facekit):
    case = scanner.CASES["neck+shoulders, eyes closed, turned <15°, cm"]  # no hair over the forehead
    scan = scanner.scanner_scan(facekit, np.random.default_rng(1), case)
    seen = scanner.seen_vertices(tsm, scan)
    truth = syn.apply(scan["head_frame"], scan["truth"][:syn.NARROW_VERTICES])
    eye = scan["eye"] / case["units"]
    lm = facekit.landmarks68
    forehead = near(truth, truth[lm[27]] + [0, 0.3 * eye, 0], 0.15 * eye) & (truth[:, 2] > truth[lm[27], 2] - 0.2 * eye)
    assert forehead.sum() > 20 and seen[forehead].all()
    # Behind the line between the nostril wings (the nostrils' insides, bridged over) little is seen.
    alar = truth[lm[[31, 35]]].mean(axis=0)
    nostrils = (np.linalg.norm(truth - alar, axis=1) < 0.15 * eye) & (truth[:, 2] < alar[2])
    assert nostrils.sum() > 20 and seen[nostrils].mean() < 0.2
    # Scores over the seen vertices only do not move when the unseen ones do.
    tris = syn.face_triangles(facekit)
    fitted = scan["truth"].copy()
    fitted[:syn.NARROW_VERTICES][~seen] += 0.1 * scan["eye"] * np.array([0.0, 0.0, 1.0])
    masked = syn.scores(tsm, fitted, scan["truth"], tris, tris, scan["eye"], mask=seen)
    whole = syn.scores(tsm, fitted, scan["truth"], tris, tris, scan["eye"])
    assert masked["correspondence_pct"] < 1e-9 and whole["correspondence_pct"] > 1.0
    assert masked["fit_to_truth_pct"] < 0.05 < whole["fit_to_truth_pct"]


def test_covered_clicks_are_the_inner_landmarks_the_scan_covers(tsm, facekit):
    case = scanner.CASES["neck+hair, eyes open, turned 30-40°, mm"]
    scan = scanner.scanner_scan(facekit, np.random.default_rng(3), case)
    idx, clicks = scanner.covered_clicks(tsm, facekit, scan, np.random.default_rng(0))
    assert set(scanner.REQUIRED_FIVE) <= set(idx.tolist()) and idx.min() >= 17
    assert {27, 28, 29, 30, 51} <= set(idx.tolist())  # the nose ridge and the upper lip face the view
    assert 20 < len(idx) < 51  # the turn and the bridged creases hide some
    off = np.linalg.norm(clicks - scan["truth"][facekit.landmarks68[idx]], axis=1) / scan["eye"] * 100
    assert off.max() < 2.0 and 0.1 < off.mean() < 0.6  # 0.5 % click noise
