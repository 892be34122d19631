#!/usr/bin/env python3
"""What holding the model's nose interior back until Algorithm 2 (targets.interior_in_details_only,
docs/method.md) costs on scans that do show the nasal passage's walls: the generated neutral scans
of Table 2 (the template's own surface re-triangulated, walls included), fitted by T-splineMM_Ref
with the five landmarks, with the interior held back (the default) and matched from the start.
Scored over the narrow face area and over it without the interior's vertices (% of the eye
distance): surface distance both ways and per-vertex correspondence.

    /usr/bin/python3 experiments/nose_interior.py [--samples 12] [--seed 1] [--model out/evaluation/model_id10.tsmm]

Prints JSON.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    data_paths.add_arguments(ap)
    data_paths.add_evaluation_model(ap, options=False)
    ap.add_argument("--samples", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm
    import synthetic as syn

    model = tsm.load_model(a.model)
    interior = np.asarray(model.interior_vertices)
    if len(interior) == 0:
        sys.exit(f"{a.model} marks no nose interior: build it again with tsplinemm build-model")
    outside = np.ones(syn.NARROW_VERTICES, bool)
    outside[interior[interior < syn.NARROW_VERTICES]] = False
    fk = tsm.read_facekit(a.ict)
    tris = syn.face_triangles(fk)
    fitter = tsm.Fitter(model)
    rng = np.random.default_rng(a.seed)
    scores = {"held back": [], "matched from the start": []}
    for _ in range(a.samples):
        scan = syn.neutral_scan(fk, tris, rng)
        truth, eye = scan["truth"], scan["eye"]
        for name, held_back in (("held back", True), ("matched from the start", False)):
            fit = fitter.fit(scan["vertices"], scan["faces"], scan["indices"], scan["landmarks"], method="tsmm-ref",
                             identity_only=True, options={"targets": {"interior_in_details_only": held_back}})
            every = syn.scores(tsm, fit["fitted"], truth, tris, tris, eye)
            rest = syn.scores(tsm, fit["fitted"], truth, tris, tris, eye, mask=outside)
            scores[name].append([every["surface_pct"], rest["surface_pct"], every["correspondence_pct"],
                                 rest["correspondence_pct"]])
    keys = ["surface_pct", "surface_outside_interior_pct", "correspondence_pct",
            "correspondence_outside_interior_pct"]
    out = {"samples": a.samples, "seed": a.seed, "interior_vertices": int(len(interior))}
    for name, rows in scores.items():
        out[name] = {k: round(float(v), 4) for k, v in zip(keys, np.mean(rows, axis=0))}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
