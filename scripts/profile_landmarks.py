#!/usr/bin/env python3
"""Places midline iBUG landmarks on a scan from its profile (docs/landmark_benchmark.md).

The profile is the scan cut by its midline plane (placed from the scan's own five landmarks), front-most per 0.25 mm of height. On it, by
the anthropometric definitions:

* 30 pronasale: the most anterior point of the nose;
* 27 sellion (the top of the nose bridge): the deepest point between the brow ridge (the most
  anterior point above the nose) and the nose tip;
* 33 subnasale: below the nose tip, the point furthest behind the chord from the nose tip to
  the upper lip's most anterior point;
* 51 labrale superius, 57 labrale inferius: the most anterior points of the upper and lower lip;
* 62 / 66 stomion: the deepest point between them (a closed mouth: the inner lips meet there).

"Twice independently" is two midline planes: A through the landmark file's nose tip and the
midpoints of its inner eye corners and of its mouth corners; B the scan's own mirror-symmetry
plane (the scan within 60 mm of the nose tip matched with its mirror image, from A). The scan must look along +Z with +Y up (the MeshMonk scan does).

    /usr/bin/python3 scripts/profile_landmarks.py --scan DemoFace_10K.obj --landmarks DemoFaceLandmarks.csv \\
        --out tests/data/meshmonk_profile_landmarks.txt
"""
import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
FIVE = (39, 42, 30, 48, 54)  # the MeshMonk landmark file's rows, in iBUG numbering


def profile(vertices, faces, origin, normal, step=0.25):
    """The scan's section by the plane (origin, normal), front-most (largest Z) per `step` of
    height: (heights, points) sorted by height, top first."""
    d = (vertices - origin) @ normal
    points = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        a, b = faces[:, i], faces[:, j]
        cross = (d[a] > 0) != (d[b] > 0)
        t = d[a[cross]] / (d[a[cross]] - d[b[cross]])
        points.append(vertices[a[cross]] + t[:, None] * (vertices[b[cross]] - vertices[a[cross]]))
    points = np.vstack(points)
    bins = np.floor(points[:, 1] / step).astype(int)
    order = np.lexsort((-points[:, 2], -bins))
    first = np.ones(len(order), bool)
    first[1:] = bins[order[1:]] != bins[order[:-1]]
    front = points[order[first]]
    return front[:, 1], front


def place(heights, points, five):
    """The midline landmarks on one profile (see the module's docstring); `five` (the landmark
    file's points) only bound the searches: the nose tip within 15 mm of the file's height, the
    nose bridge within 12 mm of the inner eye corners' height, the lips within 20 mm of the mouth
    corners'."""
    z = points[:, 2]

    def within(centre, half):
        return np.flatnonzero(np.abs(heights - centre) < half)

    nose = within(five[30][1], 15)
    tip = nose[np.argmax(z[nose])]
    eyes = within((five[39][1] + five[42][1]) / 2, 12)
    sellion = eyes[np.argmin(z[eyes])]
    mouth_height = (five[48][1] + five[54][1]) / 2
    lips = within(mouth_height, 20)
    # Stomion: the deepest point between the two most anterior lip points (upper above it, lower below).
    upper_lip = lips[heights[lips] >= mouth_height][np.argmax(z[lips][heights[lips] >= mouth_height])]
    lower_lip = lips[heights[lips] < mouth_height][np.argmax(z[lips][heights[lips] < mouth_height])]
    between = np.arange(upper_lip, lower_lip + 1)
    stomion = between[np.argmin(z[between])]
    upper = np.arange(tip, stomion + 1)
    upper = upper[heights[upper] < heights[stomion] + 15]
    upper_lip = upper[np.argmax(z[upper])]
    lower = np.arange(stomion, len(heights))
    lower = lower[heights[lower] > heights[stomion] - 20]
    lower_lip = lower[np.argmax(z[lower])]
    # Subnasale: between the tip and the upper lip, the point furthest behind their chord.
    span = np.arange(tip, upper_lip + 1)
    chord = points[upper_lip] - points[tip]
    behind = np.cross(chord[1:], points[span][:, 1:] - points[tip][1:]) / np.hypot(*chord[1:])
    subnasale = span[np.argmax(-behind * np.sign(chord[1]))]
    return {27: points[sellion], 30: points[tip], 33: points[subnasale], 51: points[upper_lip],
            62: points[stomion], 66: points[stomion], 57: points[lower_lip]}


def symmetry_plane(vertices, origin, normal, radius=60.0, rounds=20):
    """The scan's mirror-symmetry plane near `origin` (within `radius`), from (origin, normal): each
    round mirrors the points, pairs each with the scan's point nearest its mirror image, and puts
    the plane through the pairs' midpoints, normal along their mean difference."""
    from scipy.spatial import cKDTree

    points = vertices[np.linalg.norm(vertices - origin, axis=1) < radius]
    tree = cKDTree(points)
    normal = normal / np.linalg.norm(normal)
    for _ in range(rounds):
        mirrored = points - 2 * ((points - origin) @ normal)[:, None] * normal
        distance, nearest = tree.query(mirrored)
        pairs = distance < np.quantile(distance, 0.8)  # the best-matched 80 %
        p, q = points[pairs], points[nearest[pairs]]
        diff = p - q
        diff *= np.sign(diff @ normal)[:, None]
        keep = np.linalg.norm(diff, axis=1) > 5.0  # pairs across the midline
        normal = diff[keep].mean(axis=0)
        normal /= np.linalg.norm(normal)
        origin = ((p + q) / 2).mean(axis=0)
    return origin, normal


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scan", required=True)
    ap.add_argument("--landmarks", required=True, help="the scan's five (rows 39, 42, 30, 48, 54), CSV")
    ap.add_argument("--out", required=True)
    data_paths.add_arguments(ap, ict=False)
    a = ap.parse_args()
    sys.path.insert(0, a.build)
    import _tsplinemm

    mesh = _tsplinemm.read_mesh(a.scan)
    vertices, faces = mesh.vertices, mesh.faces
    five = dict(zip(FIVE, np.loadtxt(a.landmarks, delimiter=",")))
    eyes, mouth = (five[39] + five[42]) / 2, (five[48] + five[54]) / 2
    normal = np.cross(eyes - five[30], mouth - five[30])
    planes = {"A": (five[30], normal), "B": symmetry_plane(vertices, five[30], normal)}
    placed = {}
    for name, (origin, normal) in planes.items():
        heights, points = profile(vertices, faces, origin, normal / np.linalg.norm(normal))
        placed[name] = place(heights, points, five)
    lines = ["# Midline iBUG landmarks of the MeshMonk demo scan (DemoFace_10K.obj, mm), placed by",
             "# scripts/profile_landmarks.py on the midline plane A; the B lines (its symmetry plane)",
             "# measure the placement's own spread. INDEX X Y Z."]
    for k in placed["A"]:
        p = placed["A"][k]
        lines.append(f"{k} {p[0]:.2f} {p[1]:.2f} {p[2]:.2f}")
    for k in placed["A"]:
        q = placed["B"][k]
        lines.append(f"# B {k} {q[0]:.2f} {q[1]:.2f} {q[2]:.2f}  A-B {np.linalg.norm(placed['A'][k] - q):.2f} mm")
    Path(a.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
