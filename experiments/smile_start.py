#!/usr/bin/env python3
"""The landmark-free start's smiles (fit/jaw_start) on generated faces: N random faces (all 100
identity modes) x head turns 0, 20, 40, 60° about the up axis (tipped 5°), in mm, fitted by
T-splineMM_Ref without landmarks (the head's axes given), neutral and with one-sided and
two-sided smiles. Per scan set: the worse mouth corner's error (iBUG 48 / 54, % of the eye
distance; mean and worst of the fits), the scored landmarks' mean (tests/fit/scanner.py SCORED),
how many fits started from a smile, and the start's median time.

    /usr/bin/python3 experiments/smile_start.py [--model out/model.tsmm] [--faces 4]
        [--first-face 4] [--options '{"jaw": {"smile_weights": []}}']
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

SCANS = {"neutral": {}, "mouthSmile_L 0.8": {"mouthSmile_L": 0.8}, "mouthSmile_R 0.6": {"mouthSmile_R": 0.6},
         "both smiles 0.7": {"mouthSmile_L": 0.7, "mouthSmile_R": 0.7}}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    ap.add_argument("--faces", type=int, default=4)
    ap.add_argument("--first-face", type=int, default=4, help="the first face's number (its seed is 1000 x it + the turn)")
    ap.add_argument("--options", default="{}", help="fit options as JSON")
    data_paths.add_arguments(ap)
    a = ap.parse_args()
    if a.faces < 1 or a.first_face < 0:
        sys.exit("smile_start.py: --faces must be at least 1 and --first-face at least 0")
    try:
        options = json.loads(a.options)
    except json.JSONDecodeError as e:
        sys.exit(f"smile_start.py: --options is not JSON: {e}")
    if not Path(a.model).exists():
        sys.exit(f"smile_start.py: model file not found: {a.model} (bash scripts/setup.sh builds it)")
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    fk = tsm.read_facekit(a.ict, identity_modes=100, expressions=["mouthSmile_L", "mouthSmile_R"])
    fitter = tsm.Fitter(tsm.load_model(a.model))
    summary = {}
    for label, expressions in SCANS.items():
        corners, scored, smiles, times = [], [], 0, []
        for face in range(a.first_face, a.first_face + a.faces):
            for turn in (0, 20, 40, 60):
                s = syn.turned_face(fk, 1000 * face + turn, turn, expressions=expressions or None)
                r = fitter.fit(s["vertices"], s["faces"], up=s["up"], forward=s["forward"], options=options)
                error = {d["index"]: 100 * np.linalg.norm(np.array(d["position"]) -
                                                          s["truth"][fk.landmarks68[d["index"]]]) / s["eye"]
                         for d in r["report"]["landmarks"]}
                corners.append(max(error[48], error[54]))
                scored.append(np.mean([error[k] for k in scanner.SCORED]))
                start = r["report"]["auto_alignment"]
                smiles += start.get("smile", 0) > 0
                times.append(r["report"]["stages"].get("jaw_start_ms", 0))
        summary[label] = {"corner_mean_pct": round(float(np.mean(corners)), 2),
                          "corner_worst_pct": round(float(np.max(corners)), 2),
                          "scored_mean_pct": round(float(np.mean(scored)), 2),
                          "smile_starts": f"{smiles}/{len(corners)}",
                          "start_median_ms": round(float(np.median(times)), 1)}
        print(json.dumps({label: summary[label]}), flush=True)


if __name__ == "__main__":
    main()
