#!/usr/bin/env python3
"""Times `tsplinemm bake-texture` on a generated ~37k-vertex textured scan (OBJ + MTL + a
2,048² PNG) and prints JSON: the bake's wall time and stages (best of --repeats), and the peak
memory of the whole command against `fit` alone on the same scan.

    /usr/bin/python3 scripts/bench_texture.py --model out/model.tsmm [--size 2048]
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
sys.path.insert(0, str(REPO / "tests"))  # gltf_check.py, which test_texture imports
BUILD = data_paths.BUILD_DIR
sys.path.insert(0, str(BUILD))

import _tsplinemm as tsm  # noqa: E402
import synthetic as syn  # noqa: E402
from test_texture import write_textured_obj  # noqa: E402


def peak_mb(command):
    """Runs a command; (its JSON line, its peak resident memory in MB)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    run = subprocess.run(command, capture_output=True, text=True, check=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return json.loads(run.stdout), max(after, before) / 1024


def write_generated_scan(folder, ict, texels=2048):
    """folder/scan.obj + MTL + a texels² PNG (test_texture's colour_of) and scan.lm: a ~37k-vertex
    generated face in mm, posed. Returns (vertices, triangles, the colour's wavelength)."""
    facekit = tsm.read_facekit(ict, identity_modes=10, expressions=["jawOpen"])
    rng = np.random.default_rng(3)
    posed, _ = syn.draw_face(facekit, rng)
    verts, faces = syn.subdivide(posed, syn.face_triangles(facekit), rng)
    pose = syn.random_pose(rng, units=10)
    verts = syn.apply(pose, verts)
    idx, lm = syn.landmark_clicks(facekit, syn.apply(pose, posed), rng)
    wavelength = 0.6 * np.ptp(verts[:, 0])
    write_textured_obj(folder, verts, faces, wavelength, texels)
    tsm.write_landmarks(str(folder / "scan.lm"), idx, lm)
    return verts, faces, wavelength


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    data_paths.add_arguments(ap, build=False)
    ap.add_argument("--size", type=int, default=2048)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        n = 2048
        verts, _, _ = write_generated_scan(tmp, args.ict, n)
        common = ["--model", args.model, "--scan", str(tmp / "scan.obj"), "--landmarks", str(tmp / "scan.lm")]
        _, fit_mb = peak_mb([str(BUILD / "tsplinemm"), "fit", *common, "--out", str(tmp / "fit.obj")])
        runs = []
        for _ in range(args.repeats):
            subprocess.run([str(BUILD / "tsplinemm"), "bake-texture", *common, "--size", str(args.size),
                            "--out", str(tmp / "face.png"), "--report", str(tmp / "r.json")],
                           capture_output=True, text=True, check=True)
            runs.append(json.loads((tmp / "r.json").read_text())["texture"])
        bake_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    best = min(runs, key=lambda r: r["bake_ms"])
    print(json.dumps({"scan_vertices": len(verts), "scan_texture": [n, n], "size": args.size,
                      "bake_ms": best["bake_ms"], "stages_ms": best["stages_ms"],
                      "bake_ms_all": [r["bake_ms"] for r in runs],
                      "region_texels": best["region_texels"], "sampled_texels": best["sampled_texels"],
                      "peak_mb_bake_texture": round(bake_mb, 1), "peak_mb_fit_alone": round(fit_mb, 1),
                      "threads": os.environ.get("OMP_NUM_THREADS", "all"), "load_average": os.getloadavg()[0]}))


if __name__ == "__main__":
    main()
