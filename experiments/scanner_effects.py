#!/usr/bin/env python3
"""What moves the features on scanner-like scans (docs/evaluation.md): the frontal scanner-like
case of tests/fit/scanner.py with one scanner effect at a time taken away, fitted by
T-splineMM_Ref with the five landmarks; surface, per-vertex and held-out landmark errors (% of the
eye distance), and the inner eye corners' mean offset in the head's frame.

    /usr/bin/python3 experiments/scanner_effects.py [--samples 4] [--model out/evaluation/model_id10.tsmm]
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
sys.path.insert(0, str(REPO / "scripts"))
import evaluate as ev  # noqa: E402

BASE = dict(ev.scanner.CASES["hair+shoulders, eyes open, frontal, mm"], hair=False, shoulders=False)
VARIANTS = {
    "frontal scanner-like scan, eyes open": {},
    "without the eyeballs (eye openings empty)": {"eyeballs": False},
    "eyes closed": {"blink": 1.0},
    "without projector shadows": {"projector": False},
    "without noise": {"noise": 0.0},
    "square pixels": {"aspect": 1.0},
    "pixels 3.5 % of the eye distance": {"pixel": 0.035},
    "turned 30-40°": {"turn": (30, 40)},
}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--seed", type=int, default=29)
    data_paths.add_arguments(ap)
    data_paths.add_evaluation_model(ap)
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    fk = tsm.read_facekit(a.ict)
    tris = ev.syn.face_triangles(fk)
    fitter = tsm.Fitter(tsm.load_model(a.model))
    print("| scans | surface % | per vertex % | held-out % | 39 / 42 % | 39 offset x, y, z | 42 offset x, y, z |")
    print("|---|---|---|---|---|---|---|")
    for name, change in VARIANTS.items():
        rows = []
        for sample in range(a.samples):  # the same identities and poses for every variant
            scan = ev.scanner.scanner_scan(fk, np.random.default_rng(a.seed + sample), {**BASE, **change})
            r = fitter.fit(scan["vertices"], scan["faces"], scan["indices"], scan["landmarks"], method="tsmm-ref",
                           options=json.loads(a.options))
            s = ev.syn.scores(tsm, r["fitted"], scan["truth"], tris, tris, scan["eye"])
            e = ev.landmark_errors(fk, r["fitted"], scan["truth"], scan["eye"])
            o = ev.landmark_shifts(fk, r["fitted"], scan["truth"], scan["eye"], scan["head_frame"])
            rows.append((s["surface_pct"], s["correspondence_pct"], np.mean([e[k] for k in ev.scanner.HELD_OUT]),
                         e[39], e[42], *o[39], *o[42]))
        m = np.mean(rows, axis=0)
        print(f"| {name} | {m[0]:.3f} | {m[1]:.2f} | {m[2]:.2f} | {m[3]:.2f} / {m[4]:.2f} | "
              f"{m[5]:+.1f}, {m[6]:+.1f}, {m[7]:+.1f} | {m[8]:+.1f}, {m[9]:+.1f}, {m[10]:+.1f} |")


if __name__ == "__main__":
    main()
