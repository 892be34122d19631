#!/usr/bin/env python3
"""Can the scan's own geometry place the inner eye corners (iBUG 39 / 42) better than the fit?
(docs/evaluation.md). The scanner-like scans of scripts/evaluate.py (the same seed and cases),
fitted by T-splineMM_Ref with the five landmarks; near each fitted inner corner (within --radius
eye distances across the fitted face's frame) three detectors pick a scan vertex:

  depth      the deepest below the plane fitted to the scan points 6-12 % of the eye distance
             round it (the canthus as a pit);
  concavity  the strongest concavity: the mean curvature of a quadric fitted to the points within
             5 % of the eye distance (in the local PCA frame);
  bridge     the medial end (90th percentile toward the nose) of the triangles tilted more than
             30° from the local surface in the eye's box (the lid margins the mesh bridges).

Each is scored against the true corner (% of the eye distance), beside the fitted corner's error
on the same eyes. Then the bound on what detected corners could give as soft landmarks: the same
fits given the true corners as two more landmarks (random offsets of --noise % of the eye
distance): held-out (39, 42, 51, 57), surface and per-vertex errors.

    /usr/bin/python3 experiments/canthus_detection.py [--samples 3] [--model out/evaluation/model_id10.tsmm]
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
import scanner  # noqa: E402
import synthetic as syn  # noqa: E402

INNER = ((39, 36), (42, 45))  # inner corner, outer corner of the same eye


def face_frame(points, lm):
    """Rows x (36 -> 45), y (mouth -> eyes), z (toward the nose tip); the eye distance."""
    x = points[lm[45]] - points[lm[36]]
    eye = np.linalg.norm(x)
    x = x / eye
    y = (points[lm[36]] + points[lm[45]] - points[lm[48]] - points[lm[54]]) / 2
    y = y - (y @ x) * x
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    if z @ (points[lm[30]] - (points[lm[36]] + points[lm[45]]) / 2) < 0:
        z = -z
    return np.array([x, y, z]), eye


def plane_normal(p):
    return np.linalg.svd(p - p.mean(axis=0), full_matrices=False)[2][2]


def depth(q, tree, i):
    near = np.array(tree.query_ball_point(q[i], 0.12), int)
    ring = near[np.linalg.norm(q[near] - q[i], axis=1) > 0.06]
    if len(ring) < 6:
        return np.nan
    a = np.column_stack([np.ones(len(ring)), q[ring, :2]])
    c = np.linalg.lstsq(a, q[ring, 2], rcond=None)[0]
    return q[i, 2] - (c[0] + c[1:] @ q[i, :2])


def concavity(q, tree, i):
    near = tree.query_ball_point(q[i], 0.05)
    if len(near) < 7:
        return np.nan
    p = q[near] - q[i]
    n = plane_normal(p)
    n = n if n[2] > 0 else -n
    e1 = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)[2][0]
    e2 = np.cross(n, e1)
    u, w = p @ e1, p @ e2
    c = np.linalg.lstsq(np.column_stack([np.ones(len(p)), u, w, u * u, u * w, w * w]), p @ n, rcond=None)[0]
    return -(c[3] + c[5])  # lowest = most concave


def detect_point(q, score, radius):
    tree = cKDTree(q)
    near = np.where((np.linalg.norm(q[:, :2], axis=1) < radius) & (np.abs(q[:, 2]) < 0.1))[0]
    s = np.array([score(q, tree, i) for i in near])
    ok = ~np.isnan(s)
    return q[near[ok][np.argmin(s[ok])]] if ok.any() else None


def detect_bridge(q, faces):
    """q relative to the eye's centre, +x toward the nose."""
    centre = q[faces].mean(axis=1)
    box = (centre[:, 0] > -0.2) & (centre[:, 0] < 0.3) & (np.abs(centre[:, 1]) < 0.08) & (np.abs(centre[:, 2]) < 0.15)
    tris, centre = faces[box], centre[box]
    tree = cKDTree(q)
    steep = []
    for t, c in zip(tris, centre):
        near = tree.query_ball_point(c, 0.08)
        n = np.cross(q[t[1]] - q[t[0]], q[t[2]] - q[t[0]])
        steep.append(len(near) >= 6 and abs(plane_normal(q[near]) @ n) < np.cos(np.radians(30)) * np.linalg.norm(n))
    s = centre[np.array(steep, bool)]
    if len(s) < 4:
        return None
    x = np.percentile(s[:, 0], 90)
    end = s[s[:, 0] >= x - 0.03]
    return np.array([x, np.median(end[:, 1]), np.median(end[:, 2])])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2017 + 3000, help="scripts/evaluate.py's scanner-like stream")
    ap.add_argument("--radius", type=float, default=0.05)
    ap.add_argument("--noise", type=float, nargs="+", default=[0.5, 2.0, 4.0])
    data_paths.add_arguments(ap)
    data_paths.add_evaluation_model(ap, options=False)
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    fk = tsm.read_facekit(a.ict)
    lm = fk.landmarks68
    tris = syn.face_triangles(fk)
    fitter = tsm.Fitter(tsm.load_model(a.model))
    rng = np.random.default_rng(a.seed)
    scans = [scanner.scanner_scan(fk, rng, case) for _ in range(a.samples) for case in scanner.CASES.values()]
    errors = {"fit": [], "depth": [], "concavity": [], "bridge": []}
    for s in scans:
        fitted = fitter.fit(s["vertices"], s["faces"], s["indices"], s["landmarks"])["fitted"]
        axes, eye = face_frame(fitted, lm)
        for inner, outer in INNER:
            toward_nose = np.diag([1.0 if inner == 39 else -1.0, 1, 1]) @ axes
            truth = s["truth"][lm[inner]]
            errors["fit"].append(np.linalg.norm(fitted[lm[inner]] - truth) / eye * 100)
            for name, score in (("depth", depth), ("concavity", concavity)):
                q = (s["vertices"] - fitted[lm[inner]]) @ toward_nose.T / eye
                found = detect_point(q, score, a.radius)
                t = (truth - fitted[lm[inner]]) @ toward_nose.T / eye
                errors[name].append(np.nan if found is None else np.linalg.norm(found - t) * 100)
            centre = (fitted[lm[inner]] + fitted[lm[outer]]) / 2
            found = detect_bridge((s["vertices"] - centre) @ toward_nose.T / eye, s["faces"])
            t = (truth - centre) @ toward_nose.T / eye
            errors["bridge"].append(np.nan if found is None else np.linalg.norm(found - t) * 100)
    summary = {"corners": len(errors["fit"])}
    for name, e in errors.items():
        e = np.array(e)
        ok = ~np.isnan(e)
        summary[name] = {"found": int(ok.sum()), "mean_pct": float(e[ok].mean()), "median_pct": float(np.median(e[ok])),
                         "max_pct": float(e[ok].max()),
                         "fit_on_the_same_mean_pct": float(np.array(errors["fit"])[ok].mean())}
    print(json.dumps(summary), flush=True)

    noise_rng = np.random.default_rng(1)
    for noise in [None] + a.noise:
        rows = []
        for s in scans:
            idx, pos = s["indices"], s["landmarks"]
            if noise is not None:
                offset = noise_rng.normal(size=(2, 3))
                offset *= noise / 100 * s["eye"] / np.linalg.norm(offset, axis=1, keepdims=True)
                idx = np.concatenate([idx, [39, 42]])
                pos = np.vstack([pos, s["truth"][lm[[39, 42]]] + offset])
            f = fitter.fit(s["vertices"], s["faces"], idx, pos)["fitted"]
            score = syn.scores(tsm, f, s["truth"], tris, tris, s["eye"])
            held = np.mean([np.linalg.norm(f[lm[k]] - s["truth"][lm[k]]) / s["eye"] * 100 for k in scanner.HELD_OUT])
            rows.append((score["surface_pct"], score["correspondence_pct"], held))
        r = np.mean(rows, axis=0)
        print(json.dumps({"true_inner_corners_given": noise is not None, "offset_pct": noise, "surface_pct": r[0],
                          "per_vertex_pct": r[1], "held_out_pct": r[2]}), flush=True)


if __name__ == "__main__":
    main()
