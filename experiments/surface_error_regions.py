#!/usr/bin/env python3
"""Where T-splineMM_Ref's surface error on the scanner-like scans lies (docs/evaluation.md): the
scanner-like cases of scripts/evaluate.py (tests/fit/scanner.py), fitted with the five landmarks;
each narrow-face vertex's surface error (both ways, % of the eye distance, as evaluate.py scores
"surface") split by what the scanner saw and by region of ICT-FaceKit's neutral face:

  seen / unseen    the scan's surface passes within 0.5 % of the eye distance of the true vertex
                   (scanner.seen_vertices) or not;
  not fitted       ICT-FaceKit's vertices outside its fitting set (idx_to_fitting_verts: the
                   eyelid and lip insides, the nostrils' walls), which no scan shows;
  forehead, below the mouth, the sides (|x| beyond 4.5 cm), the rest: the fitting set's skin.

Per group: its share of the vertices, its part of the mean (the group's sum over all vertices,
so the parts add up to the surface error) and its own mean.

    /usr/bin/python3 experiments/surface_error_regions.py [--samples 2] [--model out/evaluation/model_id10.tsmm]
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


def regions(facekit):
    """Boolean masks over the narrow face area's vertices, by region of the neutral face (cm)."""
    n = syn.NARROW_VERTICES
    neutral = np.asarray(facekit.neutral)[:n]
    lm = np.asarray(facekit.landmarks68)
    fitted = np.zeros(n, bool)
    fitting = np.asarray(facekit.vertex_sets["idx_to_fitting_verts"])
    fitted[fitting[fitting < n]] = True
    brow = neutral[lm[[19, 24]], 1].mean()
    mouth = neutral[lm[[48, 54]], 1].mean()
    forehead = fitted & (neutral[:, 1] > brow)
    below = fitted & (neutral[:, 1] < mouth - 0.5) & ~forehead
    sides = fitted & (np.abs(neutral[:, 0]) > 4.5) & ~forehead & ~below
    return {"not fitted (eyelid, lip and nostril insides)": ~fitted, "forehead": forehead,
            "below the mouth": below, "the sides": sides,
            "the rest of the skin": fitted & ~forehead & ~below & ~sides}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=2, help="scans per case (at least 1)")
    ap.add_argument("--seed", type=int, default=7)
    data_paths.add_arguments(ap)
    data_paths.add_evaluation_model(ap)
    a = ap.parse_args()
    if a.samples < 1:
        sys.exit("surface_error_regions.py: --samples must be at least 1")
    if not Path(a.model).is_file():
        sys.exit(f"surface_error_regions.py: no model at {a.model} (scripts/evaluate.py builds it)")
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    facekit = tsm.read_facekit(a.ict)
    tris = syn.face_triangles(facekit)
    narrow_tris = tris[(tris < syn.NARROW_VERTICES).all(axis=1)]
    fitter = tsm.Fitter(tsm.load_model(a.model))
    masks = regions(facekit)
    rng = np.random.default_rng(a.seed)
    parts = {"seen": [], "unseen": [], **{name: [] for name in masks}}
    totals = []
    for _ in range(a.samples):
        for case in scanner.CASES.values():
            scan = scanner.scanner_scan(facekit, rng, case)
            seen = scanner.seen_vertices(tsm, scan)
            fit = fitter.fit(scan["vertices"], scan["faces"], scan["indices"], scan["landmarks"],
                             method="tsmm-ref", options=json.loads(a.options))
            fitted, truth = np.asarray(fit["fitted"]), scan["truth"]
            n = syn.NARROW_VERTICES
            to_truth = syn.SurfaceDistance(tsm, truth, tris)(fitted[:n])
            from_truth = syn.SurfaceDistance(tsm, fitted, narrow_tris)(truth[:n])
            error = 0.5 * (to_truth + from_truth) * 100 / scan["eye"]
            totals.append(error.mean())
            for name, mask in {"seen": seen, "unseen": ~seen, **masks}.items():
                parts[name].append((mask.mean(), error[mask].sum() / n, error[mask].mean() if mask.any() else 0))
    print(f"T-splineMM_Ref, five landmarks, {len(totals)} scanner-like scans: surface {np.mean(totals):.3f} % "
          "of the eye distance")
    print("| vertices | share | part of the surface error % | their mean % |")
    print("|---|---|---|---|")
    for name, rows in parts.items():
        share, part, mean = np.mean(rows, axis=0)
        print(f"| {name} | {100 * share:.0f} % | {part:.3f} | {mean:.2f} |")


if __name__ == "__main__":
    main()
