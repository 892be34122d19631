#!/usr/bin/env python3
"""Renders a scan for placing landmarks by eye, and turns the pixels picked on the renders into
points on the scan (docs/landmark_benchmark.md).

`render` writes an orthographic, shaded view of the scan with a labelled pixel grid: Lambert
shading from a key light above the viewer's left, darkened in concave creases and lightened on
ridges (mean curvature), so that eye corners, nostrils and the lip line stand out on a scan
without texture. Beside the PNG it writes the view (`.view.json`), from which `place` maps a
pixel back to the scan: the point of the scan's surface seen at that pixel's centre.

    landmark_renders.py render --scan S.obj --out eyes.png --centre X Y Z --width 60 [--yaw 20]
    landmark_renders.py render --scan S.obj --out eyes.png --view eyes.png.view.json   # again
    landmark_renders.py place --scan S.obj --picks picks.txt --out landmarks.txt

A picks file has one line per landmark, `INDEX RENDER.png PX PY` (the iBUG index, a render
written by `render` — relative paths from the picks file's folder — and the pixel picked on it);
`#` starts a comment. The scan must look along +Z with +Y up, or be turned so by --yaw / --pitch.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402


def view_rotation(yaw_degrees, pitch_degrees):
    """Scan -> view axes: turned by `yaw` about +Y (the head turns to its left for yaw > 0), then
    tipped by `pitch` about +X (the head nods down for pitch > 0); the viewer looks along -Z."""
    y, p = np.radians(yaw_degrees), np.radians(pitch_degrees)
    about_y = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    about_x = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    return about_x @ about_y


def vertex_normals(vertices, faces):
    n = np.zeros_like(vertices)
    face_normals = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    for k in range(3):
        np.add.at(n, faces[:, k], face_normals)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def mean_curvature(vertices, faces, normals):
    """Per vertex: the offset of the vertex from its neighbours' mean along its normal, over the
    mean edge length squared (a umbrella-operator estimate; > 0 on ridges, < 0 in creases)."""
    n = len(vertices)
    edges = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    total, count, length = np.zeros((n, 3)), np.zeros(n), np.zeros(n)
    for a, b in ((0, 1), (1, 0)):
        np.add.at(total, edges[:, a], vertices[edges[:, b]])
        np.add.at(count, edges[:, a], 1)
        np.add.at(length, edges[:, a], np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1))
    count = np.maximum(count, 1)
    offset = ((vertices - total / count[:, None]) * normals).sum(axis=1)
    return offset / np.maximum((length / count) ** 2, 1e-300)


def rasterise(points, faces, size):
    """Z-buffer of the triangles `faces` over `points` given in pixels (x right, y down, z towards
    the viewer): per pixel the front-most triangle (-1 where none) and its barycentric weights."""
    height, width = size
    depth = np.full((height, width), -np.inf)
    triangle = np.full((height, width), -1, dtype=np.int64)
    weights = np.zeros((height, width, 3))
    corners = points[faces]
    low = np.clip(np.floor(corners[:, :, :2].min(axis=1)).astype(int), 0, [width, height])
    high = np.clip(np.ceil(corners[:, :, :2].max(axis=1)).astype(int) + 1, 0, [width, height])
    visible = np.flatnonzero((high[:, 0] > low[:, 0]) & (high[:, 1] > low[:, 1]))
    for t in visible:
        (x0, y0), (x1, y1) = low[t], high[t]
        a, b, c = corners[t]
        area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        if abs(area) < 1e-12:
            continue
        px, py = np.meshgrid(np.arange(x0, x1) + 0.5, np.arange(y0, y1) + 0.5)
        wb = ((px - a[0]) * (c[1] - a[1]) - (py - a[1]) * (c[0] - a[0])) / area
        wc = ((b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])) / area
        wa = 1 - wb - wc
        inside = (wa >= 0) & (wb >= 0) & (wc >= 0)
        z = wa * a[2] + wb * b[2] + wc * c[2]
        window = depth[y0:y1, x0:x1]
        front = inside & (z > window)
        window[front] = z[front]
        triangle[y0:y1, x0:x1][front] = t
        weights[y0:y1, x0:x1][front] = np.stack([wa, wb, wc], axis=-1)[front]
    return triangle, weights


def native(build):
    sys.path.insert(0, build)
    import _tsplinemm

    return _tsplinemm


def read_scan(tsm, path):
    try:
        mesh = tsm.read_mesh(str(path))
    except ValueError as e:
        sys.exit(f"landmark_renders.py: {e}")
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)


def project(vertices, view):
    """Scan points -> pixels (x right, y down, z towards the viewer) of `view`."""
    rotation = view_rotation(view["yaw_degrees"], view["pitch_degrees"])
    scale = view["pixels"] / view["width_mm"]
    local = (vertices - np.asarray(view["centre"])) @ rotation.T
    return np.column_stack([view["pixels"] / 2 + scale * local[:, 0], view["pixels"] / 2 - scale * local[:, 1],
                            scale * local[:, 2]])


def surface_at(vertices, faces, view):
    """Per pixel of `view`: the scan's surface point seen there (NaN where the scan is not)."""
    triangle, weights = rasterise(project(vertices, view), faces, (view["pixels"], view["pixels"]))
    seen = triangle >= 0
    points = np.full(triangle.shape + (3,), np.nan)
    points[seen] = np.einsum("nk,nkd->nd", weights[seen], vertices[faces[triangle[seen]]])
    return triangle, weights, points


MARK_COLOURS = ((255, 40, 40), (40, 230, 40), (0, 220, 255), (255, 160, 0))


def render(vertices, faces, view, out, marks=()):
    """Writes the view as a PNG with its grid (and each of `marks`, {index: scan point}, drawn as
    labelled crosses in a colour of its own), and the view beside it."""
    from PIL import Image, ImageDraw

    normals = vertex_normals(vertices, faces)
    curvature = mean_curvature(vertices, faces, normals)
    curvature = np.clip(curvature / max(np.quantile(np.abs(curvature), 0.95), 1e-300), -1, 1)
    triangle, weights, _ = surface_at(vertices, faces, view)
    seen = triangle >= 0
    rotation = view_rotation(view["yaw_degrees"], view["pitch_degrees"])
    normal = np.einsum("nk,nkd->nd", weights[seen], normals[faces[triangle[seen]]]) @ rotation.T
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    key = np.array([-0.45 if view.get("light", "left") == "left" else 0.45, 0.55, 0.7])
    light = 0.12 + 0.6 * np.clip(normal @ (key / np.linalg.norm(key)), 0, 1) + 0.18 * np.clip(normal[:, 2], 0, 1)
    bend = np.einsum("nk,nk->n", weights[seen], curvature[faces[triangle[seen]]])
    image = np.full(triangle.shape + (3,), 40.0)
    shade = 255 * np.clip(light * (1 + 0.2 * bend), 0, 1)
    image[seen] = np.column_stack([shade * (1 + 0.15 * np.clip(bend, 0, 1)), shade,
                                   shade * (1 + 0.25 * np.clip(-bend, 0, 1))]).clip(0, 255)
    picture = Image.fromarray(image.astype(np.uint8))
    draw = ImageDraw.Draw(picture)
    n = view["pixels"]
    # Grid lines every 100 pixels (labelled at the edges), ticks every 10 along the edges.
    for p in range(0, n + 1, 10) if view.get("grid", True) else ():
        tick = 14 if p % 50 == 0 else 6
        for line in (((p, 0), (p, tick)), ((p, n - tick), (p, n)), ((0, p), (tick, p)), ((n - tick, p), (n, p))):
            draw.line(line, fill=(255, 255, 0), width=1)
        if p % 100 == 0:
            draw.line([(p, 0), (p, n)], fill=(0, 170, 220), width=1)
            draw.line([(0, p), (n, p)], fill=(0, 170, 220), width=1)
            for x, y in ((p + 2, 16), (p + 2, n - 28), (16, p + 2), (n - 40, p + 2)):
                draw.text((x, y), str(p), fill=(255, 255, 0))
    for number, points in enumerate(marks):
        colour = MARK_COLOURS[number % len(MARK_COLOURS)]
        for index, point in points.items():
            x, y, _ = project(np.asarray(point, float)[None], view)[0]
            draw.line([(x - 6, y), (x + 6, y)], fill=colour, width=2)
            draw.line([(x, y - 6), (x, y + 6)], fill=colour, width=2)
            draw.text((x + 5, y + 3), str(index), fill=colour)
    picture.save(out)
    Path(str(out) + ".view.json").write_text(json.dumps(view, indent=1) + "\n")


def read_picks(path):
    picks = []
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        if len(fields) != 4:
            sys.exit(f"landmark_renders.py: {path}:{number}: expected INDEX RENDER.png PX PY, got '{line}'")
        picks.append((int(fields[0]), Path(path).parent / fields[1], float(fields[2]), float(fields[3])))
    return picks


def place(vertices, faces, picks):
    """Each pick -> the scan's point seen at that pixel of its render ({index: point})."""
    cache, placed = {}, {}
    for index, render_path, px, py in picks:
        view_path = Path(str(render_path) + ".view.json")
        if not view_path.is_file():
            sys.exit(f"landmark_renders.py: no view {view_path} for landmark {index} (render it first)")
        if view_path not in cache:
            cache[view_path] = surface_at(vertices, faces, json.loads(view_path.read_text()))[2]
        points = cache[view_path]
        row, column = int(py), int(px)
        if not (0 <= row < points.shape[0] and 0 <= column < points.shape[1]) or np.isnan(points[row, column, 0]):
            sys.exit(f"landmark_renders.py: landmark {index}: pixel ({px}, {py}) of {render_path.name} shows no scan")
        placed[index] = points[row, column]
    return placed


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="a shaded view with a pixel grid, and its .view.json")
    r.add_argument("--view", help="render the view of a .view.json again (the other view flags then unused)")
    r.add_argument("--centre", type=float, nargs=3, help="the scan point at the image's centre")
    r.add_argument("--width", type=float, help="the image's width, in the scan's units")
    r.add_argument("--yaw", type=float, default=0.0, help="degrees about +Y")
    r.add_argument("--pitch", type=float, default=0.0, help="degrees about +X")
    r.add_argument("--pixels", type=int, default=1000)
    r.add_argument("--light", choices=("left", "right"), default="left", help="the key light's side (viewer's)")
    r.add_argument("--no-grid", action="store_true", help="leave the pixel grid out (for pictures)")
    r.add_argument("--mark", action="append", default=[],
                   help="a landmark file (INDEX X Y Z lines) to draw on the render (repeatable: red, green, cyan, ...)")
    r.add_argument("--out", required=True)
    p = sub.add_parser("place", help="picked pixels -> landmark file")
    p.add_argument("--picks", required=True)
    p.add_argument("--out", required=True)
    for parser in (r, p):
        parser.add_argument("--scan", default=str(data_paths.SCAN_DIR / "DemoFace_10K.obj"))
        data_paths.add_arguments(parser, ict=False)
    a = ap.parse_args()
    tsm = native(a.build)
    vertices, faces = read_scan(tsm, a.scan)
    if a.command == "render":
        if a.view:
            try:
                view = json.loads(Path(a.view).read_text())
            except (OSError, ValueError) as e:
                sys.exit(f"landmark_renders.py: --view: cannot read {a.view} ({e})")
            a.centre, a.width, a.yaw, a.pitch = view["centre"], view["width_mm"], view["yaw_degrees"], view["pitch_degrees"]
            a.pixels, a.light, a.no_grid = view["pixels"], view.get("light", "left"), not view.get("grid", True)
        if a.centre is None or a.width is None:
            sys.exit("landmark_renders.py: render needs --view, or --centre and --width")
        if a.width <= 0 or not 16 <= a.pixels <= 4000:
            sys.exit("landmark_renders.py: --width must be positive and --pixels within 16-4000")
        marks = []
        for path in a.mark:
            try:
                landmarks = tsm.read_landmarks(path)
            except ValueError as e:
                sys.exit(f"landmark_renders.py: --mark: {e}")
            marks.append(dict(zip(landmarks.indices.tolist(), np.asarray(landmarks.positions))))
        view = {"centre": list(a.centre), "width_mm": a.width, "yaw_degrees": a.yaw, "pitch_degrees": a.pitch,
                "pixels": a.pixels, "light": a.light}
        if a.no_grid:
            view["grid"] = False
        render(vertices, faces, view, a.out, marks)
        return
    placed = place(vertices, faces, read_picks(a.picks))
    lines = [f"# iBUG landmarks placed on {Path(a.scan).name} from renders ({Path(a.picks).name}). INDEX X Y Z."]
    lines += [f"{k} {q[0]:.2f} {q[1]:.2f} {q[2]:.2f}" for k, q in sorted(placed.items())]
    Path(a.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
