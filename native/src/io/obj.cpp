#include <tiny_obj_loader.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <istream>
#include <string>
#include <string_view>
#include <vector>

#include "mesh_formats.h"
#include "text_fields.h"
#include "tsplinemm/core/error.h"

namespace tsplinemm::io {
namespace {

// ---------------------------------------------------------------------------------------------
// OBJ through tinyobjloader (its double-precision build), after one pass over the text.

// tinyobjloader 2.0.0rc10 is lenient where a scan must not be. A number field it cannot read
// becomes 0 and one with more after the number is cut short ("nan", a word and "0x1p4" give 0,
// "1,5" gives 1, "1.5abc" gives 1.5), a missing coordinate becomes 0, and face indices go through
// atoi ("1.5" is 1, an index past the int range wraps, a negative one reaching before the first
// vertex stays negative). It also has undefined behaviour on inputs a scan never needs (found by
// fuzz_obj): a signed overflow on exponents past the int range (1e2147483648), and float-to-int
// casts of `vw` (vertex weight) joint ids. So before it sees the text, prepare_obj_text goes over
// the lines once:
//  * every field of a v, vn, vt or f line is checked with parse_field (text_fields.h), and a field
//    or a count tinyobjloader would misread is an error naming the line;
//  * every other line becomes a comment (o, g, s, usemtl, mtllib, l, p, vw, ... hold nothing a
//    scan needs), and a comment after the data of a v, vn, vt or f line is blanked (tinyobjloader
//    would read its '#' as a face index of 0).
// Line numbers stay as they were: both take \n, \r\n and a lone \r as line breaks, and ' ' and
// '\t' as blanks.

// Why an OBJ field is not a number, with a hint for the two usual causes: decimal commas (a German
// or French locale's export) and commas between the numbers.
std::string obj_number_problem(std::string_view field, FieldResult result) {
  const std::string shown = "'" + std::string(field.substr(0, 40)) + "'";
  if (result == FieldResult::kOutOfRange) return shown + " is beyond the range of double";
  if (field.find(',') == std::string_view::npos) return shown + " is not a number";
  std::string dotted(field);
  std::replace(dotted.begin(), dotted.end(), ',', '.');
  double value;
  if (parse_whole(dotted, &value)) {
    return shown + " is not a number: it looks like a decimal comma (export with '.' as the " +
           "decimal separator)";
  }
  return shown + " is not a number (separate the numbers with spaces, not commas)";
}

// Whether a number's written exponent is beyond +-400 (`field` is a number parse_field read). No
// double needs one, but a zero or a long mantissa can carry one ("0e2147483648"), and
// tinyobjloader computes 5^exponent: past the int range that overflows an int, and past about 440
// it is inf or 0, so the number comes back as inf, nan or 0.
bool has_huge_exponent(std::string_view field) {
  size_t digits = field.size();
  while (digits > 0 && field[digits - 1] >= '0' && field[digits - 1] <= '9') --digits;
  size_t mark = digits;
  if (mark > 0 && (field[mark - 1] == '+' || field[mark - 1] == '-')) --mark;
  if (mark == 0 || (field[mark - 1] != 'e' && field[mark - 1] != 'E')) return false;
  while (digits < field.size() && field[digits] == '0') ++digits;
  const std::string_view exponent = field.substr(digits);
  return exponent.size() > 3 || (exponent.size() == 3 && exponent > "400");
}

// Splits a face corner (v, v/vt, v//vn or v/vt/vn) at its slashes; false when it is malformed.
bool split_face_corner(std::string_view corner, std::string_view parts[3], size_t* count) {
  *count = 0;
  for (;;) {
    const size_t slash = corner.find('/');
    parts[(*count)++] = corner.substr(0, slash);
    if (slash == std::string_view::npos) break;
    if (*count == 3) return false;  // a fourth part
    corner.remove_prefix(slash + 1);
  }
  // Only the vt of v//vn may be empty.
  return !parts[0].empty() && !parts[*count - 1].empty();
}

// Character classes for prepare_obj_text's scan.
enum ObjChar : uint8_t { kPlain, kBlank, kLineBreak, kComment, kExponent, kNul };
constexpr std::array<ObjChar, 256> kObjChars = [] {
  std::array<ObjChar, 256> classes{};
  classes[' '] = classes['\t'] = kBlank;
  classes['\n'] = classes['\r'] = kLineBreak;
  classes['#'] = kComment;
  classes['e'] = classes['E'] = kExponent;
  classes['\0'] = kNul;
  return classes;
}();

// What the pass keeps of the lines it turns into comments: the mtllib files, the usemtl names
// and the material of each f line (an index into names, -1 before any usemtl).
struct ObjMaterials {
  std::vector<std::string> libraries, names;
  std::vector<int> face_material;
};

// The pass described above, in place. `path` only names the source in messages.
void prepare_obj_text(std::string* text_in, const std::string& path, ObjMaterials* materials) {
  int current_material = -1;
  std::string& text = *text_in;
  int64_t vertex_count = 0, normal_count = 0, texcoord_count = 0;
  // Faces that refer to a vertex not read yet (allowed: it may come later), as line and greatest
  // index, checked against the file's vertex count at the end.
  std::vector<std::pair<int, int64_t>> forward_references;
  std::vector<std::string_view> fields;
  int line_number = 0;
  const auto fail = [&](std::string problem) {
    // A field quoted in `problem` may hold a NUL byte, which would cut the message short.
    for (size_t nul = problem.find('\0'); nul != std::string::npos; nul = problem.find('\0', nul)) {
      problem.replace(nul, 1, "\\0");
    }
    return Error("'" + path + "' line " + std::to_string(line_number) + ": " + problem);
  };
  const auto numbers = [](size_t count) {
    return std::to_string(count) + (count == 1 ? " number" : " numbers");
  };
  // Checks a 1-based index, or a negative one counting back from the last of the `so_far` read so
  // far; returns it.
  const auto check_index = [&](std::string_view corner, std::string_view field, int64_t so_far,
                               const char* what) -> int64_t {
    int64_t index = 0;
    const FieldResult result = parse_field(field, &index);
    if (result == FieldResult::kNotANumber) {
      throw fail("face corner '" + std::string(corner.substr(0, 40)) +
                 "' is not v, v/vt, v//vn or v/vt/vn with whole-number indices");
    }
    if (result == FieldResult::kOutOfRange || index > kMaxIndex || index < -kMaxIndex) {
      throw fail("face refers to " + std::string(what) + " " + std::string(field.substr(0, 40)) +
                 ", more than this reader supports (2^31 - 1)");
    }
    if (index == 0) throw fail("face refers to " + std::string(what) + " 0 (OBJ counts from 1)");
    if (-index > so_far) {
      throw fail("face refers to " + std::string(what) + " " + std::to_string(index) +
                 " but only " + std::to_string(so_far) + " come before it");
    }
    return index;
  };

  // One look at each character: split the line into fields, up to its line break or a '#'. The
  // string's terminating '\0' (at `stop`) ends the scan; any other '\0' is part of a field.
  const auto kind = [](const char* c) { return kObjChars[static_cast<unsigned char>(*c)]; };
  char* const stop = text.data() + text.size();
  for (char* p = text.data(); p < stop;) {
    ++line_number;
    fields.clear();
    bool exponent = false;  // an 'e' or 'E' somewhere on the line
    char* comment = nullptr;
    for (;;) {
      while (kind(p) == kBlank) ++p;
      if (kind(p) == kLineBreak || p == stop) break;
      if (kind(p) == kComment) {
        comment = p;
        p = static_cast<char*>(std::memchr(p, '\n', stop - p));
        if (!p) p = stop;
        if (void* cr = std::memchr(comment, '\r', p - comment)) p = static_cast<char*>(cr);
        break;
      }
      const char* field = p;
      for (;; ++p) {
        const ObjChar c = kind(p);
        if (c == kPlain || (c == kNul && p != stop)) continue;
        if (c != kExponent) break;
        exponent = true;
      }
      fields.emplace_back(field, p - field);
    }
    char* const line_end = p;
    if (p < stop && *p == '\r') ++p;
    if (p < stop && *p == '\n') ++p;

    if (fields.empty()) continue;  // blank, or a comment line
    const std::string_view keyword = fields[0];
    const bool has_numbers = keyword == "v" || keyword == "vn" || keyword == "vt";
    if (!has_numbers && keyword != "f") {
      if ((keyword == "mtllib" || keyword == "usemtl") && fields.size() > 1) {
        // The rest of the line: a file or material name may hold spaces.
        const std::string rest(fields[1].data(),
                               fields.back().data() + fields.back().size() - fields[1].data());
        if (keyword == "mtllib") {
          materials->libraries.push_back(rest);
        } else {
          const auto known = std::find(materials->names.begin(), materials->names.end(), rest);
          current_material = static_cast<int>(known - materials->names.begin());
          if (known == materials->names.end()) materials->names.push_back(rest);
        }
      }
      text[keyword.data() - text.data()] = '#';
      continue;
    }
    if (comment) std::fill(comment, line_end, ' ');
    const size_t count = fields.size() - 1;

    if (has_numbers) {
      for (size_t k = 1; k < fields.size(); ++k) {
        double value = 0;
        const FieldResult result = parse_field(fields[k], &value);
        if (result != FieldResult::kOk) throw fail(obj_number_problem(fields[k], result));
        if (!std::isfinite(value)) {
          // Numbered from 0, as validate_mesh numbers vertices.
          const std::string what = keyword == "v" ? "vertex " + std::to_string(vertex_count)
                                   : keyword == "vn"
                                       ? "normal " + std::to_string(normal_count)
                                       : "texture coordinate " + std::to_string(texcoord_count);
          throw fail(what + " has a non-finite " + (keyword == "vt" ? "value" : "coordinate") +
                     " '" + std::string(fields[k].substr(0, 40)) + "'");
        }
        if (exponent && has_huge_exponent(fields[k])) {
          throw fail("'" + std::string(fields[k].substr(0, 40)) +
                     "' has an exponent beyond the range of double");
        }
      }
      if (keyword == "v") {
        // x y z, then an optional weight w or an r g b colour (both unused here).
        if (count != 3 && count != 4 && count != 6) {
          throw fail("OBJ vertex has " + numbers(count) +
                     " (expected x y z, x y z w or x y z r g b)");
        }
        ++vertex_count;
      } else if (keyword == "vn") {
        if (count != 3) throw fail("OBJ normal has " + numbers(count) + " (expected x y z)");
        ++normal_count;
      } else {
        if (count < 1 || count > 3) {
          throw fail("OBJ texture coordinate has " + numbers(count) +
                     " (expected u, u v or u v w)");
        }
        ++texcoord_count;
      }
      continue;
    }

    if (count < 3) throw fail("OBJ face with fewer than 3 corners (a face needs at least 3)");
    materials->face_material.push_back(current_material);
    int64_t greatest = 0;
    for (size_t k = 1; k < fields.size(); ++k) {
      const std::string_view corner = fields[k];
      std::string_view parts[3];
      size_t part_count = 0;
      if (!split_face_corner(corner, parts, &part_count)) {
        throw fail("face corner '" + std::string(corner.substr(0, 40)) +
                   "' is not v, v/vt, v//vn or v/vt/vn with whole-number indices");
      }
      greatest = std::max(greatest, check_index(corner, parts[0], vertex_count, "vertex"));
      if (part_count >= 2 && !parts[1].empty()) {
        check_index(corner, parts[1], texcoord_count, "texture coordinate");
      }
      if (part_count == 3) check_index(corner, parts[2], normal_count, "normal");
    }
    if (greatest > vertex_count) forward_references.emplace_back(line_number, greatest);
  }

  for (const auto& [line, index] : forward_references) {
    if (index > vertex_count) {
      throw Error("'" + path + "' line " + std::to_string(line) + ": face refers to vertex " +
                  std::to_string(index) + " but the file has " + std::to_string(vertex_count) +
                  " vertices");
    }
  }
}

}  // namespace

// `path` only names the source in messages.
Mesh parse_obj(std::string_view bytes, const std::string& path) {
  std::string text(strip_utf8_bom(bytes));
  ObjMaterials obj_materials;
  prepare_obj_text(&text, path, &obj_materials);
  // tinyobjloader reads a stream: one over `text` itself, where ObjReader::ParseFromString would
  // copy the text into a std::stringbuf first.
  struct TextBuffer : std::streambuf {
    explicit TextBuffer(std::string* text) {
      setg(text->data(), text->data(), text->data() + text->size());
    }
  } buffer(&text);
  std::istream stream(&buffer);
  tinyobj::attrib_t attrib;
  std::vector<tinyobj::shape_t> shapes;
  std::vector<tinyobj::material_t> materials;
  std::string warning, error;
  // No material reader (mtllib lines are comments by now); triangulate = false keeps quads, as we
  // fan-triangulate ourselves; no default vertex colours.
  if (!tinyobj::LoadObj(&attrib, &shapes, &materials, &warning, &error, &stream, nullptr, false,
                        false)) {
    error.erase(std::remove(error.begin(), error.end(), '\n'), error.end());
    throw Error("'" + path + "': OBJ parse failed: " + error);
  }
  // tinyobjloader skips faces of fewer than 3 corners with a warning (the pass above refuses
  // them first); refuse them as the PLY and STL readers do rather than lose them silently.
  if (warning.find("Degenerated face") != std::string::npos) {
    throw Error("'" + path +
                "': OBJ has a face with fewer than 3 corners (a face needs at least 3)");
  }
  // It also stores each face's corner count in one byte: a face of 256+ corners would shift
  // every later face, so the counts must add up to the corners stored.
  for (const tinyobj::shape_t& shape : shapes) {
    size_t corners = 0;
    for (const auto count : shape.mesh.num_face_vertices) corners += count;
    if (corners != shape.mesh.indices.size()) {
      throw Error("'" + path + "': OBJ has a face with more than 255 corners (not supported)");
    }
  }
  Mesh mesh;
  const Eigen::Index vertex_count = static_cast<Eigen::Index>(attrib.vertices.size() / 3);
  mesh.vertices =
      Eigen::Map<const Eigen::Matrix<tinyobj::real_t, Eigen::Dynamic, 3, Eigen::RowMajor>>(
          attrib.vertices.data(), vertex_count, 3)
          .cast<double>();
  const Eigen::Index normal_count = static_cast<Eigen::Index>(attrib.normals.size() / 3);
  bool every_corner_has_normal = normal_count > 0;
  Eigen::MatrixX3d normals = Eigen::MatrixX3d::Zero(vertex_count, 3);

  FaceCollector faces(&mesh);
  std::vector<int64_t> corners;
  // Per triangle (fan order, as FaceCollector splits faces): corner texcoords and material.
  const int texcoord_count = static_cast<int>(attrib.texcoords.size() / 2);
  std::vector<int> triangle_texcoords, triangle_materials;
  std::vector<int> corner_texcoords;
  uint64_t face = 0;
  for (const tinyobj::shape_t& shape : shapes) {
    size_t offset = 0;
    for (const auto face_corners : shape.mesh.num_face_vertices) {
      const size_t corner_count = face_corners;
      if (offset + corner_count > shape.mesh.indices.size()) {
        throw Error("'" + path + "': OBJ face " + std::to_string(face) + " is incomplete");
      }
      corners.resize(corner_count);
      corner_texcoords.resize(corner_count);
      for (size_t k = 0; k < corner_count; ++k) {
        const tinyobj::index_t& index = shape.mesh.indices[offset + k];
        corners[k] = index.vertex_index;
        corner_texcoords[k] = index.texcoord_index >= 0 && index.texcoord_index < texcoord_count
                                  ? index.texcoord_index
                                  : -1;
        if (index.normal_index < 0 || index.normal_index >= normal_count) {
          every_corner_has_normal = false;
        } else if (index.vertex_index >= 0 && index.vertex_index < vertex_count) {
          for (int axis = 0; axis < 3; ++axis) {
            normals(index.vertex_index, axis) = attrib.normals[3 * index.normal_index + axis];
          }
        }
      }
      faces.add(corners.data(), static_cast<int64_t>(corner_count), vertex_count, face, path);
      const int material =
          face < obj_materials.face_material.size() ? obj_materials.face_material[face] : -1;
      for (size_t k = 1; k + 1 < corner_count; ++k) {
        triangle_texcoords.insert(
            triangle_texcoords.end(),
            {corner_texcoords[0], corner_texcoords[k], corner_texcoords[k + 1]});
        triangle_materials.push_back(material);
      }
      offset += corner_count;
      ++face;
    }
  }
  faces.finish();
  if (texcoord_count > 0) {
    mesh.texcoords =
        Eigen::Map<const Eigen::Matrix<tinyobj::real_t, Eigen::Dynamic, 2, Eigen::RowMajor>>(
            attrib.texcoords.data(), texcoord_count, 2)
            .cast<double>();
    mesh.face_texcoords = Eigen::Map<const Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>>(
        triangle_texcoords.data(), static_cast<Eigen::Index>(triangle_materials.size()), 3);
  }
  if (!obj_materials.names.empty()) {
    mesh.material_names = obj_materials.names;
    mesh.face_materials = Eigen::Map<const Eigen::VectorXi>(
        triangle_materials.data(), static_cast<Eigen::Index>(triangle_materials.size()));
  }
  mesh.material_libraries = obj_materials.libraries;
  // `v x y z r g b` on every line (0-1; files written with 0-255 are scaled).
  if (vertex_count > 0 && attrib.colors.size() == attrib.vertices.size()) {
    mesh.colours =
        Eigen::Map<const Eigen::Matrix<tinyobj::real_t, Eigen::Dynamic, 3, Eigen::RowMajor>>(
            attrib.colors.data(), vertex_count, 3)
            .cast<double>();
    if (mesh.colours.maxCoeff() > 1.0) mesh.colours /= 255.0;
    mesh.colours = mesh.colours.cwiseMax(0.0).cwiseMin(1.0);
  }
  if (every_corner_has_normal && face > 0) {
    mesh.normals = std::move(normals);
  } else if (face == 0 && normal_count == vertex_count && vertex_count > 0) {
    // A point cloud with one vn per v, in the same order.
    mesh.normals =
        Eigen::Map<const Eigen::Matrix<tinyobj::real_t, Eigen::Dynamic, 3, Eigen::RowMajor>>(
            attrib.normals.data(), normal_count, 3)
            .cast<double>();
  }
  return mesh;
}

void write_obj(const std::string& path, const Mesh& mesh) {
  validate_mesh(mesh, "mesh for '" + path + "'");
  const bool with_normals = mesh.normals.rows() > 0;
  std::string out;
  out.reserve(static_cast<size_t>(mesh.vertices.rows()) * (with_normals ? 80 : 40) +
              static_cast<size_t>(mesh.faces.rows()) * 30);
  out += "# written by tsplinemm\n";
  const auto append_row = [&](const char* tag, const Eigen::MatrixX3d& m, Eigen::Index i) {
    out += tag;
    for (int k = 0; k < 3; ++k) {
      out += ' ';
      append_number(out, m(i, k));
    }
    out += '\n';
  };
  for (Eigen::Index i = 0; i < mesh.vertices.rows(); ++i) append_row("v", mesh.vertices, i);
  if (with_normals) {
    for (Eigen::Index i = 0; i < mesh.normals.rows(); ++i) append_row("vn", mesh.normals, i);
  }
  const Eigen::MatrixX4i faces = faces_to_write(mesh);
  for (Eigen::Index f = 0; f < faces.rows(); ++f) {
    out += 'f';
    for (int k = 0; k < 4 && faces(f, k) >= 0; ++k) {
      const int64_t one_based = faces(f, k) + 1;
      out += ' ';
      append_number(out, one_based);
      if (with_normals) {
        out += "//";
        append_number(out, one_based);
      }
    }
    out += '\n';
  }
  write_file_atomically(path, out);
}

}  // namespace tsplinemm::io
