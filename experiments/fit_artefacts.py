#!/usr/bin/env python3
"""Per-region artefact figures of a fit of the MeshMonk demo scan (issue 28): the nostril wings,
the ears, the neck edge and the rest of the skin, each with

* fitted -> scan: mean distance of the region's fitted vertices to the scan's surface (mm; what
  the heat map colours), and the share above 0.5 mm (the heat map's red), over the vertices the
  scan reaches: those past the scan's own edge (`past_scan_edge`: their closest point on the
  scan's surface lies on its boundary; grey on the heat map) are counted apart (beyond the
  scan), and the mean over all the region's vertices is given too;
* scan -> fitted: mean distance of the scan's vertices nearest to the region (within 5 mm of the
  fitted face) to the fitted surface (mm);
* folded: the share of the region's fitted triangles whose normal is turned more than 90° from
  the same triangle of ICT-FaceKit's neutral face under the best rotation (a flap or a fold: a
  face does not turn a nostril wall or an ear over);
* behind: of the region's vertices the scan reaches lying more than 0.5 mm from it, the share
  behind the scan (their closest scan vertex in front of them along the fitted head's forward
  axis).

Regions are ICT-FaceKit template vertices, in its neutral face's frame (cm): nostrils = within
1.5 cm of iBUG 31-35; ears = more than 6.5 cm from the midline, behind z = 3 cm, 4 cm below to
6 cm above the origin; neck edge = two rings of the template's boundary below the chin; skin =
the rest of ICT's fitting set in the narrow face area (demo.py's skin); the nostrils split into
their insides (outside ICT's fitting set: the walls a scan does not see) and their skin; the lip
seam = the skin's vertices whose nearest landmark is on the inner lip line (iBUG 60-67), part of
the skin, where ICT's lips roll in toward the mouth (and the skin off the lip seam).

    /usr/bin/python3 experiments/fit_artefacts.py [--fit FIT.obj] [--options OPTIONS.json]

Without --fit it fits the scan with `tsplinemm fit` (the five landmarks demo.py writes) first.
Prints JSON.
"""
import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
NARROW_VERTICES = 6706


def triangle_normals(v, f):
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def best_rotation(source, target):
    """Kabsch: the rotation R minimising |R (source - mean) - (target - mean)|."""
    u, _, wt = np.linalg.svd((target - target.mean(0)).T @ (source - source.mean(0)))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ wt))])
    return u @ d @ wt


def rings_from_boundary(faces, n, rings):
    edges = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    unique, count = np.unique(edges, axis=0, return_counts=True)
    ring = np.full(n, rings + 1)
    ring[np.unique(unique[count == 1])] = 0
    for r in range(1, rings + 1):
        at = ring == r - 1
        near = np.zeros(n, bool)
        for a, b in unique:
            if at[a] or at[b]:
                near[a] = near[b] = True
        ring[near & (ring > r)] = r
    return ring


def regions(fk, faces, n):
    neutral = np.asarray(fk.neutral)[:n]
    lm = np.asarray(fk.landmarks68)
    nostril_points = neutral[lm[[31, 32, 33, 34, 35]]]
    nostrils = np.min(np.linalg.norm(neutral[:, None] - nostril_points[None], axis=2), axis=1) < 1.5
    ears = (np.abs(neutral[:, 0]) > 6.5) & (neutral[:, 2] < 3) & (neutral[:, 1] > -4) & (neutral[:, 1] < 6)
    neck = (rings_from_boundary(faces, n, 2) <= 2) & (neutral[:, 1] < neutral[lm[8], 1])
    fitting = np.zeros(n, bool)
    fs = np.asarray(fk.vertex_sets["idx_to_fitting_verts"])
    fitting[fs[fs < n]] = True
    skin = fitting & (np.arange(n) < NARROW_VERTICES) & ~nostrils & ~ears & ~neck
    nearest_landmark = cKDTree(neutral[lm]).query(neutral)[1]
    lip_seam = skin & (nearest_landmark >= 60) & (nearest_landmark <= 67)
    return {"nostrils": nostrils, "nostril_insides": nostrils & ~fitting, "nostril_skin": nostrils & fitting,
            "ears": ears, "neck_edge": neck, "skin": skin, "lip_seam": lip_seam,
            "skin_off_the_lip_seam": skin & ~lip_seam}


def forward_axis(v, lm):
    """The fitted head's forward axis: normal to the eye line and the eyes-to-mouth line, toward
    the nose tip."""
    eyes, mouth = (v[lm[36]] + v[lm[45]]) / 2, (v[lm[48]] + v[lm[54]]) / 2
    axis = np.cross(v[lm[45]] - v[lm[36]], eyes - mouth)
    axis /= np.linalg.norm(axis)
    return axis if (v[lm[30]] - eyes) @ axis > 0 else -axis


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    data_paths.add_arguments(ap, scans=True)
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    ap.add_argument("--fit", help="a fitted face (template vertex order) to score instead of fitting")
    ap.add_argument("--options", help="fit options JSON for the fit")
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm as tsm

    scan_file = Path(a.scans) / "DemoFace_10K.obj"
    scan = tsm.read_mesh(str(scan_file))
    fit_file = a.fit
    if not fit_file:
        tmp = Path(tempfile.mkdtemp(prefix="tsplinemm_artefacts_"))
        rows = np.loadtxt(Path(a.scans) / "DemoFaceLandmarks.csv", delimiter=",")
        tsm.write_landmarks(str(tmp / "landmarks.txt"), np.array(tsm.ibug.FIVE_POINTS), rows)
        fit_file = str(tmp / "fit.obj")
        run = subprocess.run([str(Path(a.build) / "tsplinemm"), "fit", "--model", a.model, "--scan", str(scan_file),
                              "--landmarks", str(tmp / "landmarks.txt"), "--out", fit_file,
                              *(["--options", a.options] if a.options else [])], capture_output=True, text=True)
        if run.returncode != 0:
            sys.exit(f"fit failed: {run.stderr.strip()}")
    fitted = tsm.read_mesh(fit_file)
    v = np.asarray(fitted.vertices, np.float64)
    f = np.asarray(fitted.faces)[:, :3]
    n = len(v)
    fk = tsm.read_facekit(a.ict, expressions=[])
    parts = regions(fk, f, n)

    to_scan = np.asarray(tsm.MeshDistance(scan.vertices, scan.faces).distances(v))
    past = np.asarray(tsm.past_scan_edge(v, scan.vertices, scan.faces))
    scan_points = np.asarray(scan.vertices, np.float64)
    from_scan = np.asarray(tsm.MeshDistance(v, f).distances(scan_points))
    nearest = cKDTree(v).query(scan_points)[1]
    behind = (scan_points[cKDTree(scan_points).query(v)[1]] - v) @ forward_axis(v, np.asarray(fk.landmarks68)) > 0
    covered = from_scan < 5.0
    neutral = np.asarray(fk.neutral)[:n]
    rotation = best_rotation(neutral[:NARROW_VERTICES], v[:NARROW_VERTICES])
    turned = (triangle_normals(v, f) * (triangle_normals(neutral, f) @ rotation.T)).sum(axis=1) < 0
    out = {"fit": fit_file}
    for name, mask in parts.items():
        tri = mask[f].all(axis=1)
        back = covered & mask[nearest]
        seen = mask & ~past
        out[name] = {
            "vertices": int(mask.sum()),
            "beyond_the_scan": int((mask & past).sum()),
            "fitted_to_scan_mm": round(float(to_scan[seen].mean()), 3),
            "above_0_5_mm": round(float((to_scan[seen] > 0.5).mean()), 3),
            "fitted_to_scan_all_vertices_mm": round(float(to_scan[mask].mean()), 3),
            "scan_to_fitted_mm": round(float(from_scan[back].mean()), 3),
            "folded": round(float(turned[tri].mean()), 4),
            "behind": round(float(behind[seen & (to_scan > 0.5)].mean()), 3) if (seen & (to_scan > 0.5)).any() else None,
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
