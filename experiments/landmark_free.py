#!/usr/bin/env python3
"""Landmark-free fits of expression scans generated from ICT-FaceKit: random identity (all 100
modes) and expressions (the jaw open on half of them), re-triangulated, in mm and a random pose,
fitted by `tsmm-ref` without landmarks, with and without the jaw-opening and smile start
(jaw_start.h).
Errors in % of the outer-eye-corner distance over the narrow face area: surface (both ways),
per-vertex correspondence, and correspondence around the mouth (within 30 % of the eye distance
of a mouth landmark). With --lip-holes N, also N closed-mouth faces with a hole of 15, 25 and 35 %
of the eye distance cut between the lips (as scanners leave there), which must keep the jaw
closed: the jaw opening chosen and how much better than the mean face it scored. With --crops N,
also the automatic alignment alone (auto_initial_alignment, ICT's generic neutral face area as the
model) on N face-area-only scans of other people (seeds 0..N-1 of synthetic.face_area_scan: random
identity, two random expressions, mm, random pose), with and without the start centred on a scan
about one face wide: how many started more than 10 mm (median over the face) off. Prints JSON.

    /usr/bin/python3 experiments/landmark_free.py [--samples 8] [--lip-holes 6] [--crops 120] [--seed 0] [--model out/model.tsmm]
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
import synthetic as syn  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    data_paths.add_arguments(ap)
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--lip-holes", type=int, default=0)
    ap.add_argument("--crops", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    if min(a.samples, a.lip_holes, a.crops) < 0:
        ap.error("--samples, --lip-holes and --crops must be >= 0")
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
        near = np.linalg.norm(truth[:syn.NARROW_VERTICES, None] - truth[fk.landmarks68[tsm.ibug.OUTER_LIP_FIRST:]][None], axis=2)
        mouth = near.min(axis=1) < 0.3 * eye
        scan = {"expressions": expressions}
        for key, on in (("jaw_start", 1), ("mean_face_start", 0)):
            r = fitter.fit(syn.apply(pose, verts), faces, method="tsmm-ref", options={"jaw_start": bool(on)})
            s = syn.scores(tsm, r["fitted"], truth, tris, tris, eye)
            error = np.linalg.norm(r["fitted"][:syn.NARROW_VERTICES] - truth[:syn.NARROW_VERTICES], axis=1) / eye * 100
            s["mouth_correspondence_pct"] = float(error[mouth].mean())
            s["jaw_open"] = r["report"]["auto_alignment"].get("jaw_open")
            s["smile"] = r["report"]["auto_alignment"].get("smile")
            rows[key].append(s)
            scan[key] = s
        scans.append(scan)
    holes = []
    for _ in range(a.lip_holes):
        expressions = {str(n): float(rng.uniform(0.3, 0.9)) for n in rng.choice(others, 1)}
        posed, _ = syn.draw_face(fk, rng, expressions=expressions)
        verts, faces = syn.subdivide(posed, tris, rng)
        pose = syn.random_pose(rng, units=10.0)
        scan, truth = syn.apply(pose, verts), syn.apply(pose, posed)
        for radius in (0.15, 0.25, 0.35):
            hole = {"expressions": expressions, "radius": radius}
            try:
                r = fitter.fit(*syn.cut_lip_hole(fk, scan, faces, truth, radius), method="tsmm-su",
                               options={"subspace_rounds": 1})
            except ValueError as e:  # the landmark-free start can fail on a large hole
                hole["error"] = str(e)
                holes.append(hole)
                continue
            scores = r["report"]["auto_alignment"]["jaw_scores"]
            hole.update(jaw_open=r["report"]["auto_alignment"]["jaw_open"],
                        smile=r["report"]["auto_alignment"]["smile"],
                        best_gain_pct=100 * (1 - min(scores) / scores[0]))
            holes.append(hole)
    crops = {}
    if a.crops:
        crop_kit = tsm.read_facekit(a.ict, identity_modes=100, expressions=syn.FACE_AREA_EXPRESSIONS)
        generic = np.asarray(tsm.read_mesh(str(Path(a.ict) / "generic_neutral_mesh.obj")).vertices)
        generic = generic[:syn.FACE_VERTICES]
        for name, ratio in (("centred_start", tsm.AutoAlignOptions().face_crop_extent_ratio),
                            ("depth_map_search_only", 0.0)):
            options = tsm.AutoAlignOptions()
            options.face_crop_extent_ratio = ratio
            errors = []
            for seed in range(a.crops):
                scan, _, truth = syn.face_area_scan(crop_kit, seed)
                found, _ = tsm.auto_initial_alignment(generic, scan, options=options)
                errors.append(float(np.median(np.linalg.norm(found.apply(generic) - truth, axis=1))))
            crops[name] = {"off_by_more_than_10mm": int(sum(e > 10 for e in errors)),
                           "median_error_mm": float(np.median(errors)),
                           "worst_error_mm": float(max(errors)),
                           "seeds_off": [i for i, e in enumerate(errors) if e > 10]}
    summary = {k: {m: float(np.mean([s[m] for s in v])) for m in ("surface_pct", "correspondence_pct",
                                                                     "mouth_correspondence_pct")}
               for k, v in rows.items() if v}
    fitted = [h for h in holes if "error" not in h]
    opened = sum(h["jaw_open"] > 0 for h in fitted)
    smiling = sum(h["smile"] > 0 for h in fitted)
    print(json.dumps({"samples": a.samples, "seed": a.seed, "mean": summary,
                      "lip_holes_opened": f"{opened} of {len(fitted)} ({len(holes) - len(fitted)} failed)",
                      "lip_holes_smiling": f"{smiling} of {len(fitted)}",
                      "lip_holes_best_gain_pct": max((h["best_gain_pct"] for h in fitted), default=None),
                      "face_area_crops": crops, "scans": scans, "lip_holes": holes}, indent=1))


if __name__ == "__main__":
    main()
