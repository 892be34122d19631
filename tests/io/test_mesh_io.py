"""Mesh and scan files: OBJ, PLY (ascii, binary LE/BE) and STL (ascii, binary) readers and writers."""
import os
import random
import struct

import numpy as np
import pytest

# A unit cube with one quad split into two triangles: mixed quads and triangles, awkward decimals.
CUBE_VERTICES = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
    dtype=float,
) * np.array([1 / 3, 0.1, 12345.678901]) + np.array([-7.25, 1e-3, 2.0])
CUBE_POLYGONS = np.array(
    [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, -1], [2, 7, 6, -1], [3, 0, 4, 7]]
)


def cube_triangles():
    rows = []
    for a, b, c, d in CUBE_POLYGONS:
        rows.append([a, b, c])
        if d >= 0:
            rows.append([a, c, d])
    return np.array(rows)


@pytest.fixture
def cube(tsm):
    return tsm.Mesh(CUBE_VERTICES, polygons=CUBE_POLYGONS)


def triangle_soup(vertices, faces):
    """Triangles as sorted tuples of corner coordinates: compares geometry regardless of vertex order."""
    return sorted(tuple(map(tuple, vertices[f])) for f in faces)


def test_mesh_from_polygons_triangulates(cube):
    assert np.array_equal(cube.faces, cube_triangles())
    assert np.array_equal(cube.polygons, CUBE_POLYGONS)
    assert cube.normals.shape == (0, 3)


def test_obj_round_trip_keeps_quads(tsm, cube, tmp_path):
    path = tmp_path / "cube.obj"
    tsm.write_obj(path, cube)
    back = tsm.read_mesh(path)
    # tinyobjloader's double build keeps doubles, but its number parser is not correctly rounded:
    # the shortest round-trip text can come back a few ULPs off (relative error below 1e-15).
    np.testing.assert_allclose(back.vertices, CUBE_VERTICES, rtol=2e-15, atol=0)
    assert np.array_equal(back.polygons, CUBE_POLYGONS)
    assert np.array_equal(back.faces, cube_triangles())


def test_obj_with_normals_and_uppercase_extension(tsm, tmp_path):
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    mesh = tsm.Mesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]], normals=normals)
    path = tmp_path / "quad.OBJ"
    tsm.write_obj(path, mesh)
    assert "f 1//1 2//2 3//3" in path.read_text()
    back = tsm.read_mesh(path)
    assert np.array_equal(back.normals, normals)
    assert back.polygons.shape == (0, 4)  # all triangles: faces say everything


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian", "ascii"])
def test_ply_round_trip_is_exact(tsm, cube, tmp_path, fmt):
    path = tmp_path / f"cube_{fmt}.ply"
    tsm.write_ply(path, cube, format=fmt)
    assert f"format {fmt} 1.0" in path.read_bytes()[:200].decode("ascii", "replace")
    back = tsm.read_mesh(path)
    assert np.array_equal(back.vertices, CUBE_VERTICES)  # doubles, shortest round-trip text
    assert np.array_equal(back.polygons, CUBE_POLYGONS)
    assert np.array_equal(back.faces, cube_triangles())


def test_written_big_endian_ply_decodes_with_struct(tsm, cube, tmp_path):
    path = tmp_path / "be.ply"
    tsm.write_ply(path, cube, format="binary_big_endian")
    data = path.read_bytes()
    body = data[data.index(b"end_header\n") + len(b"end_header\n"):]
    first = struct.unpack(">3d", body[:24])
    assert first == tuple(CUBE_VERTICES[0])
    face_start = 24 * len(CUBE_VERTICES)
    assert struct.unpack(">B4i", body[face_start:face_start + 17]) == (4, *CUBE_POLYGONS[0])


def test_hand_written_big_endian_ply_with_extra_properties(tsm, tmp_path):
    vertices = [(1.5, -2.25, 3.0), (4.0, 5.5, -6.0), (7.0, 8.0, 9.125), (0.5, 0.25, 0.125)]
    header = (
        "ply\nformat binary_big_endian 1.0\ncomment made by hand\n"
        "element vertex 4\nproperty uchar red\nproperty float x\nproperty float y\nproperty float z\n"
        "property list uchar float weights\n"
        "element face 2\nproperty int flags\nproperty list uchar uint vertex_indices\n"
        "end_header\n"
    ).encode()
    body = b""
    for i, (x, y, z) in enumerate(vertices):
        body += struct.pack(">B3fB", 200 + i, x, y, z, i) + struct.pack(f">{i}f", *range(i))
    body += struct.pack(">iB3I", 7, 3, 0, 1, 2) + struct.pack(">iB4I", -1, 4, 0, 2, 3, 1)
    path = tmp_path / "be_hand.ply"
    path.write_bytes(header + body)
    mesh = tsm.read_mesh(path)
    assert np.array_equal(mesh.vertices, np.array(vertices))
    assert np.array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [0, 3, 1]])
    assert np.array_equal(mesh.polygons, [[0, 1, 2, -1], [0, 2, 3, 1]])


def test_ascii_ply_with_normals_colours_and_other_elements(tsm, tmp_path):
    text = """ply
format ascii 1.0
comment colours, quality, texture coordinates and an edge element the reader must step over
element vertex 3
property float x
property float y
property float z
property float nx
property float ny
property float nz
property uchar red
property uchar green
property uchar blue
property float quality
element face 1
property list uchar int vertex_indices
property list uchar float texcoord
element edge 1
property int vertex1
property int vertex2
end_header
0 0 0  0 0 1  255 0 0  0.5
1 0 0  0 0 1  0 255.0 0  1e-3
0 1 0  0 0.6 0.8  0 0 255  +2
3 2 1 0 6 0 0 1 0 0 1
0 1
"""
    path = tmp_path / "extra.ply"
    path.write_text(text)
    mesh = tsm.read_mesh(path)
    assert np.array_equal(mesh.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(mesh.normals, [[0, 0, 1], [0, 0, 1], [0, 0.6, 0.8]], rtol=1e-7)
    assert np.array_equal(mesh.faces, [[2, 1, 0]])


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
def test_point_cloud_ply_without_faces(tsm, tmp_path, fmt):
    points = np.random.default_rng(1).normal(size=(50, 3))
    path = tmp_path / "cloud.ply"
    tsm.write_ply(path, tsm.Mesh(points), format=fmt)
    assert b"element face" not in path.read_bytes()[:300]
    back = tsm.read_mesh(path)
    assert np.array_equal(back.vertices, points)
    assert back.faces.shape == (0, 3) and back.polygons.shape == (0, 4)


def test_binary_stl_round_trip_welds_vertices(tsm, cube, tmp_path):
    path = tmp_path / "cube.stl"
    tsm.write_stl(path, cube)
    assert path.stat().st_size == 84 + 50 * len(cube_triangles())
    back = tsm.read_mesh(path)
    assert back.vertices.shape == (8, 3)  # 36 corners welded back into the cube's 8 vertices
    assert len(back.faces) == len(cube_triangles())
    as_float = CUBE_VERTICES.astype(np.float32).astype(float)
    assert triangle_soup(back.vertices, back.faces) == triangle_soup(as_float, cube_triangles())
    # STL stores facet normals: the first one is the unit normal of the first triangle.
    stored = np.frombuffer(path.read_bytes()[84:96], dtype="<f4")
    a, b, c = CUBE_VERTICES[cube_triangles()[0]]
    expected = np.cross(b - a, c - a)
    np.testing.assert_allclose(stored, expected / np.linalg.norm(expected), atol=1e-6)


def test_ascii_stl_welds_shared_corners_and_signed_zero(tsm, tmp_path):
    text = """solid two triangles
  facet normal 0 0 1
    outer loop
      vertex 0 0 0
      vertex 1 0 0
      vertex 1 1 0
    endloop
  endfacet
  facet normal 0 0 1
    outer loop
      vertex -0.0 0 0
      vertex 1 1 0
      vertex 0 1 0.0
    endloop
  endfacet
endsolid two triangles
"""
    path = tmp_path / "two.stl"
    path.write_text(text)
    mesh = tsm.read_mesh(path)
    assert mesh.vertices.shape == (4, 3)
    assert np.array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3]])
    assert np.array_equal(mesh.vertices, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])


def test_binary_stl_starting_with_solid_is_read_as_binary(tsm, tmp_path):
    header = b"solid but binary".ljust(80, b" ")
    facet = struct.pack("<12fH", 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0)
    path = tmp_path / "solid_binary.stl"
    path.write_bytes(header + struct.pack("<I", 1) + facet)
    mesh = tsm.read_mesh(path)
    assert np.array_equal(mesh.vertices, [[0, 0, 0], [2, 0, 0], [0, 3, 0]])


def test_demo_face_scan_loads(tsm, scan_dir):
    mesh = tsm.read_mesh(scan_dir / "DemoFace_10K.obj")
    assert mesh.vertices.shape == (10000, 3)
    assert mesh.faces.shape == (18324, 3)
    assert mesh.faces.min() == 0 and mesh.faces.max() < 10000
    first = next(line for line in open(scan_dir / "DemoFace_10K.obj") if line.startswith("v "))
    np.testing.assert_allclose(mesh.vertices[0], [float(x) for x in first.split()[1:4]], rtol=1e-6)
    width = np.ptp(mesh.vertices[:, 0])
    assert 400 < width < 700  # mm: the scan is ~550 mm across with shoulders and hair


VALID_PLY_HEADER = "ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("garbage.ply", b"\x00\x01garbage" * 10, "not a PLY file"),
        ("empty.ply", b"", "not a PLY file"),
        ("no_end.ply", b"ply\nformat ascii 1.0\nelement vertex 3\n", "end_header"),
        ("no_format.ply", b"ply\nelement vertex 1\nproperty float x\nend_header\n", "format"),
        ("bad_type.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n", "unknown property type"),
        ("bad_count.ply", b"ply\nformat ascii 1.0\nelement vertex -4\nend_header\n", "not a non-negative whole number"),
        ("no_xyz.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float u\nend_header\n1\n", "x, y, z"),
        ("zero.ply", (VALID_PLY_HEADER.format(n=0) + "end_header\n").encode(), "0 vertices"),
        ("lying.ply", (VALID_PLY_HEADER.format(n=10**9) + "end_header\n").encode() + b"\0" * 120,
         "PLY header says 1000000000 vertices but the file holds"),
        ("short_ascii.ply", b"ply\nformat ascii 1.0\nelement vertex 100\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 1 1", "PLY header says 100 vertices but the file holds"),
        ("ascii_trunc.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n10.5 20.5 30.5 40.5 50.5 60.5 70.5 80.5\n", "ends inside 'vertex' 2 of 3"),
        ("ascii_word.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 zero 0\n", "'zero' is not a number"),
        ("nan.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 nan 0\n", "non-finite"),
        ("face_range.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n", "refers to vertex 3 but the file has 3 vertices"),
        ("face_two.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n", "2 corners"),
        ("cloud.xyz", b"1 2 3\n4 5 6\n", "unknown mesh extension '.xyz'"),
        ("noext", b"1 2 3\n", "unknown mesh extension"),
        ("words.obj", b"hello world\nthis is not a mesh\n", "0 vertices: is the file a point cloud without a header?"),
        ("face_range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "refers to vertex"),
        ("inf.obj", b"v 0 0 0\nv 1e999 0 0\n", "line 2: '1e999' is beyond the range of double"),
        ("short.stl", b"\x00" * 40, "not an STL file"),
        ("lying.stl", b"\x00" * 80 + struct.pack("<I", 1000) + b"\x00" * 50, "header says 1000 triangles"),
        ("square.stl", b"solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 1 1 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid\n", "4 vertices"),
        ("cut.stl", b"solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n", "ends inside a facet"),
        ("word.stl", b"solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 zero 0\n", "STL vertex needs 3 numbers"),
        ("nothing.stl", b"solid empty\nendsolid empty\n", "0 vertices"),
    ],
)
def test_bad_files_raise_value_error_with_reason(tsm, tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ValueError) as error:
        tsm.read_mesh(path)
    assert message in str(error.value)
    assert "\n" not in str(error.value)


def test_truncated_binary_ply_and_huge_face_list(tsm, cube, tmp_path):
    path = tmp_path / "cube.ply"
    tsm.write_ply(path, cube)
    data = path.read_bytes()
    truncated = tmp_path / "truncated.ply"
    truncated.write_bytes(data[:-5])
    with pytest.raises(ValueError, match="truncated"):
        tsm.read_mesh(truncated)
    # A face whose list count claims 200 int indices that are not there.
    header = VALID_PLY_HEADER.format(n=3) + "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    body = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + struct.pack("<B3i", 200, 0, 1, 2)
    (tmp_path / "list.ply").write_bytes(header.encode() + body)
    with pytest.raises(ValueError, match="does not fit"):
        tsm.read_mesh(tmp_path / "list.ply")


# Three vertices and a face around a line under test (line 4), so errors must name that line.
def obj_with_line_4(line):
    return f"v 0 0 0\nv 1 0 0\n# the line under test is next\n{line}\nv 0 1 0\nf 1 2 3\n"


@pytest.mark.parametrize(
    "line, message",
    [
        ("v nan 0 0", "vertex 2 has a non-finite coordinate 'nan'"),
        ("v 0 NaN 0", "vertex 2 has a non-finite coordinate 'NaN'"),
        ("v 0 0 inf", "vertex 2 has a non-finite coordinate 'inf'"),
        ("v -inf 0 0", "vertex 2 has a non-finite coordinate '-inf'"),
        ("v 1.0 abc 2.0", "'abc' is not a number"),
        ("v 1.0 2.0", "OBJ vertex has 2 numbers (expected x y z, x y z w or x y z r g b)"),
        ("v 1 2 3 4 5", "OBJ vertex has 5 numbers"),
        ("v", "OBJ vertex has 0 numbers"),
        ("v 15.05,29.6,119.7", "'15.05,29.6,119.7' is not a number (separate the numbers with spaces, not commas)"),
        ("v -61,6823 9,1567 -34,0349", "'-61,6823' is not a number: it looks like a decimal comma"),
        ("v 0x1p4 0 0", "'0x1p4' is not a number"),
        ("v 1.5abc 0 0", "'1.5abc' is not a number"),
        ("v +-1 0 0", "'+-1' is not a number"),
        ("v 0e2147483648 0 0", "'0e2147483648' has an exponent beyond the range of double"),
        ("v 0 0e500 0", "'0e500' has an exponent beyond the range of double"),
        ("v 0 0 0\0", "'0\\0' is not a number"),  # a NUL byte is shown, not cutting the message
        ("vn 0 0 nan", "normal 0 has a non-finite coordinate 'nan'"),
        ("vn 0 1", "OBJ normal has 2 numbers (expected x y z)"),
        ("vt 0.5 zero", "'zero' is not a number"),
        ("f 1.5 2 3", "face corner '1.5' is not v, v/vt, v//vn or v/vt/vn with whole-number indices"),
        ("f 1 2 99999999999999999999", "face refers to vertex 99999999999999999999, more than this reader supports"),
        ("f 1 2 3000000000", "face refers to vertex 3000000000, more than this reader supports"),
        ("f 0 1 2", "face refers to vertex 0 (OBJ counts from 1)"),
        ("f 1 2 -3", "face refers to vertex -3 but only 2 come before it"),
        ("f 1/1/1/1 2 3", "face corner '1/1/1/1' is not v, v/vt"),
        ("f 1// 2 3", "face corner '1//' is not v, v/vt"),
        ("f 1/x 2 3", "face corner '1/x' is not v, v/vt"),
        ("f 1 2", "OBJ face with fewer than 3 corners"),
        ("f 1 2 9", "face refers to vertex 9 but the file has 3 vertices"),
    ],
)
def test_obj_malformed_numbers_and_indices_are_errors_naming_the_line(tsm, tmp_path, line, message):
    """Each field is parsed whole: no silent 0 for nan or a word, no missing z, no clamped index."""
    path = tmp_path / "bad.obj"
    path.write_text(obj_with_line_4(line))
    with pytest.raises(ValueError) as error:
        tsm.read_mesh(path)
    assert f"'{path}' line 4: {message}" in str(error.value)
    assert "\n" not in str(error.value)


def test_obj_valid_number_and_corner_forms_are_read_exactly(tsm, tmp_path):
    text = (
        "# every form a scan exporter writes\r\n"
        "v 1.5 -2.25 3\r\n"
        "v\t+1e-3   2E+2\t-0.5 1.0\r\n"  # tabs, extra blanks, exponents, '+', a weight w
        "v 4 5 6 0.5 0.25 1\r\n"  # colour 0-1
        "v 7 8 9 255 128 0\r\n"  # colour 0-255
        "v .5 5. -7e-3  # a comment after the data\r\n"
        "vt 0 0\r\nvt 1 0 0\r\nvt 0.5\r\n"
        "vn 0 0 1\r\n"
        "f 1/1/1 2/2/1 3/3/1\r\n"
        "f 1//1 3//1 4//1\r\n"
        "f 1/1 4/2 5/3\r\n"
        "f -5 -1 -4\r\n"
        "f 1 2 3 4 5  # a comment after a face\r\n"
    )
    path = tmp_path / "forms.obj"
    path.write_bytes(text.encode())
    mesh = tsm.read_mesh(path)
    assert np.array_equal(
        mesh.vertices, [[1.5, -2.25, 3], [1e-3, 200, -0.5], [4, 5, 6], [7, 8, 9], [0.5, 5, -7e-3]]
    )
    assert np.array_equal(
        mesh.faces, [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [0, 1, 2], [0, 2, 3], [0, 3, 4]]
    )


def test_obj_face_of_more_than_255_corners(tsm, tmp_path):
    path = tmp_path / "big.obj"
    path.write_text("".join(f"v {k} {k % 7} 0\n" for k in range(300)) + "f " + " ".join(map(str, range(1, 301))) + "\n")
    # tinyobjloader stores a face's corner count in one byte; such a face is refused, not misread.
    with pytest.raises(ValueError, match="OBJ has a face with more than 255 corners"):
        tsm.read_mesh(path)


def ascii_stl(triangles, end="endsolid s\n"):
    text = "solid s\n"
    for triangle in triangles:
        text += "  facet normal 0 0 1\n    outer loop\n"
        text += "".join("      vertex {} {} {}\n".format(*corner) for corner in triangle)
        text += "    endloop\n  endfacet\n"
    return text + end


TWO_TRIANGLES = [[(0, 0, 0), (1, 0, 0), (1, 1, 0)], [(0, 0, 0), (1, 1, 0), (0, 1, 0)]]
ASCII_PLY_TRIANGLE = (
    "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
)


@pytest.mark.parametrize(
    "name, text",
    [
        ("first_line_v.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
        ("ascii.ply", ASCII_PLY_TRIANGLE),
        ("ascii.stl", ascii_stl(TWO_TRIANGLES)),
        ("crlf.stl", ascii_stl(TWO_TRIANGLES).replace("\n", "\r\n")),
    ],
)
def test_utf8_byte_order_mark_is_skipped_by_every_text_reader(tsm, tmp_path, name, text):
    plain, marked = tmp_path / f"plain_{name}", tmp_path / f"bom_{name}"
    plain.write_text(text)
    marked.write_bytes(b"\xef\xbb\xbf" + text.encode())
    expected, got = tsm.read_mesh(plain), tsm.read_mesh(marked)
    assert np.array_equal(got.vertices, expected.vertices)
    assert np.array_equal(got.faces, expected.faces)


def test_binary_stl_header_starting_with_bom_bytes_is_still_binary(tsm, tmp_path):
    facet = struct.pack("<12fH", 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0)
    path = tmp_path / "bom_header.stl"
    path.write_bytes(b"\xef\xbb\xbfsolid binary".ljust(80, b" ") + struct.pack("<I", 1) + facet)
    assert np.array_equal(tsm.read_mesh(path).vertices, [[0, 0, 0], [2, 0, 0], [0, 3, 0]])


@pytest.mark.parametrize(
    "cut_after, facet_line",
    [
        ("  facet normal 0 0 1\n", 9),  # the second facet begins on line 9
        ("    outer loop\n", 9),
        ("      vertex 1 1 0\n", 9),
        ("    endloop\n", 9),
        ("      vertex 0 1", 9),  # inside a vertex's numbers
        ("  endfac", 9),
    ],
)
def test_ascii_stl_cut_inside_a_facet_says_truncated(tsm, tmp_path, cut_after, facet_line):
    text = ascii_stl(TWO_TRIANGLES)
    second_facet = text.index("facet", text.index("endfacet") + 8)
    cut = text.index(cut_after, second_facet - 2) + len(cut_after)
    path = tmp_path / "cut.stl"
    path.write_text(text[:cut])
    with pytest.raises(ValueError) as error:
        tsm.read_mesh(path)
    assert str(error.value) == (
        f"'{path}': ASCII STL ends inside a facet (truncated file?): the facet on line {facet_line} has no endfacet"
    )


def test_ascii_stl_without_final_endsolid_is_read(tsm, tmp_path):
    path = tmp_path / "no_endsolid.stl"
    path.write_text(ascii_stl(TWO_TRIANGLES, end=""))
    assert tsm.read_mesh(path).faces.shape == (2, 3)


def binary_stl(triangle_count, stored_count, extra=b""):
    facets = b"".join(struct.pack("<12fH", 0, 0, 1, t, 0, 0, t + 1, 0, 0, t, 1, 0, 0) for t in range(triangle_count))
    return b"binary".ljust(80, b" ") + struct.pack("<I", stored_count) + facets + extra


@pytest.mark.parametrize("triangles, stored", [(3, 1), (3, 0), (2, 1)])
def test_binary_stl_count_below_the_triangles_held_is_an_error(tsm, tmp_path, triangles, stored):
    path = tmp_path / "undercount.stl"
    path.write_bytes(binary_stl(triangles, stored))
    with pytest.raises(ValueError) as error:
        tsm.read_mesh(path)
    assert f"binary STL header says {stored} triangles but the file holds {triangles}" in str(error.value)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("extra", [1, 49, 60, 149])
def test_binary_stl_stray_trailing_bytes_are_accepted(tsm, tmp_path, extra):
    path = tmp_path / "padded.stl"
    path.write_bytes(binary_stl(2, 2, extra=b"\0" * extra))
    assert tsm.read_mesh(path).faces.shape == (2, 3)


def test_missing_file_and_folder(tsm, tmp_path):
    with pytest.raises(ValueError, match="No such file"):
        tsm.read_mesh(tmp_path / "missing.ply")
    folder = tmp_path / "folder.obj"
    folder.mkdir()
    with pytest.raises(ValueError, match="is a folder"):
        tsm.read_mesh(folder)


def test_corrupted_files_never_crash(tsm, cube, tmp_path):
    """Flip random bytes in valid files: each read must succeed or raise ValueError, never crash."""
    rng = random.Random(7)
    originals = {}
    for name, write in [
        ("c.ply", lambda p: tsm.write_ply(p, cube)),
        ("c_ascii.ply", lambda p: tsm.write_ply(p, cube, format="ascii")),
        ("c.stl", lambda p: tsm.write_stl(p, cube)),
        ("c.obj", lambda p: tsm.write_obj(p, cube)),
    ]:
        write(tmp_path / name)
        originals[name] = (tmp_path / name).read_bytes()
    outcomes = {"ok": 0, "error": 0}
    for trial in range(400):
        name = rng.choice(sorted(originals))
        data = bytearray(originals[name])
        for _ in range(rng.randint(1, 8)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        if rng.random() < 0.3:
            data = data[: rng.randrange(len(data))]
        path = tmp_path / f"fuzz_{trial}{os.path.splitext(name)[1]}"
        path.write_bytes(bytes(data))
        try:
            mesh = tsm.read_mesh(path)
            assert np.isfinite(mesh.vertices).all()
            assert mesh.faces.size == 0 or (0 <= mesh.faces.min() and mesh.faces.max() < len(mesh.vertices))
            outcomes["ok"] += 1
        except ValueError:
            outcomes["error"] += 1
    assert outcomes["error"] > 0 and outcomes["ok"] > 0


def test_failed_write_leaves_no_file_and_keeps_old_one(tsm, cube, tmp_path):
    with pytest.raises(ValueError, match="STL holds triangles"):
        tsm.write_stl(tmp_path / "cloud.stl", tsm.Mesh(CUBE_VERTICES))
    with pytest.raises(ValueError, match="cannot write"):
        tsm.write_ply(tmp_path / "no" / "such" / "dir.ply", cube)
    assert sorted(os.listdir(tmp_path)) == []
    keep = tmp_path / "keep.obj"
    keep.write_text("old")
    with pytest.raises(ValueError, match="unknown PLY format"):
        tsm.write_ply(keep, cube, format="binary")
    assert keep.read_text() == "old"
    assert sorted(os.listdir(tmp_path)) == ["keep.obj"]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"vertices": np.zeros((4, 2))}, "vertices must have shape (n, 3), got (4, 2)"),
        ({"vertices": np.zeros(6)}, "vertices must have shape (n, 3), got (6,)"),
        ({"vertices": [["a", "b", "c"]]}, "real numbers"),
        ({"vertices": np.zeros((0, 3))}, "0 vertices"),
        ({"vertices": [[0, 0, np.inf]]}, "non-finite"),
        ({"vertices": np.zeros((3, 3)), "faces": [[0, 1, 2.0]]}, "faces must hold integers"),
        ({"vertices": np.zeros((3, 3)), "faces": [[0, 1, 3]]}, "refers to vertex 3"),
        ({"vertices": np.zeros((3, 3)), "faces": [[0, 1, 2, 0]]}, "faces must have shape (n, 3)"),
        ({"vertices": np.zeros((3, 3)), "faces": [[0, 1, 2**40]]}, "32-bit"),
        ({"vertices": np.zeros((3, 3)), "normals": np.zeros((2, 3))}, "2 normals for 3 vertices"),
        ({"vertices": np.zeros((3, 3)), "polygons": [[0, 1, 2, 3]]}, "polygon 0 refers to vertex 3"),
    ],
)
def test_mesh_rejects_bad_arrays_with_value_error(tsm, kwargs, message):
    with pytest.raises(ValueError) as error:
        tsm.Mesh(**kwargs)
    assert message in str(error.value)


def test_mesh_attributes_are_read_only_views_and_validated_on_assignment(tsm, cube):
    with pytest.raises(ValueError):
        cube.vertices[0, 0] = 5.0  # a read-only view of the C++ array
    with pytest.raises(ValueError, match="refers to vertex 8"):
        cube.faces = [[0, 1, 8]]
    assert np.array_equal(cube.faces, cube_triangles())  # unchanged after the failed assignment
    cube.faces = [[0, 1, 2]]
    assert cube.polygons.shape == (0, 4)  # stale quads dropped
    cube.vertices = CUBE_VERTICES * 2
    assert np.array_equal(cube.vertices, CUBE_VERTICES * 2)
