"""Sequence fitting (fit/fit_sequence.h): the frames of one person fitted with one identity, in the
binding and on the command line (fit-sequence), on sequences generated from ICT-FaceKit
(synthetic.sequence). Figures on larger sequences: scripts/evaluate_sequence.py."""
import ctypes
import importlib.util
import json
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import synthetic as syn

REPO = Path(__file__).resolve().parents[2]
FRAMES = 6


@pytest.fixture(scope="module")
def facekit(tsm, ict_dir):
    return tsm.read_facekit(ict_dir, identity_modes=100,
                            expressions=["jawOpen", "mouthSmile_L", "mouthFunnel"])


@pytest.fixture(scope="module")
def fitter(tsm, small_model):
    return tsm.Fitter(tsm.load_model(str(small_model[0])))


@pytest.fixture(scope="module")
def frames(facekit):
    """One person, the small model's two expressions changing, mouthFunnel (not in the model) on
    a run of the frames."""
    return syn.sequence(facekit, 7, frames=FRAMES, held_out=("mouthFunnel",))


@pytest.fixture(scope="module")
def fitted(fitter, frames):
    stages = []
    result = fitter.fit_sequence(frames, progress=lambda stage, f: stages.append((stage, f)) or True)
    return result, stages


def identity_error(tsm, facekit, neutral, frame):
    tris = syn.face_triangles(facekit)
    return syn.scores(tsm, neutral, frame["neutral"], tris, tris, frame["eye"])["surface_pct"]


def test_one_identity_recovers_the_neutral_better_than_each_frame(tsm, facekit, frames, fitted):
    result, stages = fitted
    own = [identity_error(tsm, facekit, r["own_neutral"], f) for r, f in zip(result["frames"], frames)]
    shared = [identity_error(tsm, facekit, r["neutral"], f) for r, f in zip(result["frames"], frames)]
    assert np.mean(shared) < 0.8 * np.mean(own), (shared, own)
    # One neutral: every frame's is the same face in that frame's pose.
    to_model = [np.linalg.inv(r["model_to_scan"]) for r in result["frames"]]
    in_model = [syn.apply(m, r["neutral"]) for m, r in zip(to_model, result["frames"])]
    assert max(np.abs(v - in_model[0]).max() for v in in_model) < 1e-6 * np.abs(in_model[0]).max()
    # The weights follow the truth (mean absolute error per expression).
    names = list(result["frames"][0]["expressions"])
    assert "jawOpen" in names
    truth = np.array([[f["weights"]["jawOpen"], f["weights"]["mouthSmile_L"]] for f in frames])
    got = np.array([[r["expressions"]["jawOpen"], r["expressions"]["mouthSmileLeft"]]
                    for r in result["frames"]])
    assert np.abs(got - truth).mean() < 0.15, (got, truth)
    fractions = [f for _, f in stages]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert any(s.startswith(f"frame {FRAMES}: ") for s, _ in stages)


def test_smoothing_in_time_stops_at_cuts(tsm, fitter, frames, fitted):
    few = frames[:4]
    smooth = fitter.fit_sequence(few, smooth=50.0)
    cut = fitter.fit_sequence(few, smooth=50.0, cuts=[2])
    w = lambda r: np.array([f["expression_weights"] for f in r["frames"]])
    # A strong temporal weight pulls neighbours together, but not across the cut.
    assert np.abs(np.diff(w(smooth), axis=0)).max() < 0.05
    assert np.abs(w(cut)[2] - w(cut)[1]).max() > 2 * np.abs(w(smooth)[2] - w(smooth)[1]).max()
    with pytest.raises(ValueError, match="jobs must be 0 .* not -1"):
        fitter.fit_sequence(few, jobs=-1)
    # Frames fitted two at a time leave the caller's OpenMP thread count as it was (the next
    # automatic jobs count it as the cores to share).
    gomp = ctypes.CDLL("libgomp.so.1")
    before = gomp.omp_get_max_threads()
    gomp.omp_set_num_threads(2)
    fitter.fit_sequence(few[:2], jobs=2)
    assert gomp.omp_get_max_threads() == 2
    gomp.omp_set_num_threads(before)
    with pytest.raises(ValueError, match="cut 9 is not a frame"):
        fitter.fit_sequence(few, cuts=[9])
    with pytest.raises(ValueError, match="frame 2: .*too few"):
        fitter.fit_sequence([few[0], {"vertices": few[1]["vertices"][:20]}])
    with pytest.raises(tsm.FitCancelled):
        fitter.fit_sequence(few, progress=lambda stage, f: not stage.startswith("frame 2"))
    with pytest.raises(ValueError, match="T-spline method"):
        fitter.fit_sequence(few, options={"method": "3dmm-global"})


def capture_reader():
    """The add-on's Live Link Face reader (capture.read_live_link_csv) outside Blender: the module
    imports bpy, mathutils and add-on modules (for the playback) at the top; the reader uses none."""
    for name in ("bpy", "mathutils"):
        sys.modules.setdefault(name, types.SimpleNamespace(Matrix=None))
    package = types.ModuleType("tsplinemm_blender")
    package.__path__ = [str(REPO / "addon" / "tsplinemm_blender")]
    sys.modules.setdefault("tsplinemm_blender", package)
    for name in ("key_names", "head", "model_cache"):
        sys.modules.setdefault(f"tsplinemm_blender.{name}", types.SimpleNamespace(FaceError=Exception))
    spec = importlib.util.spec_from_file_location(
        "tsplinemm_blender.capture", REPO / "addon" / "tsplinemm_blender" / "capture.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.read_live_link_csv


def test_cli_writes_the_neutral_and_a_capture_the_addon_reads(tsm, cli, small_model, frames,
                                                              tmp_path):
    scans = tmp_path / "scans"
    scans.mkdir()
    lines = []
    for k, f in enumerate(frames[:4]):
        tsm.write_ply(str(scans / f"f{k}.ply"), tsm.Mesh(f["vertices"], f["faces"]))
        tsm.write_landmarks(str(scans / f"f{k}.lm"), f["landmark_indices"], f["landmark_positions"])
        lines += (["cut"] if k == 2 else []) + [f"f{k}.ply f{k}.lm"]
    (scans / "list.txt").write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    run = subprocess.run([cli, "fit-sequence", "--model", str(small_model[0]), "--list",
                          str(scans / "list.txt"), "--out-dir", str(out), "--frames-out",
                          "--fps", "60"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    line = json.loads(run.stdout)
    assert line["frames"] == 4 and line["per_frame_ms"] > 0
    assert sorted(p.name for p in out.iterdir()) == ["f0.obj", "f1.obj", "f2.obj", "f3.obj",
                                                     "neutral.obj", "weights.csv", "weights.json"]
    neutral = tsm.read_mesh(str(out / "neutral.obj"))
    assert len(neutral.vertices) == syn.FACE_VERTICES
    summary = json.loads((out / "weights.json").read_text())
    assert [f["cut_before"] for f in summary["frames"]] == [False, False, True, False]
    capture = capture_reader()(str(out / "weights.csv"), capture_fps=60)
    assert np.allclose(capture.times, np.arange(4) / 60)
    assert np.allclose(capture.columns["JawOpen"],
                       [f["expressions"]["jawOpen"] for f in summary["frames"]], atol=1e-5)
    assert {"MouthSmileLeft", "HeadYaw", "HeadPitch", "HeadRoll"} <= set(capture.columns)
    # A frame that cannot be read fails the sequence: one line, exit 2, nothing written.
    (scans / "list.txt").write_text("f0.ply f0.lm\nmissing.ply\n")
    bad = subprocess.run([cli, "fit-sequence", "--model", str(small_model[0]), "--list",
                          str(scans / "list.txt"), "--out-dir", str(tmp_path / "bad")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "missing.ply" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "bad").exists() or not any((tmp_path / "bad").iterdir())


def test_cli_reads_a_folder_of_frames(tsm, cli, small_model, frames, tmp_path):
    scans = tmp_path / "frames"
    scans.mkdir()
    for k, f in enumerate(frames[:2]):  # by name: b0 before b1; their landmarks beside them
        tsm.write_ply(str(scans / f"b{k}.ply"), tsm.Mesh(f["vertices"], f["faces"]))
        tsm.write_landmarks(str(scans / f"b{k}_landmarks.txt"), f["landmark_indices"],
                            f["landmark_positions"])
    base = [cli, "fit-sequence", "--model", str(small_model[0]), "--list", str(scans)]
    refused = subprocess.run(base + ["--out-dir", str(tmp_path / "o"), "--neutral", "x/n.obj"],
                             capture_output=True, text=True)
    assert refused.returncode == 2 and "is a file name in --out-dir" in refused.stderr
    run = subprocess.run(base + ["--out-dir", str(tmp_path / "o"), "--smooth", "0"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "o" / "weights.json").read_text())
    assert [Path(f["scan"]).name for f in summary["frames"]] == ["b0.ply", "b1.ply"]
    assert all(f["converged"] for f in summary["frames"])
    # The frames are fitted one per core by default; one at a time, the files are the same.
    one = subprocess.run(base + ["--out-dir", str(tmp_path / "one"), "--smooth", "0", "--jobs", "1"],
                         capture_output=True, text=True)
    assert one.returncode == 0, one.stderr
    for name in ("neutral.obj", "weights.csv"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "o" / name).read_bytes(), name


def test_frames_fitted_apart_and_joined_equal_the_sequence(tsm, fitter, frames, tmp_path):
    """fit_sequence's two halves (what the Dask entry maps and joins): fit_frame per scan file,
    its FrameFit through pickle, then join_sequence."""
    import pickle

    files = []
    for k, f in enumerate(frames[:2]):
        tsm.write_ply(str(tmp_path / f"f{k}.ply"), tsm.Mesh(f["vertices"], f["faces"]))
        tsm.write_landmarks(str(tmp_path / f"f{k}.lm"), f["landmark_indices"], f["landmark_positions"])
        files.append((str(tmp_path / f"f{k}.ply"), str(tmp_path / f"f{k}.lm")))
    apart = [pickle.loads(pickle.dumps(fitter.fit_frame(scan, marks))) for scan, marks in files]
    joined = fitter.join_sequence(apart, smooth=0.2)
    read = [dict(vertices=tsm.read_mesh(s).vertices, faces=tsm.read_mesh(s).faces,
                 landmark_indices=tsm.read_landmarks(m).indices, landmark_positions=tsm.read_landmarks(m).positions)
            for s, m in files]
    whole = fitter.fit_sequence(read, smooth=0.2)
    assert np.allclose(joined["neutral"], whole["neutral"], rtol=0, atol=1e-9)
    for a, b in zip(joined["frames"], whole["frames"]):
        assert np.allclose(a["expression_weights"], b["expression_weights"], rtol=0, atol=1e-9)
        assert np.allclose(a["model_to_scan"], b["model_to_scan"], rtol=0, atol=1e-9)
    assert apart[0].converged == whole["frames"][0]["converged"] and apart[0].mean_distance > 0
