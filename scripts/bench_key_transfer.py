#!/usr/bin/env python3
"""Times the key transfer (`_tsplinemm.transfer_keys`, what `tsplinemm transfer-keys` runs after
the fit) onto a ~50k-vertex mesh (the default model's head skin, 1-to-4 subdivided with jittered
new vertices) for all its keys, and prints JSON: binding and total wall time (best of
--repeats), the vertex and key counts, and the peak memory (the process's, and what the transfer
added to it).

    /usr/bin/python3 scripts/bench_key_transfer.py --model out/model.tsmm
"""
import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
BUILD = data_paths.BUILD_DIR
sys.path.insert(0, str(BUILD))

import _tsplinemm as tsm  # noqa: E402
import synthetic as syn  # noqa: E402


def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    model = tsm.load_model(args.model)
    rig = tsm.HeadRig(model)
    face = model.evaluate(model.control_points_for(np.zeros(0), np.zeros(0)))
    head = rig.whole_head(face, model_to_face=tsm.Similarity())
    s = tsm.key_surface(model, rig, head)
    # The target: the skin's used vertices, subdivided (its own vertices and triangles).
    used = np.unique(s["faces"])
    remap = np.full(len(s["vertices"]), -1)
    remap[used] = np.arange(len(used))
    verts, faces = syn.subdivide(s["vertices"][used], remap[s["faces"]], np.random.default_rng(1))
    eye = s["eye_distance"]
    before = peak_mb()
    runs = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        out = tsm.transfer_keys(s["vertices"], s["faces"], s["deltas"], verts, faces, surface_sides=s["sides"],
                                full_distance=0.2 * eye, zero_distance=0.6 * eye)
        runs.append((time.perf_counter() - start, out["report"]["bind_ms"] / 1000))
    total, bind = min(runs)
    print(json.dumps({
        "target_vertices": len(verts), "target_triangles": len(faces), "keys": len(s["deltas"]),
        "surface_vertices": int(len(used)), "surface_triangles": len(s["faces"]),
        "transfer_s": round(total, 3), "bind_s": round(bind, 3), "keys_s": round(total - bind, 3),
        "peak_rss_mb": round(peak_mb(), 1), "transfer_added_mb": round(peak_mb() - before, 1),
        "bound_fraction": out["report"]["bound_fraction"], "threads": os.cpu_count(),
    }))


if __name__ == "__main__":
    main()
