#!/usr/bin/env python3
"""The doubtful-fit check (fit/assess_fit) on generated faces: N random faces (all 100 identity
modes) x head turns 0, 20, 40, 60° about the up axis (tipped 5°), in mm, each fitted with the five
landmarks the CLI needs (0.5 % click noise), landmark-free (the head's axes given), landmark-free
as a face-only crop (0.9 eye distances round the nose tip) and landmark-free with a one-sided smile
(mouthSmile_L 0.8). Per fit one JSON line: whether it is doubtful and why, the reliability
figures, the largest error of a scored landmark (tests/fit/scanner.py SCORED) and of the mouth's
(51, 57, 62, 66), % of the eye distance; then a summary: the fits flagged, and the largest feature
offsets among the fits not flagged. The model: 10 identity modes, jawOpen and mouthSmile_L (the
tests' small model; built into --out if missing).

    /usr/bin/python3 experiments/reliability_sweep.py [--faces 4] [--out out/reliability_sweep]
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
import scanner  # noqa: E402
import synthetic as syn  # noqa: E402
from evaluate import build  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--faces", type=int, default=4)
    data_paths.add_arguments(ap)
    ap.add_argument("--out", default=str(REPO / "out" / "reliability_sweep"))
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    model = build(str(Path(a.build) / "tsplinemm"), a.ict, out / "small.tsmm", "--identity-modes", "10",
                  "--expressions", "jawOpen,mouthSmile_L")
    fk = tsm.read_facekit(a.ict, identity_modes=100, expressions=["jawOpen", "mouthSmile_L", "eyeBlink_L",
                                                                    "mouthFunnel"])
    fitter = tsm.Fitter(tsm.load_model(str(model)))
    rows = []
    for face in range(a.faces):
        for turn in (0, 20, 40, 60):
            for case in ("five", "free", "crop", "smile"):
                s = syn.turned_face(fk, 1000 * face + turn, turn, crop=0.9 if case == "crop" else None,
                                    expressions={"mouthSmile_L": 0.8} if case == "smile" else None)
                row = {"face": face, "turn": turn, "case": case}
                try:
                    if case == "five":
                        idx, lm = syn.landmark_clicks(fk, s["truth"], np.random.default_rng(face), 0.005,
                                                      scanner.REQUIRED_FIVE)
                        r = fitter.fit(s["vertices"], s["faces"], idx, lm)
                    else:
                        r = fitter.fit(s["vertices"], s["faces"], up=s["up"], forward=s["forward"])
                except ValueError as e:  # refused: not a fit to judge
                    row["refused"] = str(e)
                    print(json.dumps(row), flush=True)
                    continue
                error = {d["index"]: 100 * np.linalg.norm(np.array(d["position"]) -
                                                          s["truth"][fk.landmarks68[d["index"]]]) / s["eye"]
                         for d in r["report"]["landmarks"] if d["index"] in scanner.SCORED}
                row.update(r["report"]["reliability"], worst_landmark_pct=max(error.values()),
                           mouth_pct=max(error[k] for k in (51, 57, 62, 66)))
                rows.append(row)
                print(json.dumps(row), flush=True)
    kept = [r for r in rows if not r["doubtful"]]
    worst = lambda key: max((r[key] for r in kept if key in r), default=None)  # noqa: E731
    print(json.dumps({"fits": len(rows), "doubtful": [f"{r['face']}/{r['turn']}/{r['case']}" for r in rows
                                                     if r["doubtful"]],
                      "not_doubtful_worst_landmark_pct": worst("worst_landmark_pct"),
                      "not_doubtful_nose_tip_offset_pct": worst("nose_tip_offset_pct"),
                      "not_doubtful_lip_line_offset_pct": worst("lip_line_offset_pct")}))


if __name__ == "__main__":
    main()
