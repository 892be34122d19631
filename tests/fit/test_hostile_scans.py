"""Hostile scans (issue 6): each gives a correct fit or a clear one-line error, in Python and
through the CLI (non-zero exit, no partial output)."""
import subprocess

import numpy as np
import pytest

import synthetic as syn
from test_fit_scan import facekit, fitter, model_path, neutral_scan, score  # noqa: F401  (fixtures)


def fit(fitter, s, vertices=None, faces=None, landmarks=None, **kw):
    return fitter.fit(s["vertices"] if vertices is None else vertices,
                      s["faces"] if faces is None else faces, s["indices"],
                      s["landmarks"] if landmarks is None else landmarks, identity_only=True, **kw)


@pytest.fixture(scope="module")
def clean_fit(fitter, neutral_scan):
    return np.asarray(fit(fitter, neutral_scan)["fitted"])


@pytest.fixture(scope="module")
def baseline(tsm, facekit, neutral_scan, clean_fit):
    return score(tsm, facekit, dict(fitted=clean_fit), neutral_scan)["surface_pct"]


@pytest.mark.parametrize("scale", [1e30, 1e-30])
def test_extreme_coordinates_fit_like_millimetres(tsm, fitter, facekit, neutral_scan, baseline, scale):
    s = neutral_scan
    r = fit(fitter, s, vertices=s["vertices"] * scale, landmarks=s["landmarks"] * scale)
    assert np.isfinite(r["fitted"]).all()
    err = score(tsm, facekit, dict(fitted=r["fitted"] / scale), s)["surface_pct"]
    assert err < baseline * 1.05 + 0.01, (err, baseline)


def test_triangle_soup_is_welded(tsm, fitter, facekit, neutral_scan, baseline):
    # Every triangle with its own three vertices (as STL stores them) and 1,000 zero-area faces.
    s = neutral_scan
    soup = s["vertices"][s["faces"].reshape(-1)]
    faces = np.arange(len(soup)).reshape(-1, 3)
    degenerate = np.stack([faces[:1000, 0], faces[:1000, 0], faces[:1000, 1]], axis=1)
    r = fit(fitter, s, vertices=soup, faces=np.vstack([faces, degenerate]))
    rep = r["report"]["scan"]
    assert rep["welded_duplicates"] == len(soup) - len(s["vertices"])
    assert rep["dropped_faces"] == 1000
    assert score(tsm, facekit, r, s)["surface_pct"] < baseline * 1.05 + 0.01


def test_repeated_faces_are_dropped(fitter, neutral_scan, clean_fit):
    # Every face twice, once in the other winding: the copies hid the scan's boundary (each edge
    # looked shared), which moved the fit by ~0.1 mm; now it is the clean scan's fit exactly.
    s = neutral_scan
    r = fit(fitter, s, faces=np.vstack([s["faces"], s["faces"][:, ::-1]]))
    assert r["report"]["scan"]["dropped_faces"] == len(s["faces"])
    np.testing.assert_array_equal(r["fitted"], clean_fit)


def test_a_stray_point_astronomically_far_away_does_not_move_the_fit(fitter, neutral_scan, clean_fit):
    # The normalisation's mean and RMS radius followed a point 10^10 eye distances away (the face
    # became 10^-8 of the frame; the fit moved by ~0.6 % of the eye distance).
    s = neutral_scan
    far = np.vstack([s["vertices"], s["vertices"][:1] + [1e10 * s["eye"], 0, 0]])
    moved = np.linalg.norm(np.asarray(fit(fitter, s, vertices=far)["fitted"]) - clean_fit, axis=1)
    assert moved.max() < 1e-4 * s["eye"]


def test_inside_out_and_non_manifold_meshes_fit(tsm, fitter, facekit, neutral_scan, baseline):
    s = neutral_scan
    inside_out = s["faces"][:, ::-1]
    assert score(tsm, facekit, fit(fitter, s, faces=inside_out), s)["surface_pct"] < baseline * 1.05 + 0.01
    # Fins: a third and fourth triangle on 300 edges, through new vertices off the surface.
    edges = s["faces"][:300, :2]
    tips = s["vertices"][edges].mean(axis=1) + 5.0
    v = np.vstack([s["vertices"], tips])
    fins = np.column_stack([edges, len(s["vertices"]) + np.arange(300)])
    r = fit(fitter, s, vertices=v, faces=np.vstack([s["faces"], fins, fins[:, [1, 0, 2]]]))
    assert score(tsm, facekit, r, s)["surface_pct"] < baseline * 1.2 + 0.02


def test_large_point_clouds_are_subsampled_to_the_budget(tsm, fitter, facekit, neutral_scan, baseline):
    s = neutral_scan
    r = fit(fitter, s, faces=np.zeros((0, 3), dtype=np.int64), options={"prepare": {"max_points": 15000}})
    rep = r["report"]["scan"]
    assert rep["subsampled"] and 14000 <= rep["fitted_points"] <= 16000 and rep["points"] == len(s["vertices"])
    assert score(tsm, facekit, r, s)["surface_pct"] < 3 * baseline + 0.1


def test_landmarks_outside_the_scan_are_refused(tsm, fitter, neutral_scan):
    s = neutral_scan
    moved = s["landmarks"].copy()
    moved[list(s["indices"]).index(tsm.ibug.NOSE_TIP)] += 3 * s["eye"]
    with pytest.raises(ValueError, match=f"landmark {tsm.ibug.NOSE_TIP} is .* away from the scan"):
        fit(fitter, s, landmarks=moved)


def test_flat_scans_are_refused(fitter, neutral_scan):
    with pytest.raises(ValueError, match="no extent|too few"):
        fitter.fit(np.ones((500, 3)))


def test_cli_hostile_inputs_exit_with_one_line_and_no_output(tsm, cli, model_path, neutral_scan, tmp_path):
    s = neutral_scan
    scan = tmp_path / "scan.stl"
    tsm.write_stl(str(scan), tsm.Mesh(s["vertices"], s["faces"]))
    far = tmp_path / "far.lm"
    moved = s["landmarks"] + 10 * s["eye"]
    tsm.write_landmarks(str(far), s["indices"], moved)
    out = tmp_path / "fit.obj"
    run = subprocess.run([cli, "fit", "--model", str(model_path), "--scan", str(scan), "--landmarks", str(far),
                          "--out", str(out)], capture_output=True, text=True)
    assert run.returncode != 0
    assert run.stderr.startswith("tsplinemm: error: landmark") and len(run.stderr.strip().splitlines()) == 1
    assert not out.exists()
    # The same STL (a triangle soup on disk) fits.
    ok = subprocess.run([cli, "fit", "--model", str(model_path), "--scan", str(scan), "--out", str(out),
                         "--identity-only"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert tsm.read_mesh(str(out)).vertices.shape == (9409, 3)


def test_landmark_free_scan_of_no_plausible_size_names_its_size(fitter, neutral_scan):
    # A face in units that are none of mm, cm, inches, m (1000 x mm) and no landmarks to fix the scale.
    with pytest.raises(ValueError, match=r"units across\) is not the size of a face"):
        fitter.fit(neutral_scan["vertices"] * 1000.0, neutral_scan["faces"])


@pytest.mark.parametrize("units_per_mm", [0.1, 1 / 25.4, 0.001])  # cm, inches, m
def test_landmark_free_scan_in_other_units_fits_like_millimetres(fitter, neutral_scan, units_per_mm):
    """Without landmarks the scan's unit is guessed from the face's size: cm, inches (STL files
    often are; refused as "not the size of a face" before) and m fit as the same scan in mm."""
    s = neutral_scan
    mm = fitter.fit(s["vertices"], s["faces"], method="tsmm-su", identity_only=True)
    r = fitter.fit(s["vertices"] * units_per_mm, s["faces"], method="tsmm-su", identity_only=True)
    assert r["report"]["auto_alignment"]["scan_units_per_meter"] == pytest.approx(
        mm["report"]["auto_alignment"]["scan_units_per_meter"] * units_per_mm, rel=1e-3)
    assert np.abs(r["fitted"] / units_per_mm - mm["fitted"]).max() < 0.01  # mm


def test_sparse_point_clouds_fit(tsm, fitter, scan_dir):
    """A sparse cloud's points lie far apart, so the aligned face is far from the nearest one
    even where it meets the surface: 1,500 points of the MeshMonk scan (about 400 on the face) put
    the median at ~7 % of the eye distance, beyond the 6 % at which the "is it a face" check
    refused them. It now allows for half the scan's point spacing; the fit stays within ~1.5 mm
    of the full scan's surface (this small model: 1.34-1.43 mm over three subsamples, given the
    file's five or the CLI's five placed by eye; the default model 1.25-1.31 mm)."""
    mesh = tsm.read_mesh(str(scan_dir / "DemoFace_10K.obj"))
    rows = np.loadtxt(scan_dir / "DemoFaceLandmarks.csv", delimiter=",")
    surface = tsm.MeshDistance(mesh.vertices, mesh.faces)
    keep = np.random.default_rng(0).choice(len(mesh.vertices), 1500, replace=False)
    r = fitter.fit(np.asarray(mesh.vertices)[keep], None, np.array(tsm.ibug.FIVE_POINTS), rows,
                   identity_only=True)
    icp = r["report"]["icp"]
    assert icp["median_distance_pct_of_eye_distance"] > 6 and icp["scan_spacing_pct_of_eye_distance"] > 5
    assert surface.distances(r["fitted"][:syn.NARROW_VERTICES]).mean() < 1.5


def test_a_face_only_crop_just_beyond_the_eye_corners_fits(tsm, fitter, scan_dir):
    """The MeshMonk scan cropped to the face, 45 mm either side of the nose tip (5 mm beyond
    the outer eye corners), from below the chin to the forehead: more than half of the model
    (the ears, the neck, the sides of the head) then lies past the crop's edge, and the "is it a
    face" check, reading the median over all the model's samples, refused it even with its own
    landmarks ("check the landmarks"). The check now also reads the median over the samples
    whose nearest scan point is inside the mesh (not on its boundary): the crop fits, keeps its
    landmarks and lies where the full scan's fit lies inside the crop. Non-faces with an edge
    (a sheet, a dome, a bump) are still refused."""
    mesh = tsm.read_mesh(str(scan_dir / "DemoFace_10K.obj"))
    rows = np.loadtxt(scan_dir / "DemoFaceLandmarks.csv", delimiter=",")
    five = np.array(tsm.ibug.FIVE_POINTS)
    vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    nose = rows[list(five).index(tsm.ibug.NOSE_TIP)]

    def inside(points):
        return ((np.abs(points[:, 0] - nose[0]) < 45) & (points[:, 1] > nose[1] - 75)
                & (points[:, 1] < nose[1] + 55))

    keep = inside(vertices)
    renumber = np.cumsum(keep) - 1
    crop_faces = renumber[faces[keep[faces].all(axis=1)]]
    full = fitter.fit(vertices, faces, five, rows, identity_only=True)
    crop = fitter.fit(vertices[keep], crop_faces, five, rows, identity_only=True)
    icp = crop["report"]["icp"]
    assert icp["median_distance_pct_of_eye_distance"] > 8 > icp["median_inside_pct_of_eye_distance"]
    fitted_landmarks = {m["index"]: np.asarray(m["position"]) for m in crop["report"]["landmarks"]}
    assert max(np.linalg.norm(fitted_landmarks[k] - p) for k, p in zip(five, rows)) < 2.0
    fitted, reference = np.asarray(crop["fitted"]), np.asarray(full["fitted"])
    seen = inside(reference) & (np.arange(len(reference)) < syn.NARROW_VERTICES)
    assert np.linalg.norm(fitted[seen] - reference[seen], axis=1).mean() < 3.0
    surface = tsm.MeshDistance(vertices[keep], crop_faces)
    assert np.median(surface.distances(fitted[seen])) < 0.2
    # Shapes with an edge that are no face stay refused, given face-like landmarks or none.
    grid = np.linspace(-1.0, 1.0, 60)
    u, v = (a.ravel() for a in np.meshgrid(grid, grid))
    at = np.arange(60 * 60).reshape(60, 60)
    quads = np.stack([at[:-1, :-1], at[1:, :-1], at[:-1, 1:], at[1:, 1:]], axis=-1).reshape(-1, 4)
    triangles = np.concatenate([quads[:, [0, 1, 2]], quads[:, [2, 1, 3]]])
    for depth in (0 * u, np.sqrt(np.clip(1 - u * u - v * v, 0, None)) * 90, 40 * np.exp(-(u * u + v * v) * 8)):
        shape = np.stack([u * 100, v * 100, depth], axis=1)
        on_shape = shape[np.argmin(np.linalg.norm(shape[None, :, :2] - (rows - nose)[:, None, :2], axis=2), axis=1)]
        for given in ((five, on_shape), (None, None)):
            with pytest.raises(ValueError, match="does not look like a face"):
                fitter.fit(shape, triangles, *given, identity_only=True)
