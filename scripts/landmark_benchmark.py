#!/usr/bin/env python3
"""Landmark benchmark on the MeshMonk demo scan (docs/landmark_benchmark.md): the fitted face's
iBUG landmarks against the scan's own five (DemoFaceLandmarks.csv: 39, 42, 30, 48, 54) and the
midline points placed by scripts/profile_landmarks.py (tests/data/meshmonk_midline_landmarks.txt),
for a fit given the five and a landmark-free fit (+Y up, +Z forward). Per landmark in mm and in %
of the five-landmark fit's outer-eye-corner distance (the benchmark has no outer eye corners).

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
FIVE = (39, 42, 30, 48, 54)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    data_paths.add_arguments(ap, scans=True)
    ap.add_argument("--midline", default=str(REPO / "tests" / "data" / "meshmonk_midline_landmarks.txt"))
    ap.add_argument("--options", default="{}", help="JSON fit options for both fits, by name (FitOptions)")
    ap.add_argument("--json", help="also write the figures here")
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    mesh = tsm.read_mesh(str(Path(a.scans) / "DemoFace_10K.obj"))
    five = np.loadtxt(Path(a.scans) / "DemoFaceLandmarks.csv", delimiter=",")
    reference = dict(zip(FIVE, five))
    midline = tsm.read_landmarks(a.midline)
    for k, p in zip(midline.indices, midline.positions):
        reference.setdefault(int(k), p)  # the file's nose tip stays; the profile's is a check of it
    rows = tsm.read_facekit(a.ict).landmarks68
    fitter = tsm.Fitter(tsm.load_model(a.model))
    options = tsm.FitOptions.from_dict(json.loads(a.options))
    fits = {"five given": fitter.fit(mesh.vertices, mesh.faces, np.array(FIVE), five, options=options),
            "landmark-free": fitter.fit(mesh.vertices, mesh.faces, None, None, options=options)}
    given = fits["five given"]["fitted"]
    eye = float(np.linalg.norm(given[rows[36]] - given[rows[45]]))
    figures = {"eye_distance_mm": eye, "landmarks": {}}
    lines = [f"MeshMonk demo scan; % of the eye-corner distance {eye:.1f} mm (the five-landmark fit's 36-45)", "",
             "| iBUG | five given: mm | % | landmark-free: mm | % |", "|---|---|---|---|---|"]
    for k in sorted(reference, key=lambda k: (k not in FIVE, k)):
        cells = []
        for name, r in fits.items():
            d = float(np.linalg.norm(r["fitted"][rows[k]] - reference[k]))
            figures["landmarks"].setdefault(str(k), {})[name] = d
            cells += [f"{d:.2f}", f"{100 * d / eye:.2f}"]
        label = f"{k} (given)" if k in FIVE else str(k)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    for group, keys in (("the five (39, 42, 30, 48, 54)", FIVE),
                        ("midline held out (33, 51, 62, 66, 57)", (33, 51, 62, 66, 57))):
        cells = []
        for name in fits:
            d = np.mean([figures["landmarks"][str(k)][name] for k in keys])
            figures.setdefault("means_mm", {})[f"{name}: {group}"] = float(d)
            cells += [f"{d:.2f}", f"{100 * d / eye:.2f}"]
        lines.append(f"| mean, {group} | " + " | ".join(cells) + " |")
    print("\n".join(lines))
    if a.json:
        Path(a.json).write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
