"""ICT-FaceKit FaceXModel reader: the real folder, and small synthetic folders for the edge cases."""
import json
import re
import shutil

import numpy as np
import pytest

# ICT-FaceKit README, "Multi-PIE 68 point facial landmarks indices".
README_LANDMARKS = [
    1225, 1888, 1052, 367, 1719, 1722, 2199, 1447, 966, 3661, 4390, 3927, 3924, 2608, 3272, 4088,
    3443, 268, 493, 1914, 2044, 1401, 3615, 4240, 4114, 2734, 2509, 978, 4527, 4942, 4857, 1140,
    2075, 1147, 4269, 3360, 1507, 1542, 1537, 1528, 1518, 1511, 3742, 3751, 3756, 3721, 3725, 3732,
    5708, 5695, 2081, 0, 4275, 6200, 6213, 6346, 6461, 5518, 5957, 5841, 5702, 5711, 5533, 6216,
    6207, 6470, 5517, 5966,
]

PRONASALE = 4841  # the model's nose tip, iBUG 30


def parse_v_lines(path):
    """Reference parse with Python floats (correctly rounded, like the C++ reader's from_chars)."""
    with open(path) as f:
        return np.array([[float(x) for x in line.split()[1:4]] for line in f if line.startswith("v ")])


@pytest.fixture(scope="session")
def kit(tsm, ict_dir):
    return tsm.read_facekit(ict_dir)


def test_full_folder_counts_and_names(kit, ict_dir):
    assert kit.neutral.shape == (26719, 3)
    assert kit.faces.shape == (26384, 4)
    assert (kit.faces[:, 3] == -1).sum() == 548  # the ICT mesh has 548 triangles among its quads
    assert kit.triangles.shape == (26384 + 26384 - 548, 3)
    assert kit.uvs.shape == (28911, 2) and kit.face_uvs.shape == (26384, 4)
    assert kit.identity_names == [f"identity{i:03d}" for i in range(100)]
    assert len(kit.identity_modes) == 100
    assert len(kit.expression_names) == 53 and len(kit.expression_modes) == 53
    assert kit.expression_names == sorted(kit.expression_names)
    with open(ict_dir / "vertex_indices.json") as f:
        indices = json.load(f)
    assert kit.expression_names == sorted(indices["expressions"])
    assert "jawOpen" in kit.expression_names and "cheekRaiser_L" not in kit.expression_names
    assert all(mode.shape == (26719, 3) for mode in kit.identity_modes + kit.expression_modes)


def test_modes_are_file_minus_neutral(kit, ict_dir):
    neutral = parse_v_lines(ict_dir / "generic_neutral_mesh.obj")
    assert np.array_equal(kit.neutral, neutral)
    identity = parse_v_lines(ict_dir / "identity007.obj")
    assert np.array_equal(kit.identity_modes[7], identity - neutral)
    jaw = kit.expression_names.index("jawOpen")
    assert np.array_equal(kit.expression_modes[jaw], parse_v_lines(ict_dir / "jawOpen.obj") - neutral)
    assert np.abs(kit.expression_modes[jaw]).max() > 1.0  # jawOpen moves the chin by centimetres


def test_faces_uvs_and_landmarks_match_the_files(kit, ict_dir):
    with open(ict_dir / "generic_neutral_mesh.obj") as f:
        lines = f.read().splitlines()
    first_face = next(line for line in lines if line.startswith("f "))
    corners = [token.split("/") for token in first_face.split()[1:]]
    assert kit.faces[0].tolist() == [int(c[0]) - 1 for c in corners]
    assert kit.face_uvs[0].tolist() == [int(c[1]) - 1 for c in corners]
    first_vt = next(line for line in lines if line.startswith("vt "))
    assert kit.uvs[0].tolist() == [float(x) for x in first_vt.split()[1:3]]
    # The README's landmarks but the nose tip, which is the pronasale (below).
    assert kit.landmarks68.tolist() == README_LANDMARKS[:30] + [PRONASALE] + README_LANDMARKS[31:]
    with open(ict_dir / "vertex_indices.json") as f:
        indices = json.load(f)
    assert kit.vertex_sets["idx_to_landmark_verts"].tolist() == README_LANDMARKS
    assert kit.vertex_sets["idx_to_fitting_verts"].tolist() == indices["idx_to_fitting_verts"]
    assert kit.vertex_sets["idx_to_rigid_landmark_idx"].tolist() == indices["idx_to_rigid_landmark_idx"]
    assert not kit.neutral.flags.writeable  # a read-only view of the C++ model


def test_choosing_modes_and_expressions(tsm, ict_dir):
    kit = tsm.read_facekit(ict_dir, identity_modes=3, expressions=["jawOpen", "cheekRaiser_L"])
    assert kit.identity_names == ["identity000", "identity001", "identity002"]
    assert kit.expression_names == ["jawOpen", "cheekRaiser_L"]  # the caller's order
    assert np.array_equal(
        kit.expression_modes[1], parse_v_lines(ict_dir / "cheekRaiser_L.obj") - kit.neutral
    )
    none = tsm.read_facekit(ict_dir, identity_modes=0, expressions=[])
    assert none.identity_modes == [] and none.expression_modes == []
    available = tsm.list_facekit_expressions(ict_dir)
    assert len(available) == 57 and available == sorted(available)  # 53 + PupilDilate/cheekRaiser _L/_R


def test_unknown_expression_lists_available_names(tsm, ict_dir):
    with pytest.raises(ValueError) as error:
        tsm.read_facekit(ict_dir, identity_modes=0, expressions=["jawOpen", "smileBig"])
    message = str(error.value)
    assert "unknown expression 'smileBig'" in message and "jawOpen" in message and "mouthSmile_L" in message
    with pytest.raises(ValueError, match="asked for 101 identity modes"):
        tsm.read_facekit(ict_dir, identity_modes=101, expressions=[])


# ---- synthetic folders: a 4-vertex quad + triangle model ---------------------------------------

NEUTRAL = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [2.0, 0.5, 0.25]])


def full_obj(vertices, crlf=False):
    """A complete OBJ (header comment, v, vt, f with v/vt) in the ICT style."""
    lines = ["# synthetic FaceKit mesh", "mtllib none.mtl", "usemtl M"]
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices]
    lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1", "vt 0.5 0.5"]
    lines += ["f 1/1 2/2 3/3 4/4", "f 2/2 5/5 3/3"]
    return ("\r\n" if crlf else "\n").join(lines) + "\n"


def v_only_obj(vertices):
    return "#####\n# header only\n#####\n" + "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in vertices)


def make_folder(root, identities=2, expressions=("smile", "blink"), json_data=None):
    root.mkdir(parents=True, exist_ok=True)
    (root / "generic_neutral_mesh.obj").write_text(full_obj(NEUTRAL))
    rng = np.random.default_rng(5)
    offsets = {}
    for i in range(identities):
        offsets[f"identity{i:03d}"] = rng.normal(size=NEUTRAL.shape)
        text = full_obj if i % 2 == 0 else v_only_obj  # both forms of mode OBJ
        (root / f"identity{i:03d}.obj").write_text(text(NEUTRAL + offsets[f"identity{i:03d}"]))
    for name in expressions:
        offsets[name] = rng.normal(size=NEUTRAL.shape)
        (root / f"{name}.obj").write_bytes(full_obj(NEUTRAL + offsets[name], crlf=True).encode())
    if json_data is not None:
        (root / "vertex_indices.json").write_text(json.dumps(json_data))
    return offsets


def test_synthetic_folder_with_both_obj_forms(tsm, tmp_path):
    offsets = make_folder(tmp_path / "kit", identities=3)
    kit = tsm.read_facekit(tmp_path / "kit")
    assert np.array_equal(kit.neutral, NEUTRAL)
    assert kit.faces.tolist() == [[0, 1, 2, 3], [1, 4, 2, -1]]
    assert kit.face_uvs.tolist() == [[0, 1, 2, 3], [1, 4, 2, -1]]
    assert kit.identity_names == ["identity000", "identity001", "identity002"]
    assert kit.expression_names == ["blink", "smile"]  # without a json: every other OBJ, sorted
    for name, mode in zip(kit.identity_names + kit.expression_names, kit.identity_modes + kit.expression_modes):
        # (neutral + offset) - neutral is the offset up to rounding of the decimal round trip
        np.testing.assert_allclose(mode, offsets[name], rtol=0, atol=1e-12)
    assert kit.landmarks68.shape == (0,)  # not the ICT topology and no json landmarks
    assert kit.vertex_sets == {}


def test_repository_root_is_accepted(tsm, tmp_path):
    make_folder(tmp_path / "ICT-FaceKit" / "FaceXModel", identities=1)
    kit = tsm.read_facekit(tmp_path / "ICT-FaceKit")
    assert kit.folder.endswith("FaceXModel") and len(kit.identity_modes) == 1


def test_json_expressions_and_sets(tsm, tmp_path):
    make_folder(tmp_path, identities=1, expressions=("smile", "blink", "extra"),
                json_data={"expressions": ["smile", "blink"], "idx_to_fitting_verts": [0, 2, 4],
                           "idx_to_landmark_verts": list(range(5)) * 13 + [0, 1, 2],
                           "incompatibilities": []})
    kit = tsm.read_facekit(tmp_path)
    assert kit.expression_names == ["blink", "smile"]  # the json's set, sorted; "extra" only on request
    assert kit.vertex_sets["idx_to_fitting_verts"].tolist() == [0, 2, 4]
    assert kit.landmarks68.tolist() == list(range(5)) * 13 + [0, 1, 2]
    assert tsm.read_facekit(tmp_path, expressions=["extra"]).expression_names == ["extra"]


@pytest.mark.parametrize(
    "break_folder, message",
    [
        (lambda d: (d / "identity001.obj").write_text(v_only_obj(NEUTRAL[:4])),
         r"identity001\.obj' has 4 vertices but generic_neutral_mesh\.obj has 5"),
        (lambda d: (d / "smile.obj").write_text(v_only_obj(np.vstack([NEUTRAL, NEUTRAL]))),
         r"smile\.obj' has 10 vertices"),
        (lambda d: (d / "blink.obj").write_text("v 0 0 0\nv 1 x 0\n"), r"blink\.obj' line 2: 'v' needs x y z"),
        (lambda d: (d / "identity001.obj").rename(d / "identity005.obj"),
         r"not numbered from 0 without gaps: identity001\.obj is missing before identity005\.obj"),
        (lambda d: (d / "generic_neutral_mesh.obj").unlink(), r"generic_neutral_mesh\.obj is missing"),
        (lambda d: (d / "generic_neutral_mesh.obj").write_text(v_only_obj(NEUTRAL)),
         r"needs vertices and faces: the neutral must be the full OBJ"),
        (lambda d: (d / "generic_neutral_mesh.obj").write_text(full_obj(NEUTRAL).replace("f 2/2 5/5 3/3", "f 2/2 5/5 9/3")),
         r"a face refers to vertex 9 but there are 5 vertices"),
        (lambda d: (d / "generic_neutral_mesh.obj").write_text(full_obj(NEUTRAL) + "f 1 2 3 4 5\n"),
         r"more than 4 corners"),
        (lambda d: (d / "vertex_indices.json").write_text('{"idx_to_fitting_verts": [0, 5]}'),
         r'"idx_to_fitting_verts" holds 5, outside 0\.\.4'),
        (lambda d: (d / "vertex_indices.json").write_text('{"expressions": ["smile", "frown"]}'),
         r"lists expression 'frown' but frown\.obj is missing"),
        (lambda d: (d / "vertex_indices.json").write_text("{not json"), r"is not valid JSON"),
        (lambda d: shutil.rmtree(d), r"does not exist"),
    ],
)
def test_broken_folders_raise_value_error_naming_the_problem(tsm, tmp_path, break_folder, message):
    folder = tmp_path / "kit"
    make_folder(folder, identities=2)
    break_folder(folder)
    with pytest.raises(ValueError) as error:
        tsm.read_facekit(folder)
    assert re.search(message, str(error.value)), str(error.value)


def test_bad_options(tsm, tmp_path):
    make_folder(tmp_path, identities=2)
    with pytest.raises(ValueError, match="asked for 3 identity modes but .* holds 2"):
        tsm.read_facekit(tmp_path, identity_modes=3)
    with pytest.raises(ValueError, match="identity_modes must be None"):
        tsm.read_facekit(tmp_path, identity_modes=-2)
    with pytest.raises(ValueError, match="'smile' is asked for twice"):
        tsm.read_facekit(tmp_path, expressions=["smile", "smile"])
    with pytest.raises(ValueError, match=r"unknown expression 'identity000'.*available: blink, smile$"):
        tsm.read_facekit(tmp_path, expressions=["identity000"])


def test_the_nose_tip_is_the_neutral_faces_most_anterior_point(kit):
    # Pronasale, the tip people place: the most anterior vertex (+Z) of the neutral face's nose
    # within 1 cm of the README's 30, which lies about 3 mm above it on the tip's dome.
    neutral = np.asarray(kit.neutral)
    listed = neutral[README_LANDMARKS[30]]
    near = np.flatnonzero(np.linalg.norm(neutral - listed, axis=1) < 1.0)
    assert near[np.argmax(neutral[near, 2])] == PRONASALE == kit.landmarks68[30]
    assert 0.25 < listed[1] - neutral[PRONASALE, 1] < 0.4  # cm
