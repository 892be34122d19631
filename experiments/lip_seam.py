#!/usr/bin/env python3
"""The lip seam on scans made like a single view's (docs/method.md, `targets.lip_seam_bridge_edge`):
the scanner-like cases of scripts/evaluate.py (tests/fit/scanner.py), whose triangles span the
lips' parting, fitted with the five landmarks with the seam's bridged pairs dropped in Algorithm 1's
later rounds (the default) and kept (`lip_seam_bridge_edge` 0). Over the model's lip seam
(Model.lip_seam_vertices): the mean distance to the true vertices and the mean offset along the
head's forward axis (% of the eye distance), and the share of the seam's triangles turned over
against the truth's; over the narrow face, the mean per-vertex error.

    /usr/bin/python3 experiments/lip_seam.py [--samples 2] [--model out/model.tsmm]

The default model (all modes and expressions): the mouth's expressions are what the bridge's pairs
pull forward. Prints JSON.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
import scanner  # noqa: E402
import synthetic as syn  # noqa: E402

KEPT = {"targets": {"lip_seam_bridge_edge": 0}}


def triangle_normals(v, triangles):
    return np.cross(v[triangles[:, 1]] - v[triangles[:, 0]], v[triangles[:, 2]] - v[triangles[:, 0]])


def figures(fit, scan, seam, seam_triangles):
    fitted, truth = np.asarray(fit["fitted"]), scan["truth"]
    offset = fitted - truth
    rotation = scan["head_frame"][:3, :3] / np.cbrt(np.linalg.det(scan["head_frame"][:3, :3]))
    error = np.linalg.norm(offset, axis=1) / scan["eye"] * 100
    turned = np.sum(triangle_normals(fitted, seam_triangles) * triangle_normals(truth, seam_triangles), axis=1) < 0
    return {"seam_error_pct": float(error[seam].mean()),
            "seam_forward_pct": float((offset[seam] @ rotation.T)[:, 2].mean() / scan["eye"] * 100),
            "seam_folded": float(turned.mean()),
            "per_vertex_pct": float(error[:syn.NARROW_VERTICES].mean())}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=2, help="scans per case (at least 1)")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    data_paths.add_arguments(ap)
    a = ap.parse_args()
    if a.samples < 1:
        sys.exit("lip_seam.py: --samples must be at least 1")
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    try:
        facekit = tsm.read_facekit(a.ict)
        model = tsm.load_model(a.model)
    except ValueError as e:
        sys.exit(f"lip_seam.py: {e}")
    seam = np.asarray(model.lip_seam_vertices)
    if len(seam) == 0:
        sys.exit(f"lip_seam.py: {a.model} has no lip seam (build it with this build's build-model)")
    fitter = tsm.Fitter(model)
    triangles = syn.face_triangles(facekit)
    on_seam = np.zeros(len(np.asarray(facekit.neutral)), bool)
    on_seam[seam] = True
    seam_triangles = triangles[on_seam[triangles].all(axis=1)]
    rng = np.random.default_rng(a.seed)
    runs = {"dropped": [], "kept": []}
    for _ in range(a.samples):
        for case in scanner.CASES.values():
            scan = scanner.scanner_scan(facekit, rng, case)
            for name, options in (("dropped", {}), ("kept", KEPT)):
                fit = fitter.fit(scan["vertices"], scan["faces"], scan["indices"], scan["landmarks"],
                                 options=options)
                runs[name].append(figures(fit, scan, seam, seam_triangles))
    out = {"scans": len(runs["kept"]), "seam_vertices": int(len(seam))}
    for name, rows in runs.items():
        out[name] = {key: round(float(np.mean([r[key] for r in rows])), 4) for key in rows[0]}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
