#!/usr/bin/env python3
"""Reproduces the paper's evaluation protocol (Sec. 4) on scans generated from ICT-FaceKit.

Table 2 analog: neutral faces from all 100 identity modes, fitted with a model built from 10.
Table 3 analog: random identity + expressions; the model has only part of the expressions.
Kinect analog: front-view depth-camera-like point clouds (visible side, noise, holes).
Expression-free: neutral faces fitted with the expressions on (the usual scan, the default
fit): the neutral the fit returns against the true one (its own random stream, so the other
tables do not move with it).
Scanner-like: single-view scans made like a structured-light scanner's (tests/fit/scanner.py:
2.5-D Delaunay meshes bridging the concavities, anisotropic and uneven sampling, noise, holes,
neck, hair and shoulders or a face-only crop, head turns beyond 30°, eyes open and closed, mm /
cm / m), fitted with the five landmarks the CLI needs (0.5 % click noise) and landmark-free (the
head's axes given); scored on the surface, per vertex and per landmark (its own random stream).
Errors are % of the outer-eye-corner distance over the narrow face area (vertices 0..6705).

    /usr/bin/python3 scripts/evaluate.py [--samples N] [--out out/evaluation]
"""
import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
import scanner  # noqa: E402
import synthetic as syn  # noqa: E402

METHODS = ["3dmm-global", "3dmm-segments", "tsmm-su", "tsmm-ref"]
PAPER = {  # the paper's Table 2 (mean error) and Table 3 (Ex, Id)
    "table2": {"3dmm-global": 8.68, "3dmm-segments": 6.16, "tsmm-su": 4.99, "tsmm-ref": 1.21},
    "table3_ex": {"3dmm-global": 12.64, "tsmm-ref": 0.84},
    "table3_id": {"3dmm-global": 10.69, "tsmm-ref": 8.50},
}


def build(cli, ict, out, *args):
    if not out.exists():
        subprocess.run([cli, "build-model", "--ict", str(ict), "--out", str(out), *args], check=True,
                       capture_output=True)
    return out


def landmark_errors(fk, fitted, truth, eye):
    """Distance of each scored fitted landmark (scanner.SCORED) to the true one, % of the eye distance."""
    rows = fk.landmarks68[list(scanner.SCORED)]
    return {int(k): float(e) for k, e in
            zip(scanner.SCORED, np.linalg.norm(fitted[rows] - truth[rows], axis=1) / eye * 100)}


def landmark_shifts(fk, fitted, truth, eye, head_frame):
    """Each scored fitted landmark's offset from the true one in the head's frame (x toward the
    subject's left, y up, z forward), % of the eye distance: where the landmarks slide."""
    rows = fk.landmarks68[list(scanner.SCORED)]
    rot = head_frame[:3, :3] / np.cbrt(np.linalg.det(head_frame[:3, :3]))
    shift = (fitted[rows] - truth[rows]) @ rot.T / eye * 100
    return {int(k): [float(c) for c in v] for k, v in zip(scanner.SCORED, shift)}


COVERED = "tsmm-ref, the inner landmarks it covers given"


def scanner_scans(tsm, fitter, fk, tris, samples, seed):
    """Scanner-like scans, each case of scanner.CASES once per sample: every method with the five
    landmarks, and T-splineMM_Ref landmark-free and with every inner landmark the scan covers
    (scanner.covered_clicks). Returns the tables (markdown) and the figures."""
    rng = np.random.default_rng(seed)
    clicks_rng = np.random.default_rng(seed + 1)  # its own stream: the scans stay as they are
    runs = {m: [] for m in METHODS + ["tsmm-ref, landmark-free", COVERED]}
    for _ in range(samples):
        for case_name, case in scanner.CASES.items():
            scan = scanner.scanner_scan(fk, rng, case)
            surface = scanner.scan_surface(tsm, scan)
            seen = scanner.seen_vertices(tsm, scan, surface)
            for m in runs:
                free = m.endswith("landmark-free")
                row = {"case": case_name, "turn_deg": scan["turn"], "scan_vertices": len(scan["vertices"])}
                try:
                    if free:
                        r = fitter.fit(scan["vertices"], scan["faces"], None, None, method="tsmm-ref",
                                       up=scan["up"], forward=scan["forward"])
                    elif m == COVERED:
                        r = fitter.fit(scan["vertices"], scan["faces"],
                                       *scanner.covered_clicks(tsm, fk, scan, clicks_rng, surface=surface),
                                       method="tsmm-ref")
                    else:
                        r = fitter.fit(scan["vertices"], scan["faces"], scan["indices"], scan["landmarks"],
                                       method=m)
                except ValueError as e:  # refused: counted, not scored
                    row["refused"] = str(e)
                    runs[m].append(row)
                    continue
                row.update(syn.scores(tsm, r["fitted"], scan["truth"], tris, tris, scan["eye"]))
                where_seen = syn.scores(tsm, r["fitted"], scan["truth"], tris, tris, scan["eye"], mask=seen)
                row.update(seen_share=float(seen.mean()), surface_seen_pct=where_seen["surface_pct"],
                           correspondence_seen_pct=where_seen["correspondence_pct"])
                row["landmarks_pct"] = landmark_errors(fk, r["fitted"], scan["truth"], scan["eye"])
                rel = r["report"]["reliability"]
                row["doubtful"] = bool(rel["doubtful"])
                # What the report's check saw (docs/reliability.md quotes their ranges).
                row["reliability"] = {k: rel[k] for k in ("score", "nose_tip_offset_pct", "lip_line_offset_pct")
                                      if rel.get(k) is not None}
                row["landmark_shifts_pct"] = landmark_shifts(fk, r["fitted"], scan["truth"], scan["eye"],
                                                             scan["head_frame"])
                runs[m].append(row)

    def scored(rows):
        return [r for r in rows if "refused" not in r]

    def held_out(row):
        return float(np.mean([row["landmarks_pct"][k] for k in scanner.HELD_OUT]))

    lines = ["Scanner-like scans (tests/fit/scanner.py; % of the eye distance; held-out = mean of iBUG "
             "39, 42, 51, 57; worst = the largest scored landmark error of any scan; offsets in the head's "
             "frame, x to the subject's left, y up, z forward):", "",
             "| method | surface % | per-vertex correspondence % | surface where seen % | per vertex where seen % | "
             "held-out landmarks % | worst landmark % | refused |", "|---|---|---|---|---|---|---|---|"]
    def figures_of(rows):
        ok = scored(rows)
        mean = lambda values: float(np.mean(values)) if ok else None  # noqa: E731
        return {"surface_pct": mean([r["surface_pct"] for r in ok]),
                "correspondence_pct": mean([r["correspondence_pct"] for r in ok]),
                "surface_seen_pct": mean([r["surface_seen_pct"] for r in ok]),
                "correspondence_seen_pct": mean([r["correspondence_seen_pct"] for r in ok]),
                "seen_share": mean([r["seen_share"] for r in ok]),
                "held_out_pct": mean([held_out(r) for r in ok]),
                "worst_landmark_pct": float(max(max(r["landmarks_pct"].values()) for r in ok)) if ok else None,
                "refused": len(rows) - len(ok), "scans": len(rows)}

    summary = {}
    for m, rows in runs.items():
        ok = scored(rows)
        summary[m] = figures_of(rows)
        s = summary[m]
        if ok:
            lines.append(f"| {m} | {s['surface_pct']:.3f} | {s['correspondence_pct']:.2f} | "
                         f"{s['surface_seen_pct']:.3f} | {s['correspondence_seen_pct']:.2f} | {s['held_out_pct']:.2f}"
                         f"{' (mostly given)' if m == COVERED else ''} | "
                         f"{s['worst_landmark_pct']:.1f} | {s['refused']}/{s['scans']} |")
        else:
            lines.append(f"| {m} | | | | | | | {s['refused']}/{s['scans']} |")
    # Per case, T-splineMM_Ref with five landmarks and landmark-free.
    lines += ["", "| case (T-splineMM_Ref) | surface % | per vertex % | held-out % | worst % | landmark-free: "
              "surface % | per vertex % | held-out % | worst % |", "|---|---|---|---|---|---|---|---|---|"]
    per_case = {}
    for case_name in scanner.CASES:
        cells = []
        for m in ("tsmm-ref", "tsmm-ref, landmark-free"):
            figures = figures_of([r for r in runs[m] if r["case"] == case_name])
            ok, refused = figures["refused"] < figures["scans"], figures["refused"]
            per_case[f"{m}: {case_name}"] = figures
            cells += ([f"{figures['surface_pct']:.3f}", f"{figures['correspondence_pct']:.2f}",
                       f"{figures['held_out_pct']:.2f}", f"{figures['worst_landmark_pct']:.1f}"] if ok else ["", "", "", ""])
            if refused:
                cells[-1] += f" ({refused} refused)"
        lines.append(f"| {case_name} | " + " | ".join(cells) + " |")
    # The report's doubtful flag (fit/assess_fit) against the issue's bar: a fit with a scored
    # landmark beyond 15 % of the eye distance must be flagged.
    fits = [r for m in ("tsmm-ref", "tsmm-ref, landmark-free") for r in scored(runs[m])]
    bad = [r for r in fits if max(r["landmarks_pct"].values()) > 15]
    flagged = lambda rows: sum(r["doubtful"] for r in rows)  # noqa: E731
    lines += ["", f"Doubtful (T-splineMM_Ref, five given and landmark-free): {flagged(fits)} of {len(fits)} fits; "
              f"of the {len(bad)} with a landmark beyond 15 %, {flagged(bad)} flagged; of the others, "
              f"{flagged(fits) - flagged(bad)} of {len(fits) - len(bad)}."]
    # The issue's landmark bars split as it splits them: the detailed scans' held-out mean, and on
    # the low-resolution crop no landmark beyond 15 % unless the fit is flagged.
    detailed = [c for c, case in scanner.CASES.items() if not case["crop"]]
    crops = [c for c in scanner.CASES if c not in detailed]
    by_cases = {}
    for m in ("tsmm-ref", "tsmm-ref, landmark-free"):
        rows = scored(runs[m])
        crop_rows = [r for r in rows if r["case"] in crops]
        by_cases[m] = {
            "detailed_held_out_pct": float(np.mean([held_out(r) for r in rows if r["case"] in detailed])),
            "crop_worst_landmark_pct": float(max((max(r["landmarks_pct"].values()) for r in crop_rows),
                                                 default=float("nan"))),
            "crop_unflagged_beyond_15": sum(max(r["landmarks_pct"].values()) > 15 and not r["doubtful"]
                                            for r in crop_rows)}
    lines += ["", "| T-splineMM_Ref | held-out %, the detailed cases (all but the crop) | crop: worst landmark % | "
              "crop: fits with a landmark beyond 15 % not flagged |", "|---|---|---|---|"]
    for m, f in by_cases.items():
        lines.append(f"| {'five given' if m == 'tsmm-ref' else 'landmark-free'} | {f['detailed_held_out_pct']:.2f} | "
                     f"{f['crop_worst_landmark_pct']:.1f} | {f['crop_unflagged_beyond_15']} |")
    # Where the scanner saw the face (SEEN_WITHIN_PCT) against all of it.
    lines += ["", "| case (T-splineMM_Ref) | narrow area seen | five given: surface where seen % | per vertex where "
              "seen % | landmark-free: surface where seen % | per vertex where seen % |", "|---|---|---|---|---|---|"]
    for case_name in scanner.CASES:
        cells = []
        for m in ("tsmm-ref", "tsmm-ref, landmark-free"):
            f = per_case[f"{m}: {case_name}"]
            cells += ([f"{f['surface_seen_pct']:.3f}", f"{f['correspondence_seen_pct']:.2f}"]
                      if f["refused"] < f["scans"] else ["", ""])
        share = per_case[f"tsmm-ref: {case_name}"]["seen_share"]
        lines.append(f"| {case_name} | {'' if share is None else f'{100 * share:.0f} %'} | " + " | ".join(cells) + " |")
    # Per landmark, T-splineMM_Ref, mean over the scans (given ones marked).
    lines += ["", "| iBUG landmark (T-splineMM_Ref) | five given: mean % | max % | mean offset x, y, z % | "
              "landmark-free: mean % | max % | mean offset x, y, z % |", "|---|---|---|---|---|---|---|"]
    per_landmark = {}
    for k in scanner.SCORED:
        cells = []
        for m in ("tsmm-ref", "tsmm-ref, landmark-free"):
            e = [r["landmarks_pct"][k] for r in scored(runs[m])]
            if not e:  # every scan refused
                cells += ["", "", ""]
                continue
            shift = np.mean([r["landmark_shifts_pct"][k] for r in scored(runs[m])], axis=0)
            per_landmark.setdefault(m, {})[k] = {"mean_pct": float(np.mean(e)), "max_pct": float(np.max(e)),
                                                 "mean_offset_pct": [float(c) for c in shift]}
            cells += [f"{np.mean(e):.2f}", f"{np.max(e):.2f}", ", ".join(f"{c:+.1f}" for c in shift)]
        given = " (given)" if k in scanner.REQUIRED_FIVE else ""
        lines.append(f"| {k}{given} | " + " | ".join(cells) + " |")
    return "\n".join(lines), {"summary": summary, "per_case": per_case, "per_landmark": per_landmark,
                              "by_cases": by_cases, "scans": runs}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=5)
    data_paths.add_arguments(ap)
    ap.add_argument("--out", default=str(REPO / "out" / "evaluation"))
    ap.add_argument("--seed", type=int, default=2017)
    ap.add_argument("--options", default="{}",
                    help='JSON fit options for every fit, by name (FitOptions; `tsplinemm fit-options` '
                         'lists them), e.g. \'{"separation": {"nonnegative_expressions": false}}\'')
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cli = str(Path(a.build) / "tsplinemm")
    model_id = build(cli, a.ict, out / "model_id10.tsmm", "--identity-modes", "10", "--expressions",
                     "jawOpen,mouthSmile_L,mouthSmile_R,eyeBlink_L,eyeBlink_R,browInnerUp_L,browInnerUp_R")
    held_out = ["mouthFunnel", "cheekPuff_L", "mouthPucker", "browDown_R"]
    fk = tsm.read_facekit(a.ict)
    tris = syn.face_triangles(fk)
    options = tsm.FitOptions.from_dict(json.loads(a.options))
    model_fitter = tsm.Fitter(tsm.load_model(str(model_id)))

    class TunedFitter:  # every fit with the given options
        model = model_fitter.model

        @staticmethod
        def fit(*args, **kwargs):
            return model_fitter.fit(*args, options=options, **kwargs)

    fitter = TunedFitter()
    model = fitter.model
    rng = np.random.default_rng(a.seed)
    rng_neutral = np.random.default_rng(a.seed + 1000)
    rng_half = np.random.default_rng(a.seed + 2000)
    in_model = ["jawOpen", "mouthSmile_L", "mouthSmile_R", "eyeBlink_L", "browInnerUp_R"]

    results = {"table2": {m: [] for m in METHODS}, "table3": {m: [] for m in METHODS},
               "kinect": {m: [] for m in METHODS}, "seconds": {m: [] for m in METHODS},
               "neutral": {m: [] for m in METHODS}, "half": {m: [] for m in METHODS}}
    heat = {m: np.zeros(syn.FACE_VERTICES) for m in METHODS}
    held_out_floor = []
    for sample in range(a.samples):
        # Table 2: neutral.
        scan = syn.neutral_scan(fk, tris, rng)
        truth, eye = scan["truth"], scan["eye"]
        for m in METHODS:
            t0 = time.time()
            r = fitter.fit(scan["vertices"], scan["faces"], scan["indices"], scan["landmarks"], method=m,
                           identity_only=True)
            results["seconds"][m].append(time.time() - t0)
            s = syn.scores(tsm, r["fitted"], truth, tris, tris, eye)
            results["table2"][m].append(s)
            heat[m] += syn.SurfaceDistance(tsm, truth, tris)(r["fitted"]) / eye * 100 / a.samples
        # Table 3: expressions, half of them outside the model.
        expr = {n: float(rng.uniform(0.3, 0.8)) for n in rng.choice(in_model, 2, replace=False)}
        expr[str(rng.choice(held_out))] = float(rng.uniform(0.3, 0.8))
        posed, neutral = syn.draw_face(fk, rng, expressions=expr)
        verts, faces = syn.subdivide(posed, tris, rng)
        idx, lm = syn.landmark_clicks(fk, posed, rng)
        eye = np.linalg.norm(posed[syn.EYE_CORNERS[0]] - posed[syn.EYE_CORNERS[1]])
        # What the held-out expression alone costs the identity: the true neutral with only that
        # expression on (every in-model expression taken away exactly), scored like the fits.
        kept = neutral + sum(w * fk.expression_modes[fk.expression_names.index(n)][:syn.FACE_VERTICES]
                             for n, w in expr.items() if n in held_out)
        held_out_floor.append(syn.scores(tsm, kept, neutral, tris, tris, eye)["surface_pct"])
        for m in METHODS:
            r = fitter.fit(verts, faces, idx, lm, method=m)
            s = syn.scores(tsm, r["fitted"], posed, tris, tris, eye)
            # Identity recovery: the fitted neutral against the true neutral, scored like the
            # surfaces (both directions); per-vertex error beside it (tangential sliding counts).
            ident = syn.scores(tsm, r["neutral"], neutral, tris, tris, eye)
            s["identity_pct"] = ident["surface_pct"]
            s["identity_correspondence_pct"] = ident["correspondence_pct"]
            s["expressions"] = expr
            results["table3"][m].append(s)
        # Expression-free face, fitted with the expressions on: is its identity kept?
        posed, neutral = syn.draw_face(fk, rng_neutral)
        verts, faces = syn.subdivide(posed, tris, rng_neutral)
        idx, lm = syn.landmark_clicks(fk, posed, rng_neutral)
        eye = np.linalg.norm(posed[syn.EYE_CORNERS[0]] - posed[syn.EYE_CORNERS[1]])
        for m in METHODS:
            r = fitter.fit(verts, faces, idx, lm, method=m)
            results["neutral"][m].append(syn.scores(tsm, r["neutral"], neutral, tris, tris, eye))
        # Kinect analog: visible side of a neutral face, noise and holes, no faces.
        posed, neutral = syn.draw_face(fk, rng)
        cloud = syn.depth_camera(posed, tris, rng)
        idx, lm = syn.landmark_clicks(fk, posed, rng)
        eye = np.linalg.norm(posed[syn.EYE_CORNERS[0]] - posed[syn.EYE_CORNERS[1]])
        for m in METHODS:
            r = fitter.fit(cloud, None, idx, lm, method=m, identity_only=True)
            results["kinect"][m].append(syn.scores(tsm, r["fitted"], posed, tris, tris, eye))

        # Half face: one side cut off beyond the outer eye corner, scored on the side it misses.
        half = syn.half_face(fk, rng_half)
        distance = syn.SurfaceDistance(tsm, half["truth"], half["truth_faces"])
        for m in METHODS:
            r = fitter.fit(half["vertices"], half["faces"], half["indices"], half["landmarks"], method=m,
                           identity_only=True)
            e = distance(r["fitted"][:syn.NARROW_VERTICES]) / half["eye"] * 100
            results["half"][m].append({"missing_pct": float(e[half["hidden"]].mean()),
                                       "seen_pct": float(e[~half["hidden"]].mean())})

    def mean(rows, key):
        return float(np.mean([r[key] for r in rows]))

    summary = {}
    lines = ["| method | Table 2 surface % (paper) | Table 2 correspondence % | Table 3 expression surface % | "
             "Table 3 identity surface % | Table 3 identity per-vertex % | Kinect-like surface % | seconds per fit | "
             "expression-free identity surface % | half-face missing side % (seen side) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for m in METHODS:
        summary[m] = {
            "table2_surface_pct": mean(results["table2"][m], "surface_pct"),
            "table2_correspondence_pct": mean(results["table2"][m], "correspondence_pct"),
            "table3_surface_pct": mean(results["table3"][m], "surface_pct"),
            "table3_identity_pct": mean(results["table3"][m], "identity_pct"),
            "table3_identity_correspondence_pct": mean(results["table3"][m], "identity_correspondence_pct"),
            "kinect_surface_pct": mean(results["kinect"][m], "surface_pct"),
            "seconds": float(np.mean(results["seconds"][m])),
            "expression_free_identity_pct": mean(results["neutral"][m], "surface_pct"),
            "half_face_missing_pct": mean(results["half"][m], "missing_pct"),
            "half_face_seen_pct": mean(results["half"][m], "seen_pct"),
        }
        s = summary[m]
        lines.append(f"| {m} | {s['table2_surface_pct']:.3f} ({PAPER['table2'][m]}) | "
                     f"{s['table2_correspondence_pct']:.2f} | {s['table3_surface_pct']:.3f} | "
                     f"{s['table3_identity_pct']:.3f} | {s['table3_identity_correspondence_pct']:.2f} | "
                     f"{s['kinect_surface_pct']:.3f} | {s['seconds']:.2f} | "
                     f"{s['expression_free_identity_pct']:.3f} | "
                     f"{s['half_face_missing_pct']:.3f} ({s['half_face_seen_pct']:.3f}) |")
        # Mean distance of each fitted vertex to the true surface (Table 2 scans); red = 1 %.
        model.write_heat_map(heat[m], 1.0, str(out / f"heatmap_{m}.png"))
    table = "\n".join(lines)
    # The ordering scan by scan: for each pair of neighbours in Glb > Segs > SUs > Ref, the mean
    # per-scan difference (coarser minus finer, > 0 = the paper's order) with its standard error,
    # and on how many scans the finer method is ahead; a difference within ~2 standard errors is
    # a tie on this many samples.
    columns = [("Table 2 surface", "table2", "surface_pct"), ("Table 3 expression", "table3", "surface_pct"),
               ("Table 3 identity", "table3", "identity_pct"), ("Kinect-like", "kinect", "surface_pct"),
               ("half-face missing side", "half", "missing_pct")]
    pairs = list(zip(METHODS[:-1], METHODS[1:]))
    paired = {}
    order = ["", "| pair | " + " | ".join(c[0] for c in columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for coarse, fine in pairs:
        cells = []
        for label, key, field in columns:
            d = np.array([c[field] - f[field] for c, f in zip(results[key][coarse], results[key][fine])])
            se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")
            paired[f"{coarse} - {fine}: {label}"] = {"mean": float(d.mean()), "se": se,
                                                    "finer_ahead": int((d > 0).sum()), "scans": len(d)}
            cells.append(f"{d.mean():+.3f} ± {se:.3f} ({(d > 0).sum()}/{len(d)})")
        order.append(f"| {coarse} − {fine} | " + " | ".join(cells) + " |")
    table += "\n" + "\n".join(order)
    # Per Table 3 scan: its expressions (the held-out one included) and each method's identity
    # error, to see how the error follows the expression the model does not have.
    per_scan = [{"expressions": results["table3"][METHODS[0]][i]["expressions"],
                 "identity_pct": {m: results["table3"][m][i]["identity_pct"] for m in METHODS},
                 "held_out_expression_alone_pct": held_out_floor[i]}
                for i in range(a.samples)]
    glb_identity = summary["3dmm-global"]["table3_identity_pct"]
    floor = float(np.mean(held_out_floor))
    table += (f"\n\nTable 3 identity ÷ 3DMM_Glb's: T-splineMM_Ref "
              f"{100 * summary['tsmm-ref']['table3_identity_pct'] / glb_identity:.0f} %; the held-out "
              f"expression alone (the true neutral with only it on) {floor:.3f} % = "
              f"{100 * floor / glb_identity:.0f} % of 3DMM_Glb's")
    scanner_table, scanner_results = scanner_scans(tsm, fitter, fk, tris, a.samples, a.seed + 3000)
    table += "\n\n" + scanner_table
    (out / "evaluation.json").write_text(json.dumps({"samples": a.samples, "seed": a.seed, "summary": summary,
                                                     "table3_held_out_expression_alone_pct": floor,
                                                     "ordering_paired": paired, "table3_scans": per_scan,
                                                     "scanner_like": scanner_results},
                                                    indent=2))
    (out / "evaluation.md").write_text(table + "\n")
    print(table)


if __name__ == "__main__":
    main()
