#!/usr/bin/env python3
"""Throughput of the Dask entry (python/tsplinemm_dask) with one and with two local workers (one
thread and one OpenMP thread each, under a nanny as `dask worker` starts them), beside `tsplinemm fit-batch` on the same cores: scans per
second and per second per core, for a first run (each worker loads the model) and a second run
on the same workers (warm); with more than one worker also fit-batch fitting one scan at a time
on all the cores (`--jobs 1`). Prints JSON (docs/batches.md).

    /usr/bin/python3 scripts/bench_dask.py [--model out/model.tsmm] [--scans 12] [--no-nanny]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
sys.path.insert(0, str(REPO / "python"))
import synthetic as syn  # noqa: E402
from tsplinemm_dask.local import LocalCluster  # noqa: E402


def write_scans(tsm, ict, folder, count):
    """`count` generated faces (random people and expressions, re-triangulated, posed, clicked
    landmarks) and the list naming them."""
    fk = tsm.read_facekit(ict, expressions=["jawOpen", "mouthSmile_L", "mouthSmile_R"])
    tris = syn.face_triangles(fk)
    lines = []
    for k in range(count):
        rng = np.random.default_rng(1000 + k)
        posed, _ = syn.draw_face(fk, rng, expressions={"jawOpen": 0.3 * rng.random(), "mouthSmile_L": 0.5 * rng.random()})
        verts, faces = syn.subdivide(posed, tris, rng)
        pose = syn.random_pose(rng, units=10.0)
        idx, lm = syn.landmark_clicks(fk, syn.apply(pose, posed), rng)
        tsm.write_ply(str(folder / f"scan{k}.ply"), tsm.Mesh(syn.apply(pose, verts), faces))
        tsm.write_landmarks(str(folder / f"scan{k}.lm"), idx, lm)
        lines.append(f"scan{k}.ply scan{k}.lm")
    (folder / "list.txt").write_text("\n".join(lines) + "\n")
    return folder / "list.txt"


def rate(count, seconds, cores):
    return dict(seconds=round(seconds, 2), scans_per_s=round(count / seconds, 3),
                scans_per_s_per_core=round(count / seconds / cores, 3))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    data_paths.add_arguments(ap)
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    ap.add_argument("--scans", type=int, default=12)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--nanny", action=argparse.BooleanOptionalAction, default=True,
                    help="workers under a nanny, as `dask worker` starts them (--no-nanny: bare processes)")
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    out = {"scans": a.scans, "model": a.model, "cpu_cores": os.cpu_count(), "nanny": a.nanny}
    env = dict(os.environ, PYTHONPATH=f"{REPO / 'python'}:{a.build}", OMP_NUM_THREADS="1",
               OMP_WAIT_POLICY="PASSIVE", GLIBC_TUNABLES="glibc.malloc.hugetlb=1")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        listing = write_scans(tsm, a.ict, tmp, a.scans)
        for workers in a.workers:
            # fit-batch on as many cores, one thread per fit (--jobs), as the reference.
            start = time.perf_counter()
            subprocess.run([str(Path(a.build) / "tsplinemm"), "fit-batch", "--model", a.model, "--list", str(listing),
                            "--out-dir", str(tmp / f"batch{workers}"), "--jobs", str(workers)],
                           env=dict(env, OMP_NUM_THREADS=str(workers)), check=True, capture_output=True)
            runs = {"fit_batch": rate(a.scans, time.perf_counter() - start, workers)}
            if workers > 1:  # one fit at a time on all the cores: what --jobs' default avoids
                start = time.perf_counter()
                subprocess.run([str(Path(a.build) / "tsplinemm"), "fit-batch", "--model", a.model, "--list",
                                str(listing), "--out-dir", str(tmp / f"single{workers}"), "--jobs", "1"],
                               env=dict(env, OMP_NUM_THREADS=str(workers)), check=True, capture_output=True)
                runs["fit_batch_one_at_a_time"] = rate(a.scans, time.perf_counter() - start, workers)
            with open(tmp / "dask.log", "w") as log, LocalCluster(workers, env, log, nanny=a.nanny) as cluster:
                for run in ("dask_first", "dask_warm"):
                    start = time.perf_counter()
                    subprocess.run([sys.executable, "-m", "tsplinemm_dask", "--scheduler", cluster.address,
                                    "--model", a.model, "--list", str(listing),
                                    "--out-dir", str(tmp / f"{run}{workers}")], env=env, check=True, capture_output=True)
                    runs[run] = rate(a.scans, time.perf_counter() - start, workers)
            out[f"workers_{workers}"] = runs
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
