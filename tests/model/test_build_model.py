"""T-spline morphable model built from the real ICT-FaceKit folder (paper Sec. 3.1-3.2)."""
import json
import struct
import subprocess

import numpy as np
import pytest


@pytest.fixture(scope="module")
def facekit(tsm, ict_dir):
    return tsm.read_facekit(ict_dir, identity_modes=10, expressions=["jawOpen", "mouthSmile_L"])


def test_build_reports_the_requested_subspace(small_model, cli):
    path, built = small_model
    info = json.loads(subprocess.run([cli, "info", str(path)], capture_output=True, text=True,
                                     check=True).stdout)
    assert info["identity_modes"] == 10
    assert info["expressions"] == ["jawOpen", "mouthSmile_L"]
    assert info["template_vertices"] == 9409
    assert 1000 <= info["control_points"] <= 3500  # default budget 3,300 (mean error < 0.1 %)
    assert info["control_points"] == built["control_points"]
    assert "ICT" in info["metadata"]["licence"] and "MIT" in info["metadata"]["licence"]
    assert info["mean_reconstruction_error_pct"] == pytest.approx(built["mean_reconstruction_error_pct"])
    # The fit operators stored with it, under the key this build reads.
    assert info["fit_operators"]["read"] is True and info["fit_operators"]["key"].startswith("fit operators ")


def test_shape_units_are_nonempty_and_partition_the_control_points(small_model, tsm):
    path, built = small_model
    model = tsm.load_model(str(path))
    counts = np.bincount(model.shape_unit, minlength=9)
    assert len(counts) == 9 and (counts > 0).all()
    assert counts.sum() == model.control_points
    assert built["shape_units"] == dict(zip(tsm.SHAPE_UNIT_NAMES, counts.tolist()))
    # Boundary copies share their knot's unit.
    copies = np.flatnonzero(model.tmesh.copy_of >= 0)
    assert (model.shape_unit[copies] == model.shape_unit[model.tmesh.copy_of[copies]]).all()
    png = open(built["shape_unit_map"], "rb").read()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", png[16:24])
    assert (width, height) == (900, 900)


def test_shape_unit_rules_on_landmarks(small_model, tsm):
    model = tsm.load_model(str(small_model[0]))
    lm = model.landmark_params
    unit = lambda p: tsm.SHAPE_UNIT_NAMES[tsm.shape_unit_at(np.asarray(p, float), lm)]
    assert unit(lm[30]) == "C"                       # nose tip
    assert unit(lm[62]) == "E"                       # inner upper lip
    assert unit(lm[37]) == "B1" and unit(lm[44]) == "B2"  # upper eyelids, subject's right/left
    assert unit(lm[19] + [0, 0.3]) == "A"           # well above the right brow
    assert unit((lm[2] + lm[31]) / 2) == "D1"       # right cheek
    assert unit((lm[14] + lm[35]) / 2) == "D2"      # left cheek
    assert unit((lm[57] + lm[8]) / 2) == "F"        # between lower lip and chin
    assert unit(lm[0] - [0.4, 0]) == "G"            # beyond the jaw line


def test_mean_face_is_reproduced(small_model, tsm, facekit):
    """B P̄ at the template parameter points against ICT's neutral (narrow face area)."""
    model = tsm.load_model(str(small_model[0]))
    surface = model.evaluate(model.control_points_for())
    neutral = facekit.neutral[:9409]
    eye = np.linalg.norm(neutral[1507] - neutral[3721])
    err = np.linalg.norm(surface - neutral, axis=1)[:6706] / eye * 100
    assert err.mean() == pytest.approx(small_model[1]["mean_reconstruction_error_pct"], rel=1e-6)
    # The bound: mean < 0.1 % of the eye distance over the narrow area (measured 0.094 %).
    assert err.mean() < 0.1
    assert np.percentile(err, 95) < 0.5
    # Modes are reproduced too: jawOpen through the expression basis.
    opened = model.evaluate(model.control_points_for(np.zeros(0), np.array([1.0, 0.0])))
    target = neutral + facekit.expression_modes[facekit.expression_names.index("jawOpen")][:9409]
    assert np.median(np.linalg.norm(opened - target, axis=1)[:6706] / eye * 100) < 0.15


def test_model_file_round_trip_is_bit_exact(small_model, tsm, tmp_path):
    path = small_model[0]
    data = path.read_bytes()
    model = tsm.load_model(str(path))
    assert model.to_bytes() == data
    again = tmp_path / "again.tsmm"
    model.save(str(again))
    assert again.read_bytes() == data
    assert path.stat().st_size < 30e6


def test_corrupt_truncated_and_future_files_are_rejected(small_model, tsm, tmp_path):
    data = small_model[0].read_bytes()
    cases = {
        "truncated": data[: len(data) // 2],
        "flipped": data[:5000] + bytes([data[5000] ^ 1]) + data[5001:],
        "not a model": b"v 1 2 3\n" * 10,
        "empty": b"",
    }
    for name, blob in cases.items():
        p = tmp_path / f"{name}.tsmm"
        p.write_bytes(blob)
        with pytest.raises(ValueError, match="truncated|corrupt|not a tsplinemm model"):
            tsm.load_model(str(p))
    # A future format version is named as such (checked before the checksum).
    future = bytearray(data)
    future[8:12] = struct.pack("<I", 99)
    p = tmp_path / "future.tsmm"
    p.write_bytes(bytes(future))
    with pytest.raises(ValueError, match="newer tsplinemm .*version 99"):
        tsm.load_model(str(p))
    with pytest.raises(ValueError, match="cannot|missing|No such|not found|open"):
        tsm.load_model(str(tmp_path / "missing.tsmm"))


def test_cli_errors_are_one_line_and_leave_no_file(cli, ict_dir, tmp_path):
    out = tmp_path / "m.tsmm"
    for args, message in [
        (["--ict", str(tmp_path)], "generic_neutral_mesh"),
        (["--ict", str(ict_dir), "--expressions", "notAnExpression"], "notAnExpression"),
        (["--ict", str(ict_dir), "--region", "ears"], "full or narrow"),
        (["--ict", str(ict_dir), "--identity-modes", "0"], "at least 1"),
    ]:
        run = subprocess.run([cli, "build-model", "--out", str(out), *args], capture_output=True, text=True)
        assert run.returncode != 0
        assert message in run.stderr
        assert len(run.stderr.strip().splitlines()) == 1
        assert not out.exists()
    # A folder that is not there is found before the model is built.
    run = subprocess.run([cli, "build-model", "--ict", str(ict_dir), "--out", str(tmp_path / "missing" / "m.tsmm")],
                         capture_output=True, text=True)
    assert run.returncode == 2 and "does not exist" in run.stderr and not (tmp_path / "missing").exists()
    run = subprocess.run([cli, "info", str(tmp_path / "none.tsmm")], capture_output=True, text=True)
    assert run.returncode == 2 and run.stderr.startswith("tsplinemm: error:")


def test_area_aware_parameterisation_beats_lscm(tsm, facekit):
    lscm, rep_lscm = tsm.build_model(facekit, parameterisation="lscm", target_control_points=2000)
    area, rep_area = tsm.build_model(facekit, target_control_points=2000)
    assert abs(lscm.control_points - area.control_points) < 300
    assert rep_area["mean_error_pct"] < 0.4 * rep_lscm["mean_error_pct"]
    assert rep_area["max_error_pct"] < 0.3 * rep_lscm["max_error_pct"]


def test_narrow_region_builds(tsm, facekit):
    model, report = tsm.build_model(facekit, region="narrow", target_control_points=1200)
    assert model.template_vertices == 6706
    assert 900 <= model.control_points <= 1500
    assert report["mean_error_pct"] < 1.5
