"""End-to-end fitting on scans generated from ICT-FaceKit (paper Sec. 3.3 and 4)."""
import functools
import json
import os
import re
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

import synthetic as syn


@pytest.fixture(scope="module")
def facekit(tsm, ict_dir):
    return tsm.read_facekit(ict_dir, identity_modes=100,
                            expressions=["jawOpen", "mouthSmile_L", "eyeBlink_L", "mouthFunnel"])


@pytest.fixture(scope="module")
def model_path(small_model):
    """Limited subspace (10 identity modes, two expressions), as in the paper's Table 2."""
    return small_model[0]


@pytest.fixture(scope="module")
def fitter(tsm, model_path):
    return tsm.Fitter(tsm.load_model(str(model_path)))


@pytest.fixture(scope="module")
def neutral_scan(facekit):
    """A random identity from all 100 modes, re-triangulated, in mm and a random pose."""
    rng = np.random.default_rng(11)
    tris = syn.face_triangles(facekit)
    posed, _ = syn.draw_face(facekit, rng)
    verts, faces = syn.subdivide(posed, tris, rng)
    pose = syn.random_pose(rng, units=10)
    idx, lm = syn.landmark_clicks(facekit, syn.apply(pose, posed), rng)
    truth = syn.apply(pose, posed)
    return dict(vertices=syn.apply(pose, verts), faces=faces, indices=idx, landmarks=lm, truth=truth,
                truth_faces=tris, eye=np.linalg.norm(truth[1507] - truth[3721]))


def score(tsm, facekit, result, scan):
    return syn.scores(tsm, result["fitted"], scan["truth"], scan["truth_faces"], syn.face_triangles(facekit),
                      scan["eye"])


def test_methods_rank_as_in_the_paper_on_a_neutral_scan(tsm, fitter, facekit, neutral_scan):
    s = neutral_scan
    errors = {}
    for method in ["3dmm-global", "3dmm-segments", "tsmm-su", "tsmm-ref"]:
        r = fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"], method=method, identity_only=True)
        assert r["converged"]
        assert r["fitted"].shape == (9409, 3)
        errors[method] = score(tsm, facekit, r, s)["surface_pct"]
    # The nine shape units as the 3DMM's segments instead of Blanz & Vetter's four.
    r = fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"], method="3dmm-segments",
                   identity_only=True, options={"segments_as_shape_units": True})
    errors["3dmm-segments, nine units"] = score(tsm, facekit, r, s)["surface_pct"]
    # Paper Table 2: Glb > Segs > SUs > Ref, refinement ahead of everything by far (measured
    # here 0.81 / 0.59 / 0.50 / 0.11 %). The SUs' lead over the segments is their finer
    # division: the vertex model on the same nine units is as good as the SUs (0.50 %).
    assert errors["3dmm-global"] > 1.2 * errors["3dmm-segments"], errors
    assert errors["3dmm-segments"] > 1.1 * errors["tsmm-su"], errors
    assert errors["3dmm-segments, nine units"] < 0.95 * errors["3dmm-segments"], errors
    assert errors["tsmm-ref"] < 0.5 * min(errors["3dmm-segments"], errors["tsmm-su"]), errors
    assert errors["tsmm-ref"] < 0.3, errors


def test_fit_without_landmarks_finds_the_face(tsm, fitter, facekit, neutral_scan):
    s = neutral_scan
    r = fitter.fit(s["vertices"], s["faces"], method="tsmm-su", identity_only=True,
                   up=np.array([0.0, 1.0, 0.0]), forward=np.array([0.0, 0.0, 1.0]))
    # The random pose tilts the face by up to 20 degrees; the automatic start must still land.
    assert score(tsm, facekit, r, s)["surface_pct"] < 1.0


def test_scans_in_other_axis_conventions(tsm, fitter, facekit, neutral_scan):
    """A mesh in a depth camera's own frame (y down, face toward -z) is no face for the default
    axes: the error names the axes to give. With them, or when the caller was not told the axes
    (try_common_axes, the CLI without --up/--forward), it lands, and so does a Z-up export."""
    s = neutral_scan
    camera = np.diag([1.0, -1.0, -1.0])
    z_up = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # Y-up -> Z-up, face toward -y
    with pytest.raises(ValueError, match="does not look like a face.*--up 0 -1 0 --forward 0 0 -1"):
        fitter.fit(s["vertices"] @ camera.T, s["faces"], method="tsmm-su", identity_only=True)
    for turn, up, forward in [(camera, [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]),
                              (z_up, [0.0, 0.0, 1.0], [0.0, -1.0, 0.0])]:
        for kwargs in [dict(up=np.array(up), forward=np.array(forward)),
                       dict(options={"alignment": {"try_common_axes": True}})]:
            r = fitter.fit(s["vertices"] @ turn.T, s["faces"], method="tsmm-su", identity_only=True, **kwargs)
            r["fitted"] = r["fitted"] @ turn  # back in the scan's usual frame for the score
            assert score(tsm, facekit, r, s)["surface_pct"] < 1.0
            if "up" in kwargs or turn is camera:  # (the default axes may find the Z-up face too)
                assert r["report"]["auto_alignment"]["up"] == up
                assert r["report"]["auto_alignment"]["forward"] == forward


def test_a_scan_facing_the_other_way_is_found_from_its_front(tsm, fitter, facekit, neutral_scan):
    """Y up but the face toward -z: from the default +z the model met the back of the face's
    shell, passed the face check with its normals opposed, and the fit then failed ("too few
    scan correspondences"). When the axes were not given, opposed normals now also try the
    reversed forward axis and the closer alignment wins; an inside-out mesh facing +z keeps +z."""
    s = neutral_scan
    turn = np.diag([-1.0, 1.0, -1.0])
    # Told the default axes, the fit names the problem in one line (no solver's message).
    with pytest.raises(ValueError, match="does not look like a face.*--up/--forward"):
        fitter.fit(s["vertices"] @ turn.T, s["faces"], method="tsmm-su", identity_only=True)
    for vertices, faces, forward in [(s["vertices"] @ turn.T, s["faces"], [0.0, 0.0, -1.0]),
                                     (s["vertices"], s["faces"][:, ::-1], [0.0, 0.0, 1.0])]:
        r = fitter.fit(vertices, faces, method="tsmm-su", identity_only=True, options={"alignment": {"try_common_axes": True}})
        assert r["report"]["auto_alignment"]["forward"] == forward
        if forward[2] < 0:
            r["fitted"] = r["fitted"] @ turn
        assert score(tsm, facekit, r, s)["surface_pct"] < 1.0


def test_point_clouds_in_other_axis_conventions(tsm, fitter, facekit, neutral_scan):
    """The same for point clouds (a depth camera's output): their normals, oriented toward the
    default forward axis when the scan is prepared, turn toward each candidate's, and of the
    candidates that find a face the closest wins (the camera frame can pass for a Z-up cloud)."""
    s = neutral_scan
    camera = np.diag([1.0, -1.0, -1.0])
    z_up = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    # Turned away, the model is stopped by the alignment check (its ICP may not shrink it toward a
    # point, whose residual is small in scan units), not later by finding nothing to match.
    with pytest.raises(ValueError, match="does not look like a face: after alignment [0-9]+ % of the model "
                                         "found the scan's surface.*--up 0 -1 0 --forward 0 0 -1"):
        fitter.fit(s["vertices"] @ camera.T, None, method="tsmm-su", identity_only=True)
    for turn, up, forward in [(camera, [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]),
                              (z_up, [0.0, 0.0, 1.0], [0.0, -1.0, 0.0])]:
        r = fitter.fit(s["vertices"] @ turn.T, None, method="tsmm-su", identity_only=True,
                       options={"alignment": {"try_common_axes": True}})
        r["fitted"] = r["fitted"] @ turn
        assert score(tsm, facekit, r, s)["surface_pct"] < 1.0
        assert r["report"]["auto_alignment"]["up"] == up
        assert r["report"]["auto_alignment"]["forward"] == forward


def test_a_doubtful_fit_in_the_default_axes_is_made_again_in_the_closest_other_axes(tsm, scan_dir, small_model):
    """A real scan with shoulders and hair exported Z-up (face toward -y) in metres: the default
    axes turn the head onto its back and still meet it, so the face check passes and the fit
    comes out doubtful. Not told the axes, the other conventions are aligned after that fit, and
    the fit made again in the closest (Z-up) is kept: as told those axes, and the report says so.
    A scan no convention fits (upside down) keeps its doubtful fit, with the time spent."""
    mesh = tsm.read_mesh(str(scan_dir / "DemoFace_10K.obj"))
    z_up = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    vertices = mesh.vertices @ z_up.T * 0.001
    fitter = tsm.Fitter(tsm.load_model(str(small_model[0])))
    search = {"alignment": {"try_common_axes": True}}
    default = fitter.fit(vertices, mesh.faces)
    assert default["report"]["reliability"]["doubtful"]
    assert "other_axes_ms" not in default["report"]["stages"]
    told = fitter.fit(vertices, mesh.faces, up=np.array([0.0, 0.0, 1.0]), forward=np.array([0.0, -1.0, 0.0]))
    assert not told["report"]["reliability"]["doubtful"]
    found = fitter.fit(vertices, mesh.faces, options=search)
    report = found["report"]
    assert not report["reliability"]["doubtful"]
    assert report["auto_alignment"]["default_axes_doubtful"]
    assert (report["auto_alignment"]["up"], report["auto_alignment"]["forward"]) == ([0.0, 0.0, 1.0], [0.0, -1.0, 0.0])
    assert np.abs(found["fitted"] - told["fitted"]).max() < 1e-9
    assert report["stages"]["total_ms"] > report["stages"]["other_axes_ms"] > report["stages"]["align_ms"]
    assert "default_axes_doubtful" not in told["report"]["auto_alignment"]
    upside_down = mesh.vertices * [-1.0, -1.0, 1.0]
    kept = fitter.fit(upside_down, mesh.faces, options=search)
    assert kept["report"]["reliability"]["doubtful"]
    assert "default_axes_doubtful" not in kept["report"]["auto_alignment"]
    assert kept["report"]["stages"]["other_axes_ms"] > 0
    assert np.array_equal(kept["fitted"], fitter.fit(upside_down, mesh.faces)["fitted"])


def test_cli_tries_other_axes_only_when_not_given(tsm, cli, model_path, neutral_scan, tmp_path):
    s = neutral_scan
    scan = tmp_path / "camera.ply"
    tsm.write_ply(str(scan), tsm.Mesh(s["vertices"] * [1.0, -1.0, -1.0], s["faces"]))
    out = tmp_path / "fit.obj"
    base = [cli, "fit", "--model", str(model_path), "--scan", str(scan), "--out", str(out),
            "--identity-only", "--method", "tsmm-su"]
    run = subprocess.run(base + ["--up", "0", "1", "0"], capture_output=True, text=True)
    assert run.returncode == 2 and "--forward 0 0 -1" in run.stderr and not out.exists()
    run = subprocess.run(base, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    fitted = tsm.read_mesh(str(out)).vertices * [1.0, -1.0, -1.0]
    assert np.linalg.norm(fitted[:6706] - s["truth"][:6706], axis=1).mean() < 0.03 * s["eye"]


def test_a_scan_missing_one_side_gets_it_from_the_other(tsm, fitter, facekit):
    """The missing side follows the seen one reflected in the scan's own symmetry plane
    (mirrored targets) instead of whatever the subspace does without data; the seen side stays
    as it was."""
    errors = {0.0: [], 0.25: []}
    for seed in (700, 701):
        scan = syn.half_face(facekit, np.random.default_rng(seed))
        assert scan["hidden"].mean() > 0.05
        distance = syn.SurfaceDistance(tsm, scan["truth"], scan["truth_faces"])
        for weight in errors:
            r = fitter.fit(scan["vertices"], scan["faces"], scan["indices"], scan["landmarks"],
                           identity_only=True, options={"targets": {"mirror_weight": weight}})
            assert (r["report"]["mirrored_samples"] > 100) == (weight > 0)
            e = distance(r["fitted"][:syn.NARROW_VERTICES]) / scan["eye"] * 100
            errors[weight].append((e[~scan["hidden"]].mean(), e[scan["hidden"]].mean()))
    (seen_off, hidden_off), (seen_on, hidden_on) = (np.mean(errors[w], axis=0) for w in errors)
    assert hidden_on < 0.75 * hidden_off, errors
    assert seen_on < 1.1 * seen_off, errors


def landmark_free_mouth_errors(fitter, facekit, seed, expressions, start_off):
    """A generated expression scan (mm, random pose) fitted by tsmm-su without landmarks with the
    options `start_off` (0) and without (1): per setting the correspondence error around the mouth (within 30 % of
    the eye distance of a mouth landmark; % of the eye distance) and the automatic alignment's
    report."""
    rng = np.random.default_rng(seed)
    tris = syn.face_triangles(facekit)
    posed, _ = syn.draw_face(facekit, rng, expressions=expressions)
    verts, faces = syn.subdivide(posed, tris, rng)
    pose = syn.random_pose(rng, units=10)
    truth = syn.apply(pose, posed)
    eye = np.linalg.norm(truth[1507] - truth[3721])
    mouth = np.linalg.norm(truth[:6706, None] - truth[facekit.landmarks68[syn.ibug().OUTER_LIP_FIRST:]][None], axis=2).min(1) < 0.3 * eye
    errors, reports = {}, {}
    for on in (0, 1):
        r = fitter.fit(syn.apply(pose, verts), faces, method="tsmm-su", options={} if on else start_off)
        errors[on] = np.linalg.norm(r["fitted"][:6706] - truth[:6706], axis=1)[mouth].mean() / eye * 100
        reports[on] = r["report"]["auto_alignment"]
    return errors, reports


def test_landmark_free_fit_starts_with_the_scans_jaw_opening(tsm, fitter, facekit, neutral_scan):
    """Without landmarks an open mouth's lips and chin slid when the fit started from the closed
    mean face; the start now takes the jaw opening that meets the scan best (and a closed mouth
    stays closed, also with a hole between the lips: with a 3 % margin this scan started with
    its jaw 0.6 open)."""
    errors, reports = landmark_free_mouth_errors(fitter, facekit, 23, {"jawOpen": 0.7}, {"jaw_start": False})
    assert "jaw_open" not in reports[0] and reports[1]["jaw_open"] >= 0.4
    # The mean face, five openings, then with the mouth closed and with the opening two smiles
    # (the test model has one side) and at most one more where their parabola is lowest.
    assert 10 <= len(reports[1]["jaw_scores"]) <= 12
    assert errors[1] < 0.6 * errors[0], errors
    # A closed mouth stays closed, also when the scanner left a hole between the lips.
    s = neutral_scan
    r = fitter.fit(s["vertices"], s["faces"], method="tsmm-su")
    assert r["report"]["auto_alignment"]["jaw_open"] == 0 and r["report"]["auto_alignment"]["smile"] == 0
    r = fitter.fit(*syn.cut_lip_hole(facekit, s["vertices"], s["faces"], s["truth"], 0.25),
                   method="tsmm-su")
    assert r["report"]["auto_alignment"]["jaw_open"] == 0 and r["report"]["auto_alignment"]["smile"] == 0


def test_landmark_free_fit_starts_with_the_scans_smile(tsm, fitter, facekit):
    """A smile moves the mouth corners up and back along the surface, which closest points do
    not see: from the mean face they stayed where a neutral mouth has them. The start tries
    smiles too, each judged where smiles move the face: over the whole face a smile's better
    match there was lost in the rest, and it won on 1 of 8 such scans (seeds 0-7); now on 5 of
    them (the test model has mouthSmile_L only and 10 identity modes)."""
    errors, won = {0: [], 1: []}, 0
    for seed in range(6):
        e, reports = landmark_free_mouth_errors(fitter, facekit, seed, {"mouthSmile_L": 0.9},
                                                {"jaw": {"smile_weights": []}})
        assert reports[0]["smile"] == 0
        won += reports[1]["smile"] > 0
        if reports[1]["smile"] > 0:
            assert reports[1]["smile_expressions"] == ["mouthSmile_L"]
        for on in (0, 1):
            errors[on].append(e[on])
    assert won >= 3, errors
    assert np.mean(errors[1]) < 0.75 * np.mean(errors[0]), errors


def test_landmark_free_smile_start_takes_the_scans_sides(tsm, cli, ict_dir, tmp_path):
    """With both smiles in the model the start tries each side alone and both together, judged on
    the same samples (those any smile moves): a one-sided smile starts from that side's smile
    alone, a smile of both sides from both (seeds 0-3; a one-sided smile judged on its own half
    beat both sides on two-sided smiles)."""
    model = tmp_path / "smiles.tsmm"
    run = subprocess.run([cli, "build-model", "--ict", str(ict_dir), "--out", str(model), "--identity-modes",
                          "10", "--expressions", "jawOpen,mouthSmile_L,mouthSmile_R"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    facekit = tsm.read_facekit(ict_dir, identity_modes=100, expressions=["jawOpen", "mouthSmile_L", "mouthSmile_R"])
    fitter = tsm.Fitter(tsm.load_model(str(model)))
    for expressions, least in (({"mouthSmile_R": 0.9}, 2), ({"mouthSmile_L": 0.8, "mouthSmile_R": 0.8}, 3)):
        errors, smiled = {0: [], 1: []}, 0
        for seed in range(4):
            e, reports = landmark_free_mouth_errors(fitter, facekit, seed, expressions,
                                                    {"jaw": {"smile_weights": []}})
            if reports[1]["smile"] > 0:
                smiled += 1
                assert reports[1]["smile_expressions"] == sorted(expressions), (seed, reports[1])
            for on in (0, 1):
                errors[on].append(e[on])
        assert smiled >= least, (expressions, errors)
        assert np.mean(errors[1]) < 0.75 * np.mean(errors[0]), (expressions, errors)


def test_landmark_free_fit_of_a_smiling_face_with_a_hole_between_the_lips(tsm, fitter, ict_dir):
    """Smiling faces with a hole of 35 % of the eye distance between the lips, without landmarks:
    the automatic alignment took a model a tenth of the face's size (the wrong unit), the
    refining ICP then shrank it to a point and the fit failed ("only 0 % of the model found
    matching scan surface"). They now fit like any landmark-free scan."""
    facekit = tsm.read_facekit(ict_dir, identity_modes=100, expressions=["mouthSmile_L", "mouthSmile_R"])
    tris = syn.face_triangles(facekit)
    for seed, radius in ((25, 0.4), (37, 0.35)):  # 2 of 120 such scans failed (seeds 0-39)
        verts, faces, truth = syn.smiling_face_with_lip_hole(facekit, seed, radius)
        r = fitter.fit(verts, faces, method="tsmm-su")
        assert r["report"]["auto_alignment"]["scan_units_per_meter"] == pytest.approx(1000, rel=0.25)
        eye = np.linalg.norm(truth[syn.EYE_CORNERS[0]] - truth[syn.EYE_CORNERS[1]])
        # against the complete face, the lips in the hole included
        assert syn.scores(tsm, r["fitted"], truth, tris, tris, eye)["surface_pct"] < 1.5


def test_expression_scan_separates_identity(tsm, fitter, facekit):
    tris = syn.face_triangles(facekit)
    verts, faces, idx, lm, posed, neutral, eye = syn.expression_scan(
        facekit, 5, {"jawOpen": 0.6, "mouthSmile_L": 0.5})
    errors = {}
    for method in ["3dmm-global", "tsmm-ref"]:
        r = fitter.fit(verts, faces, idx, lm, method=method)
        fit_err = syn.scores(tsm, r["fitted"], posed, tris, tris, eye)["surface_pct"]
        neutral_err = np.linalg.norm(r["neutral"][:6706] - neutral[:6706], axis=1).mean() / eye * 100
        neutral_surface = syn.scores(tsm, r["neutral"], neutral, tris, tris, eye)["surface_pct"]
        errors[method] = (fit_err, neutral_err, neutral_surface)
    posed_err = np.linalg.norm(posed[:6706] - neutral[:6706], axis=1).mean() / eye * 100
    assert errors["tsmm-ref"][0] < 0.6 < errors["3dmm-global"][0], errors
    # The identity part is closer to the true neutral than the expression scan itself and than
    # the global 3DMM's identity (paper Table 3).
    assert errors["tsmm-ref"][1] < 0.75 * posed_err, (errors, posed_err)
    assert errors["tsmm-ref"][1] < errors["3dmm-global"][1], errors
    # As a surface, the recovered neutral is at most about half as far from the truth (the
    # issue's target; the per-vertex error above also counts tangential sliding).
    assert errors["tsmm-ref"][2] < 0.6 * errors["3dmm-global"][2], errors


def test_first_fit_of_a_model_separates_like_later_ones(tsm, model_path, facekit):
    """A model's first fit factorises the identity separation on a thread of its own while it
    fits (a one-shot command line call no longer pays it at the end): its neutral face is the
    later fits': bit for bit when the same scan is fitted again, and a fresh model's first fit of
    another scan is the fit of that scan after this one (up to rounding: the separation's cached
    columns for the weights held at 0 are summed in the order earlier fits found them)."""
    tris = syn.face_triangles(facekit)
    scans = []
    for seed in (5, 6):
        rng = np.random.default_rng(seed)
        posed, _ = syn.draw_face(facekit, rng, expressions={"jawOpen": 0.5, "mouthSmile_L": 0.6})
        verts, faces = syn.subdivide(posed, tris, rng)
        scans.append((verts, faces) + syn.landmark_clicks(facekit, posed, rng))
    fresh = tsm.Fitter(tsm.load_model(str(model_path)))
    first = fresh.fit(*scans[0], method="tsmm-ref")
    assert np.abs(first["neutral"] - first["fitted"]).max() > 1.0  # the expression was taken away
    other = fresh.fit(*scans[1], method="tsmm-ref")
    again = fresh.fit(*scans[0], method="tsmm-ref")
    for key in ("fitted", "neutral", "expression"):
        np.testing.assert_array_equal(first[key], again[key])
    second = tsm.Fitter(tsm.load_model(str(model_path))).fit(*scans[1], method="tsmm-ref")
    assert np.abs(second["neutral"] - other["neutral"]).max() < 1e-9 * np.abs(other["neutral"]).max()


def test_neutral_face_has_its_mouth_closed(tsm, fitter, facekit):
    """A neutral face has its mouth closed (paper Sec. 3.3.2): the identity separation holds the
    neutral's inner-lip and eyelid openings to its identity part's and the units to one weight
    per blend shape. Before, on these jaw-open scans the units' least-squares weights of the
    open jaw fell to 0.52-0.67 of the true 0.7 and the rest stayed in the neutral face as an open
    mouth (measured: neutral error 0.437 / 0.628 / 0.383 % before, 0.344 / 0.467 / 0.296 % now;
    the inner lips 2.70 / 5.34 / 2.06 % of the eye distance off the true neutral's opening
    before, 1.90 / 4.28 / 1.77 % now)."""
    tris = syn.face_triangles(facekit)
    lips = facekit.landmarks68[[61, 62, 63]], facekit.landmarks68[[67, 66, 65]]
    before = {"separation": {"contour_gaps": 0, "expression_coupling": 10}}
    gaps = []
    for seed in (1, 2, 3):
        verts, faces, idx, lm, posed, neutral, eye = syn.expression_scan(
            facekit, seed, {"jawOpen": 0.7, "mouthSmile_L": 0.4})

        def opening(v):
            return np.linalg.norm(v[lips[0]] - v[lips[1]], axis=1).mean() / eye * 100

        errors = []
        for options in ({}, before):
            r = fitter.fit(verts, faces, idx, lm, method="tsmm-ref", options=options)
            errors.append(syn.scores(tsm, r["neutral"], neutral, tris, tris, eye)["surface_pct"])
            gaps.append(abs(opening(r["neutral"]) - opening(neutral)))
        assert errors[0] < 0.85 * errors[1], (seed, errors)
    now, then = np.mean(gaps[0::2]), np.mean(gaps[1::2])
    assert now < 0.85 * then, gaps


def test_contour_term_holds_the_identity_to_the_mean_faces_contours(tsm, fitter, facekit):
    """E_c (Eq. 8) compares the identity part's eye and mouth contours with the mean face's, as
    in the paper (neutral faces are alike there in second order), when it splits the fitted
    detail into identity and expression, not with Algorithm 1's identity part, whose per-unit
    identity coefficients already follow part of the expression: a funnelled mouth the model has
    no blend shape for then leaves less of itself in the neutral face (measured: 0.967 / 0.881 /
    1.124 % against 0.985 / 0.918 / 1.134 % of the eye distance). The reference decides only the
    split: the fitted face is the same with either."""
    tris = syn.face_triangles(facekit)
    errors = []
    for seed in (1, 2, 3):
        verts, faces, idx, lm, posed, neutral, eye = syn.expression_scan(
            facekit, seed, {"jawOpen": 0.3, "mouthFunnel": 0.7})
        fits = [fitter.fit(verts, faces, idx, lm, method="tsmm-ref",
                           options={"details": {"contour_reference_mean": t}}) for t in (True, False)]
        assert np.abs(fits[0]["fitted"] - fits[1]["fitted"]).max() < 1e-9 * eye
        errors.append([syn.scores(tsm, f["neutral"], neutral, tris, tris, eye)["surface_pct"]
                       for f in fits])
    errors = np.array(errors)
    assert (errors[:, 0] < errors[:, 1]).all(), errors
    assert errors[:, 0].mean() < 0.99 * errors[:, 1].mean(), errors


def test_weak_expressions_stay_in_the_neutral_face(tsm, fitter, facekit):
    """The identity separation takes an expression away only when it finds it at a weight of at
    least 0.15: weaker ones are mostly identity detail read as a blend shape, so on faces
    without an expression, fitted with the expressions on (the usual scan), the neutral face
    stays closer to the true one (measured: 0.114 / 0.123 / 0.155 / 0.127 % of the eye distance,
    against 0.114 / 0.123 / 0.155 / 0.299 % when every weight found is taken away)."""
    tris = syn.face_triangles(facekit)
    errors = []
    for seed in (1, 2, 3, 4):
        verts, faces, idx, lm, posed, neutral, eye = syn.expression_scan(facekit, seed, {})
        errors.append([syn.scores(tsm, fitter.fit(verts, faces, idx, lm, method="tsmm-ref",
                                                  options={"separation": {"min_expression_weight": t}})[
                                                      "neutral"],
                                  neutral, tris, tris, eye)["surface_pct"] for t in (0.15, 0)])
    errors = np.array(errors)
    assert errors[:, 0].mean() < 0.9 * errors[:, 1].mean(), errors


def test_vertex_distance_is_to_the_scan_surface_or_its_points(tsm, fitter, neutral_scan):
    """The per-vertex error (the add-on's heat map, the report's mean distance) is the distance to
    the scan's surface for a mesh (not to its nearest vertex, ~the vertex spacing even for a
    perfect fit), and to its nearest point for a point cloud."""
    s = neutral_scan
    mesh = fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"], identity_only=True)
    exact = tsm.MeshDistance(s["vertices"], s["faces"]).distances(mesh["fitted"])
    assert mesh["report"]["distance_to"] == "surface"
    assert np.quantile(np.abs(mesh["vertex_distance"] - exact), 0.99) < 1e-9 * s["eye"]
    nearest_vertex = np.sqrt(tsm.PointCloudIndex(s["vertices"]).nearest(mesh["fitted"])[1])
    assert np.median(mesh["vertex_distance"]) < 0.5 * np.median(nearest_vertex)
    # The vertices past the scan's edge: the scan is the template's own surface, so only a
    # rim (the outline, the eye and mouth openings) slides past where the scan ends; its
    # distance there is to the edge (211 vertices, median 1.3 mm against 0.035 mm).
    past = mesh["vertex_past_scan_edge"]
    assert past.dtype == bool and past.shape == (9409,)
    assert (past == tsm.past_scan_edge(mesh["fitted"], s["vertices"], s["faces"])).mean() > 0.995
    assert 50 < past.sum() < 500, past.sum()
    assert np.median(mesh["vertex_distance"][past]) > 10 * np.median(mesh["vertex_distance"][~past])
    cloud = fitter.fit(s["vertices"], None, s["indices"], s["landmarks"], identity_only=True)
    assert not cloud["vertex_past_scan_edge"].any()
    assert cloud["report"]["distance_to"] == "points"
    nearest = np.sqrt(tsm.PointCloudIndex(s["vertices"]).nearest(cloud["fitted"])[1])
    assert np.allclose(cloud["vertex_distance"], nearest, rtol=1e-9, atol=1e-12 * s["eye"])


def test_separation_changes_only_the_split_and_stays_consistent(tsm, fitter, facekit):
    """The identity separation re-splits the finished fit: the fitted face is the same with and
    without it, and fitted = identity part + Σ β P_ex + ξ_ex holds for what is returned (the
    add-on rebuilds the neutral face from exactly these)."""
    rng = np.random.default_rng(9)
    tris = syn.face_triangles(facekit)
    posed, _ = syn.draw_face(facekit, rng, expressions={"jawOpen": 0.5, "eyeBlink_L": 0.6})
    verts, faces = syn.subdivide(posed, tris, rng)
    idx, lm = syn.landmark_clicks(facekit, posed, rng)
    model = fitter.model
    for method in ["tsmm-ref", "tsmm-su"]:
        kept = fitter.fit(verts, faces, idx, lm, method=method, options={"separation": {"enabled": False}})
        r = fitter.fit(verts, faces, idx, lm, method=method)
        np.testing.assert_allclose(r["fitted"], kept["fitted"], rtol=0, atol=1e-9 * np.abs(posed).max())
        moved = np.linalg.norm(r["neutral"] - kept["neutral"], axis=1).mean()
        assert moved > 1e-4 * np.linalg.norm(posed[1507] - posed[3721]), method
        expression_part = model.control_points_for_units(np.zeros_like(r["identity"]), r["expression"]) - model.mean
        np.testing.assert_allclose(r["control_points"] - r["identity_control_points"] - r["expression_detail"],
                                   expression_part, rtol=0, atol=1e-9)
        identity_part = model.control_points_for_units(r["identity"], np.zeros_like(r["expression"]))
        np.testing.assert_allclose(r["identity_control_points"] - r["identity_detail"], identity_part,
                                   rtol=0, atol=1e-9)
        assert "separation_ms" in r["report"]["stages"]


def test_progress_is_reported_and_cancel_stops(tsm, fitter, neutral_scan):
    s = neutral_scan
    stages = []
    fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"], method="tsmm-su",
               progress=lambda stage, f: stages.append((stage, f)) or True)
    fractions = [f for _, f in stages]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert {"aligning", "fitting the shape units"} <= {st for st, _ in stages}
    with pytest.raises(tsm.FitCancelled):
        fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"],
                   progress=lambda stage, f: stage != "fitting the shape units")


def test_bad_scans_raise_clear_errors(tsm, fitter, neutral_scan):
    s = neutral_scan
    with pytest.raises(ValueError, match="too few"):
        fitter.fit(s["vertices"][:10])
    bad = s["vertices"].copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="finite|NaN"):
        fitter.fit(bad, s["faces"])
    with pytest.raises(ValueError, match="must include"):
        fitter.fit(s["vertices"], s["faces"], s["indices"][:30], s["landmarks"][:30])
    # Left and right swapped.
    swapped = s["landmarks"][tsm.ibug68_mirror_rows(s["indices"])]
    with pytest.raises(ValueError, match="mirrored"):
        fitter.fit(s["vertices"], s["faces"], s["indices"], swapped)
    # A box is not a face.
    rng = np.random.default_rng(0)
    box = rng.uniform(-100, 100, (5000, 3))
    box[np.arange(5000), rng.integers(0, 3, 5000)] = rng.choice([-100.0, 100.0], 5000)
    with pytest.raises(ValueError, match="face"):
        fitter.fit(box)
    with pytest.raises(ValueError, match="unknown method"):
        fitter.fit(s["vertices"], method="magic")
    with pytest.raises(ValueError, match="unknown fit option 'subspace.smoothnes'"):
        fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"],
                   options={"subspace": {"smoothnes": 1}})
    with pytest.raises(ValueError, match="fit option 'detail_rounds' must be a whole number"):
        fitter.fit(s["vertices"], options={"detail_rounds": 1.5})
    for value in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="fit option 'subspace.tolerance' must be a finite number"):
            fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"],
                       options={"subspace": {"tolerance": value}})
    # Out of range: a negative prior failed inside a solver ("not positive definite"), a billion
    # detail rounds never ended. Checked by the core, so a FitOptions object is refused alike.
    for path, value, message in [("subspace.prior", -1, r"at least 0 \(got -1\)"),
                                 ("detail_rounds", 10 ** 9, r"in \[0, 10\]"),
                                 ("subspace_rounds", 0, r"in \[1, 100\]"),
                                 ("targets.mirror_weight", 2, r"in \[0, 1\]")]:
        options = tsm.FitOptions()
        *groups, name = path.split(".")
        setattr(functools.reduce(getattr, groups, options), name, value)
        with pytest.raises(ValueError, match=f"fit option '{re.escape(path)}' must be {message}"):
            fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"], options=options)


def test_the_operators_stored_with_the_model_give_the_fit_they_would_compute(tsm, model_path, neutral_scan):
    # build-model stores Algorithm 1's Gram matrices; a Fitter of the model without them computes
    # them: the same fit, bit for bit (same process, same threads).
    stored = tsm.load_model(str(model_path))
    assert stored.stored_operators_key.startswith("fit operators ")
    plain = stored.without_stored_operators()
    assert plain.stored_operators_key is None
    s = neutral_scan
    a, b = (tsm.Fitter(m).fit(s["vertices"], s["faces"], s["indices"], s["landmarks"]) for m in (stored, plain))
    for key in ("fitted", "neutral", "identity", "expression", "identity_detail", "expression_detail"):
        assert np.array_equal(a[key], b[key]), key
    assert a["report"]["mean_distance"] == b["report"]["mean_distance"]


def scan_files(tsm, s, folder):
    """The scan `s` as folder/scan.ply and its landmarks as folder/scan.lm, for the CLI."""
    scan, lm = folder / "scan.ply", folder / "scan.lm"
    tsm.write_ply(str(scan), tsm.Mesh(s["vertices"], s["faces"]))
    tsm.write_landmarks(str(lm), s["indices"], s["landmarks"])
    return scan, lm


def test_cli_fit_writes_outputs_in_the_scan_frame(tsm, cli, model_path, neutral_scan, tmp_path):
    s = neutral_scan
    scan, lm = scan_files(tsm, s, tmp_path)
    out, neutral, report = tmp_path / "fit.obj", tmp_path / "neutral.obj", tmp_path / "report.json"
    run = subprocess.run([cli, "fit", "--model", str(model_path), "--scan", str(scan), "--landmarks", str(lm),
                          "--out", str(out), "--neutral-out", str(neutral), "--report", str(report),
                          "--identity-only"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    fitted = tsm.read_mesh(str(out))
    assert fitted.vertices.shape == (9409, 3)
    # Same frame and units as the scan: close to the ground truth in mm.
    err = np.linalg.norm(fitted.vertices[:6706] - s["truth"][:6706], axis=1).mean()
    assert err < 0.03 * s["eye"]
    rep = json.loads(report.read_text())
    for key in ["prepare_ms", "kdtree_ms", "align_ms", "subspace_ms", "details_ms", "total_ms"]:
        assert rep["stages"][key] >= 0
    assert rep["converged"] is True and len(rep["rounds"]) >= 2


def test_cli_one_shot_fit_equals_a_fitters(tsm, cli, fitter, model_path, neutral_scan, tmp_path):
    """`fit` sets the operators up while the scan is matched and computes only the data rows it
    needs; a Fitter sets them up first and keeps them all: the same fit (to rounding: the command's
    allocations sit elsewhere, which moves the vectorised sums' split)."""
    s = neutral_scan
    scan, lm = scan_files(tsm, s, tmp_path)
    out, neutral, report = tmp_path / "fit.obj", tmp_path / "neutral.obj", tmp_path / "report.json"
    run = subprocess.run([cli, "fit", "--model", str(model_path), "--scan", str(scan), "--landmarks", str(lm),
                          "--out", str(out), "--neutral-out", str(neutral), "--report", str(report)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    scan_mesh, marks = tsm.read_mesh(str(scan)), tsm.read_landmarks(str(lm))
    r = fitter.fit(scan_mesh.vertices, scan_mesh.faces, marks.indices, marks.positions)
    size = np.abs(r["fitted"]).max()
    assert np.abs(tsm.read_mesh(str(out)).vertices - r["fitted"]).max() < 1e-12 * size
    assert np.abs(tsm.read_mesh(str(neutral)).vertices - r["neutral"]).max() < 1e-12 * size
    rep = json.loads(report.read_text())
    assert rep["mean_distance"] == pytest.approx(r["report"]["mean_distance"], rel=1e-12)
    assert [x["iterations"] for x in rep["rounds"]] == [x["iterations"] for x in r["report"]["rounds"]]
    # The fitted face alone skips the identity separation (no output shows it): the same bytes.
    alone = tmp_path / "alone.obj"
    run_alone = subprocess.run([cli, "fit", "--model", str(model_path), "--scan", str(scan), "--landmarks",
                                str(lm), "--out", str(alone)], capture_output=True, text=True)
    assert run_alone.returncode == 0, run_alone.stderr
    assert alone.read_bytes() == out.read_bytes()
    line, line_alone = json.loads(run.stdout), json.loads(run_alone.stdout)
    assert {k: v for k, v in line.items() if k not in ("output", "total_ms")} == {
        k: v for k, v in line_alone.items() if k not in ("output", "total_ms")}


def test_one_fitter_fits_from_several_threads_at_once(tsm, fitter, facekit, neutral_scan):
    # The model's shared state (Laplacian editor, pooled detail solvers, the identity separator)
    # must not mix up fits running at once: each equals the same fit run alone, neutral included.
    rng = np.random.default_rng(12)
    tris = syn.face_triangles(facekit)
    posed, _ = syn.draw_face(facekit, rng, expressions={"jawOpen": 0.4})
    verts, faces = syn.subdivide(posed, tris, rng)
    idx, lm = syn.landmark_clicks(facekit, posed, rng)
    s = neutral_scan
    jobs = [(s["vertices"], s["faces"], s["indices"], s["landmarks"]), (verts, faces, idx, lm)]
    def outputs(job):
        r = fitter.fit(*job)
        return np.vstack([r["fitted"], r["neutral"]])

    alone = [outputs(job) for job in jobs]
    results = [None] * 4
    threads = [threading.Thread(target=lambda k=k: results.__setitem__(k, outputs(jobs[k % 2]))) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for k in range(4):
        assert results[k] is not None
        assert np.abs(results[k] - alone[k % 2]).max() < 1e-9 * np.abs(alone[k % 2]).max()


def test_cli_restarts_on_huge_pages_with_the_same_fit(tsm, cli, model_path, neutral_scan, tmp_path):
    """The command line asks glibc for transparent huge pages (a restart with GLIBC_TUNABLES) unless
    TSPLINEMM_HUGEPAGES=0 or the caller set the tunable, and OpenMP for sleeping threads unless
    the caller set a policy (also then): the fit is the same byte for byte."""
    s = neutral_scan
    scan, lm = scan_files(tsm, s, tmp_path)
    base = {k: v for k, v in os.environ.items()
            if k not in ("GLIBC_TUNABLES", "TSPLINEMM_HUGEPAGES", "OMP_WAIT_POLICY")}
    outputs, flags, policies = [], [], []
    for extra in ({}, {"TSPLINEMM_HUGEPAGES": "0"}, {"GLIBC_TUNABLES": "glibc.malloc.hugetlb=0"},
                  {"OMP_WAIT_POLICY": "ACTIVE"}, {"TSPLINEMM_HUGEPAGES": "0", "OMP_WAIT_POLICY": "ACTIVE"}):
        out, report = tmp_path / f"fit{len(outputs)}.obj", tmp_path / f"fit{len(outputs)}.json"
        run = subprocess.run([cli, "fit", "--model", str(model_path), "--scan", str(scan), "--landmarks", str(lm),
                              "--out", str(out), "--report", str(report), "--identity-only"],
                             capture_output=True, text=True, env={**base, **extra})
        assert run.returncode == 0, run.stderr
        outputs.append(out.read_bytes())
        flags.append(json.loads(report.read_text())["huge_pages"])
        policies.append(json.loads(report.read_text())["omp_wait_policy"])
    assert flags == [True, False, False, True, False]
    assert policies == ["PASSIVE", "PASSIVE", "PASSIVE", "ACTIVE", "ACTIVE"]
    assert all(output == outputs[0] for output in outputs)
    # Started through the dynamic loader, /proc/self/exe is the loader: the command runs as started.
    loaders = sorted(Path("/lib64").glob("ld-linux*.so.*")) + sorted(Path("/lib").glob("ld-linux*.so.*"))
    if loaders:
        out, report = tmp_path / "loader.obj", tmp_path / "loader.json"
        run = subprocess.run([str(loaders[0]), cli, "fit", "--model", str(model_path), "--scan", str(scan),
                              "--landmarks", str(lm), "--out", str(out), "--report", str(report), "--identity-only"],
                             capture_output=True, text=True, env=base)
        assert run.returncode == 0, run.stderr
        assert json.loads(report.read_text())["huge_pages"] is False
        assert json.loads(report.read_text())["omp_wait_policy"] == ""
        assert out.read_bytes() == outputs[0]


def cli_identity_fit(tsm, cli, model_path, scan, landmarks, stem, *args):
    """`tsplinemm fit --identity-only` to STEM.obj / STEM.json: the fitted vertices and the report."""
    out, report = stem.with_suffix(".obj"), stem.with_suffix(".json")
    run = subprocess.run([cli, "fit", "--model", str(model_path), "--scan", str(scan), "--landmarks", str(landmarks),
                          "--out", str(out), "--report", str(report), "--identity-only", *args],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return tsm.read_mesh(str(out)).vertices, json.loads(report.read_text())


def test_cli_detail_rounds_sets_algorithm_2s_rounds(tsm, cli, model_path, neutral_scan, tmp_path):
    s = neutral_scan
    scan, lm = scan_files(tsm, s, tmp_path)

    def fit(name, *args):
        vertices, rep = cli_identity_fit(tsm, cli, model_path, scan, lm, tmp_path / name, *args)
        return vertices, [r["stage"] for r in rep["rounds"]].count("details")

    uncoupled = tmp_path / "uncoupled.json"  # tsmm-su's Algorithm 1 keeps the units uncoupled
    uncoupled.write_text('{"subspace": {"identity_coupling": 0}}')
    default, rounds_default = fit("default")
    two, rounds_two = fit("two", "--detail-rounds", "2")
    none, rounds_none = fit("none", "--detail-rounds", "0", "--options", str(uncoupled))
    su, _ = fit("su", "--method", "tsmm-su")
    assert (rounds_default, rounds_two, rounds_none) == (1, 2, 0)
    # No detail round is Algorithm 1 alone; detail rounds change the surface.
    assert np.array_equal(none, su)
    assert np.abs(two - default).max() > 0 and np.abs(default - none).max() > 0
    bad = subprocess.run([cli, "fit", "--model", str(model_path), "--scan", str(scan), "--out",
                          str(tmp_path / "bad.obj"), "--detail-rounds", "-1"], capture_output=True, text=True)
    assert bad.returncode != 0 and not (tmp_path / "bad.obj").exists()


def test_cli_mirror_weight_turns_the_mirrored_targets_off(tsm, cli, model_path, facekit, tmp_path):
    s = syn.half_face(facekit, np.random.default_rng(700))
    scan, lm = tmp_path / "half.stl", tmp_path / "half.lm"
    tsm.write_stl(str(scan), tsm.Mesh(s["vertices"], s["faces"]))
    tsm.write_landmarks(str(lm), s["indices"], s["landmarks"])
    distance = syn.SurfaceDistance(tsm, s["truth"], s["truth_faces"])

    def fit(name, *args):
        vertices, rep = cli_identity_fit(tsm, cli, model_path, scan, lm, tmp_path / name, *args)
        missing = (distance(np.asarray(vertices)[:syn.NARROW_VERTICES]) / s["eye"] * 100)[s["hidden"]].mean()
        return rep["mirrored_samples"], missing

    (on, missing_on), (off, missing_off) = fit("on"), fit("off", "--mirror-weight", "0")
    assert on > 100 and off == 0
    assert missing_on < 0.75 * missing_off
    bad = subprocess.run([cli, "fit", "--model", str(model_path), "--scan", str(scan), "--out",
                          str(tmp_path / "bad.obj"), "--mirror-weight", "2"], capture_output=True, text=True)
    assert bad.returncode != 0 and not (tmp_path / "bad.obj").exists()


def test_cli_fit_errors_leave_no_output(cli, model_path, tmp_path):
    out = tmp_path / "fit.obj"
    empty = tmp_path / "empty.ply"
    empty.write_text("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    cases = [
        (["--scan", str(tmp_path / "missing.obj")], ""),
        (["--scan", str(empty)], ""),
        (["--scan", str(empty), "--method", "magic"], ""),
    ]
    for args, _ in cases:
        run = subprocess.run([cli, "fit", "--model", str(model_path), "--out", str(out), *args],
                             capture_output=True, text=True)
        assert run.returncode != 0
        assert run.stderr.startswith("tsplinemm: error:") and len(run.stderr.strip().splitlines()) == 1
        assert not out.exists()
    # Command-line mistakes are one line too, exit 2.
    for args, message in [(["fitt"], "unknown command 'fitt'"), (["fit", "--model", str(model_path)], "--scan"),
                          (["fit", "--model", str(model_path), "--scan", "s.obj", "--out", "o.obj", "--bogus"],
                           "--bogus")]:
        run = subprocess.run([cli, *args], capture_output=True, text=True)
        assert run.returncode == 2 and message in run.stderr, run.stderr
        assert run.stderr.startswith("tsplinemm: error:") and len(run.stderr.strip().splitlines()) == 1
    bad_model = tmp_path / "bad.tsmm"
    bad_model.write_bytes(b"garbage")
    run = subprocess.run([cli, "fit", "--model", str(bad_model), "--scan", str(empty), "--out", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 2 and "not a tsplinemm model" in run.stderr and not out.exists()


def test_cli_fit_batch_fits_a_list_and_skips_bad_scans(tsm, cli, model_path, neutral_scan, tmp_path):
    s = neutral_scan
    scans = tmp_path / "scans"
    scans.mkdir()
    tsm.write_ply(str(scans / "first.ply"), tsm.Mesh(s["vertices"], s["faces"]))
    tsm.write_landmarks(str(scans / "first.lm"), s["indices"], s["landmarks"])
    tsm.write_stl(str(scans / "second.stl"), tsm.Mesh(s["vertices"] + [5.0, 0.0, 0.0], s["faces"]))
    tsm.write_landmarks(str(scans / "second.lm"), s["indices"], s["landmarks"] + [5.0, 0.0, 0.0])
    (scans / "broken.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    listing = scans / "list.txt"
    listing.write_text("# scan, landmarks\nfirst.ply\tfirst.lm\n\nbroken.ply\nsecond.stl second.lm\n")
    out = tmp_path / "out"
    run = subprocess.run([cli, "fit-batch", "--model", str(model_path), "--list", str(listing),
                          "--out-dir", str(out), "--identity-only", "--jobs", "2"],
                         capture_output=True, text=True)
    # One scan failed: exit 2, one line about it, the others fitted; nothing of it written.
    assert run.returncode == 2
    errors = run.stderr.strip().splitlines()
    assert len(errors) == 1 and errors[0].startswith("tsplinemm: error:") and "broken.ply" in errors[0]
    lines = [json.loads(line) for line in run.stdout.splitlines()]
    assert sorted((Path(r["scan"]).name, r["ok"]) for r in lines) == [
        ("broken.ply", False), ("first.ply", True), ("second.stl", True)]
    names = sorted(p.name for p in out.iterdir())
    assert names == ["batch.json", "first.json", "first.obj", "first_neutral.obj",
                     "second.json", "second.obj", "second_neutral.obj"]
    summary = json.loads((out / "batch.json").read_text())
    assert (summary["fitted"], summary["failed"]) == (2, 1)
    # Each output is what `fit` writes for that scan (to rounding: with two jobs each fit runs on
    # one thread), in that scan's frame (second is moved 5 mm).
    single = tmp_path / "single.obj"
    subprocess.run([cli, "fit", "--model", str(model_path), "--scan", str(scans / "first.ply"),
                    "--landmarks", str(scans / "first.lm"), "--out", str(single), "--identity-only"],
                   check=True, capture_output=True)
    first, second = (tsm.read_mesh(str(out / f"{n}.obj")).vertices for n in ("first", "second"))
    assert np.abs(first - tsm.read_mesh(str(single)).vertices).max() < 1e-6 * s["eye"]
    assert np.abs((second - first).mean(axis=0) - [5.0, 0.0, 0.0]).max() < 0.05
    # Without --jobs as many scans as there are cores (and memory) are fitted at once, each on its
    # share of the cores: the faces are those of --jobs 2, to the byte; --jobs below 0 is refused.
    listing.write_text("first.ply first.lm\nsecond.stl second.lm\n")
    auto = tmp_path / "auto"
    run = subprocess.run([cli, "fit-batch", "--model", str(model_path), "--list", str(listing),
                          "--out-dir", str(auto), "--identity-only"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    for name in ("first.obj", "second.obj", "second_neutral.obj"):
        assert (auto / name).read_bytes() == (out / name).read_bytes(), name
    run = subprocess.run([cli, "fit-batch", "--model", str(model_path), "--list", str(listing),
                          "--out-dir", str(tmp_path / "never"), "--jobs", "-1"], capture_output=True, text=True)
    assert run.returncode == 2 and "--jobs" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "never").exists()
    # Scans whose outputs would overwrite each other (the same name, a name like another's neutral
    # face or like the summary) are refused before anything is fitted; so is an unusable folder.
    again = tmp_path / "again"
    for text, message in [("first.ply\n../scans/first.ply\n", "'first.obj' of scan '../scans/first.ply'"
                           " is also an output of line 1"),
                          ("first.ply\nfirst_neutral.ply\n", "'first_neutral.obj'"),
                          ("batch.ply\n", "is also the batch summary")]:
        listing.write_text(text)
        run = subprocess.run([cli, "fit-batch", "--model", str(model_path), "--list", str(listing),
                              "--out-dir", str(again)], capture_output=True, text=True)
        assert run.returncode == 2 and message in run.stderr, run.stderr
        assert len(run.stderr.strip().splitlines()) == 1 and not again.exists()
    listing.write_text("first.ply\n")
    run = subprocess.run([cli, "fit-batch", "--model", str(model_path), "--list", str(listing),
                          "--out-dir", str(scans / "first.ply")], capture_output=True, text=True)
    assert run.returncode == 2 and "cannot create the output folder" in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1


def test_cli_fit_batch_resume_fits_only_what_an_earlier_run_left_undone(tsm, cli, model_path, neutral_scan,
                                                                       tmp_path):
    s = neutral_scan
    for name in ("a", "b", "c"):
        tsm.write_ply(str(tmp_path / f"{name}.ply"), tsm.Mesh(s["vertices"], s["faces"]))
    tsm.write_landmarks(str(tmp_path / "a.lm"), s["indices"], s["landmarks"])
    listing = tmp_path / "list.txt"
    listing.write_text("a.ply a.lm\nb.ply\nc.ply\n")
    out = tmp_path / "out"
    batch = [cli, "fit-batch", "--model", str(model_path), "--list", str(listing), "--out-dir", str(out),
             "--identity-only", "--method", "tsmm-su", "--write-landmarks"]

    def run(*extra):
        done = subprocess.run(batch + list(extra), capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        return {Path(r["scan"]).name: r for r in map(json.loads, done.stdout.splitlines())}

    first = run()
    assert not any(r.get("resumed") for r in first.values())
    # An interrupted run: b's report never written, c's neutral face lost.
    (out / "b.json").unlink()
    (out / "c_neutral.obj").unlink()
    kept = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.iterdir() if p.name.startswith("a")}
    second = run("--resume")
    assert {n: r.get("resumed", False) for n, r in second.items()} == {"a.ply": True, "b.ply": False, "c.ply": False}
    # The resumed scan's line is the one its fit printed; its files are not touched.
    assert {k: v for k, v in second["a.ply"].items() if k != "resumed"} == first["a.ply"]
    assert kept == {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.iterdir() if p.name.startswith("a")}
    summary = json.loads((out / "batch.json").read_text())
    assert [r.get("resumed", False) for r in summary["scans"]] == [True, False, False]
    assert (summary["fitted"], summary["failed"]) == (3, 0)
    # Other options, a rebuilt model or a scan changed since: fitted again.
    assert not any(r.get("resumed") for r in run("--resume", "--detail-rounds", "2").values())
    assert all(r.get("resumed") for r in run("--resume", "--detail-rounds", "2").values())
    # A report edited by hand into another shape is fitted again, not trusted.
    report = json.loads((out / "b.json").read_text())
    (out / "b.json").write_text(json.dumps(dict(report, run_key=5, reliability="?")))
    assert {n: r.get("resumed", False) for n, r in run("--resume", "--detail-rounds", "2").items()} == {
        "a.ply": True, "b.ply": False, "c.ply": True}
    later = (out / "a.json").stat().st_mtime + 5
    os.utime(tmp_path / "a.lm", (later, later))
    assert {n: r.get("resumed", False) for n, r in run("--resume", "--detail-rounds", "2").items()} == {
        "a.ply": False, "b.ply": True, "c.ply": True}
    # The same model written again without its stored operators: another file, so another run.
    tsm.load_model(str(model_path)).without_stored_operators().save(str(tmp_path / "rebuilt.tsmm"))
    batch[batch.index("--model") + 1] = str(tmp_path / "rebuilt.tsmm")
    assert not any(r.get("resumed") for r in run("--resume", "--detail-rounds", "2").values())


def test_cli_fit_that_cannot_write_its_report_leaves_no_face(tsm, cli, model_path, neutral_scan, tmp_path):
    # The fit succeeds, the report cannot be written: the face files written before it go too.
    s = neutral_scan
    scan = tmp_path / "scan.ply"
    tsm.write_ply(str(scan), tsm.Mesh(s["vertices"], s["faces"]))
    out, neutral = tmp_path / "fit.obj", tmp_path / "neutral.obj"
    # /dev/full accepts the open and fails the write (ENOSPC), after the fit: a disk that fills up.
    run = subprocess.run([cli, "fit", "--model", str(model_path), "--scan", str(scan), "--out", str(out),
                          "--neutral-out", str(neutral), "--report", "/dev/full",
                          "--identity-only", "--method", "tsmm-su"], capture_output=True, text=True)
    assert run.returncode == 2 and len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert "'/dev/full' failed" in run.stderr
    assert not out.exists() and not neutral.exists() and Path("/dev/full").exists()


def test_cli_refuses_outputs_that_would_overwrite_inputs_before_fitting(tsm, cli, model_path, neutral_scan,
                                                                       tmp_path):
    s = neutral_scan
    scan, lm = tmp_path / "scan.obj", tmp_path / "scan.lm"
    tsm.write_obj(str(scan), tsm.Mesh(s["vertices"], s["faces"]))
    tsm.write_landmarks(str(lm), s["indices"], s["landmarks"])
    (tmp_path / "sub").mkdir()
    (tmp_path / "link.obj").symlink_to(scan)
    before = {p: p.read_bytes() for p in (scan, lm, model_path)}
    fit = [cli, "fit", "--model", str(model_path), "--scan", str(scan), "--landmarks", str(lm)]
    for args, message in [
        (["--out", str(scan)], "is the --scan file"),
        (["--out", str(tmp_path / "sub" / ".." / "scan.obj")], "is the --scan file"),
        (["--out", str(tmp_path / "link.obj")], "is the --scan file"),
        (["--out", str(tmp_path / "f.obj"), "--report", str(lm)], "is the --landmarks file"),
        (["--out", str(tmp_path / "f.obj"), "--neutral-out", str(tmp_path / "f.obj")], "is also --out"),
        (["--out", str(tmp_path / "f.obj"), "--report", str(tmp_path / "f.obj")], "is also --out"),
        (["--out", str(tmp_path / "f.txt")], "unknown mesh extension '.txt'"),
        (["--out", str(tmp_path / "missing" / "f.obj")], "does not exist"),
        (["--out", str(tmp_path / "f.obj"), "--report", str(tmp_path / "missing" / "r.json")], "does not exist"),
        (["--out", str(tmp_path / "sub")], "is a folder"),
    ]:
        run = subprocess.run(fit + args, capture_output=True, text=True)
        assert run.returncode == 2 and message in run.stderr, (args, run.stderr)
        assert run.stderr.startswith("tsplinemm: error:") and len(run.stderr.strip().splitlines()) == 1
    assert all(p.read_bytes() == b for p, b in before.items())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.obj", "scan.lm", "scan.obj", "sub"]
    assert (tmp_path / "link.obj").is_symlink()
    # fit-batch: a list in the output folder naming the scans there (saved with a UTF-8 BOM,
    # which is not part of the first path).
    (tmp_path / "list.txt").write_bytes(b"\xef\xbb\xbfscan.obj scan.lm\n")
    run = subprocess.run([cli, "fit-batch", "--model", str(model_path), "--list", str(tmp_path / "list.txt"),
                          "--out-dir", str(tmp_path)], capture_output=True, text=True)
    assert run.returncode == 2 and "is the scan file" in run.stderr, run.stderr
    assert all(p.read_bytes() == b for p, b in before.items()) and not (tmp_path / "batch.json").exists()


def test_cli_writes_the_format_the_extension_names_and_through_links(tsm, cli, model_path, neutral_scan, tmp_path):
    s = neutral_scan
    scan = tmp_path / "scan.ply"
    tsm.write_ply(str(scan), tsm.Mesh(s["vertices"], s["faces"]))
    target = tmp_path / "faces" / "fitted.ply"
    target.parent.mkdir()
    (tmp_path / "fit.ply").symlink_to(target)  # a link to a file not written yet
    run = subprocess.run([cli, "fit", "--model", str(model_path), "--scan", str(scan), "--out",
                          str(tmp_path / "fit.ply"), "--neutral-out", str(tmp_path / "neutral.STL"),
                          "--report", "/dev/stdout", "--identity-only", "--method", "tsmm-su"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    # The report went to stdout (before the summary line), the link stays a link to the face.
    report = json.loads(run.stdout[:run.stdout.rindex("\n{")])
    assert report["method"] == "tsmm-su"
    assert (tmp_path / "fit.ply").is_symlink() and target.read_bytes().startswith(b"ply\n")
    stl = (tmp_path / "neutral.STL").read_bytes()
    fitted, neutral = tsm.read_mesh(str(target)), tsm.read_mesh(str(tmp_path / "neutral.STL"))
    assert len(stl) == 84 + 50 * len(neutral.faces) and not stl.startswith(b"solid")
    assert fitted.vertices.shape == (syn.FACE_VERTICES, 3) and neutral.vertices.shape == (syn.FACE_VERTICES, 3)
    # An identity-only fit is its own neutral face (STL stores single precision and welds its
    # triangles' corners in the order they come).
    _, squared = tsm.PointCloudIndex(fitted.vertices).nearest(neutral.vertices)
    assert np.sqrt(squared).max() < 1e-5 * np.abs(fitted.vertices).max()


def test_report_carries_the_fitted_landmarks_and_a_confident_reliability(tsm, fitter, facekit, neutral_scan):
    s = neutral_scan
    r = fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"], identity_only=True)
    landmarks = r["report"]["landmarks"]
    indices = [d["index"] for d in landmarks]
    assert len(indices) >= 60 and len(set(indices)) == len(indices)
    # Each is the fitted face's vertex at that landmark, and near the truth's.
    for d in landmarks:
        vertex = facekit.landmarks68[d["index"]]
        np.testing.assert_allclose(d["position"], r["fitted"][vertex], rtol=0, atol=1e-9)
    eye_corner = next(d for d in landmarks if d["index"] == tsm.ibug.RIGHT_EYE_OUTER)
    assert np.linalg.norm(np.array(eye_corner["position"]) - s["truth"][1507]) < 0.03 * s["eye"]
    rel = r["report"]["reliability"]
    assert rel["doubtful"] is False and rel["reasons"] == []
    assert rel["score"] > 0.9 and rel["face_matched_fraction"] > 0.9
    assert rel["median_distance_pct"] < 0.5 and rel["landmark_error_pct"] < 3
    # The scan's own nose tip and lip line are where the fitted face has them (the thresholds
    # are 12 and 10 %).
    assert rel["nose_tip_offset_pct"] < 6 and rel["lip_line_offset_pct"] < 3


def test_a_fit_that_misses_the_mouth_is_called_doubtful(tsm, fitter, facekit):
    """A scan cut off at the nose (the mouth and chin missing), fitted without landmarks: the
    surface lies on what is there, but nothing placed the mouth (it comes out 8-18 % of the eye
    distance off), and the report says so."""
    for seed in (5, 6):
        rng = np.random.default_rng(seed)
        posed, _ = syn.draw_face(facekit, rng)
        verts, faces = syn.subdivide(posed, syn.face_triangles(facekit), rng)
        keep = verts[:, 1] > posed[facekit.landmarks68[tsm.ibug.NOSE_BOTTOM], 1]
        remap = -np.ones(len(keep), int)
        remap[keep] = np.arange(keep.sum())
        r = fitter.fit(10 * verts[keep], remap[faces[keep[faces].all(axis=1)]])
        rel = r["report"]["reliability"]
        assert rel["doubtful"] is True, rel
        assert rel["reasons"][0].endswith("% of the mouth met the scan"), rel["reasons"]
        assert rel["score"] < 0.1


def test_a_landmark_free_crop_whose_face_slid_is_called_doubtful(tsm, fitter, facekit):
    """Face-only crops of heads turned 40°, fitted without landmarks (the axes given). On one the
    face slides over the scan (its worst landmark more than an eye distance off) while more than
    half of each feature still meets the scan: only the scan's own nose tip, compared with the
    fitted one, gives it away. On the other the fit is right, and the same comparison finds the
    features where the fit put them."""
    for seed, slid in ((1042, True), (40, False)):
        s = syn.turned_face(facekit, seed, 40, crop=0.9)
        truth, eye = s["truth"], s["eye"]
        r = fitter.fit(s["vertices"], s["faces"], up=s["up"], forward=s["forward"])
        fitted = {d["index"]: np.array(d["position"]) for d in r["report"]["landmarks"]}
        worst = max(np.linalg.norm(p - truth[facekit.landmarks68[k]]) for k, p in fitted.items()) / eye
        rel = r["report"]["reliability"]
        assert rel["score"] > 0.5 and rel["median_distance_pct"] < 2  # the earlier checks pass
        if slid:
            assert worst > 0.3
            assert rel["doubtful"] is True and rel["nose_tip_offset_pct"] > 30, rel
            assert any(w.endswith("of the eye distance from the scan's most prominent point")
                       for w in rel["reasons"]), rel["reasons"]
        else:
            assert worst < 0.1
            assert rel["doubtful"] is False and rel["reasons"] == [], rel
            assert rel["nose_tip_offset_pct"] < 6 and rel["lip_line_offset_pct"] < 3


def test_a_single_view_scan_whose_features_confirm_the_fit_is_not_doubtful(tsm, fitter, facekit):
    """A scanner-like scan of a head turned 30-40° (the far eye in the projector's shadow, the
    eye openings bridged): a good fit (every scored landmark within 5 % of the eye distance) meets
    less than half of one eye, but the scan's nose tip and lip line lie where the fitted face has
    them, so the lower threshold (min_feature_matched_confirmed) applies; asked for the usual
    one, the report calls it doubtful."""
    import scanner
    s = scanner.scanner_scan(facekit, np.random.default_rng(0),
                             scanner.CASES["neck+hair, eyes open, turned 30-40°, mm"])
    for confirmed in (0.2, 0.5):
        r = fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"],
                       options={"reliability": {"min_feature_matched_confirmed": confirmed}})
        rel = r["report"]["reliability"]
        worst = max(np.linalg.norm(r["fitted"][facekit.landmarks68[k]] - s["truth"][facekit.landmarks68[k]])
                    for k in scanner.SCORED) / s["eye"]
        assert worst < 0.05 and 0.2 < rel["score"] < 0.5, rel
        assert rel["nose_tip_offset_pct"] < 3 and rel["lip_line_offset_pct"] < 3, rel
        if confirmed < rel["score"]:
            assert rel["doubtful"] is False and rel["reasons"] == [], rel
        else:
            assert rel["reasons"] == [f"only {100 * rel['score']:.0f} % of the subject's right eye met the scan"]


def test_reliability_thresholds_are_options(tsm, fitter, neutral_scan):
    s = neutral_scan
    r = fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"], identity_only=True,
                   options={"reliability": {"max_landmark_error_pct": 0.001}})
    rel = r["report"]["reliability"]
    assert rel["doubtful"] is True
    assert rel["reasons"] == [f"the fitted landmarks lie {rel['landmark_error_pct']:.1f} % of the eye "
                              "distance from the given ones"]
    r = fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"], identity_only=True,
                   options={"reliability": {"max_nose_tip_offset_pct": 1e-6, "max_lip_line_offset_pct": 1e-6}})
    rel = r["report"]["reliability"]
    # Both features lie near where the scan shows them, yet beyond such thresholds: each reason given.
    assert 1e-6 < rel["nose_tip_offset_pct"] < 5 and 1e-6 < rel["lip_line_offset_pct"] < 5
    assert rel["reasons"] == [f"the nose tip lies {rel['nose_tip_offset_pct']:.0f} % of the eye distance "
                              "from the scan's most prominent point",
                              f"the mouth lies {rel['lip_line_offset_pct']:.0f} % of the eye distance "
                              "from the scan's lip line"]


def test_cli_writes_the_fitted_landmarks_and_warns_on_a_doubtful_fit(tsm, cli, model_path, neutral_scan, tmp_path):
    s = neutral_scan
    scan, lm = scan_files(tsm, s, tmp_path)
    base = [cli, "fit", "--model", str(model_path), "--scan", str(scan), "--landmarks", str(lm),
            "--identity-only"]
    run = subprocess.run(base + ["--out", str(tmp_path / "a.obj"), "--landmarks-out", str(tmp_path / "a.lm"),
                                 "--report", str(tmp_path / "a.json")], capture_output=True, text=True)
    assert run.returncode == 0 and run.stderr == "", run.stderr
    assert json.loads(run.stdout)["doubtful"] is False
    written = tsm.read_landmarks(str(tmp_path / "a.lm"))
    report = json.loads((tmp_path / "a.json").read_text())
    assert list(written.indices) == [d["index"] for d in report["landmarks"]]
    np.testing.assert_allclose(written.positions, [d["position"] for d in report["landmarks"]], rtol=1e-12)
    # Thresholds no fit meets: the fit is written, and one warning line says why.
    options = tmp_path / "strict.json"
    options.write_text(json.dumps({"reliability": {"min_feature_matched": 1.0, "max_median_distance_pct": 1e-9}}))
    run = subprocess.run(base + ["--out", str(tmp_path / "b.obj"), "--options", str(options)],
                         capture_output=True, text=True)
    assert run.returncode == 0 and (tmp_path / "b.obj").exists()
    line = json.loads(run.stdout)
    assert line["doubtful"] is True and any("from the scan" in w for w in line["warnings"])
    assert run.stderr.count("\n") == 1 and run.stderr.startswith(f"tsplinemm: warning: {scan}: the fit may be wrong (")
    # fit-batch flags the scan in its summary and writes its landmarks on request.
    listing = tmp_path / "list.txt"
    listing.write_text(f"{scan}\t{lm}\n")
    out_dir = tmp_path / "batch"
    run = subprocess.run([cli, "fit-batch", "--model", str(model_path), "--list", str(listing), "--out-dir",
                          str(out_dir), "--identity-only", "--write-landmarks", "--options", str(options)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    summary = json.loads((out_dir / "batch.json").read_text())
    assert summary["doubtful"] == 1 and summary["scans"][0]["doubtful"] is True
    assert (out_dir / "scan_landmarks.txt").exists() and "warning" in run.stderr


def test_identity_coupling_makes_the_coupled_shape_units_agree(tsm, fitter, facekit, neutral_scan):
    s = neutral_scan
    names = ["A", "B1", "B2", "C", "D1", "D2", "E", "F", "G"]
    free = [names.index(u) for u in tsm.FitOptions().subspace.free_identity_units]
    coupled = [u for u in range(9) if u not in free]
    alpha, surface = {}, {}
    for key, subspace in (("uncoupled", {"identity_coupling": 0.0}),
                          ("default_free", {"identity_coupling": 1e3}),
                          ("none_free", {"identity_coupling": 1e3, "free_identity_units": []})):
        r = fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"], identity_only=True,
                       options={"subspace": subspace})
        alpha[key] = np.asarray(r["identity"])  # identity modes x shape units (Algorithm 1's)
        assert alpha[key].shape[1] == 9
        surface[key] = score(tsm, facekit, r, s)["surface_pct"]

    def spread(a, units):
        part = a[:, units]
        return np.abs(part - part.mean(axis=1, keepdims=True)).max()

    # Strongly coupled, the coupled units' α are one identity and the free ones keep their own;
    # with none free all nine agree. The fit stays a face on the scan.
    assert free and spread(alpha["default_free"], coupled) < 0.01 * spread(alpha["uncoupled"], coupled)
    assert spread(alpha["default_free"], list(range(9))) > 0.1 * spread(alpha["uncoupled"], list(range(9)))
    assert spread(alpha["none_free"], list(range(9))) < 0.01 * spread(alpha["uncoupled"], list(range(9)))
    assert max(surface.values()) < 2.0
    with pytest.raises(ValueError, match="identity_coupling"):
        fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"],
                   options={"subspace": {"identity_coupling": -1}})
    with pytest.raises(ValueError, match="'H' is not a shape unit"):
        fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"],
                   options={"subspace": {"free_identity_units": ["E", "H"]}})
