#!/usr/bin/env python3
"""The main job: fit the T-spline face model to (1) a scan generated from ICT-FaceKit (random
identity + expression, re-triangulated, in mm, random pose, clicked landmarks) and (2) the
MeshMonk demo scan, through the `tsplinemm fit` command line. Writes into out/ and prints a
summary with the accuracy against the generated scan's ground truth.

    /usr/bin/python3 scripts/demo.py [--model out/model.tsmm] [--scan FILE --landmarks FILE]
"""
import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
import synthetic as syn  # noqa: E402


def fit(cli, model, scan, landmarks, out, extra=()):
    run = subprocess.run([cli, "fit", "--model", str(model), "--scan", str(scan), "--out", str(out / "fit.obj"),
                          "--neutral-out", str(out / "neutral.obj"), "--report", str(out / "report.json"),
                          *(["--landmarks", str(landmarks)] if landmarks else []), *extra],
                         capture_output=True, text=True)
    if run.returncode != 0:
        sys.exit(f"fit failed: {run.stderr.strip()}")
    return json.loads((out / "report.json").read_text())


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    data_paths.add_arguments(ap, scans=True)
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    ap.add_argument("--out", default=str(REPO / "out"))
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    cli = str(Path(a.build) / "tsplinemm")
    out = Path(a.out)
    if not Path(a.model).exists():
        subprocess.run([cli, "build-model", "--ict", a.ict, "--out", a.model], check=True)
    summary = {}

    # 1. A generated scan with known ground truth.
    fk = tsm.read_facekit(a.ict, expressions=["jawOpen", "mouthSmile_L", "mouthSmile_R"])
    rng = np.random.default_rng(7)
    tris = syn.face_triangles(fk)
    posed, neutral = syn.draw_face(fk, rng, expressions={"mouthSmile_L": 0.6, "mouthSmile_R": 0.5, "jawOpen": 0.2})
    verts, faces = syn.subdivide(posed, tris, rng)
    pose = syn.random_pose(rng, units=10.0)
    gen = out / "generated"
    gen.mkdir(parents=True, exist_ok=True)
    tsm.write_ply(str(gen / "scan.ply"), tsm.Mesh(syn.apply(pose, verts), faces))
    idx, lm = syn.landmark_clicks(fk, syn.apply(pose, posed), rng)
    tsm.write_landmarks(str(gen / "scan_landmarks.txt"), idx, lm)
    report = fit(cli, a.model, gen / "scan.ply", gen / "scan_landmarks.txt", gen)
    fitted = np.asarray(tsm.read_mesh(str(gen / "fit.obj")).vertices)
    neutral_fit = np.asarray(tsm.read_mesh(str(gen / "neutral.obj")).vertices)
    truth, truth_neutral = syn.apply(pose, posed), syn.apply(pose, neutral)
    eye = np.linalg.norm(truth[syn.EYE_CORNERS[0]] - truth[syn.EYE_CORNERS[1]])
    s = syn.scores(tsm, fitted, truth, tris, tris, eye)
    s["identity_pct"] = float(np.linalg.norm(neutral_fit[:syn.NARROW_VERTICES] - truth_neutral[:syn.NARROW_VERTICES],
                                             axis=1).mean() / eye * 100)
    s["fit_ms"] = report["stages"]["total_ms"]
    summary["generated_scan"] = s

    # 2. The MeshMonk demo scan (mm; its 5 landmarks: inner eye corners, nose tip, mouth corners).
    scan = Path(a.scans) / "DemoFace_10K.obj"
    if scan.exists():
        mm = out / "meshmonk"
        mm.mkdir(parents=True, exist_ok=True)
        rows = np.loadtxt(Path(a.scans) / "DemoFaceLandmarks.csv", delimiter=",")
        tsm.write_landmarks(str(mm / "landmarks.txt"), np.array(tsm.ibug.FIVE_POINTS), rows)
        report = fit(cli, a.model, scan, mm / "landmarks.txt", mm)
        # Exact distance of the fitted vertices to the scan's surface. "Skin" = the narrow face
        # area's vertices in ICT-FaceKit's own fitting set (idx_to_fitting_verts), i.e. without
        # the eyelid and lip tubes that turn into the eyes and mouth and the nostrils' insides,
        # which no scan sees.
        scan_mesh = tsm.read_mesh(str(scan))
        d = tsm.MeshDistance(scan_mesh.vertices, scan_mesh.faces).distances(
            tsm.read_mesh(str(mm / "fit.obj")).vertices)
        fitting = np.asarray(fk.vertex_sets["idx_to_fitting_verts"])
        skin = fitting[fitting < syn.NARROW_VERTICES]
        summary["meshmonk"] = {
            "skin_vertices": int(len(skin)),
            "skin_mean_distance_mm": float(d[skin].mean()),
            "skin_median_distance_mm": float(np.median(d[skin])),
            "skin_p95_distance_mm": float(np.percentile(d[skin], 95)),
            "narrow_area_mean_distance_mm": float(d[:syn.NARROW_VERTICES].mean()),
            "fit_ms": report["stages"]["total_ms"],
            "stages_ms": report["stages"],
        }
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
