"""The Dask entry (python/tsplinemm_dask): a fit-batch list on a real scheduler and two real
workers on localhost, one of them killed part-way; a sequence's frames fitted there and joined
on the client as fit-sequence joins them."""
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import synthetic as syn

pytest.importorskip("distributed")
REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "python"))
from tsplinemm_dask.local import LocalCluster, stop  # noqa: E402

SCANS = 6  # fitted ones; the list has one broken scan besides


@pytest.fixture(scope="module")
def facekit(tsm, ict_dir):
    return tsm.read_facekit(ict_dir, identity_modes=10, expressions=["jawOpen", "mouthSmile_L"])


@pytest.fixture(scope="module")
def scans(tsm, facekit, tmp_path_factory):
    """SCANS faces of random people and expressions (the small model's), each with its
    landmarks, and a broken scan; the list names them all."""
    folder = tmp_path_factory.mktemp("dask_scans")
    lines = []
    for k in range(SCANS):
        rng = np.random.default_rng(100 + k)
        posed, _ = syn.draw_face(facekit, rng, expressions={"jawOpen": 0.4 * rng.random()})
        pose = syn.random_pose(rng, units=10)
        idx, lm = syn.landmark_clicks(facekit, syn.apply(pose, posed), rng)
        tsm.write_ply(str(folder / f"face{k}.ply"), tsm.Mesh(syn.apply(pose, posed), syn.face_triangles(facekit)))
        tsm.write_landmarks(str(folder / f"face{k}.lm"), idx, lm)
        lines.append(f"face{k}.ply face{k}.lm")
    (folder / "broken.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    lines.insert(2, "broken.ply")
    (folder / "list.txt").write_text("\n".join(lines) + "\n")
    return folder / "list.txt"


@pytest.fixture(scope="module")
def cluster(tsm, tmp_path_factory):
    """A dask-scheduler and two dask-workers (one thread each, no dashboard, random ports)."""
    env = dict(os.environ, PYTHONPATH=f"{REPO / 'python'}:{Path(tsm.__file__).parent}", OMP_NUM_THREADS="1",
               GLIBC_TUNABLES="glibc.malloc.hugetlb=1", OMP_WAIT_POLICY="PASSIVE")
    with open(tmp_path_factory.mktemp("dask") / "dask.log", "w") as log, LocalCluster(2, env, log) as cluster:
        yield cluster


def test_a_batch_on_dask_survives_a_lost_worker_and_writes_what_fit_batch_writes(tsm, cli, small_model, scans, cluster,
                                                                                  tmp_path):
    model = small_model[0]
    common = ["--model", str(model), "--list", str(scans), "--identity-only", "--write-landmarks"]
    run = subprocess.Popen([sys.executable, "-m", "tsplinemm_dask", "--scheduler", cluster.address, "--out-dir", "dask",
                            *common], cwd=tmp_path, env=cluster.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    # Part-way (a scan's report is there, most scans are not): one worker is lost.
    reports = lambda: [p for p in (tmp_path / "dask").glob("face*.json")]
    while not reports() and run.poll() is None:
        time.sleep(0.05)
    done_at_kill = len(reports())
    stop(cluster.workers[1])
    stdout, stderr = run.communicate(timeout=300)
    assert done_at_kill < SCANS
    # The broken scan is reported (one line) and the run exits 2; every other scan is fitted once.
    assert run.returncode == 2, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("tsplinemm")]
    assert len(errors) == 1 and "broken.ply" in errors[0] and "error" in errors[0], stderr
    lines = [json.loads(line) for line in stdout.splitlines()]
    assert sorted(Path(r["scan"]).name for r in lines) == sorted(["broken.ply"] + [f"face{k}.ply" for k in range(SCANS)])
    # The same run by fit-batch (one thread per fit, as each worker has).
    subprocess.run([cli, "fit-batch", "--out-dir", "batch", "--jobs", "2", *common], cwd=tmp_path,
                   capture_output=True, check=False)
    dask_files = sorted(p.name for p in (tmp_path / "dask").iterdir())
    assert dask_files == sorted(p.name for p in (tmp_path / "batch").iterdir())  # no staging folder left
    assert len(dask_files) == 1 + 4 * SCANS
    # Equal but for float noise (~1e-15 relative: the fits run in other processes).
    for name in dask_files:
        a, b = (tmp_path / d / name for d in ("dask", "batch"))
        if name.endswith(".json"):
            assert same_report(json.loads(a.read_text()), json.loads(b.read_text())), name
        elif name.endswith(".obj"):
            ma, mb = tsm.read_mesh(str(a)), tsm.read_mesh(str(b))
            assert np.array_equal(ma.faces, mb.faces) and np.allclose(ma.vertices, mb.vertices, rtol=0, atol=1e-9)
        else:
            assert np.allclose(np.loadtxt(a), np.loadtxt(b), rtol=0, atol=1e-9), name
    # Resumed (--resume) after face1's report went: only face1 and the broken scan go to the
    # cluster; the other scans' files are left as they were, their lines from their reports.
    (tmp_path / "dask" / "face1.json").unlink()
    kept = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "dask").iterdir() if not p.name.startswith("face1")}
    again = subprocess.run([sys.executable, "-m", "tsplinemm_dask", "--scheduler", cluster.address, "--out-dir", "dask",
                            "--resume", *common], cwd=tmp_path, env=cluster.env, capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 2, again.stderr
    resumed = {Path(r["scan"]).name: r.get("resumed", False) for r in map(json.loads, again.stdout.splitlines())}
    assert resumed == {"broken.ply": False, "face1.ply": False, **{f"face{k}.ply": True for k in range(SCANS) if k != 1}}
    assert {n: t for n, t in kept.items() if n != "batch.json"} == {
        p.name: p.stat().st_mtime_ns for p in (tmp_path / "dask").iterdir()
        if not p.name.startswith("face1") and p.name != "batch.json"}
    assert same_report(json.loads((tmp_path / "dask" / "face1.json").read_text()),
                       json.loads((tmp_path / "batch" / "face1.json").read_text()))


def same_report(a, b, key=""):
    """The reports (or summaries) agree but for times and the output folder's name."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same_report(a[k], b[k], k) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(same_report(x, y, key) for x, y in zip(a, b))
    if key.endswith("_ms") or key in ("ms", "seconds"):
        return True
    if key == "output":
        return a.replace("dask/", "batch/") == b
    if isinstance(a, float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


HEAP_PROBE = """
import ctypes, sys
import numpy as np
class MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = MallInfo2
from tsplinemm_dask.task import keep_heap
if sys.argv[1] == "keep":
    assert keep_heap()
first = np.ones(1 << 20)  # 8 MB, then freed: a fit's matrices come and go like this
del first
second = np.ones(1 << 20)
print(libc.mallinfo2().hblkhd >= 8 << 20)  # the second one a new mapping (pages to clear)?
"""


def test_a_worker_keeps_its_heap_for_the_next_fit():
    """Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536, which pins glibc's mmap
    threshold: every large block is mapped anew. keep_heap (called with a worker's first Fitter)
    lets the heap serve them again, as a plain process does."""
    # glibc's own malloc (not the sanitizer run's, which LD_PRELOAD puts in its place).
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "MALLOC_TRIM_THRESHOLD_")}
    env["PYTHONPATH"] = str(REPO / "python")
    mapped = {}
    for trim in ("", "65536"):
        for keep in ("none", "keep"):
            run_env = dict(env, MALLOC_TRIM_THRESHOLD_=trim) if trim else env
            out = subprocess.run([sys.executable, "-c", HEAP_PROBE, keep], env=run_env, capture_output=True,
                                 text=True, check=True).stdout.split()
            mapped[trim, keep] = out[-1] == "True"
    assert mapped == {("", "none"): False, ("", "keep"): False, ("65536", "none"): True, ("65536", "keep"): False}


def test_a_task_run_again_for_a_finished_scan_neither_fits_nor_writes(tmp_path):
    from tsplinemm_dask.task import fit_scan

    staging, out = tmp_path / "staging", tmp_path / "out"
    staging.mkdir(), out.mkdir()
    line = {"ok": True, "output": "out/face.obj", "mean_distance": 0.25}
    (staging / "face.done").write_text(json.dumps(line))
    # The model is missing: a fit would fail.
    job = dict(model=str(tmp_path / "missing.tsmm"), scan=str(tmp_path / "face.ply"), landmarks="", stem="face",
               out_dir=str(out), shown_dir="out", staging=str(staging), options={}, names="arkit",
               write_landmarks=False)
    assert fit_scan(job) == line
    assert not list(out.iterdir()) and [p.name for p in staging.iterdir()] == ["face.done"]
    (staging / "face.done").unlink()
    failed = fit_scan(job)
    assert failed["ok"] is False and "missing.tsmm" in failed["error"]
    assert not list(out.iterdir()) and not list(staging.iterdir())


def test_a_bad_list_or_model_is_one_line_and_writes_nothing(small_model, cluster, tmp_path):
    # Refused before the scheduler is asked: an address nothing listens on would time out.
    nowhere = "tcp://127.0.0.1:9"
    (tmp_path / "list.txt").write_text("a.ply\n../b/a.ply\n")
    run = subprocess.run([sys.executable, "-m", "tsplinemm_dask", "--scheduler", nowhere, "--timeout", "2", "--model",
                          str(small_model[0]), "--list", str(tmp_path / "list.txt"), "--out-dir", str(tmp_path / "out")],
                         env=cluster.env, capture_output=True, text=True)
    assert run.returncode == 2 and run.stderr.startswith("tsplinemm_dask: error:"), run.stderr
    assert "'a.obj' of scan '../b/a.ply' is also an output of line 1" in run.stderr.splitlines()[-1]
    (tmp_path / "list.txt").write_text("a.ply\n")
    run = subprocess.run([sys.executable, "-m", "tsplinemm_dask", "--scheduler", nowhere, "--timeout", "2", "--model",
                          str(tmp_path / "none.tsmm"), "--list", str(tmp_path / "list.txt"), "--out-dir",
                          str(tmp_path / "out")], env=cluster.env, capture_output=True, text=True)
    assert run.returncode == 2 and run.stderr.splitlines()[-1].startswith("tsplinemm_dask: error: cannot read the model")
    assert not (tmp_path / "out").exists()


def test_a_sequence_on_dask_writes_what_fit_sequence_writes(tsm, cli, small_model, facekit, cluster, tmp_path):
    from gltf_check import read_glb, validate_glb

    frames = tmp_path / "frames"
    frames.mkdir()
    for k, f in enumerate(syn.sequence(facekit, 11, frames=3)):  # a folder: by name, landmarks beside
        tsm.write_ply(str(frames / f"f{k}.ply"), tsm.Mesh(f["vertices"], f["faces"]))
        tsm.write_landmarks(str(frames / f"f{k}_landmarks.txt"), f["landmark_indices"], f["landmark_positions"])
    common = ["--model", str(small_model[0]), "--list", "frames", "--neutral", "neutral.glb", "--frames-out",
              "--fps", "24"]
    dask = [sys.executable, "-m", "tsplinemm_dask", "--scheduler", cluster.address, "--sequence"]
    run = subprocess.run([*dask, "--out-dir", "dask", *common], cwd=tmp_path, env=cluster.env,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    line = json.loads(run.stdout)
    assert line["frames"] == 3 and line["join_ms"] > 0 and line["per_frame_ms"] > 0
    # fit-sequence with one thread per frame, as each worker has.
    run = subprocess.run([cli, "fit-sequence", "--out-dir", "cli", "--jobs", "3", *common], cwd=tmp_path,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    names = sorted(p.name for p in (tmp_path / "dask").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "cli").iterdir())
    assert names == ["f0.obj", "f1.obj", "f2.obj", "neutral.glb", "weights.csv", "weights.json"]
    a, b = (json.loads((tmp_path / d / "weights.json").read_text()) for d in ("dask", "cli"))
    assert Path(a.pop("neutral")).name == Path(b.pop("neutral")).name == "neutral.glb"
    assert Path(a.pop("csv")).name == Path(b.pop("csv")).name == "weights.csv"
    assert same_report(a, b) and max(f["expressions"]["jawOpen"] for f in a["frames"]) > 0.1
    # The CSV: its header and timecodes alike, its numbers as printed (6 decimals; a zero may be -0).
    csv_a, csv_b = ([line.split(",") for line in (tmp_path / d / "weights.csv").read_text().splitlines()]
                    for d in ("dask", "cli"))
    assert csv_a[0] == csv_b[0] and [r[0] for r in csv_a] == [r[0] for r in csv_b] and len(csv_a) == 4
    assert np.allclose(np.array([r[1:] for r in csv_a[1:]], float), np.array([r[1:] for r in csv_b[1:]], float), rtol=0, atol=1.5e-6)
    for k in range(3):
        ma, mb = (tsm.read_mesh(str(tmp_path / d / f"f{k}.obj")) for d in ("dask", "cli"))
        assert np.allclose(ma.vertices, mb.vertices, rtol=0, atol=1e-9)
    # The neutral head: the validator's 0 errors, and the same arrays (float32 in the file).
    issues = validate_glb(tmp_path / "cli" / "neutral.glb")
    assert issues["numErrors"] == 0, issues["messages"][:5]
    (doc_a, array_a), (doc_b, array_b) = (read_glb(tmp_path / d / "neutral.glb") for d in ("dask", "cli"))
    assert doc_a["meshes"] == doc_b["meshes"] and len(doc_a["accessors"]) == len(doc_b["accessors"])
    for i, accessor in enumerate(doc_a["accessors"]):
        if accessor["componentType"] == 5126:
            assert np.allclose(array_a(i), array_b(i), rtol=1e-6, atol=1e-6), i
    # A frame that cannot be read fails the sequence: one line naming it, exit 2, no file.
    (frames / "f1.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    run = subprocess.run([*dask, "--out-dir", "bad", *common], cwd=tmp_path, env=cluster.env,
                         capture_output=True, text=True)
    errors = [line for line in run.stderr.splitlines() if line.startswith("tsplinemm")]
    assert run.returncode == 2 and len(errors) == 1, run.stderr
    assert "frame 2 (" in errors[0] and "f1.ply" in errors[0] and not (tmp_path / "bad").exists()
