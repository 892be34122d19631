"""The CLI's whole-head outputs: `fit --out head.glb` (glTF 2.0, checked by the Khronos glTF
Validator) and `--whole-head` for OBJ/PLY/STL."""
import json
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

import synthetic as syn
from gltf_check import read_glb, validate_glb

@pytest.fixture(scope="module")
def facekit(tsm, ict_dir):
    return tsm.read_facekit(ict_dir, identity_modes=10, expressions=["jawOpen", "mouthSmile_L"])


@pytest.fixture(scope="module")
def scan_files(tsm, facekit, tmp_path_factory):
    rng = np.random.default_rng(5)
    posed, _ = syn.draw_face(facekit, rng, expressions={"jawOpen": 0.3})
    verts, faces = syn.subdivide(posed, syn.face_triangles(facekit), rng)
    pose = syn.random_pose(rng, units=10)
    idx, lm = syn.landmark_clicks(facekit, syn.apply(pose, posed), rng)
    folder = tmp_path_factory.mktemp("head_scan")
    tsm.write_ply(str(folder / "scan.ply"), tsm.Mesh(syn.apply(pose, verts), faces))
    tsm.write_landmarks(str(folder / "scan.lm"), idx, lm)
    return folder / "scan.ply", folder / "scan.lm"


def fit(cli, model, scan_files, *outputs):
    scan, lm = scan_files
    return subprocess.run([cli, "fit", "--model", str(model), "--scan", str(scan), "--landmarks", str(lm),
                           *map(str, outputs)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def fitted(cli, small_model, scan_files, tmp_path_factory):
    folder = tmp_path_factory.mktemp("head_out")
    face, head, whole = folder / "fit.obj", folder / "head.glb", folder / "fit_head.obj"
    run = fit(cli, small_model[0], scan_files, "--out", face, "--neutral-out", head)
    assert run.returncode == 0, run.stderr
    neutral, report = folder / "neutral_head.obj", folder / "report.json"
    run = fit(cli, small_model[0], scan_files, "--out", whole, "--whole-head", "--neutral-out", neutral,
              "--report", report)
    assert run.returncode == 0, run.stderr
    return dict(face=face, head=head, whole=whole, neutral=neutral, report=report)


def test_glb_passes_the_khronos_validator(fitted):
    issues = validate_glb(fitted["head"])
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:5]


def test_glb_holds_every_part_with_uvs_and_named_targets(tsm, small_model, fitted):
    model = tsm.load_model(str(small_model[0]))
    doc, array = read_glb(fitted["head"])
    names = [m["name"] for m in doc["meshes"]]
    assert names == list(model.head.names)
    total = 0
    # The keys as the add-on names them (ARKit by default), in that order.
    keys = [k.name for k in tsm.blendshape_keys(list(model.expression_names), "arkit")]
    assert "mouthSmileLeft" in keys and "mouthSmile_L" not in keys
    for mesh in doc["meshes"]:
        # Each part keeps the keys that move it, in the keys' order; the face has them all.
        names = mesh.get("extras", {}).get("targetNames", [])
        assert names == [k for k in keys if k in names]
        (primitive,) = mesh["primitives"]
        count = doc["accessors"][primitive["attributes"]["POSITION"]]["count"]
        assert doc["accessors"][primitive["attributes"]["TEXCOORD_0"]]["count"] == count
        assert len(primitive.get("targets", [])) == len(names)
        total += count
    assert doc["meshes"][0]["extras"]["targetNames"] == keys
    assert total >= len(model.head.neutral)  # every vertex, split where its UVs are


def test_glb_parts_meet_the_face_and_jaw_moves_teeth(tsm, small_model, fitted):
    doc, array = read_glb(fitted["head"])
    meshes = {m["name"]: m["primitives"][0] for m in doc["meshes"]}
    names = {m["name"]: m.get("extras", {}).get("targetNames", []) for m in doc["meshes"]}
    face = array(meshes["face"]["attributes"]["POSITION"])
    face_set = {tuple(v) for v in face}
    neck = array(meshes["head_and_neck"]["attributes"]["POSITION"])
    shared = sum(tuple(v) in face_set for v in neck)
    assert shared >= 200  # the seam's face vertices, bit for bit the face's
    # The face here is the neutral of the CLI's face output (same vertices, float32).
    jaw = names["teeth"].index("jawOpen")
    teeth = meshes["teeth"]
    moved = np.linalg.norm(array(teeth["targets"][jaw]["POSITION"]), axis=1)
    assert moved.max() > 5.0  # mm: the scan is in mm; the lower teeth drop
    assert (moved < 0.05 * moved.max()).sum() > 1000  # the upper teeth stay


def test_glb_targets_read_back_as_the_dense_keys(tsm, small_model, fitted):
    # The keys computed here from the fit's neutral head (its OBJ) and frame (the report), against
    # each part's morph targets as any reader expands them (most are sparse accessors).
    model = tsm.load_model(str(small_model[0]))
    rig = tsm.HeadRig(model)
    neutral = np.asarray(tsm.read_mesh(str(fitted["neutral"])).vertices)
    frame = json.loads(fitted["report"].read_text())["model_to_scan"]
    head = rig.whole_head(neutral[:model.template_vertices],
                          model_to_face=tsm.Similarity(frame["scale"], np.array(frame["rotation"]),
                                                       np.array(frame["translation"])))
    deltas = [np.asarray(d) for d in head.expression_deltas]
    keys = {k.name: sum((deltas[e] for e in k.expressions), np.zeros_like(neutral))
            for k in tsm.blendshape_keys(list(model.expression_names), "arkit")}
    doc, array = read_glb(fitted["head"])
    size = np.linalg.norm(np.ptp(neutral, axis=0))
    parts = model.head
    sparse = total = 0
    for k, mesh in enumerate(doc["meshes"]):
        (primitive,) = mesh["primitives"]
        # The part's glTF vertices are its faces' vertices (split by UV): matched by place.
        faces = np.asarray(parts.faces)[parts.face_begin[k]:parts.face_begin[k + 1]]
        candidates = np.unique(faces[faces >= 0])
        positions = array(primitive["attributes"]["POSITION"]).astype(float)
        gap, nearest = cKDTree(neutral[candidates]).query(positions)
        source = candidates[nearest]
        assert gap.max() < 1e-5 * size
        for name, target in zip(mesh.get("extras", {}).get("targetNames", []), primitive.get("targets", [])):
            sparse += "sparse" in doc["accessors"][target["POSITION"]]
            total += 1
            # Equal to float precision; a vertex moved by at most 1e-6 of the head's size reads as 0.
            np.testing.assert_allclose(array(target["POSITION"]), keys[name][source], rtol=0,
                                       atol=2e-6 * size)
    assert 0 < sparse < total  # sparse where a key moves few of a part's vertices, else dense


def test_whole_head_appends_the_parts_after_the_face(tsm, fitted):
    face = tsm.read_mesh(str(fitted["face"]))
    whole = tsm.read_mesh(str(fitted["whole"]))
    assert face.vertices.shape == (9409, 3) and whole.vertices.shape == (26719, 3)
    np.testing.assert_allclose(whole.vertices[:9409], face.vertices, atol=1e-6)


def test_glb_for_a_model_without_head_parts_fails_cleanly(tsm, cli, small_model, scan_files, tmp_path):
    model = tsm.load_model(str(small_model[0]))
    data = Path(small_model[0]).read_bytes()
    size = struct.unpack_from("<Q", data, 12)[0]
    header = json.loads(data[20:20 + size])
    del header["head"]
    header["arrays"] = [a for a in header["arrays"] if not a["name"].startswith("head_")]
    text = json.dumps(header).encode()
    # As a build without head parts wrote it: format version 1, FNV-1a checksum.
    body = data[:8] + struct.pack("<IQ", 1, len(text)) + text + data[20 + size:-8]
    h = 1469598103934665603
    for b in body:
        h = ((h ^ b) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    old = tmp_path / "old.tsmm"
    old.write_bytes(body + struct.pack("<Q", h))
    assert tsm.load_model(str(old)).head is None and model.head is not None
    out = tmp_path / "head.glb"
    run = fit(cli, old, scan_files, "--out", out)
    assert run.returncode == 2 and "no head parts" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert not out.exists() and list(tmp_path.iterdir()) == [old]
    run = fit(cli, small_model[0], scan_files, "--out", tmp_path / "head.gltf")
    assert run.returncode == 2 and ".glb" in run.stderr


def test_a_malformed_landmark_file_fails_before_the_model_loads(cli, small_model, scan_files, tmp_path):
    bad = tmp_path / "bad.lm"
    bad.write_text("not a landmark line\n")
    out = tmp_path / "head.glb"
    for model in (small_model[0], tmp_path / "missing.tsmm"):
        run = fit(cli, model, (scan_files[0], bad), "--out", out)
        # The landmark file's error, even for a model that is not there: it is read first.
        assert run.returncode == 2 and "bad.lm" in run.stderr and len(run.stderr.strip().splitlines()) == 1
        assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.lm"]
