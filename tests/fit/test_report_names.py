"""The fit report's expression weights, named as the add-on names the keys (`--names`)."""
import json
import subprocess

import numpy as np
import pytest

import synthetic as syn


@pytest.fixture(scope="module")
def smile_scan(tsm, ict_dir, tmp_path_factory):
    """A face with jawOpen 0.5 and mouthSmile_L 0.6 (the small model's two expressions)."""
    facekit = tsm.read_facekit(ict_dir, identity_modes=10, expressions=["jawOpen", "mouthSmile_L"])
    rng = np.random.default_rng(5)
    posed, _ = syn.draw_face(facekit, rng, expressions={"jawOpen": 0.5, "mouthSmile_L": 0.6})
    tris = syn.face_triangles(facekit)
    idx, lm = syn.landmark_clicks(facekit, posed, rng)
    folder = tmp_path_factory.mktemp("names")
    scan, marks = folder / "smile.ply", folder / "smile.lm"
    tsm.write_ply(str(scan), tsm.Mesh(posed, tris))
    tsm.write_landmarks(str(marks), idx, lm)
    return scan, marks


def fit_report(cli, model, scan, marks, out_dir, *flags):
    report = out_dir / "report.json"
    run = subprocess.run([cli, "fit", "--model", str(model), "--scan", str(scan), "--landmarks", str(marks),
                          "--out", str(out_dir / "fit.obj"), "--report", str(report), *flags],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return json.loads(report.read_text())


def test_report_names_the_fitted_expressions_in_each_style(cli, small_model, smile_scan, tmp_path):
    model = small_model[0]
    arkit = fit_report(cli, model, *smile_scan, tmp_path)  # default: ARKit
    assert set(arkit["expressions"]) == {"jawOpen", "mouthSmileLeft"}
    # The weights follow what the scan was drawn with (as closely as the fit separates identity
    # from expression on a 10-mode model: ~0.1-0.2 low).
    assert arkit["expressions"]["jawOpen"] == pytest.approx(0.5, abs=0.25)
    assert arkit["expressions"]["mouthSmileLeft"] == pytest.approx(0.6, abs=0.25)
    ict = fit_report(cli, model, *smile_scan, tmp_path, "--names", "ict")
    assert ict["expressions"] == {"jawOpen": arkit["expressions"]["jawOpen"],
                                  "mouthSmile_L": arkit["expressions"]["mouthSmileLeft"]}
    capital = fit_report(cli, model, *smile_scan, tmp_path, "--names", "capitalised")
    assert set(capital["expressions"]) == {"JawOpen", "MouthSmileLeft"}
    identity = fit_report(cli, model, *smile_scan, tmp_path, "--identity-only")
    assert identity["expressions"] == {}


def test_the_report_weights_are_the_fits_beta(tsm, small_model, smile_scan):
    model = tsm.load_model(str(small_model[0]))
    scan, marks = smile_scan
    mesh = tsm.read_mesh(str(scan))
    marks = tsm.read_landmarks(str(marks))
    r = tsm.Fitter(model).fit(mesh.vertices, mesh.faces, marks.indices, marks.positions)
    w = tsm.expression_weights(model, r["expression"])
    np.testing.assert_allclose(r["expression_weights"], w)
    assert r["report"]["expressions"] == {"jawOpen": w[0], "mouthSmileLeft": w[1]}


def test_an_unknown_style_is_refused_before_anything_runs(cli, small_model, smile_scan, tmp_path):
    out = tmp_path / "fit.obj"
    run = subprocess.run([cli, "fit", "--model", str(small_model[0]), "--scan", str(smile_scan[0]),
                          "--out", str(out), "--names", "ARKit"], capture_output=True, text=True)
    assert run.returncode == 2 and "--names" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_weights_are_the_least_squares_weight_of_the_per_unit_beta(tsm, small_model):
    model = tsm.load_model(str(small_model[0]))
    beta = np.zeros((2, 9))
    beta[0] = 0.3  # the same in every unit: that weight
    beta[1, 6] = 1.0  # only the mouth unit (E): the share of the mode's motion there
    w = tsm.expression_weights(model, beta)
    assert w[0] == pytest.approx(0.3)
    basis = np.asarray(model.expression_basis)[:, 1].reshape(-1, 3)
    energy = np.bincount(np.asarray(model.shape_unit), weights=(basis ** 2).sum(1), minlength=9)
    assert w[1] == pytest.approx(energy[6] / energy.sum())
    assert 0.0 < w[1] < 1.0
    np.testing.assert_allclose(tsm.expression_weights(model, beta[:, :1]), beta[:, 0])
    np.testing.assert_allclose(tsm.expression_weights(model, beta[:, :4]), beta[:, :4].mean(1))
    with pytest.raises(ValueError, match="3 rows of β for 2 expressions"):
        tsm.expression_weights(model, np.zeros((3, 9)))


def test_fit_batch_names_each_scans_report(cli, small_model, smile_scan, tmp_path):
    scan, marks = smile_scan
    listing = tmp_path / "scans.txt"
    listing.write_text(f"{scan}\t{marks}\n")
    run = subprocess.run([cli, "fit-batch", "--model", str(small_model[0]), "--list", str(listing),
                          "--out-dir", str(tmp_path / "out"), "--names", "capitalised"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    report = json.loads((tmp_path / "out" / "smile.json").read_text())
    assert set(report["expressions"]) == {"JawOpen", "MouthSmileLeft"}


def test_every_method_reports_its_weights(tsm, small_model, smile_scan):
    # The baselines' β has 1 (global) or 4 (Blanz & Vetter's segments) columns, the T-spline fits 9.
    model = tsm.load_model(str(small_model[0]))
    mesh = tsm.read_mesh(str(smile_scan[0]))
    marks = tsm.read_landmarks(str(smile_scan[1]))
    fitter = tsm.Fitter(model)
    for method in ("3dmm-global", "3dmm-segments", "tsmm-su", "tsmm-ref"):
        r = fitter.fit(mesh.vertices, mesh.faces, marks.indices, marks.positions, method=method)
        weights = r["report"]["expressions"]
        assert set(weights) == {"jawOpen", "mouthSmileLeft"}, method
        assert 0.2 < weights["jawOpen"] < 0.8, (method, weights)
