"""Keys on any mesh (docs/key_transfer.md): a re-tessellated copy of a generated head takes the
model's keys with the truth from the T-spline at the same surface points; the mouth and the eyes
open and close without their rims crossing; far vertices stay; `transfer-keys` writes the scan
itself keyed as .glb (Khronos validator), and refuses what it cannot key in one line."""
import json
import subprocess

import numpy as np
import pytest
from scipy.spatial import Delaunay, cKDTree

import synthetic as syn
from gltf_check import read_glb, validate_glb

EXPRESSIONS = "jawOpen,mouthFunnel,eyeBlink_L,eyeBlink_R,mouthSmile_L"
UPPER_LIP, LOWER_LIP = 1, 2
LIDS = ((3, 4), (5, 6))


@pytest.fixture(scope="module")
def keys_model(cli, ict_dir, tmp_path_factory):
    """A small model with the keys whose rims must not cross."""
    out = tmp_path_factory.mktemp("keys_model") / "keys.tsmm"
    run = subprocess.run([cli, "build-model", "--ict", str(ict_dir), "--out", str(out), "--identity-modes",
                          "10", "--expressions", EXPRESSIONS], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return out


@pytest.fixture(scope="module")
def head(tsm, keys_model):
    model = tsm.load_model(str(keys_model))
    rig = tsm.HeadRig(model)
    alpha = np.zeros(len(model.identity_names))
    alpha[:3] = [1.2, -0.8, 0.6]
    cp = model.control_points_for(alpha, np.zeros(0))
    face = model.evaluate(cp)
    whole = rig.whole_head(face, model_to_face=tsm.Similarity())
    surface = tsm.key_surface(model, rig, whole)
    return dict(model=model, rig=rig, cp=cp, face=face, surface=surface,
                eye=np.linalg.norm(face[syn.EYE_CORNERS[0]] - face[syn.EYE_CORNERS[1]]))


def template_triangles(model):
    f = model.template_faces
    return np.vstack([f[:, [0, 1, 2]], f[f[:, 3] >= 0][:, [0, 2, 3]]])


def locate(params, tri_params, points):
    """Template triangle holding each 2-D point (-1 outside), by its nearest centroids."""
    corners = params[tri_params]
    tree = cKDTree(corners.mean(axis=1))
    _, near = tree.query(points, k=12)
    found = np.full(len(points), -1)
    for k in range(near.shape[1]):
        t = near[:, k]
        a, b, c = corners[t, 0], corners[t, 1], corners[t, 2]
        m = np.stack([b - a, c - a], axis=2)
        det = np.linalg.det(m)
        ok = np.abs(det) > 1e-18
        vw = np.zeros((len(points), 2))
        vw[ok] = np.linalg.solve(m[ok], (points - a)[ok][..., None])[..., 0]
        inside = ok & (vw >= -1e-9).all(axis=1) & (vw.sum(axis=1) <= 1 + 1e-9) & (found < 0)
        found[inside] = t[inside]
    return found


@pytest.fixture(scope="module")
def retessellated(head):
    """The face sampled anew on the T-spline (random parameter points, Delaunay in the parameter
    plane, the openings kept as holes): its own vertices and triangles, and each vertex's side."""
    model, rng = head["model"], np.random.default_rng(3)
    params, tris = model.template_params, template_triangles(model)
    corners = params[tris]
    pick = rng.integers(0, len(tris), 14000)
    w = rng.dirichlet(np.ones(3), len(pick))
    uv = np.einsum("ij,ijk->ik", w, corners[pick])
    delaunay = Delaunay(uv).simplices
    keep = locate(params, tris, uv[delaunay].mean(axis=1)) >= 0
    faces = delaunay[keep]
    vertices = model.evaluate(head["cp"], uv)
    sides = head["surface"]["sides"][:len(params)][tris[pick]]
    side = np.where((sides == sides[:, :1]).all(axis=1), sides[:, 0], -1)  # -1: mixed corners
    return dict(uv=uv, vertices=vertices, faces=faces, side=side)


def truth_deltas(head, uv):
    """Each key's displacement of the T-spline at the parameter points."""
    model, zero = head["model"], np.zeros(len(head["model"].identity_names))
    rest = model.control_points_for(zero, np.zeros(len(model.expression_names)))
    out = {}
    for name in head["surface"]["names"]:
        beta = np.zeros(len(model.expression_names))
        for e in head_expressions(head, name):
            beta[e] = 1
        out[name] = model.evaluate(model.control_points_for(zero, beta) - rest, uv)
    return out


def head_expressions(head, name):
    import _tsplinemm

    (key,) = [k for k in _tsplinemm.blendshape_keys(list(head["model"].expression_names), "arkit") if k.name == name]
    return key.expressions


def transfer(tsm, head, vertices, faces):
    s = head["surface"]
    return tsm.transfer_keys(s["vertices"], s["faces"], s["deltas"], vertices, faces, surface_sides=s["sides"],
                             full_distance=0.2 * s["eye_distance"], zero_distance=0.6 * s["eye_distance"])


@pytest.fixture(scope="module")
def keyed(tsm, head, retessellated):
    return transfer(tsm, head, retessellated["vertices"], retessellated["faces"])


def test_retessellated_face_takes_the_models_keys(head, retessellated, keyed):
    truth = truth_deltas(head, retessellated["uv"])
    names = head["surface"]["names"]
    assert set(names) >= {"jawOpen", "mouthFunnel", "eyeBlinkLeft", "eyeBlinkRight"}
    # On the surface (the T-spline between template vertices is off their triangles by ~0.1 mm).
    assert keyed["report"]["bound_fraction"] == 1.0 and keyed["report"]["mean_distance"] < 0.002 * head["eye"]
    for name, delta in zip(names, keyed["deltas"]):
        error = np.linalg.norm(delta - truth[name], axis=1)
        assert error.mean() <= 0.01 * head["eye"], (name, error.mean() / head["eye"])
        assert np.linalg.norm(truth[name], axis=1).max() > 0.05 * head["eye"]  # the key moves


def rim_pairs(vertices, upper, lower, rest=None, bins=12):
    """Along an opening (bins across its width), the lowest upper-rim point minus the highest
    lower-rim point (negative where the rims overlap in height, as curled lips and closed lids
    do); the opening's vertical is the direction from the lower rim's centroid to the upper's and
    its width the rims' main axis, both of the `rest` positions (default: `vertices`)."""
    rest = vertices if rest is None else rest
    up = rest[upper].mean(axis=0) - rest[lower].mean(axis=0)
    up /= np.linalg.norm(up)
    both = rest[upper | lower]
    across = np.linalg.svd(both - both.mean(axis=0))[2][0]
    x = rest @ across
    edges = np.linspace(x[upper | lower].min(), x[upper | lower].max(), bins + 1)[1:-1]
    gaps = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        u = upper & (x >= lo) & (x < hi)
        d = lower & (x >= lo) & (x < hi)
        if u.any() and d.any():
            gaps.append((vertices[u] @ up).min() - (vertices[d] @ up).max())
    return np.array(gaps)


@pytest.mark.parametrize("key,rims", [("jawOpen", [(UPPER_LIP, LOWER_LIP)]),
                                      ("mouthFunnel", [(UPPER_LIP, LOWER_LIP)]),
                                      ("eyeBlinkLeft", LIDS), ("eyeBlinkRight", LIDS)])
def test_lips_and_lids_never_cross(head, retessellated, keyed, key, rims):
    v, side, eye = retessellated["vertices"], retessellated["side"], head["eye"]
    delta = keyed["deltas"][head["surface"]["names"].index(key)]
    truth = truth_deltas(head, retessellated["uv"])[key]
    for upper_label, lower_label in rims:
        upper, lower = side == upper_label, side == lower_label
        # Bound on their own rim (a few beyond the corners, where the two labels meet on one
        # continuous surface, take the other label).
        assert (keyed["side"][upper] == lower_label).mean() < 0.01
        assert (keyed["side"][lower] == upper_label).mean() < 0.01
        # Every rim vertex moves with its own rim: one following the other rim would be off by the
        # rims' relative motion (a lip's opening, a lid's closing: > 10 % of the eye distance);
        # the largest errors are where a lip rolls and its closest point is a fold away.
        for rim in (upper, lower):
            error = np.linalg.norm(delta[rim] - truth[rim], axis=1)
            assert np.percentile(error, 99) < 0.02 * eye and error.max() < 0.06 * eye, (key, error.max() / eye)
        # Along the opening the keyed rims keep the model's own gap (the lids close onto each
        # other, the lips part).
        gaps = rim_pairs(v + delta, upper, lower, v)
        assert len(gaps) >= 5 and (gaps > rim_pairs(v + truth, upper, lower, v) - 0.005 * eye).all(), key


def test_far_vertices_stay_and_near_ones_fade(tsm, head, retessellated):
    v, f = retessellated["vertices"], retessellated["faces"]
    rng = np.random.default_rng(4)
    eye = head["eye"]
    chin = v[v[:, 1].argmin()]
    blob = chin + np.array([0, -1.5 * eye, 0.5 * eye]) + rng.normal(scale=0.1 * eye, size=(200, 3))
    result = transfer(tsm, head, np.vstack([v, blob]), f)
    jaw = result["deltas"][head["surface"]["names"].index("jawOpen")]
    assert (result["weight"][len(v):] == 0).all()
    assert np.abs(jaw[len(v):]).max() == 0
    # The face itself moves as without the blob.
    assert np.allclose(jaw[:len(v)], transfer(tsm, head, v, f)["deltas"][head["surface"]["names"].index("jawOpen")])


@pytest.fixture(scope="module")
def scan_files(tsm, ict_dir, tmp_path_factory):
    """A generated scan (ICT face, its own re-triangulation, posed in mm) and its landmarks."""
    facekit = tsm.read_facekit(ict_dir, identity_modes=10, expressions=["jawOpen"])
    rng = np.random.default_rng(8)
    posed, _ = syn.draw_face(facekit, rng, expressions={"jawOpen": 0.2})
    verts, faces = syn.subdivide(posed, syn.face_triangles(facekit), rng)
    pose = syn.random_pose(rng, units=10)
    idx, lm = syn.landmark_clicks(facekit, syn.apply(pose, posed), rng)
    folder = tmp_path_factory.mktemp("keys_scan")
    tsm.write_ply(str(folder / "scan.ply"), tsm.Mesh(syn.apply(pose, verts), faces))
    tsm.write_landmarks(str(folder / "scan.lm"), idx, lm)
    return folder / "scan.ply", folder / "scan.lm", syn.apply(pose, verts)


def transfer_keys(cli, model, scan_files, *args):
    scan, lm, _ = scan_files
    return subprocess.run([cli, "transfer-keys", "--model", str(model), "--scan", str(scan), "--landmarks", str(lm),
                           *map(str, args)], capture_output=True, text=True)


def test_cli_keys_the_scan_itself(tsm, cli, keys_model, scan_files, head, tmp_path):
    out, report = tmp_path / "scan_keys.glb", tmp_path / "report.json"
    run = transfer_keys(cli, keys_model, scan_files, "--target", scan_files[0], "--out", out, "--report", report)
    assert run.returncode == 0, run.stderr
    line = json.loads(run.stdout)
    assert line["bound_fraction"] > 0.95 and line["keys"] == len(head["surface"]["names"])
    assert json.loads(report.read_text())["key_transfer"]["bound"] == line["bound"]
    issues = validate_glb(out)
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:5]
    doc, array = read_glb(out)
    (mesh,) = doc["meshes"]
    assert mesh["extras"]["targetNames"] == head["surface"]["names"]
    (primitive,) = mesh["primitives"]
    assert "TEXCOORD_0" not in primitive["attributes"]  # the scan has no UVs
    positions = array(primitive["attributes"]["POSITION"])
    verts = scan_files[2]
    assert len(positions) == len(verts)
    order = cKDTree(verts).query(positions)[1]
    assert np.allclose(positions, verts[order], atol=1e-3)  # the Basis is the scan, untouched
    jaw = array(primitive["targets"][mesh["extras"]["targetNames"].index("jawOpen")]["POSITION"])
    # The scan's own ICT vertices (before its subdivision's): the lips on their sides, the mouth
    # opening without the upper lip passing below the lower.
    sides = head["surface"]["sides"]
    first = order < syn.FACE_VERTICES
    side = np.full(len(positions), 0)
    side[first] = sides[order[first]]
    eye = np.linalg.norm(verts[syn.EYE_CORNERS[0]] - verts[syn.EYE_CORNERS[1]])
    assert np.linalg.norm(jaw, axis=1).max() > 0.05 * eye
    # jawOpen parts the lips: along the middle of the mouth the lower lip drops away from the
    # upper one by more than 1 % of the eye distance (toward the corners the cheek stretches and
    # the labels meet beyond them).
    before = rim_pairs(positions, side == UPPER_LIP, side == LOWER_LIP)
    after = rim_pairs(positions + jaw, side == UPPER_LIP, side == LOWER_LIP, positions)
    assert len(after) == 8 and (after[2:-2] > before[2:-2] + 0.01 * eye).all(), (before, after)


def one_line_error(run):
    assert run.returncode == 2 and run.stdout == ""
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tsplinemm: error:"), run.stderr
    return lines[0]


def test_cli_errors_are_one_line_and_leave_no_file(tsm, cli, keys_model, scan_files, tmp_path):
    out = tmp_path / "keys.glb"
    garbage = tmp_path / "garbage.obj"
    garbage.write_text("v 1 2\nf 1 2 3\n")
    assert "garbage.obj" in one_line_error(transfer_keys(cli, keys_model, scan_files, "--target", garbage, "--out", out))
    assert "use .glb" in one_line_error(
        transfer_keys(cli, keys_model, scan_files, "--target", scan_files[0], "--out", tmp_path / "keys.obj"))
    # The target a metre away from the face: a clear refusal, not a mesh of still keys.
    far = tmp_path / "far.ply"
    mesh = tsm.read_mesh(str(scan_files[0]))
    tsm.write_ply(str(far), tsm.Mesh(mesh.vertices + np.array([1000.0, 0, 0]), mesh.faces))
    assert "does not lie over the fitted face" in one_line_error(
        transfer_keys(cli, keys_model, scan_files, "--target", far, "--out", out))
    assert not out.exists() and not list(tmp_path.glob("*.glb*"))
