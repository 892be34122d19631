#!/usr/bin/env python3
"""How long a fit takes inside a Dask worker started under a nanny (as `dask worker` starts them:
with MALLOC_TRIM_THRESHOLD_=65536, distributed.nanny.pre-spawn-environ), before and after the
worker keeps its heap (tsplinemm_dask.task.keep_heap, which a worker's first Fitter calls): the
MeshMonk scan fitted six times by fit_files in one worker, then again in a restarted worker that
called keep_heap first. Prints JSON: the worker's MALLOC_TRIM_THRESHOLD_ and the fit times (s).

    /usr/bin/python3 experiments/dask_worker_heap.py
"""
import json
import os
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
sys.path.insert(0, str(REPO / "python"))
from tsplinemm_dask.local import LocalCluster  # noqa: E402


def fit_times(keep, model, scan, landmarks):
    import time

    import _tsplinemm
    from tsplinemm_dask import task

    if keep:
        task.keep_heap()
    fitter = _tsplinemm.Fitter(_tsplinemm.load_model(model))
    folder, times = tempfile.mkdtemp(), []
    for _ in range(6):
        start = time.perf_counter()
        fitter.fit_files(scan, folder + "/face.obj", landmarks=landmarks, report=folder + "/face.json")
        times.append(round(time.perf_counter() - start, 3))
    return {"MALLOC_TRIM_THRESHOLD_": os.environ.get("MALLOC_TRIM_THRESHOLD_"), "fit_s": times}


def main():
    import argparse

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    data_paths.add_arguments(ap, ict=False, scans=True)
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    a = ap.parse_args()
    from distributed import Client

    scan = str(Path(a.scans) / "DemoFace_10K.obj")
    landmarks = str(REPO / "out" / "meshmonk" / "landmarks.txt")  # written by scripts/demo.py
    env = dict(os.environ, PYTHONPATH=f"{REPO / 'python'}:{a.build}", OMP_NUM_THREADS="1",
               OMP_WAIT_POLICY="PASSIVE", GLIBC_TUNABLES="glibc.malloc.hugetlb=1")
    out = {}
    with tempfile.TemporaryFile("w") as log, LocalCluster(1, env, log, nanny=True) as cluster:
        with Client(cluster.address) as client:
            out["as_started"] = client.submit(fit_times, False, a.model, scan, landmarks, pure=False).result()
            client.restart()
            out["heap_kept"] = client.submit(fit_times, True, a.model, scan, landmarks, pure=False).result()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
