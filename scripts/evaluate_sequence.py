#!/usr/bin/env python3
"""Sequence fitting on generated sequences (docs/sequences.md): one identity of all 100 ICT
modes, frames of changing expressions (in-model ones on smooth curves, one expression the model
lacks on a run of the frames), each re-triangulated and posed, landmarks clicked. The fitting
model is evaluate.py's (10 identity modes, 7 expressions).

Prints JSON: the identity error (the neutral face recovered against the true neutral, % of the
eye distance, scored as evaluate.py scores it) of 3DMM_Glb and T-splineMM_Ref on single frames
and of the sequence; the expression weights' mean absolute error against the truth (per model
expression, single frames and the sequence, with and without the temporal term); and the time
per frame against a single-scan fit.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
sys.path.insert(0, str(REPO / "scripts"))
import synthetic as syn  # noqa: E402
from evaluate import build  # noqa: E402

EXPRESSIONS = "jawOpen,mouthSmile_L,mouthSmile_R,eyeBlink_L,eyeBlink_R,browInnerUp_L,browInnerUp_R"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--sequences", type=int, default=2)
    ap.add_argument("--seed", type=int, default=31)
    ap.add_argument("--smooth", type=float, default=None, help="the temporal weight (default: the binding's)")
    data_paths.add_arguments(ap)
    ap.add_argument("--out", default=str(REPO / "out" / "evaluation"))
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    model_path = build(str(Path(a.build) / "tsplinemm"), a.ict, out / "model_id10.tsmm",
                       "--identity-modes", "10", "--expressions", EXPRESSIONS)
    fitter = tsm.Fitter(tsm.load_model(str(model_path)))
    names = list(fitter.model.expression_names)
    fk = tsm.read_facekit(a.ict)
    tris = syn.face_triangles(fk)
    smooth = {} if a.smooth is None else {"smooth": a.smooth}

    def identity_error(neutral, frame):
        return syn.scores(tsm, neutral, frame["neutral"], tris, tris, frame["eye"])["surface_pct"]

    def weight_error(weights, frame):
        truth = np.array([frame["weights"].get(n, 0.0) for n in names])
        return np.abs(np.asarray(weights) - truth)

    rows = {k: [] for k in ("glb_identity", "ref_identity", "sequence_identity", "ref_weights",
                            "sequence_weights", "unsmoothed_weights", "single_ms", "frame_ms",
                            "frame_ms_jobs1")}
    warm = syn.sequence(fk, 0, frames=1)[0]  # the first fit of a model pays the separation's set-up
    fitter.fit(warm["vertices"], warm["faces"], warm["landmark_indices"], warm["landmark_positions"])
    for s in range(a.sequences):
        frames = syn.sequence(fk, a.seed + s, frames=a.frames,
                              expressions=("jawOpen", "mouthSmile_L", "eyeBlink_R", "browInnerUp_R"),
                              held_out=("mouthFunnel",))
        for f in frames:
            r = fitter.fit(f["vertices"], f["faces"], f["landmark_indices"], f["landmark_positions"],
                           method="3dmm-global")
            rows["glb_identity"].append(identity_error(r["neutral"], f))
        for f in frames:  # every frame fitted alone, timed
            t0 = time.time()
            fitter.fit(f["vertices"], f["faces"], f["landmark_indices"], f["landmark_positions"])
            rows["single_ms"].append(1000 * (time.time() - t0))
        t0 = time.time()
        seq = fitter.fit_sequence(frames, **smooth)  # one frame per core at a time
        rows["frame_ms"].append(1000 * (time.time() - t0) / len(frames))
        t0 = time.time()
        fitter.fit_sequence(frames, jobs=1, **smooth)  # one frame at a time, on every core
        rows["frame_ms_jobs1"].append(1000 * (time.time() - t0) / len(frames))
        flat = fitter.fit_sequence(frames, smooth=0.0)
        for f, r, u in zip(frames, seq["frames"], flat["frames"]):
            rows["ref_identity"].append(identity_error(r["own_neutral"], f))
            rows["sequence_identity"].append(identity_error(r["neutral"], f))
            rows["ref_weights"].append(weight_error(r["own_expression_weights"], f))
            rows["sequence_weights"].append(weight_error(r["expression_weights"], f))
            rows["unsmoothed_weights"].append(weight_error(u["expression_weights"], f))
    mean = {k: float(np.mean(v)) for k, v in rows.items()}
    per_expression = {k: dict(zip(names, np.mean(rows[k], axis=0).round(4).tolist()))
                      for k in ("ref_weights", "sequence_weights", "unsmoothed_weights")}
    result = {
        "frames": a.frames, "sequences": a.sequences, "seed": a.seed,
        "identity_pct": {"3dmm-global single frame": mean["glb_identity"],
                         "tsmm-ref single frame": mean["ref_identity"],
                         "sequence": mean["sequence_identity"]},
        "sequence_over_glb": mean["sequence_identity"] / mean["glb_identity"],
        "weights_mae": {"tsmm-ref single frame": mean["ref_weights"],
                        "sequence": mean["sequence_weights"],
                        "sequence, smooth 0": mean["unsmoothed_weights"]},
        "weights_mae_per_expression": per_expression,
        "ms": {"single-scan fit (mean over the frames)": mean["single_ms"], "sequence per frame": mean["frame_ms"],
               "sequence per frame, jobs 1": mean["frame_ms_jobs1"]},
    }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
