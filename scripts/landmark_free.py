#!/usr/bin/env python3
"""Landmark-free fits of expression scans generated from ICT-FaceKit: random identity (all 100
modes) and expressions (the jaw open on half of them), re-triangulated, in mm and a random pose,
fitted by `tsmm-ref` without landmarks, with and without the jaw-opening start (jaw_start.h).
Errors in % of the outer-eye-corner distance over the narrow face area: surface (both ways),
per-vertex correspondence, and correspondence around the mouth (within 30 % of the eye distance
of a mouth landmark). Prints JSON.

    /usr/bin/python3 scripts/landmark_free.py [--samples 8] [--seed 0] [--model out/model.tsmm]
"""
import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import synthetic as syn  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--build", default=os.environ.get("TSPLINEMM_BUILD_DIR", str(REPO / "build")))
    ap.add_argument("--ict", default=os.environ.get("TSPLINEMM_ICT_DIR",
                                                    str(REPO.parent / "shared" / "ict-facekit" / "FaceXModel")))
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    model = tsm.load_model(a.model)
    fitter = tsm.Fitter(model)
    fk = tsm.read_facekit(a.ict, identity_modes=100, expressions=list(model.expression_names))
    tris = syn.face_triangles(fk)
    others = [n for n in fk.expression_names if n != "jawOpen"]
    rng = np.random.default_rng(a.seed)
    rows = {"jaw_start": [], "mean_face_start": []}
    scans = []
    for _ in range(a.samples):
        expressions = {str(n): float(rng.uniform(0.3, 0.9)) for n in rng.choice(others, 2, replace=False)}
        if rng.uniform() < 0.5:
            expressions["jawOpen"] = float(rng.uniform(0.3, 1.0))
        posed, _ = syn.draw_face(fk, rng, expressions=expressions)
        verts, faces = syn.subdivide(posed, tris, rng)
        pose = syn.random_pose(rng, units=10.0)
        truth = syn.apply(pose, posed)
        eye = np.linalg.norm(truth[syn.EYE_CORNERS[0]] - truth[syn.EYE_CORNERS[1]])
        near = np.linalg.norm(truth[:syn.NARROW_VERTICES, None] - truth[fk.landmarks68[48:68]][None], axis=2)
        mouth = near.min(axis=1) < 0.3 * eye
        scan = {"expressions": expressions}
        for key, on in (("jaw_start", 1), ("mean_face_start", 0)):
            r = fitter.fit(syn.apply(pose, verts), faces, method="tsmm-ref", tuning={"jaw_start": on})
            s = syn.scores(tsm, r["fitted"], truth, tris, tris, eye)
            error = np.linalg.norm(r["fitted"][:syn.NARROW_VERTICES] - truth[:syn.NARROW_VERTICES], axis=1) / eye * 100
            s["mouth_correspondence_pct"] = float(error[mouth].mean())
            s["jaw_open"] = r["report"]["auto_alignment"].get("jaw_open")
            rows[key].append(s)
            scan[key] = s
        scans.append(scan)
    summary = {k: {m: float(np.mean([s[m] for s in v])) for m in ("surface_pct", "correspondence_pct",
                                                                     "mouth_correspondence_pct")}
               for k, v in rows.items()}
    print(json.dumps({"samples": a.samples, "seed": a.seed, "mean": summary, "scans": scans}, indent=1))


if __name__ == "__main__":
    main()
