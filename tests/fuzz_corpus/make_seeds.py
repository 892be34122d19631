"""Writes the fuzzers' seed corpus (tests/fuzz_corpus/<target>/) and its expectations.

Every seed is a small real-format file written here by hand (struct / text, not by the library's
own writers), plus edge cases. expected.txt says what each seed must give: `ok A B` (meshes:
vertices, triangles; landmarks: count, first index; model: control points, template vertices) or
`error MESSAGE` (a substring of the one-line error). native/tests/test_fuzz_corpus.cpp replays
every file of every target and checks these lines; files not listed there (crash reproducers,
corpus entries the fuzzers found) must just parse or raise tsplinemm::Error.

Run from the repository root: /usr/bin/python3 tests/fuzz_corpus/make_seeds.py [build dir]
(the model seed takes its T-mesh from the built module's regular_tmesh).
"""
import json
import struct
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
EXPECTED = []


def seed(target, name, data, expect):
    """Writes one seed; `expect` is ('ok', a, b) or ('error', message)."""
    path = HERE / target / name
    path.parent.mkdir(exist_ok=True)
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    EXPECTED.append(f"{target}/{name} " + " ".join(str(x) for x in expect))


TETRA = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
TETRA_FACES = [(0, 2, 1), (0, 1, 3), (1, 2, 3), (0, 3, 2)]
CUBE = [(x, y, z) for z in (0, 1) for y in (0, 1) for x in (0, 1)]
CUBE_QUADS = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (1, 3, 7, 5), (3, 2, 6, 7), (2, 0, 4, 6)]
XYZ = "property float x\nproperty float y\nproperty float z\n"


def obj_seeds():
    v = "".join(f"v {x} {y} {z}\n" for x, y, z in TETRA)
    seed("obj", "tetra.obj", "# tetrahedron\n" + v + "".join(f"f {a+1} {b+1} {c+1}\n" for a, b, c in TETRA_FACES), ("ok", 4, 4))
    cube = "o cube\n" + "".join(f"v {x} {y} {z}\n" for x, y, z in CUBE) + "vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\ng sides\nusemtl none\ns off\n"
    cube += "".join("f " + " ".join(f"{i+1}/{k%3+1}/1" for k, i in enumerate(q)) + "\n" for q in CUBE_QUADS)
    seed("obj", "cube_quads_uv_normals.obj", cube.replace("\n", "\r\n"), ("ok", 8, 12))
    seed("obj", "negative_indices.obj", v + "f -4 -3 -2\nf -4 -2 -1\n", ("ok", 4, 2))
    seed("obj", "pentagon.obj", "".join(f"v {k} {k*k} 0\n" for k in range(5)) + "f 1 2 3 4 5\n", ("ok", 5, 3))
    seed("obj", "point_cloud_normals.obj", v + "vn 0 0 1\n" * 4, ("ok", 4, 0))
    seed("obj", "exponents.obj", "v 1e-30 -2.5E+3 .5\nv 1e30 0 0\nv 0 1 0\nf 1 2 3\n", ("ok", 3, 1))
    seed("obj", "face_range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", ("error", "refers to vertex"))
    seed("obj", "words.obj", "hello world\nthis is not a mesh\n", ("error", "0 vertices"))
    seed("obj", "empty.obj", "", ("error", "0 vertices"))
    seed("obj", "inf.obj", "v 0 0 0\nv 1e999 0 0\n", ("error", "line 2: '1e999' is beyond the range of double"))
    seed("obj", "two_corners.obj", "v 0 0 0\nv 1 0 0\nf 1 2\n", ("error", "fewer than 3 corners"))
    big = "".join(f"v {k} {k % 7} 0\n" for k in range(259)) + "f " + " ".join(str(k + 1) for k in range(259)) + "\nf 1 2 3\n"
    seed("obj", "face_259_corners.obj", big, ("error", "more than 255 corners"))
    # tinyobjloader extensions and number forms that hit its undefined behaviour (fuzz_obj).
    seed("obj", "vertex_weights_and_other_lines.obj",
         "v 0 0 0\nv 1 0 0\nv 0 1 0\nvw 0 1e308 1\nvp 0.5 0.5\nl 1 2\np 3\nt crease 1/0/0 5\nf 1 2 3\n", ("ok", 3, 1))
    seed("obj", "huge_exponent.obj", "v 0 0 0\nv 1 0 0\nv 1e2147483648 0 0\nf 1 2 3\n", ("error", "line 3: '1e2147483648' is beyond the range of double"))
    seed("obj", "cr_line_breaks.obj", "v 0 0 0\rv 1 0 0\r\nv 0 1 0\rf 1 2 3", ("ok", 3, 1))
    seed("obj", "mtllib_elsewhere.obj", "mtllib /etc/passwd\nusemtl root\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", ("ok", 3, 1))


def ply_header(fmt, n_vertices, vertex_props=XYZ, faces=None, face_prop="property list uchar int vertex_indices\n", extra=""):
    text = f"ply\nformat {fmt} 1.0\ncomment seed\nelement vertex {n_vertices}\n{vertex_props}"
    if faces is not None:
        text += f"element face {faces}\n{face_prop}"
    return (text + extra + "end_header\n").encode()


def ply_seeds():
    # ascii: a tetrahedron, then a cube of quads with normals, colours and an extra element.
    body = "".join(f"{x} {y} {z}\n" for x, y, z in TETRA) + "".join(f"3 {a} {b} {c}\n" for a, b, c in TETRA_FACES)
    seed("ply", "ascii_tetra.ply", ply_header("ascii", 4, faces=4) + body.encode(), ("ok", 4, 4))
    props = XYZ + "property float nx\nproperty float ny\nproperty float nz\nproperty uchar red\n"
    body = "".join(f"{x} {y} {z} 0 0 1 255.0\n" for x, y, z in CUBE) + "".join("4 " + " ".join(map(str, q)) + "\n" for q in CUBE_QUADS)
    body += "0 1\n2 3\n"
    seed("ply", "ascii_cube_normals_colours.ply",
         ply_header("ascii", 8, props, faces=6, extra="element edge 2\nproperty int vertex1\nproperty int vertex2\n").replace(b"\n", b"\r\n")
         + body.encode(), ("ok", 8, 12))
    seed("ply", "ascii_point_cloud.ply", ply_header("ascii", 3) + b"+1 2 3\n4.5 -5e-3 6\n7 8 9\n", ("ok", 3, 0))
    # binary: little endian floats + uchar/int lists, big endian doubles + extra list, int16 lists.
    for fmt, order, name in [("binary_little_endian", "<", "binary_le_tetra.ply"), ("binary_big_endian", ">", "binary_be_tetra.ply")]:
        data = b"".join(struct.pack(order + "3f", *p) for p in TETRA)
        data += b"".join(struct.pack(order + "B3i", 3, *f) for f in TETRA_FACES)
        seed("ply", name, ply_header(fmt, 4, faces=4) + data, ("ok", 4, 4))
    props = "property double x\nproperty double y\nproperty double z\nproperty list uchar float extra\n"
    data = b"".join(struct.pack(">3dB2f", *p, 2, 0.5, 0.25) for p in CUBE)
    data += b"".join(struct.pack(">H4h", 4, *q) for q in CUBE_QUADS)
    seed("ply", "binary_be_cube_quads.ply",
         ply_header("binary_big_endian", 8, props, faces=6, face_prop="property list ushort short vertex_index\n") + data,
         ("ok", 8, 12))
    seed("ply", "binary_le_point_cloud.ply", ply_header("binary_little_endian", 2) + struct.pack("<6f", 1, 2, 3, 4, 5, 6), ("ok", 2, 0))
    # Edge cases.
    seed("ply", "lying_count.ply", ply_header("binary_little_endian", 10**9) + b"\0" * 120, ("error", "PLY header says 1000000000 vertices"))
    seed("ply", "huge_count.ply", ply_header("binary_little_endian", 2**64 - 1) + b"\0" * 12, ("error", "more than this reader supports"))
    seed("ply", "count_overflow.ply", ply_header("binary_little_endian", 2**64), ("error", "not a non-negative whole number"))
    data = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + struct.pack("<B3i", 200, 0, 1, 2)
    seed("ply", "huge_face_list.ply", ply_header("binary_little_endian", 3, faces=1) + data, ("error", "does not fit"))
    data = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + struct.pack("<i3i", -5, 0, 1, 2)
    seed("ply", "negative_list_count.ply",
         ply_header("binary_little_endian", 3, faces=1, face_prop="property list int int vertex_indices\n") + data, ("error", "list of -5 items"))
    seed("ply", "face_range.ply", ply_header("ascii", 3, faces=1) + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n", ("error", "refers to vertex 3 but the file has 3 vertices"))
    seed("ply", "float_indices.ply", ply_header("ascii", 3, faces=1, face_prop="property list uchar float vertex_indices\n") + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
         ("error", "integer item type"))
    seed("ply", "no_end_header.ply", b"ply\nformat ascii 1.0\nelement vertex 3\n", ("error", "end_header"))
    seed("ply", "no_xyz.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float u\nend_header\n1\n", ("error", "x, y, z"))
    seed("ply", "nan.ply", ply_header("ascii", 1) + b"0 nan 0\n", ("error", "non-finite"))
    seed("ply", "truncated_ascii.ply", ply_header("ascii", 3) + b"10.5 20.5 30.5 40.5 50.5 60.5 70.5 80.5\n", ("error", "ends inside 'vertex' 2 of 3"))
    seed("ply", "future_format.ply", b"ply\nformat ascii 2.0\nend_header\n", ("error", "expected 'format"))
    seed("ply", "empty.ply", b"", ("error", "not a PLY file"))


def stl_binary(triangles, header=b"binary seed"):
    data = header.ljust(80, b"\0") + struct.pack("<I", len(triangles))
    for tri in triangles:
        data += struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *TETRA[i]) for i in tri) + b"\0\0"
    return data


def stl_seeds():
    text = "solid tetra\n" + "".join(
        "  facet normal 0 0 0\n    outer loop\n" + "".join(f"      vertex {x} {y} {z}\n" for x, y, z in (TETRA[i] for i in f))
        + "    endloop\n  endfacet\n" for f in TETRA_FACES) + "endsolid tetra\n"
    seed("stl", "ascii_tetra.stl", text, ("ok", 4, 4))
    seed("stl", "ascii_upper_signed_zero.stl", text.upper().replace("VERTEX 0.0 0.0 0.0", "VERTEX -0.0 +0.0 0").replace("\n", "\r\n"), ("ok", 4, 4))
    seed("stl", "binary_tetra.stl", stl_binary(TETRA_FACES), ("ok", 4, 4))
    seed("stl", "binary_says_solid.stl", stl_binary(TETRA_FACES, b"solid but binary"), ("ok", 4, 4))
    seed("stl", "lying_count.stl", b"\0" * 80 + struct.pack("<I", 1000) + b"\0" * 50, ("error", "header says 1000 triangles"))
    seed("stl", "max_count.stl", b"\0" * 80 + struct.pack("<I", 2**32 - 1) + b"\0" * 50, ("error", "header says 4294967295 triangles"))
    seed("stl", "square_facet.stl", "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 1 1 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid\n", ("error", "4 vertices"))
    seed("stl", "cut.stl", "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n", ("error", "ends inside a facet"))
    seed("stl", "word.stl", "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 zero 0\n", ("error", "STL vertex needs 3 numbers"))
    seed("stl", "nothing.stl", "solid empty\nendsolid empty\n", ("error", "0 vertices"))
    seed("stl", "short.stl", b"\0" * 40, ("error", "not an STL file"))


def landmark_seeds():
    full = "# iBUG-68, 0-based\n" + "".join(f"{i} {i * 0.5} {-i} {1e-3 * i}\n" for i in range(68))
    seed("landmarks", "all_68.txt", full, ("ok", 68, 0))
    seed("landmarks", "five_commas_crlf_bom.txt", "\ufeff# header\r\n30, 0, 0, 10\r\n\r\n48,\t-3, -4, 8 # mouth\r\n54 3 -4 8\r\n36 -4.5 3 7\r\n45 +4.5 3 7\r\n".encode(), ("ok", 5, 30))
    seed("landmarks", "index_68.txt", "68 0 0 0\n", ("error", "outside 0..67"))
    seed("landmarks", "negative.txt", "-1 0 0 0\n", ("error", "outside 0..67"))
    seed("landmarks", "repeated.txt", "30 0 0 0\n30 1 1 1\n", ("error", "already given on line 1"))
    seed("landmarks", "nan.txt", "30 nan 0 0\n", ("error", "not finite"))
    seed("landmarks", "huge.txt", "30 1e999 0 0\n", ("error", "is not a number"))
    seed("landmarks", "three_values.txt", "30 0 0\n", ("error", "expected INDEX X Y Z"))
    seed("landmarks", "header_line.txt", "index x y z\n30 0 0 0\n", ("error", "is not a whole number"))
    seed("landmarks", "comments_only.txt", "# nothing here\n\n", ("error", "holds no landmarks"))
    seed("landmarks", "empty.txt", "", ("error", "holds no landmarks"))


# ---------------------------------------------------------------------------------------------
# Model files: an independent writer of the .tsmm layout (model_file.h).

def fnv1a(data):
    h = 1469598103934665603
    for b in data:
        h = ((h ^ b) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def model_bytes(arrays, names=(["identity000"], ["jawOpen"]), version=1, table_edit=None):
    """arrays: list of (name, 'f8'|'i4', rows, cols, flat values) -> file bytes."""
    table, data = [], b""
    for name, dtype, rows, cols, values in arrays:
        data += b"\0" * (-len(data) % 8)
        raw = struct.pack(f"<{len(values)}{'d' if dtype == 'f8' else 'i'}", *values)
        table.append({"name": name, "dtype": dtype, "shape": [rows, cols], "offset": len(data), "nbytes": len(raw)})
        data += raw
    if table_edit:
        table_edit(table)
    header = {"arrays": table, "identity_names": names[0], "expression_names": names[1],
              "shape_unit_names": ["A", "B1", "B2", "C", "D1", "D2", "E", "F", "G"],
              "metadata": {"source": "tests/fuzz_corpus/make_seeds.py"}}
    text = json.dumps(header, separators=(",", ":")).encode()
    out = b"TSMMODEL" + struct.pack("<IQ", version, len(text)) + text + data
    return out + struct.pack("<Q", fnv1a(out))


def tiny_model_arrays(tsm):
    t = tsm.regular_tmesh((0.0, 0.0, 1.0, 1.0), 1, 1)
    n = t.control_points
    flat = lambda a: [float(x) for x in a.reshape(-1)] if a.dtype.kind == "f" else [int(x) for x in a.reshape(-1)]
    mean = [[s, u, 0.1 * s * u] for s, u in t.knots]
    params = [(0.25, 0.25), (0.75, 0.25), (0.75, 0.75), (0.25, 0.75)]
    landmarks = [-1] * 68
    landmarks[30], landmarks[48], landmarks[54] = 0, 1, 2
    return n, [
        ("tmesh_domain", "f8", 1, 4, list(t.domain)),
        ("tmesh_cells", "f8", len(t.cells), 4, flat(t.cells)),
        ("tmesh_cell_depth", "i4", 1, 1, [0]),
        ("tmesh_knots", "f8", n, 2, flat(t.knots)),
        ("tmesh_knot_s", "f8", n, 5, flat(t.knot_s)),
        ("tmesh_knot_t", "f8", n, 5, flat(t.knot_t)),
        ("tmesh_copy_of", "i4", n, 1, flat(t.copy_of)),
        ("tmesh_edges", "i4", len(t.edges), 2, flat(t.edges)),
        ("mean", "f8", n, 3, [x for row in mean for x in row]),
        ("identity_basis", "f8", 3 * n, 1, [0.01 * k for k in range(3 * n)]),
        ("expression_basis", "f8", 3 * n, 1, [(-1) ** k * 0.02 for k in range(3 * n)]),
        ("shape_unit", "i4", n, 1, [k % 9 for k in range(n)]),
        ("template_faces", "i4", 2, 4, [0, 1, 2, 3, 0, 2, 3, -1]),
        ("template_params", "f8", 4, 2, [x for p in params for x in p]),
        ("template_vertex_ids", "i4", 4, 1, [0, 1, 2, 3]),
        ("landmark_vertices", "i4", 68, 1, landmarks),
        ("landmark_params", "f8", 68, 2, [0.5] * 136),
    ]


def model_seeds(tsm):
    n, arrays = tiny_model_arrays(tsm)
    good = model_bytes(arrays)
    seed("model", "tiny.model", good, ("ok", n, 4))
    seed("model", "no_modes.model", model_bytes(
        [a if a[0] not in ("identity_basis", "expression_basis") else (a[0], "f8", 3 * n, 0, []) for a in arrays], names=([], [])), ("ok", n, 4))

    def edited(name, **changes):
        def edit(table):
            for entry in table:
                if entry["name"] == name:
                    entry.update(changes)
        return model_bytes(arrays, table_edit=edit)

    seed("model", "future_version.model", model_bytes(arrays, version=3), ("error", "written by a newer tsplinemm (format version 3)"))
    seed("model", "version_0.model", model_bytes(arrays, version=0), ("error", "invalid format version 0"))
    seed("model", "truncated.model", good[: len(good) // 2], ("error", "corrupt or truncated"))
    seed("model", "flipped_bit.model", good[:100] + bytes([good[100] ^ 1]) + good[101:], ("error", "checksum mismatch"))
    seed("model", "not_a_model.model", b"v 1 2 3\n" * 10, ("error", "not a tsplinemm model"))
    # Lying headers, checksum intact: each must be refused before anything is allocated.
    seed("model", "huge_array.model", edited("identity_basis", shape=[2**20, 2**20], nbytes=2**43),
         ("error", "does not fit in the file"))
    # 1824726041 x 1263665316 doubles = 2^64 + 32 bytes: a 64-bit product wraps to 32.
    seed("model", "shape_product_overflow.model", edited("identity_basis", shape=[1824726041, 1263665316], nbytes=32),
         ("error", "shape and byte count disagree"))
    seed("model", "absurd_rows.model", edited("mean", shape=[2**40, 3], nbytes=2**40 * 24), ("error", "more than this reader supports"))
    seed("model", "negative_rows.model", edited("mean", shape=[-1, 3]), ("error", "non-negative whole numbers"))
    seed("model", "float_rows.model", edited("mean", shape=[1e300, 3]), ("error", "non-negative whole numbers"))
    seed("model", "offset_past_end.model", edited("mean", offset=2**64 - 8), ("error", "does not fit in the file"))
    seed("model", "wrong_columns.model", edited("tmesh_knot_s", shape=[n * 5 // 4, 4]), ("error", "has 4 columns, expected 5"))
    seed("model", "wrong_dtype.model", edited("mean", dtype="i4"), ("error", "does not have type f8"))
    nested = 0
    for _ in range(40):
        nested = [nested]
    deep = json.dumps({"arrays": [], "metadata": nested}).encode()
    out = b"TSMMODEL" + struct.pack("<IQ", 1, len(deep)) + deep
    seed("model", "deep_header.model", out + struct.pack("<Q", fnv1a(out)), ("error", "nested deeper than"))
    bad_face = [a if a[0] != "template_faces" else (a[0], "i4", 1, 4, [0, 1, -1, 2]) for a in arrays]
    seed("model", "face_minus_one_corner.model", model_bytes(bad_face), ("error", "template face indices"))


def main():
    build = Path(sys.argv[1] if len(sys.argv) > 1 else HERE.parent.parent / "build").resolve()
    sys.path.insert(0, str(build))
    import _tsplinemm as tsm

    obj_seeds()
    ply_seeds()
    stl_seeds()
    landmark_seeds()
    model_seeds(tsm)
    (HERE / "expected.txt").write_text(
        "# Written by make_seeds.py: <target>/<seed> ok A B | error MESSAGE (see there)\n" + "\n".join(EXPECTED) + "\n")
    print(f"{len(EXPECTED)} seeds")


if __name__ == "__main__":
    main()
