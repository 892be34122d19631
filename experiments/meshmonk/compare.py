#!/usr/bin/env python3
"""MeshMonk against tsplinemm on MeshMonk's own demo scan, neither given landmarks: where each puts
the scan's five landmarks (DemoFaceLandmarks.csv: inner eye corners 39 / 42, nose tip 30, mouth
corners 48 / 54), against that file and against the placements by eye of
docs/landmark_benchmark.md, and how close each registered surface lies to the scan.

MeshMonk runs through experiments/meshmonk/register (build.sh), in three settings: its Python
demo's, its library defaults (the MATLAB demo's iteration counts), and those with the boundary
vertices flagged as its MATLAB ShapeMapper flags them. Its template's five landmarks are the
template vertices nearest TemplateLandmarks.csv, carried through the registration. tsplinemm fits
landmark-free (automatic alignment, +Y up, +Z forward), its landmarks the model's landmark vertices.

    /usr/bin/python3 experiments/meshmonk/compare.py --register BUILD/register --model out/model.tsmm
"""
import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
import synthetic as syn  # noqa: E402
FIVE = (39, 42, 30, 48, 54)
HAND = REPO / "tests" / "data" / "meshmonk_hand_landmarks"
SETTINGS = {
    "MeshMonk, Python demo (rigid 40, pyramid 10)": ["--preset", "demo"],
    "MeshMonk, library defaults (rigid 80, pyramid 90)": ["--preset", "matlab"],
    "MeshMonk, defaults, boundaries flagged": ["--preset", "matlab", "--flag-boundary", "both"],
}


def read_points(tsm, path):
    landmarks = tsm.read_landmarks(str(path))
    return {int(k): np.asarray(p, float) for k, p in zip(landmarks.indices, landmarks.positions)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--register", required=True, help="experiments/meshmonk/build.sh's register")
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    data_paths.add_arguments(ap, scans=True)
    ap.add_argument("--json", help="also write the figures here")
    a = ap.parse_args()
    for path, what in ((a.register, "MeshMonk driver"), (a.model, "model")):
        if not Path(path).is_file():
            sys.exit(f"compare.py: no {what} at {path}")
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    scans = Path(a.scans)
    mesh = tsm.read_mesh(str(scans / "DemoFace_10K.obj"))
    surface = tsm.MeshDistance(mesh.vertices, mesh.faces)
    file_five = dict(zip(FIVE, np.loadtxt(scans / "DemoFaceLandmarks.csv", delimiter=",")))
    first, second = (read_points(tsm, HAND / f"{p}.txt") for p in "ab")
    by_eye = {k: (first[k] + second[k]) / 2 for k in set(first) & set(second)}
    eye = float(np.linalg.norm(by_eye[36] - by_eye[45]))

    placed, distance = {}, {}
    with tempfile.TemporaryDirectory(prefix="meshmonk_compare_") as tmp:
        for name, flags in SETTINGS.items():
            out = Path(tmp) / "registered.obj"
            run = subprocess.run([a.register, "--data", str(scans), "--out", str(out), *flags],
                                 capture_output=True, text=True)
            if run.returncode != 0:
                sys.exit(f"compare.py: {name} failed: {(run.stderr.strip().splitlines() or ['?'])[-1]}")
            try:
                report = json.loads(run.stdout)
                landmark_vertices = report["landmark_vertex_idx"]
            except (ValueError, KeyError):
                sys.exit(f"compare.py: {a.register} printed no landmark vertices: is it build.sh's register?")
            registered = np.asarray(tsm.read_mesh(str(out)).vertices)
            placed[name] = dict(zip(FIVE, registered[landmark_vertices]))
            d = surface.distances(registered)
            distance[name] = (float(d.mean()), float(np.percentile(d, 95)))
    fit = tsm.Fitter(tsm.load_model(a.model)).fit(mesh.vertices, mesh.faces, None, None)
    facekit = tsm.read_facekit(a.ict)
    name = "tsplinemm, landmark-free"
    placed[name] = {k: fit["fitted"][facekit.landmarks68[k]] for k in FIVE}
    # Over the skin as scripts/demo.py measures it: the narrow face's vertices in ICT-FaceKit's
    # fitting set (the eyelid and lip tubes and the nostrils' insides are no skin a scan sees).
    fitting = np.asarray(facekit.vertex_sets["idx_to_fitting_verts"])
    d = surface.distances(fit["fitted"][fitting[fitting < syn.NARROW_VERTICES]])
    distance[name + " (its skin)"] = (float(d.mean()), float(np.percentile(d, 95)))

    figures = {"eye_distance_mm": eye, "surface_mean_p95_mm": distance, "errors_mm": {}}
    lines = [f"% of the outer-eye-corner distance placed by eye, {eye:.1f} mm", "",
             "| registration | reference | " + " | ".join(str(k) for k in FIVE) + " | mean mm | mean % |",
             "|---|---|" + "---|" * (len(FIVE) + 2)]
    for name, points in placed.items():
        figures["errors_mm"][name] = {}
        for ref, truth in (("scan file", file_five), ("by eye", by_eye)):
            e = {k: float(np.linalg.norm(points[k] - truth[k])) for k in FIVE}
            figures["errors_mm"][name][ref] = e
            mean = float(np.mean(list(e.values())))
            lines.append(f"| {name} | {ref} | " + " | ".join(f"{e[k]:.2f}" for k in FIVE)
                         + f" | {mean:.2f} | {100 * mean / eye:.2f} |")
    lines += ["", "| registration | template → scan surface: mean mm | p95 mm |", "|---|---|---|"]
    lines += [f"| {name} | {m:.3f} | {p:.3f} |" for name, (m, p) in distance.items()]
    print("\n".join(lines))
    if a.json:
        Path(a.json).write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
