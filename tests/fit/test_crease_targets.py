"""Targets at the template's creases (targets.crease_depth, fit/crease_targets.h): on scans whose
triangles bridge the inner eye corners' pits, as a single view's do, the fitted corners stay
behind the bridge instead of sitting on it."""
import numpy as np
import pytest

import scanner

INNER_EYE_CORNERS = (39, 42)


@pytest.fixture(scope="module")
def facekit(tsm, ict_dir):
    return tsm.read_facekit(str(ict_dir))


def corner_figures(facekit, fit, scan):
    """The inner eye corners' mean error and mean forward offset (eye distances, head frame)."""
    rows = np.asarray(facekit.landmarks68)[list(INNER_EYE_CORNERS)]
    offset = np.asarray(fit["fitted"])[rows] - scan["truth"][rows]
    rotation = scan["head_frame"][:3, :3] / np.cbrt(np.linalg.det(scan["head_frame"][:3, :3]))
    forward = (offset @ rotation.T)[:, 2]
    return np.linalg.norm(offset, axis=1).mean() / scan["eye"], forward.mean() / scan["eye"]


def test_the_inner_eye_corners_stay_behind_the_bridge(tsm, small_model, facekit):
    fitter = tsm.Fitter(tsm.load_model(str(small_model[0])))

    def figures(fit, scan):
        per_vertex = np.linalg.norm(np.asarray(fit["fitted"]) - scan["truth"], axis=1).mean() / scan["eye"]
        return (*corner_figures(facekit, fit, scan), per_vertex)

    capped, free = scanner.compare_rule(fitter, facekit, np.random.default_rng(3),
                                        {"targets": {"crease_depth": 0}}, figures)
    assert free[1] > 0.004  # without the bound the corners sit in front of where they are
    assert capped[1] < 0.5 * free[1]
    assert capped[0] < free[0]
    assert capped[2] <= free[2] + 0.0005  # and the face slides no more for it


def test_only_targets_on_long_edges_are_bounded_and_a_point_cloud_has_none(tsm, small_model, facekit):
    """With no edge as long as crease_bridge_edge asks, and on a point cloud (no edges: no
    bridges), the fit is the one without the bound."""
    fitter = tsm.Fitter(tsm.load_model(str(small_model[0])))
    scan = scanner.scanner_scan(facekit, np.random.default_rng(4),
                                scanner.CASES["hair+shoulders, eyes open, frontal, mm"])
    scanner.check_bridge_rule(fitter, scan, {"targets": {"crease_bridge_edge": 1e6}},
                              {"targets": {"crease_depth": 0}})
