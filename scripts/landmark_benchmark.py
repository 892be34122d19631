#!/usr/bin/env python3
"""Landmark benchmark on the MeshMonk demo scan (docs/landmark_benchmark.md): the fitted face's
iBUG landmarks against landmarks placed on the scan.

References:
* by eye: 19 iBUG points placed twice, independently, from renders (scripts/landmark_renders.py;
  tests/data/meshmonk_hand_landmarks/a.txt and b.txt); scored against the two placements' mean,
  and the distance between the two is the placement's own spread;
* the scan's own five (DemoFaceLandmarks.csv: 39, 42, 30, 48, 54);
* the midline points of scripts/profile_landmarks.py (tests/data/meshmonk_midline_landmarks.txt).

Three fits: given the scan file's five, given the five the CLI asks for (36, 45, 30, 48, 54)
placed by eye, and landmark-free (automatic alignment, +Y up, +Z forward). Per landmark in mm
and in % of the outer-eye-corner distance placed by eye. The chin (8) and the nose bridge's top
(27) depend on their definition and are left out of the means, as the landmarks a fit is given.

    /usr/bin/python3 scripts/landmark_benchmark.py --model out/model.tsmm [--options '{...}']
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
FILE_FIVE = (39, 42, 30, 48, 54)  # DemoFaceLandmarks.csv's rows
CLI_FIVE = (36, 45, 30, 48, 54)
UNSCORED = (8, 27)  # definition-dependent
HAND = REPO / "tests" / "data" / "meshmonk_hand_landmarks"


def read_points(tsm, path):
    landmarks = tsm.read_landmarks(str(path))
    return {int(k): np.asarray(p, float) for k, p in zip(landmarks.indices, landmarks.positions)}


def held_out_mean(errors, keys, given):
    scored = [k for k in keys if k not in given and k not in UNSCORED and k in errors]
    return float(np.mean([errors[k] for k in scored])), scored


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    data_paths.add_arguments(ap, scans=True)
    ap.add_argument("--hand", nargs=2, default=[str(HAND / "a.txt"), str(HAND / "b.txt")],
                    help="the two placements by eye (INDEX X Y Z files)")
    ap.add_argument("--midline", default=str(REPO / "tests" / "data" / "meshmonk_midline_landmarks.txt"))
    ap.add_argument("--options", default="{}", help="JSON fit options for every fit, by name (FitOptions)")
    ap.add_argument("--json", help="also write the figures here")
    ap.add_argument("--landmarks-out", help="also write each fit's landmarks at the points placed by eye "
                    "here (a folder: files_five.txt, cli_five.txt, landmark_free.txt)")
    a = ap.parse_args()
    if a.landmarks_out:
        try:  # before the fits: a bad folder is a one-line error, not a traceback after them
            Path(a.landmarks_out).mkdir(parents=True, exist_ok=True)
        except OSError as e:
            sys.exit(f"landmark_benchmark.py: cannot make the folder {a.landmarks_out}: {e.strerror}")
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    mesh = tsm.read_mesh(str(Path(a.scans) / "DemoFace_10K.obj"))
    file_five = dict(zip(FILE_FIVE, np.loadtxt(Path(a.scans) / "DemoFaceLandmarks.csv", delimiter=",")))
    first, second = (read_points(tsm, path) for path in a.hand)
    both = sorted(set(first) & set(second))
    by_eye = {k: (first[k] + second[k]) / 2 for k in both}
    spread = {k: float(np.linalg.norm(first[k] - second[k])) for k in both}
    if not set(CLI_FIVE) <= set(by_eye):
        sys.exit(f"landmark_benchmark.py: the placements by eye need {CLI_FIVE}")
    midline = read_points(tsm, a.midline)
    eye = float(np.linalg.norm(by_eye[36] - by_eye[45]))

    rows = tsm.read_facekit(a.ict).landmarks68
    fitter = tsm.Fitter(tsm.load_model(a.model))
    options = tsm.FitOptions.from_dict(json.loads(a.options))
    givens = {"file's five given": FILE_FIVE, "CLI's five given": CLI_FIVE, "landmark-free": ()}
    fitted = {
        "file's five given": fitter.fit(mesh.vertices, mesh.faces, np.array(FILE_FIVE),
                                        np.array([file_five[k] for k in FILE_FIVE]), options=options),
        "CLI's five given": fitter.fit(mesh.vertices, mesh.faces, np.array(CLI_FIVE),
                                       np.array([by_eye[k] for k in CLI_FIVE]), options=options),
        "landmark-free": fitter.fit(mesh.vertices, mesh.faces, None, None, options=options),
    }
    if a.landmarks_out:
        out = Path(a.landmarks_out)
        for name, stem in zip(fitted, ("files_five", "cli_five", "landmark_free")):
            tsm.write_landmarks(str(out / f"{stem}.txt"), np.array(both),
                                fitted[name]["fitted"][np.asarray(rows)[both]])
    references = {"by eye": by_eye, "scan file": file_five, "profile": midline}
    errors = {ref: {name: {k: float(np.linalg.norm(r["fitted"][rows[k]] - p)) for k, p in points.items()}
                    for name, r in fitted.items()} for ref, points in references.items()}
    figures = {"eye_distance_mm": eye, "placement_spread_mm": spread, "errors_mm": errors, "means_mm": {}}

    def cells(d):
        return [f"{d:.2f}", f"{100 * d / eye:.2f}"]

    lines = [f"MeshMonk demo scan; % of the outer-eye-corner distance placed by eye, {eye:.1f} mm", "",
             "| iBUG | by eye: spread mm | " + " | ".join(f"{n}: mm | %" for n in fitted) + " |",
             "|---|---|" + "---|---|" * len(fitted)]
    for k in both:
        row = [f"{spread[k]:.2f}"]
        for name in fitted:
            row += cells(errors["by eye"][name][k]) if k not in givens[name] else ["(given)", ""]
        note = " (not scored)" if k in UNSCORED else ""
        lines.append(f"| {k}{note} | " + " | ".join(row) + " |")
    row = [f"{np.mean([spread[k] for k in both if k not in UNSCORED]):.2f}"]
    for name, given in givens.items():
        mean, scored = held_out_mean(errors["by eye"][name], both, given)
        figures["means_mm"][f"by eye, held out: {name}"] = mean
        figures["means_mm"][f"by eye, held out: {name}: count"] = len(scored)
        row += cells(mean)
    lines.append("| mean, held out | " + " | ".join(row) + " |")

    lines += ["", "| other references, mean held out | " + " | ".join(f"{n}: mm | %" for n in fitted) + " |",
              "|---|" + "---|---|" * len(fitted)]
    for ref, keys in (("scan file (39, 42, 30, 48, 54)", FILE_FIVE),
                      ("profile midline (33, 51, 62, 66, 57)", (33, 51, 62, 66, 57))):
        source = "scan file" if ref.startswith("scan") else "profile"
        row = []
        for name, given in givens.items():
            kept = [k for k in keys if k not in given] or list(keys)
            mean = float(np.mean([errors[source][name][k] for k in kept]))
            figures["means_mm"][f"{source}: {name}"] = mean
            row += cells(mean)
        lines.append(f"| {ref} | " + " | ".join(row) + " |")
    print("\n".join(lines))
    if a.json:
        Path(a.json).write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
