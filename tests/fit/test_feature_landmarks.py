"""Landmarks found on the scan's own midline profile (targets.feature_landmarks): on the MeshMonk
scan, whose short columella over a tall upper lip lets the template's nose base slide down the
lip, the fitted subnasale lands where the placements by eye put it; given landmarks stay the
user's; the report lists what was found (the lip line, off by default, only on a closed mouth); the
upper lip's apex, off by default, sets the upper lip's height."""
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent.parent
HAND = REPO / "tests" / "data" / "meshmonk_hand_landmarks"
OFF = {"targets": {"feature_landmarks": {"subnasale": False, "lip_line": False}}}
UPPER_LIP = {"targets": {"feature_landmarks": {"upper_lip": True}}}
LIP_LINE = {"targets": {"feature_landmarks": {"lip_line": True, "last_round": 2}}}


@pytest.fixture(scope="module")
def meshmonk(tsm, scan_dir, ict_dir, small_model):
    mesh = tsm.read_mesh(str(scan_dir / "DemoFace_10K.obj"))
    first, second = (tsm.read_landmarks(str(HAND / f"{p}.txt")) for p in "ab")
    by_eye = dict(zip(first.indices.tolist(), (np.asarray(first.positions) + np.asarray(second.positions)) / 2))
    rows = np.asarray(tsm.read_facekit(str(ict_dir)).landmarks68)
    return mesh, by_eye, rows, tsm.Fitter(tsm.load_model(str(small_model[0])))


def fit(meshmonk, given, options=None):
    mesh, by_eye, rows, fitter = meshmonk
    fitted = fitter.fit(mesh.vertices, mesh.faces, np.array(given), np.array([by_eye[k] for k in given]),
                        options=options or {})
    return fitted, {k: float(np.linalg.norm(fitted["fitted"][rows[k]] - p)) for k, p in by_eye.items()}


def test_the_nose_base_lands_on_the_scans_own_subnasale(meshmonk):
    found, on = fit(meshmonk, [36, 45, 30, 48, 54])
    off_fit, off = fit(meshmonk, [36, 45, 30, 48, 54], OFF)
    assert found["report"]["feature_landmarks"] == [33]
    assert off_fit["report"]["feature_landmarks"] == []
    # The nose base: the surface alone leaves it on the upper lip, over 3 mm from the subnasale
    # by eye; matched in the first round, it comes up, its neighbours 32 / 34 with it (this small
    # test model: 10 identity modes); kept through every round, closer still.
    assert on[33] < off[33] - 0.5 and off[33] > 3.0
    assert np.mean([on[k] for k in (32, 34)]) < np.mean([off[k] for k in (32, 34)]) - 0.4
    kept_fit, kept = fit(meshmonk, [36, 45, 30, 48, 54], {"targets": {"feature_landmarks": {"last_round": 2}}})
    assert kept[33] < 2.5
    # The surface does not pay for it.
    assert found["report"]["mean_distance"] < 1.01 * off_fit["report"]["mean_distance"]


def test_a_given_landmark_is_the_users_not_the_profiles(meshmonk):
    mesh, by_eye, rows, _ = meshmonk
    moved = dict(by_eye)
    moved[33] = by_eye[33] + np.array([0.0, -3.0, 0.0])  # the user's subnasale, 3 mm lower
    meshmonk_moved = (mesh, moved, rows, meshmonk[3])
    found, _ = fit(meshmonk_moved, [36, 45, 30, 48, 54, 33], LIP_LINE)
    assert found["report"]["feature_landmarks"] == [62, 66]  # the lip line: the mouth is closed
    assert np.linalg.norm(found["fitted"][rows[33]] - moved[33]) < 2.0


def test_the_lip_line_sets_the_inner_lips_height_on_a_closed_mouth(meshmonk):
    mesh, by_eye, rows, _ = meshmonk
    with_line, on = fit(meshmonk, [36, 45, 30, 48, 54], LIP_LINE)
    assert with_line["report"]["feature_landmarks"] == [33, 62, 66]
    # Both inner lips at the crease's height: the stomion by eye within 1 mm of their mean's
    # height (the placements' own spread there is 0.3 mm).
    lips = (with_line["fitted"][rows[62]] + with_line["fitted"][rows[66]]) / 2
    assert abs(lips[1] - by_eye[62][1]) < 1.0
    # The subnasale alone draws the upper lip up with the nose base; the lip line holds the lips.
    _, sub = fit(meshmonk, [36, 45, 30, 48, 54], {"targets": {"feature_landmarks": {"last_round": 2}}})
    assert np.mean([on[k] for k in (51, 57, 62)]) < np.mean([sub[k] for k in (51, 57, 62)])


def test_a_feature_far_from_the_start_is_not_the_faces(meshmonk):
    # The scan's subnasale lies some mm above where the start puts the template's: with the
    # shift allowed smaller than that, it is left out and the fit is the one without it.
    found, on = fit(meshmonk, [36, 45, 30, 48, 54], {"targets": {"feature_landmarks": {"max_shift": 0.01}}})
    _, off = fit(meshmonk, [36, 45, 30, 48, 54], OFF)
    assert found["report"]["feature_landmarks"] == []
    assert on == off


def test_the_upper_lips_apex_sets_its_height(meshmonk):
    # The template's upper lip is shorter than this scan's: by default its vermilion border
    # (50-52) sits above the placements by eye; the apex matched by height brings it down onto
    # them; the surface stays as close to the scan (this small test model; the default model's
    # MeshMonk skin comes closer, docs/landmark_benchmark.md).
    with_apex, on = fit(meshmonk, [36, 45, 30, 48, 54], UPPER_LIP)
    without, off = fit(meshmonk, [36, 45, 30, 48, 54])
    assert with_apex["report"]["feature_landmarks"] == [33, 51]
    _, by_eye, rows, _ = meshmonk
    height = {name: np.mean([r["fitted"][rows[k]][1] - by_eye[k][1] for k in (50, 51, 52)])
              for name, r in (("on", with_apex), ("off", without))}
    assert height["off"] > 0.5 and abs(height["on"]) < 0.7 * height["off"]
    assert np.mean([on[k] for k in (50, 51, 52)]) < np.mean([off[k] for k in (50, 51, 52)])
    assert with_apex["report"]["mean_distance"] < 1.02 * without["report"]["mean_distance"]
