"""The whole head (fit/whole_head.h): ICT-FaceKit's other parts around the T-spline face, from the
model file's head block, following the face's identity and expressions."""
import json
import re
import struct
import subprocess

import numpy as np
import pytest

LOWER_TEETH = slice(19247, 21451)
UPPER_TEETH = slice(17039, 19247)


@pytest.fixture(scope="module")
def model(tsm, small_model):
    return tsm.load_model(str(small_model[0]))


@pytest.fixture(scope="module")
def rig(tsm, model):
    return tsm.HeadRig(model)


@pytest.fixture(scope="module")
def identity_face(model):
    """A face off the mean: the first identity modes at ±1.5, 1, 0.8 (model frame)."""
    alpha = np.zeros(len(model.identity_names))
    alpha[:4] = [1.5, -1.0, 0.8, 0.6]
    return model.evaluate(model.control_points_for(alpha, np.zeros(0)))


@pytest.fixture(scope="module")
def head(tsm, rig, identity_face):
    return rig.whole_head(identity_face, model_to_face=tsm.Similarity())


def edges_of(faces):
    corners = faces.shape[1]
    pairs = [np.stack([faces[:, c], faces[:, (c + 1) % corners]], 1) for c in range(corners)]
    e = np.concatenate(pairs)
    e = e[(e >= 0).all(1)]
    return np.unique(np.sort(e, 1), axis=0)


def pairwise(points, count=80):
    pick = np.random.default_rng(0).choice(len(points), count, replace=False)
    p = points[pick]
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    return d[np.triu_indices(count, 1)]


def test_model_carries_ict_parts_with_their_uvs(model, ict_dir):
    parts = model.head
    assert parts is not None and len(parts.names) == 17 and parts.names[0] == "face"
    assert parts.vertex_begin[1] == model.template_vertices == 9409
    assert parts.vertex_begin[-1] == len(parts.neutral) == 26719
    assert parts.face_begin[-1] == len(parts.faces) == 26384
    text = (ict_dir / "generic_neutral_mesh.obj").read_text()
    vt = np.array(re.findall(r"^vt (\S+) (\S+)", text, re.M), float)
    np.testing.assert_allclose(parts.uvs, vt, atol=1e-6)  # float32 in the file
    # One UV per vertex, for all 26719 vertices (the face's 9409 included), each one of its vt.
    uv = parts.vertex_uvs
    assert uv.shape == (len(parts.neutral), 2)
    first = re.search(r"^f (\S+)", text, re.M).group(1).split("/")
    np.testing.assert_allclose(uv[int(first[0]) - 1], vt[int(first[1]) - 1], atol=1e-6)
    assert 0 <= uv.min() and uv.max() < 8  # ICT lays its parts out on UDIM tiles along u
    # The rigid ranges: eyeballs and upper and lower teeth.
    assert sorted(map(tuple, parts.rigid_ranges)) == [(17039, 19247), (19247, 21451), (21451, 23021),
                                                     (23021, 24591)]


def test_seam_vertices_are_the_face(model, rig, head, identity_face):
    parts = rig.parts
    vf = parts.face_vertices
    np.testing.assert_array_equal(head.vertices[:vf], identity_face)
    attached = np.asarray(rig.attached)
    touching = np.where(attached >= 0)[0]
    assert len(touching) > 300  # lacrimal fluid, occlusion and lash roots on the lids
    np.testing.assert_array_equal(head.vertices[vf + touching], identity_face[attached[touching]])
    # Head and neck, mouth and eye sockets share face vertices: their faces use face rows.
    for name in ("head_and_neck", "mouth_socket", "eye_socket_left", "eye_socket_right"):
        k = parts.names.index(name)
        faces = np.asarray(parts.faces)[parts.face_begin[k]:parts.face_begin[k + 1]]
        assert (faces[faces >= 0] < vf).any(), name


def test_parts_meet_the_face_without_a_kink(model, rig, head):
    """Edges across the seam stretch like the edges beside them: the face's residual is
    diffused into the parts, not left as a step at the first ring."""
    parts = rig.parts
    vf = parts.face_vertices
    e = edges_of(np.asarray(parts.faces))
    rest = np.linalg.norm(parts.neutral[e[:, 0]] - parts.neutral[e[:, 1]], axis=1)
    now = np.linalg.norm(head.vertices[e[:, 0]] - head.vertices[e[:, 1]], axis=1)
    ratio = now / rest
    seam = (e[:, 0] < vf) != (e[:, 1] < vf)
    assert seam.sum() > 300
    assert 0.7 < np.percentile(ratio[seam], 1) and np.percentile(ratio[seam], 99) < 1.4


def test_identity_moves_the_parts(rig, head):
    """The parts follow the fitted identity: γ recovers the face's identity modes and the back
    of the head moves with them."""
    np.testing.assert_allclose(head.identity[:4], [1.5, -1.0, 0.8, 0.6], atol=0.15)
    neck = slice(9409, 11248)
    assert np.linalg.norm(head.vertices[neck] - rig.parts.neutral[neck], axis=1).mean() > 0.1


def test_rigid_parts_keep_their_shape(rig, head):
    for begin, end in rig.parts.rigid_ranges:
        ratio = pairwise(head.vertices[begin:end]) / pairwise(rig.parts.neutral[begin:end])
        assert ratio.max() - ratio.min() < 1e-9 * ratio.mean(), (begin, end)  # a similarity
        jaw = head.vertices[begin:end] + head.expression_deltas[0][begin:end]
        np.testing.assert_allclose(pairwise(jaw), pairwise(head.vertices[begin:end]), rtol=2e-5)  # float32 deltas


def test_jaw_open_moves_lower_teeth_and_tongue(model, rig, head):
    jaw = head.expression_deltas[list(model.expression_names).index("jawOpen")]
    lower = np.linalg.norm(jaw[LOWER_TEETH], axis=1).mean()
    upper = np.linalg.norm(jaw[UPPER_TEETH], axis=1).mean()
    assert lower > 1.0 and upper < 0.05 * lower  # cm: the jaw drops, the upper teeth stay
    k = rig.parts.names.index("gums_and_tongue")
    tongue = jaw[rig.parts.vertex_begin[k]:rig.parts.vertex_begin[k + 1]]
    assert np.linalg.norm(tongue, axis=1).max() > 1.0
    # The face's rows are the face's own key; attached rows copy it.
    key = model.evaluate(np.asarray(model.expression_basis)[:, 0].reshape(-1, 3))
    vf = rig.parts.face_vertices
    np.testing.assert_allclose(jaw[:vf], key, atol=1e-9)
    attached = np.asarray(rig.attached)
    touching = np.where(attached >= 0)[0]
    np.testing.assert_array_equal(jaw[vf + touching], jaw[attached[touching]])


def test_head_follows_the_faces_frame(tsm, rig, head, identity_face):
    rotation = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    frame = tsm.Similarity(scale=0.01, rotation=rotation, translation=[1.0, 2.0, 3.0])
    moved = identity_face * 0.01 @ rotation.T + [1.0, 2.0, 3.0]
    other = rig.whole_head(moved, model_to_face=frame)
    np.testing.assert_allclose(other.vertices, head.vertices * 0.01 @ rotation.T + [1, 2, 3], atol=1e-9)
    np.testing.assert_allclose(other.expression_deltas[0], head.expression_deltas[0] * 0.01 @ rotation.T,
                               atol=1e-9)
    found = rig.whole_head(moved)  # the frame estimated from the face
    assert abs(found.model_to_face.scale / 0.01 - 1) < 0.1
    np.testing.assert_array_equal(found.vertices[:rig.parts.face_vertices], moved)


def test_given_face_keys_are_followed_at_the_seam(tsm, rig, head, identity_face):
    """Face deltas other than the model's keys (a key edited by hand) are followed too."""
    vf = rig.parts.face_vertices
    deltas = [np.asarray(d[:vf]) * 1.0 for d in head.expression_deltas]
    deltas[0] = deltas[0] + [0.0, 0.2, 0.0]
    other = rig.whole_head(identity_face, model_to_face=tsm.Similarity(), expression_deltas=deltas)
    attached = np.asarray(rig.attached)
    touching = np.where(attached >= 0)[0]
    np.testing.assert_array_equal(other.expression_deltas[0][vf + touching], deltas[0][attached[touching]])
    neck = slice(9409, 11248)
    shift = other.expression_deltas[0][neck] - head.expression_deltas[0][neck]
    assert shift[:, 1].max() > 0.1  # the neck near the seam follows the face's extra lift


def test_neutral_head_alone_gives_the_same_deltas_on_demand(tsm, model, rig, head, identity_face):
    """A head made without its expression deltas (what a live edit asks for) is the same head, and
    expression_delta / pose_head give exactly what the full head holds."""
    alone = rig.whole_head(identity_face, model_to_face=tsm.Similarity(), with_expressions=False)
    assert len(alone.expression_deltas) == 0 and len(head.expression_deltas) == len(model.expression_names)
    np.testing.assert_array_equal(alone.vertices, head.vertices)
    for e in range(len(model.expression_names)):
        np.testing.assert_array_equal(rig.expression_delta(alone, e), head.expression_deltas[e])
    weights = np.zeros(len(model.expression_names))
    weights[0], weights[-1] = 0.6, 0.3
    posed_face = np.asarray(head.vertices)[:9409] + 0.6 * np.asarray(head.expression_deltas[0])[:9409]
    np.testing.assert_array_equal(rig.pose_head(alone, posed_face, weights),
                                  rig.pose_head(head, posed_face, weights))
    with pytest.raises(ValueError, match="no expression"):
        rig.expression_delta(alone, len(model.expression_names))


def fnv1a(data):
    h = 1469598103934665603
    for b in data:
        h = ((h ^ b) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def test_model_file_keeps_the_head_and_older_files_load(tsm, model, tmp_path):
    path = tmp_path / "again.tsmm"
    model.save(str(path))
    again = tsm.load_model(str(path))
    np.testing.assert_array_equal(again.head.expression_deltas, model.head.expression_deltas)
    # The same file as a build without the head block wrote it (format version 1, FNV-1a): it
    # loads, without a head.
    data = path.read_bytes()
    size = struct.unpack_from("<Q", data, 12)[0]
    header = json.loads(data[20:20 + size])
    del header["head"]
    header["arrays"] = [a for a in header["arrays"] if not a["name"].startswith("head_")]
    text = json.dumps(header).encode()
    body = data[:8] + struct.pack("<IQ", 1, len(text)) + text + data[20 + size:-8]
    older = tsm.model_from_bytes(body + struct.pack("<Q", fnv1a(body)))
    assert older.head is None and older.control_points == model.control_points
    with pytest.raises(ValueError, match="no head parts"):
        tsm.HeadRig(older)


def test_bad_input_is_refused(rig, identity_face):
    with pytest.raises(ValueError, match="rows"):
        rig.whole_head(identity_face[:-1])
    with pytest.raises(ValueError, match="expression deltas"):
        rig.whole_head(identity_face, expression_deltas=[identity_face * 0])
    bad = identity_face.copy()
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        rig.whole_head(bad)


def gaze(before, after):
    """(yaw, pitch) in degrees of the front (+z) after the rigid motion before -> after (Kabsch):
    yaw toward +x (the face's left), pitch downward."""
    u, _, vt = np.linalg.svd((before - before.mean(axis=0)).T @ (after - after.mean(axis=0)))
    rotation = vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))]) @ u.T
    g = rotation @ np.array([0.0, 0.0, 1.0])
    return np.degrees(np.arctan2(g[0], g[2])), np.degrees(np.arctan2(-g[1], np.hypot(g[0], g[2])))


def test_eye_look_keys_turn_the_eyeballs(tsm, cli, ict_dir, tmp_path):
    # ICT's eyeLook shapes leave the eyeballs still; the head block turns them (docs/whole_head.md).
    path = tmp_path / "eyes.tsmm"
    run = subprocess.run([cli, "build-model", "--ict", str(ict_dir), "--out", str(path), "--identity-modes", "2",
                          "--expressions", "eyeLookOut_L,eyeLookIn_R,eyeLookUp_R,eyeLookDown_L"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    model = tsm.load_model(str(path))
    rig = tsm.HeadRig(model)
    head = rig.whole_head(model.evaluate(model.control_points_for(np.zeros(2), np.zeros(0))),
                          model_to_face=tsm.Similarity())
    names, parts = list(model.expression_names), rig.parts
    balls = {side: slice(parts.vertex_begin[parts.names.index(f"eyeball_{side}")],
                         parts.vertex_begin[parts.names.index(f"eyeball_{side}") + 1]) for side in ("left", "right")}
    expected = {"eyeLookOut_L": ("left", (30, 0)), "eyeLookIn_R": ("right", (30, 0)),
                "eyeLookUp_R": ("right", (0, -25)), "eyeLookDown_L": ("left", (0, 30))}
    for name, (side, angles) in expected.items():
        delta = head.expression_deltas[names.index(name)]
        rest = head.vertices[balls[side]]
        np.testing.assert_allclose(gaze(rest, rest + delta[balls[side]]), angles, atol=0.05)
        # Turned, not stretched: distances kept to float32 precision; the other eye and the teeth still.
        np.testing.assert_allclose(pairwise(rest + delta[balls[side]]), pairwise(rest), rtol=1e-4)
        other = balls["right" if side == "left" else "left"]
        assert np.abs(delta[other]).max() < 1e-2 and np.abs(delta[UPPER_TEETH]).max() < 1e-2
