"""Fixtures of the add-on tests that run inside Blender (conftest.py loads them there)."""
import os

import addon_utils
import bpy
import numpy as np
import pytest

from bl_helpers import ADDON, ADDON_DIR, TO_Z_UP, sub, syn

@pytest.fixture(scope="session", autouse=True)
def addon():
    if not ADDON_DIR:
        pytest.fail("run these tests through run_blender_tests.py")
    mod = addon_utils.enable(ADDON, default_set=True, handle_error=None)
    assert mod is not None, "the add-on did not enable"
    return mod


@pytest.fixture(scope="session")
def tsm(addon):
    return sub("native").get()


@pytest.fixture(scope="session")
def model_path(addon):
    path = os.path.join(ADDON_DIR, "models", "default.tsmm")
    assert os.path.exists(path)
    return path


@pytest.fixture(scope="session")
def model(tsm, model_path):
    return tsm.load_model(model_path)


@pytest.fixture(scope="session")
def basis(tsm, model):
    csr = tsm.Basis(model.tmesh).matrix(model.template_params)
    dense_cols = {}

    def column(j):
        if j not in dense_cols:
            rows = np.repeat(np.arange(csr["shape"][0]), np.diff(csr["indptr"]))
            hit = csr["indices"] == j
            col = np.zeros(csr["shape"][0])
            col[rows[hit]] = csr["data"][hit]
            dense_cols[j] = col
        return dense_cols[j]

    csr["column"] = column
    return csr


@pytest.fixture(autouse=True)
def clean_scene():
    bpy.context.scene.frame_set(1)
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    for coll in list(bpy.data.collections):
        bpy.data.collections.remove(coll)
    for mesh in list(bpy.data.meshes):
        bpy.data.meshes.remove(mesh)
    for action in list(bpy.data.actions):
        bpy.data.actions.remove(action)
    sub("fitting").PROGRESS_HOOKS.clear()
    yield
    sub("fitting").PROGRESS_HOOKS.clear()


@pytest.fixture(scope="session")
def facekit(tsm):
    ict = os.environ.get("TSPLINEMM_ICT_DIR", "")
    if not os.path.exists(os.path.join(ict, "generic_neutral_mesh.obj")):
        pytest.skip(f"ICT-FaceKit not found at {ict!r}")
    return tsm.read_facekit(ict, identity_modes=100, expressions=["jawOpen", "mouthSmile_L"])


@pytest.fixture(scope="session")
def scan_data(facekit):
    """A random ICT face with an expression, re-triangulated, in mm and a random pose, given to
    Blender as local coordinates of an object whose matrix turns Y-up into Z-up and moves it."""
    rng = np.random.default_rng(7)
    tris = syn.face_triangles(facekit)
    posed, _ = syn.draw_face(facekit, rng, expressions={"jawOpen": 0.5, "mouthSmile_L": 0.4})
    verts, faces = syn.subdivide(posed, tris, rng)
    pose = syn.random_pose(rng, units=10, max_angle_deg=10)
    idx, lm = syn.landmark_clicks(facekit, syn.apply(pose, posed), rng)
    obj_matrix = np.eye(4)
    obj_matrix[:3, :3] = TO_Z_UP
    obj_matrix[:3, 3] = (12.0, -30.0, 5.0)
    truth = syn.apply(obj_matrix, syn.apply(pose, posed))
    return dict(local=syn.apply(pose, verts), faces=faces, matrix=obj_matrix, truth=truth, truth_faces=tris,
                landmark_indices=idx, landmarks=syn.apply(obj_matrix, lm),
                eye=np.linalg.norm(truth[1507] - truth[3721]))


