"""Texture transfer: `tsplinemm bake-texture` and `fit --texture-out` bake a scan's colour onto
the face's ICT UV layout. The scans are generated with a known procedural colour (a smooth
function of the position), as PLY vertex colours and as an OBJ + MTL + PNG whose UVs are a
planar projection; the bake is compared with that colour at the fitted face's vertices."""
import json
import struct
import subprocess
import zlib

import numpy as np
import pytest

import synthetic as syn
from test_head_outputs import read_glb, validate_glb

SIZE = 512  # texels per side: the checks are on colours, not on detail


def colour_of(points, wavelength):
    """The procedural colour (0-1) of scan points: sinusoids of x and y only, so that a planar
    texture along z can hold it exactly."""
    s = 2 * np.pi / wavelength
    x, y = points[:, 0], points[:, 1]
    return np.stack([0.5 + 0.35 * np.sin(s * x), 0.5 + 0.35 * np.cos(s * y + 1.0),
                     0.5 + 0.3 * np.sin(s * (x + y) * 0.7)], axis=1)


def write_png(path, rgb):
    """An 8-bit RGB PNG from an (H, W, 3) uint8 array (zlib; no imaging library needed)."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\0" + rgb[y].tobytes() for y in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def read_png(path):
    """(H, W, 3) uint8 of an 8-bit RGB PNG written by tsplinemm (filters undone)."""
    data = path.read_bytes()
    pos, idat, (w, h) = 8, b"", (0, 0)
    while pos < len(data):
        (length,), kind = struct.unpack(">I", data[pos:pos + 4]), data[pos + 4:pos + 8]
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            w, h = struct.unpack(">II", body[:8])
            assert body[8:10] == b"\x08\x02"
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 3 * w)
    out = np.zeros((h, 3 * w), np.int32)
    for y in range(h):
        f, line = raw[y, 0], raw[y, 1:].astype(np.int32)
        prev = out[y - 1] if y else np.zeros(3 * w, np.int32)
        if f in (0, 2):
            out[y] = (line + (prev if f == 2 else 0)) % 256
            continue
        row = np.zeros(3 * w, np.int32)
        for i in range(3 * w):
            a = row[i - 3] if i >= 3 else 0
            b, c = prev[i], (prev[i - 3] if i >= 3 else 0)
            if f == 1:
                pred = a
            elif f == 3:
                pred = (a + b) // 2
            else:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
            row[i] = (line[i] + pred) % 256
        out[y] = row
    return out.reshape(h, w, 3).astype(np.uint8)


def bilinear(image, uv):
    """Bilinear colour of an (H, W, 3) image at OBJ texture coordinates (v up), clamped."""
    h, w, _ = image.shape
    x = np.clip(uv[:, 0] * w - 0.5, 0, w - 1)
    y = np.clip((1 - uv[:, 1]) * h - 0.5, 0, h - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    ax, ay = (x - x0)[:, None], (y - y0)[:, None]
    img = image.astype(float)
    return ((1 - ay) * ((1 - ax) * img[y0, x0] + ax * img[y0, x1])
            + ay * ((1 - ax) * img[y1, x0] + ax * img[y1, x1]))


def write_textured_obj(folder, verts, faces, wavelength, texels):
    """folder/scan.obj + scan.mtl + skin.png: UVs a planar projection on x, y, the PNG (texels
    wide) holding colour_of there."""
    lo, hi = verts[:, :2].min(0) - 1, verts[:, :2].max(0) + 1
    centres = (np.arange(texels) + 0.5) / texels
    gu, gv = np.meshgrid(centres, 1 - centres)
    xy = np.stack([lo[0] + gu.ravel() * (hi[0] - lo[0]), lo[1] + gv.ravel() * (hi[1] - lo[1])], 1)
    texture = colour_of(np.c_[xy, np.zeros(len(xy))], wavelength).reshape(texels, texels, 3)
    write_png(folder / "skin.png", np.round(texture * 255).astype(np.uint8))
    (folder / "scan.mtl").write_text("newmtl skin\nKd 1 1 1\nmap_Kd -s 1 1 1 skin.png\n")
    uv = (verts[:, :2] - lo) / (hi - lo)
    with open(folder / "scan.obj", "w") as out:
        out.write("mtllib scan.mtl\n")
        out.writelines(f"v {p[0]!r} {p[1]!r} {p[2]!r}\n" for p in verts)
        out.writelines(f"vt {t[0]!r} {t[1]!r}\n" for t in uv)
        out.write("usemtl skin\n")
        out.writelines(f"f {a+1}/{a+1} {b+1}/{b+1} {c+1}/{c+1}\n" for a, b, c in faces)


@pytest.fixture(scope="module")
def facekit(tsm, ict_dir):
    return tsm.read_facekit(ict_dir, identity_modes=10, expressions=["jawOpen", "mouthSmile_L"])


@pytest.fixture(scope="module")
def scans(tsm, facekit, tmp_path_factory):
    """A ~37k-vertex generated face scan (mm) with the procedural colour, as a PLY with vertex
    colours and as an OBJ + MTL + PNG, and its landmarks."""
    rng = np.random.default_rng(11)
    posed, _ = syn.draw_face(facekit, rng, expressions={"jawOpen": 0.2})
    verts, faces = syn.subdivide(posed, syn.face_triangles(facekit), rng)
    pose = syn.random_pose(rng, units=10)
    verts = syn.apply(pose, verts)
    idx, lm = syn.landmark_clicks(facekit, syn.apply(pose, posed), rng)
    folder = tmp_path_factory.mktemp("texture_scan")
    wavelength = 0.6 * np.ptp(verts[:, 0])
    colours = colour_of(verts, wavelength)
    rgb = np.round(colours * 255).astype(int)
    with open(folder / "scan.ply", "w") as out:
        out.write(f"ply\nformat ascii 1.0\nelement vertex {len(verts)}\nproperty double x\n"
                  "property double y\nproperty double z\nproperty uchar red\nproperty uchar green\n"
                  f"property uchar blue\nelement face {len(faces)}\n"
                  "property list uchar int vertex_indices\nend_header\n")
        out.writelines(f"{p[0]!r} {p[1]!r} {p[2]!r} {c[0]} {c[1]} {c[2]}\n" for p, c in zip(verts, rgb))
        out.writelines(f"3 {t[0]} {t[1]} {t[2]}\n" for t in faces)
    write_textured_obj(folder, verts, faces, wavelength, 1024)
    tsm.write_landmarks(str(folder / "scan.lm"), idx, lm)
    return dict(folder=folder, lm=folder / "scan.lm", wavelength=wavelength, vertices=len(verts),
                face=syn.apply(pose, posed))


def bake(cli, model, scan, lm, *args):
    return subprocess.run([cli, "bake-texture", "--model", str(model), "--scan", str(scan),
                           "--landmarks", str(lm), "--size", str(SIZE), *map(str, args)],
                          capture_output=True, text=True)


def border_vertices(faces):
    """The vertices of edges only one face (F x 4, -1: a triangle) uses."""
    edges = {}
    for row in faces:
        k = 4 if row[3] >= 0 else 3
        for i in range(k):
            e = tuple(sorted((row[i], row[(i + 1) % k])))
            edges[e] = edges.get(e, 0) + 1
    return {v for e, c in edges.items() if c == 1 for v in e}


def face_errors(tsm, model_path, png, fit_obj, wavelength):
    """Per face corner: |baked - true colour| (largest channel, 0-1), and whether the corner is
    on the face's UV border."""
    parts = tsm.load_model(str(model_path)).head
    fb = np.asarray(parts.face_begin)
    faces = np.asarray(parts.faces)[fb[0]:fb[1]]
    face_uvs = np.asarray(parts.face_uvs)[fb[0]:fb[1]]
    uvs = np.asarray(parts.uvs)
    fitted = np.asarray(tsm.read_mesh(str(fit_obj)).vertices)
    used = faces >= 0
    truth = colour_of(fitted[faces[used]], wavelength)
    baked = bilinear(read_png(png), uvs[face_uvs[used]]) / 255
    error = np.abs(baked - truth).max(axis=1)
    border = border_vertices(faces)
    on_border = np.array([v in border for v in faces[used]])
    return error, on_border


@pytest.mark.parametrize("kind", ["ply", "obj"])
def test_bake_matches_the_known_colour_over_the_face(tsm, cli, small_model, scans, tmp_path, kind):
    png, fit_obj, report = tmp_path / "face.png", tmp_path / "fit.obj", tmp_path / "report.json"
    run = bake(cli, small_model[0], scans["folder"] / f"scan.{kind}", scans["lm"], "--out", png,
               "--head-out", fit_obj, "--report", report)
    assert run.returncode == 0, run.stderr
    line = json.loads(run.stdout)
    assert line["texture"]["output"] == str(png) and line["texture"]["size"] == SIZE
    assert json.loads(report.read_text())["texture"]["sampled_texels"] > 0.7 * SIZE * SIZE
    error, border = face_errors(tsm, small_model[0], png, fit_obj, scans["wavelength"])
    # Where the scan covers the face (all but the outer rim and the mouth/eye rims).
    assert error[~border].mean() <= 0.02, error[~border].mean()
    assert np.percentile(error[~border], 95) <= 0.02
    # Along the face's UV border (the island's edge: the ICT face tile has no seam inside, so
    # this is where bilinear reads and mip-maps cross into the padding): measured 1.1 % mean,
    # 6 % at most (docs/texture.md).
    assert error[border].mean() <= 0.03, error[border].mean()
    assert error[border].max() <= 0.15, error[border].max()


def test_fit_texture_out_and_a_glb_that_wears_it(cli, small_model, scans, tmp_path):
    png, glb = tmp_path / "face.png", tmp_path / "head.glb"
    run = subprocess.run([cli, "fit", "--model", str(small_model[0]), "--scan",
                          str(scans["folder"] / "scan.ply"), "--landmarks", str(scans["lm"]),
                          "--out", str(glb), "--texture-out", str(png), "--texture-size", "256"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert read_png(png).shape == (256, 256, 3)
    issues = validate_glb(glb)
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:5]
    doc, _ = read_glb(glb)
    (image,) = doc["images"]
    assert image["mimeType"] == "image/png"
    face_material = doc["materials"][doc["meshes"][0]["primitives"][0]["material"]]
    assert face_material["pbrMetallicRoughness"]["baseColorTexture"]["index"] == 0
    neck_material = doc["materials"][doc["meshes"][1]["primitives"][0]["material"]]
    assert "baseColorTexture" not in neck_material["pbrMetallicRoughness"]


def one_line_error(run):
    assert run.returncode == 2 and run.stdout == ""
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tsplinemm: error: "), run.stderr
    return lines[0]


def test_cli_errors_are_one_line_and_leave_no_file(cli, small_model, scans, tmp_path):
    folder = tmp_path / "scan"
    folder.mkdir()
    for name in ("scan.obj", "scan.mtl", "scan.lm"):
        (folder / name).write_bytes((scans["folder"] / name).read_bytes())
    png = tmp_path / "face.png"
    # The MTL's image is missing: refused before the fit.
    message = one_line_error(bake(cli, small_model[0], folder / "scan.obj", folder / "scan.lm", "--out", png))
    assert "skin.png" in message and "material 'skin'" in message
    # A file that is not an image.
    (folder / "skin.png").write_text("not a png")
    message = one_line_error(bake(cli, small_model[0], folder / "scan.obj", folder / "scan.lm", "--out", png))
    assert "cannot read the image" in message
    # A scan without colour.
    (folder / "scan.mtl").write_text("newmtl skin\nKd 1 1 1\n")
    message = one_line_error(bake(cli, small_model[0], folder / "scan.obj", folder / "scan.lm", "--out", png))
    assert "no colours" in message
    # A bad size, and an output that is not a PNG.
    run = subprocess.run([cli, "bake-texture", "--model", str(small_model[0]), "--scan",
                          str(scans["folder"] / "scan.ply"), "--size", "8", "--out", str(png)],
                         capture_output=True, text=True)
    assert "--size" in one_line_error(run)
    run = bake(cli, small_model[0], scans["folder"] / "scan.ply", scans["lm"], "--out", tmp_path / "face.jpg")
    assert "use .png" in one_line_error(run)
    assert list(tmp_path.glob("face*")) == []


def test_binding_bakes_vertex_colours_onto_a_plane(tsm):
    """_tsplinemm.bake_texture on its own: a unit square in the scan's plane, 1 mm above a
    coloured scan square, takes the scan's colour texel for texel."""
    g = np.linspace(0, 1, 21)
    x, y = np.meshgrid(g, g)
    pts = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]
    tri = []
    for j in range(20):
        for i in range(20):
            a = j * 21 + i
            tri += [[a, a + 1, a + 22], [a, a + 22, a + 21]]
    scan = tsm.Mesh(pts, np.array(tri))
    scan.colours = np.c_[pts[:, 0], pts[:, 1], np.full(len(pts), 0.5)]
    quad = np.array([[0, 0, 0.001], [1, 0, 0.001], [1, 1, 0.001], [0, 1, 0.001]])
    image, report = tsm.bake_texture(quad, np.array([[0, 1, 2, 3]]), np.array([[0, 1, 2, 3]]),
                                     quad[:, :2], scan, size=64, padding=2)
    assert image.shape == (64, 64, 3) and image.dtype == np.float32
    assert report["sampled_texels"] == 64 * 64 and report["filled_texels"] == 0
    centres = (np.arange(64) + 0.5) / 64
    np.testing.assert_allclose(image[:, :, 0], np.tile(centres, (64, 1)), atol=1e-5)
    np.testing.assert_allclose(image[:, :, 1], np.tile(1 - centres[:, None], (1, 64)), atol=1e-5)
    with pytest.raises(ValueError, match="no colours"):
        tsm.bake_texture(quad, np.array([[0, 1, 2, 3]]), np.array([[0, 1, 2, 3]]), quad[:, :2],
                         tsm.Mesh(pts, np.array(tri)), size=64)


def symmetric_colour(points, plane_x, wavelength):
    """A left/right symmetric procedural colour (0-1): sinusoids of |x - plane_x| and y."""
    s = 2 * np.pi / wavelength
    x, y = np.abs(points[:, 0] - plane_x), points[:, 1]
    return np.stack([0.5 + 0.35 * np.cos(s * x), 0.5 + 0.35 * np.cos(s * y + 1.0),
                     0.5 + 0.3 * np.sin(s * (x + y) * 0.7)], axis=1)


def test_mirroring_fills_the_side_a_half_face_scan_misses(tsm, facekit, small_model):
    """A scan of one half of the face (and a strip across the middle), coloured symmetrically:
    the missed side's texels take the colour at their mirror point, far closer to the truth than
    the push-pull fill alone."""
    parts = tsm.load_model(str(small_model[0])).head
    fb = np.asarray(parts.face_begin)
    faces, face_uvs = np.asarray(parts.faces)[fb[0]:fb[1]], np.asarray(parts.face_uvs)[fb[0]:fb[1]]
    uvs = np.asarray(parts.uvs)
    template = np.asarray(parts.neutral)[:syn.FACE_VERTICES]
    plane_x = template[:, 0].mean()
    rng = np.random.default_rng(5)
    face, _ = syn.draw_face(facekit, rng, identity_scale=0.3)
    verts, tris = syn.subdivide(face, syn.face_triangles(facekit), rng)
    width = np.ptp(face[:, 0])
    seen = verts[tris, 0].min(axis=1) > plane_x - 0.05 * width  # one side and a strip of the other
    colour = symmetric_colour(verts, plane_x, 0.3 * width)
    pose = syn.random_pose(rng, units=10)  # the bake runs in the scan's frame
    scan = tsm.Mesh(syn.apply(pose, verts), tris[seen])
    scan.colours = colour
    mirror = tsm.mirror_vertices(template)
    assert (mirror >= 0).mean() > 0.95 and (mirror[mirror[mirror >= 0]] == np.flatnonzero(mirror >= 0)).mean() > 0.9
    used = faces >= 0
    corners = faces[used]
    missed = face[corners, 0] < plane_x - 0.15 * width  # well inside the side the scan misses
    truth = symmetric_colour(face[corners], plane_x, 0.3 * width)
    errors = {}
    for name, kwargs in (("mirror", dict(mirror=mirror)), ("fill only", {})):
        image, report = tsm.bake_texture(syn.apply(pose, face), faces, face_uvs, uvs, scan, size=256, **kwargs)
        baked = bilinear(image, uvs[face_uvs[used]])
        errors[name] = np.abs(baked - truth).max(axis=1)[missed].mean()
        assert (report["mirrored_texels"] > 0.3 * report["region_texels"]) == (name == "mirror")
    print(f"\nmissed side's mean error: mirrored {errors['mirror']:.4f}, fill only {errors['fill only']:.4f}")
    assert errors["mirror"] <= 0.03 and errors["mirror"] < 0.25 * errors["fill only"], errors


def test_a_jpeg_texture_bakes_like_the_png(tsm, small_model, scans, tmp_path):
    """The OBJ's MTL names a JPEG (the PNG's texels, quality 90, 4:2:0): the bake onto the face the
    scan was made from matches the PNG's bake within the JPEG's own error."""
    image_module = pytest.importorskip("PIL.Image")  # Debian's python3-pil writes the JPEG
    for name in ("scan.obj", "skin.png"):
        (tmp_path / name).write_bytes((scans["folder"] / name).read_bytes())
    image_module.fromarray(read_png(tmp_path / "skin.png")).save(tmp_path / "skin.jpg", quality=90)
    parts = tsm.load_model(str(small_model[0])).head
    fb = np.asarray(parts.face_begin)
    faces, face_uvs = np.asarray(parts.faces)[fb[0]:fb[1]], np.asarray(parts.face_uvs)[fb[0]:fb[1]]
    uvs = np.asarray(parts.uvs)
    used = faces >= 0
    truth = colour_of(scans["face"][faces[used]], scans["wavelength"])
    errors, textures = {}, {}
    for kind in ("png", "jpg"):
        (tmp_path / "scan.mtl").write_text(f"newmtl skin\nKd 1 1 1\nmap_Kd skin.{kind}\n")
        scan = tsm.read_mesh(str(tmp_path / "scan.obj"))
        textures[kind] = tsm.read_textures(str(tmp_path / "scan.obj"), scan)
        image, _ = tsm.bake_texture(scans["face"], faces, face_uvs, uvs, scan, textures=textures[kind], size=SIZE)
        errors[kind] = np.abs(bilinear(image, uvs[face_uvs[used]]) - truth).max(axis=1)
    # The JPEG's own error: its texels against the PNG's (largest channel, 0-1).
    jpeg_error = np.abs(textures["jpg"][0].astype(float) - textures["png"][0]).max(axis=2) / 255
    print(f"\nmean error png {errors['png'].mean():.4f}, jpg {errors['jpg'].mean():.4f}; "
          f"the JPEG's texels {jpeg_error.mean():.4f}")
    assert 0 < jpeg_error.mean() < 0.02  # a lossy copy, decoded
    assert errors["jpg"].mean() <= errors["png"].mean() + jpeg_error.mean()
    assert errors["jpg"].mean() <= 0.02
