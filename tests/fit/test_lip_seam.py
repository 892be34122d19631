"""The lip seam (Model.lip_seam_vertices, targets.lip_seam_bridge_edge): what build-model marks, and
that on scans made like a single view's, whose triangles span the parted lips, dropping the seam's
pairs on those triangles in Algorithm 1's later rounds keeps the mouth from being pulled forward
onto them; a point cloud has no bridges and its fit is left as it is."""
import subprocess

import numpy as np
import pytest

import scanner

OFF = {"targets": {"lip_seam_bridge_edge": 0}}


@pytest.fixture(scope="module")
def facekit(tsm, ict_dir):
    return tsm.read_facekit(str(ict_dir))


@pytest.fixture(scope="module")
def default_model(cli, ict_dir, tmp_path_factory):
    """The default model (all identity modes and expressions): the mouth's expressions are what the
    bridge's pairs pull forward."""
    out = tmp_path_factory.mktemp("default_model") / "default.tsmm"
    run = subprocess.run([cli, "build-model", "--ict", str(ict_dir), "--out", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return out


def test_the_seam_is_the_fitting_set_along_the_inner_lip_line(tsm, small_model, facekit):
    model = tsm.load_model(str(small_model[0]))
    seam = np.asarray(model.lip_seam_vertices)
    assert len(seam) > 200 and np.all(np.diff(seam) > 0)
    assert np.isin(seam, np.asarray(facekit.vertex_sets["idx_to_fitting_verts"])).all()
    neutral = np.asarray(facekit.neutral)
    lm = np.asarray(facekit.landmarks68)
    nearest = np.argmin(np.linalg.norm(neutral[seam][:, None] - neutral[lm][None], axis=2), axis=1)
    assert np.all((nearest >= 60) & (nearest <= 67))
    assert not np.isin(seam, np.asarray(model.interior_vertices)).any()


def seam_figures(fit, scan, seam):
    """The seam's mean error and mean forward offset (eye distances, head frame), and the face's
    mean per-vertex error."""
    offset = np.asarray(fit["fitted"]) - scan["truth"]
    rotation = scan["head_frame"][:3, :3] / np.cbrt(np.linalg.det(scan["head_frame"][:3, :3]))
    error = np.linalg.norm(offset, axis=1) / scan["eye"]
    return error[seam].mean(), (offset[seam] @ rotation.T)[:, 2].mean() / scan["eye"], error.mean()


def test_the_mouth_stays_behind_the_triangles_across_the_lips(tsm, default_model, facekit):
    model = tsm.load_model(str(default_model))
    fitter, seam = tsm.Fitter(model), np.asarray(model.lip_seam_vertices)
    dropped, kept = scanner.compare_rule(fitter, facekit, np.random.default_rng(21), OFF,
                                         lambda fit, scan: seam_figures(fit, scan, seam))
    assert kept[1] > 0.005  # with the bridge's pairs the seam sits in front of where it is
    assert dropped[1] < 0.6 * kept[1]
    assert dropped[0] < 0.9 * kept[0]
    assert dropped[2] <= kept[2]  # and the face slides no more for it


def test_only_pairs_on_long_edges_are_dropped_and_a_point_cloud_has_none(tsm, small_model, facekit):
    fitter = tsm.Fitter(tsm.load_model(str(small_model[0])))
    scan = scanner.scanner_scan(facekit, np.random.default_rng(6),
                                scanner.CASES["hair+shoulders, eyes open, frontal, mm"])
    scanner.check_bridge_rule(fitter, scan, {"targets": {"lip_seam_bridge_edge": 1e6}}, OFF)
