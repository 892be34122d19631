#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "mesh_formats.h"
#include "text_fields.h"
#include "tsplinemm/core/error.h"

namespace tsplinemm::io {
namespace {

bool starts_with(std::string_view text, std::string_view prefix) {
  return text.size() >= prefix.size() && text.compare(0, prefix.size(), prefix) == 0;
}

// ---------------------------------------------------------------------------------------------
// PLY (http://paulbourke.net/dataformats/ply/): header, then elements in header order.

enum class PlyType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

bool parse_ply_type(std::string_view name, PlyType* type) {
  static const std::pair<std::string_view, PlyType> kNames[] = {
      {"char", PlyType::kInt8},      {"int8", PlyType::kInt8},       {"uchar", PlyType::kUint8},
      {"uint8", PlyType::kUint8},    {"short", PlyType::kInt16},     {"int16", PlyType::kInt16},
      {"ushort", PlyType::kUint16},  {"uint16", PlyType::kUint16},   {"int", PlyType::kInt32},
      {"int32", PlyType::kInt32},    {"uint", PlyType::kUint32},     {"uint32", PlyType::kUint32},
      {"float", PlyType::kFloat32},  {"float32", PlyType::kFloat32}, {"double", PlyType::kFloat64},
      {"float64", PlyType::kFloat64}};
  for (const auto& [text, value] : kNames) {
    if (name == text) {
      *type = value;
      return true;
    }
  }
  return false;
}

size_t ply_type_size(PlyType type) {
  switch (type) {
    case PlyType::kInt8:
    case PlyType::kUint8:
      return 1;
    case PlyType::kInt16:
    case PlyType::kUint16:
      return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32:
      return 4;
    case PlyType::kFloat64:
      return 8;
  }
  return 0;
}

bool is_integer_type(PlyType type) {
  return type != PlyType::kFloat32 && type != PlyType::kFloat64;
}

// One value of a PLY type as R: any type as double; as int64_t the integer types only (list
// counts and vertex indices are checked to be integer types), 0 for the floating-point ones.
template <typename R>
R load_ply(PlyType type, const char* p, bool swap) {
  switch (type) {
    case PlyType::kInt8:
      return load<int8_t>(p, swap);
    case PlyType::kUint8:
      return load<uint8_t>(p, swap);
    case PlyType::kInt16:
      return load<int16_t>(p, swap);
    case PlyType::kUint16:
      return load<uint16_t>(p, swap);
    case PlyType::kInt32:
      return load<int32_t>(p, swap);
    case PlyType::kUint32:
      return load<uint32_t>(p, swap);
    case PlyType::kFloat32:
      if constexpr (std::is_floating_point_v<R>) return load<float>(p, swap);
      return 0;
    case PlyType::kFloat64:
      if constexpr (std::is_floating_point_v<R>) return load<double>(p, swap);
      return 0;
  }
  return 0;
}

double load_ply_value(PlyType type, const char* p, bool swap) {
  return load_ply<double>(type, p, swap);
}

int64_t load_ply_integer(PlyType type, const char* p, bool swap) {
  return load_ply<int64_t>(type, p, swap);
}

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kFloat32;  // the item type for a list
  bool is_list = false;
  PlyType count_type = PlyType::kUint8;
};

struct PlyElement {
  std::string name;
  uint64_t count = 0;
  std::vector<PlyProperty> properties;

  int find(std::string_view property_name) const {
    for (size_t k = 0; k < properties.size(); ++k) {
      if (properties[k].name == property_name) return static_cast<int>(k);
    }
    return -1;
  }
};

struct PlyHeader {
  PlyFormat format = PlyFormat::kAscii;
  std::vector<PlyElement> elements;
  size_t data_offset = 0;
};

std::vector<std::string_view> split_whitespace(std::string_view line) {
  std::vector<std::string_view> tokens;
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && is_space(line[i])) ++i;
    const size_t start = i;
    while (i < line.size() && !is_space(line[i])) ++i;
    if (i > start) tokens.push_back(line.substr(start, i - start));
  }
  return tokens;
}

PlyHeader parse_ply_header(std::string_view bytes, const std::string& path) {
  // The header is text even in binary files; offsets stay relative to `bytes`.
  const size_t bom = bytes.size() - strip_utf8_bom(bytes).size();
  if (!starts_with(bytes.substr(bom), "ply\n") && !starts_with(bytes.substr(bom), "ply\r\n")) {
    throw Error("'" + path + "' is not a PLY file: it does not start with 'ply'");
  }
  PlyHeader header;
  bool have_format = false;
  size_t pos = bytes.find('\n', bom) + 1;
  for (int line_number = 2;; ++line_number) {
    const size_t newline = bytes.find('\n', pos);
    if (newline == std::string_view::npos) {
      throw Error("'" + path +
                  "': PLY header has no end_header line (truncated or not a PLY file)");
    }
    const std::string_view line(bytes.data() + pos, newline - pos);
    pos = newline + 1;
    const auto tokens = split_whitespace(line);
    const std::string where = "'" + path + "' PLY header line " + std::to_string(line_number);
    if (tokens.empty() || tokens[0] == "comment" || tokens[0] == "obj_info") continue;
    if (tokens[0] == "end_header") {
      if (!have_format) throw Error(where + ": end_header before any 'format' line");
      header.data_offset = pos;
      return header;
    }
    if (tokens[0] == "format") {
      if (tokens.size() != 3 || !starts_with(tokens[2], "1.")) {
        throw Error(where +
                    ": expected 'format <ascii|binary_little_endian|binary_big_endian> 1.0'");
      }
      if (tokens[1] == "ascii") {
        header.format = PlyFormat::kAscii;
      } else if (tokens[1] == "binary_little_endian") {
        header.format = PlyFormat::kBinaryLittleEndian;
      } else if (tokens[1] == "binary_big_endian") {
        header.format = PlyFormat::kBinaryBigEndian;
      } else {
        throw Error(where + ": unknown format '" + std::string(tokens[1]) + "'");
      }
      have_format = true;
    } else if (tokens[0] == "element") {
      if (tokens.size() != 3) throw Error(where + ": expected 'element <name> <count>'");
      PlyElement element;
      element.name = std::string(tokens[1]);
      const auto [end, error] =
          std::from_chars(tokens[2].data(), tokens[2].data() + tokens[2].size(), element.count);
      if (error != std::errc() || end != tokens[2].data() + tokens[2].size()) {
        throw Error(where + ": element count '" + std::string(tokens[2]) +
                    "' is not a non-negative whole number");
      }
      header.elements.push_back(std::move(element));
    } else if (tokens[0] == "property") {
      if (header.elements.empty()) throw Error(where + ": property before any element");
      PlyProperty property;
      if (tokens.size() == 5 && tokens[1] == "list") {
        property.is_list = true;
        if (!parse_ply_type(tokens[2], &property.count_type) ||
            !is_integer_type(property.count_type) || !parse_ply_type(tokens[3], &property.type)) {
          throw Error(where + ": bad list property types '" + std::string(tokens[2]) + " " +
                      std::string(tokens[3]) + "'");
        }
        property.name = std::string(tokens[4]);
      } else if (tokens.size() == 3) {
        if (!parse_ply_type(tokens[1], &property.type)) {
          throw Error(where + ": unknown property type '" + std::string(tokens[1]) + "'");
        }
        property.name = std::string(tokens[2]);
      } else {
        throw Error(where + ": expected 'property <type> <name>' or 'property list <count type> " +
                    "<item type> <name>'");
      }
      header.elements.back().properties.push_back(std::move(property));
    } else {
      throw Error(where + ": unexpected '" + std::string(tokens[0]) + "'");
    }
  }
}

// Where the vertex and face data sit inside their elements.
struct PlyLayout {
  // The elements read as vertices and faces (the first of each name; no faces when the first
  // "face" element is empty). Readers compare addresses, never names, so a repeated or empty
  // element cannot be taken for the one the indices below describe.
  const PlyElement* vertex = nullptr;
  const PlyElement* face = nullptr;
  int x = -1, y = -1, z = -1, nx = -1, ny = -1, nz = -1;  // vertex property indices
  int red = -1, green = -1, blue = -1;                    // vertex colour property indices
  double colour_scale = 1;  // 1/255 for uchar colours, 1/65535 for ushort, 1 for float
  int face_indices = -1;    // face list property index
};

// Reads the vertex colour of `row` from its three values (scaled to 0-1, clamped).
void set_colour(Mesh* mesh, const PlyLayout& layout, Eigen::Index row, double r, double g,
                double b) {
  const auto unit = [&](double v) {
    v *= layout.colour_scale;
    return std::isfinite(v) ? std::clamp(v, 0.0, 1.0) : 0.0;
  };
  mesh->colours.row(row) << unit(r), unit(g), unit(b);
}

// The fewest bytes one element item can take, counting 3 corners for the face index list (every
// face needs them) and 0 items for other lists. Guards allocations against lying headers.
size_t min_binary_item_size(const PlyElement& element, int face_list) {
  size_t size = 0;
  for (size_t k = 0; k < element.properties.size(); ++k) {
    const PlyProperty& property = element.properties[k];
    if (!property.is_list) {
      size += ply_type_size(property.type);
    } else {
      size += ply_type_size(property.count_type);
      if (static_cast<int>(k) == face_list) size += 3 * ply_type_size(property.type);
    }
  }
  return size;
}

std::string too_short_message(const std::string& path, const PlyElement& element, size_t file_size,
                              size_t remaining) {
  return "'" + path + "': PLY header says " + std::to_string(element.count) + " " +
         (element.name == "vertex" ? std::string("vertices") : "'" + element.name + "' elements") +
         " but the file holds " + std::to_string(file_size) + " bytes (" +
         std::to_string(remaining) + " after the header): it is truncated or the header is wrong";
}

void read_ply_binary(std::string_view bytes, const PlyHeader& header, const PlyLayout& layout,
                     const std::string& path, Mesh* mesh) {
  const bool file_is_little = header.format == PlyFormat::kBinaryLittleEndian;
  const bool swap = file_is_little != kHostIsLittleEndian;
  const char* cursor = bytes.data() + header.data_offset;
  const char* const end = bytes.data() + bytes.size();
  int64_t vertex_count = -1;
  FaceCollector faces(mesh);
  std::vector<int64_t> corners;
  std::vector<const char*> scalar_at;                    // per property: where its bytes start
  std::vector<std::pair<const char*, int64_t>> list_at;  // per property: items start and count

  for (const PlyElement& element : header.elements) {
    const bool is_vertex = &element == layout.vertex;
    const bool is_face = &element == layout.face;
    const int face_list = is_face ? layout.face_indices : -1;
    const size_t min_size = min_binary_item_size(element, face_list);
    const size_t remaining = static_cast<size_t>(end - cursor);
    if (min_size == 0) continue;  // no properties: the element occupies no bytes
    if (element.count > remaining / min_size) {
      throw Error(too_short_message(path, element, bytes.size(), remaining));
    }
    bool has_lists = false;
    for (const auto& property : element.properties) has_lists |= property.is_list;
    if (!is_vertex && !is_face && !has_lists) {
      cursor += element.count * min_size;
      continue;
    }
    scalar_at.assign(element.properties.size(), nullptr);
    list_at.assign(element.properties.size(), {nullptr, 0});
    // Walks one item, bounds-checking every read: lists make item sizes variable.
    const auto walk_item = [&](uint64_t item) {
      for (size_t k = 0; k < element.properties.size(); ++k) {
        const PlyProperty& property = element.properties[k];
        if (!property.is_list) {
          const size_t size = ply_type_size(property.type);
          if (static_cast<size_t>(end - cursor) < size) {
            throw Error(too_short_message(path, element, bytes.size(), remaining));
          }
          scalar_at[k] = cursor;
          cursor += size;
          continue;
        }
        const size_t count_size = ply_type_size(property.count_type);
        if (static_cast<size_t>(end - cursor) < count_size) {
          throw Error(too_short_message(path, element, bytes.size(), remaining));
        }
        const int64_t count = load_ply_integer(property.count_type, cursor, swap);
        cursor += count_size;
        const size_t item_size = ply_type_size(property.type);
        if (count < 0 ||
            static_cast<uint64_t>(count) > static_cast<size_t>(end - cursor) / item_size) {
          throw Error("'" + path + "': PLY '" + element.name + "' " + std::to_string(item) +
                      " has a list of " + std::to_string(count) +
                      " items that does not fit in the file (truncated or corrupt)");
        }
        list_at[k] = {cursor, count};
        cursor += static_cast<size_t>(count) * item_size;
      }
    };

    if (is_vertex) {
      mesh->vertices.resize(static_cast<Eigen::Index>(element.count), 3);
      if (layout.nx >= 0) mesh->normals.resize(static_cast<Eigen::Index>(element.count), 3);
      if (layout.red >= 0) mesh->colours.resize(static_cast<Eigen::Index>(element.count), 3);
    }
    if (is_face) {
      // A counting pass sizes the face matrices exactly (it reads only the list counts).
      const char* const element_start = cursor;
      Eigen::Index triangle_count = 0;
      bool has_quads = false, all_tris_or_quads = true;
      for (uint64_t item = 0; item < element.count; ++item) {
        walk_item(item);
        const int64_t corner_count = list_at[face_list].second;
        triangle_count += std::max<int64_t>(corner_count - 2, 0);
        has_quads |= corner_count == 4;
        all_tris_or_quads &= corner_count <= 4;
      }
      faces.plan(triangle_count,
                 has_quads && all_tris_or_quads ? static_cast<Eigen::Index>(element.count) : 0);
      cursor = element_start;
    }

    for (uint64_t item = 0; item < element.count; ++item) {
      walk_item(item);
      if (is_vertex) {
        const Eigen::Index row = static_cast<Eigen::Index>(item);
        const auto& props = element.properties;
        const auto value = [&](int k) { return load_ply_value(props[k].type, scalar_at[k], swap); };
        mesh->vertices.row(row) << value(layout.x), value(layout.y), value(layout.z);
        if (layout.nx >= 0) {
          mesh->normals.row(row) << value(layout.nx), value(layout.ny), value(layout.nz);
        }
        if (layout.red >= 0) {
          set_colour(mesh, layout, row, value(layout.red), value(layout.green), value(layout.blue));
        }
      } else if (is_face) {
        const auto [items, count] = list_at[face_list];
        const PlyType item_type = element.properties[face_list].type;
        const size_t item_size = ply_type_size(item_type);
        corners.resize(static_cast<size_t>(count));
        for (int64_t k = 0; k < count; ++k) {
          corners[k] = load_ply_integer(item_type, items + k * item_size, swap);
        }
        faces.add(corners.data(), count, vertex_count < 0 ? kMaxIndex : vertex_count, item, path);
      }
    }
    if (is_vertex) vertex_count = static_cast<int64_t>(element.count);
  }
  faces.finish();
}

// Whitespace-separated tokens of the ascii body; every read says which element it was reading.
class AsciiTokens {
 public:
  AsciiTokens(std::string_view bytes, size_t offset, const std::string& path)
      : cursor_(bytes.data() + offset), end_(bytes.data() + bytes.size()), path_(path) {}

  std::string_view next(const PlyElement& element, uint64_t item) {
    while (cursor_ < end_ && is_space(*cursor_)) ++cursor_;
    if (cursor_ == end_) {
      throw Error("'" + path_ + "': PLY data ends inside '" + element.name + "' " +
                  std::to_string(item) + " of " + std::to_string(element.count) +
                  " (truncated file or wrong count in the header)");
    }
    const char* start = cursor_;
    while (cursor_ < end_ && !is_space(*cursor_)) ++cursor_;
    return std::string_view(start, static_cast<size_t>(cursor_ - start));
  }

  double number(const PlyElement& element, uint64_t item) {
    const std::string_view token = next(element, item);
    double value = 0;
    if (!parse_whole(token, &value)) throw bad_token(token, element, item, "a number");
    return value;
  }

  int64_t integer(const PlyElement& element, uint64_t item) {
    const std::string_view token = next(element, item);
    int64_t value = 0;
    if (!parse_whole(token, &value)) throw bad_token(token, element, item, "a whole number");
    return value;
  }

  size_t remaining() const { return static_cast<size_t>(end_ - cursor_); }

 private:
  Error bad_token(std::string_view token, const PlyElement& element, uint64_t item,
                  const char* expected) const {
    const std::string shown(token.substr(0, 40));
    return Error("'" + path_ + "': PLY '" + element.name + "' " + std::to_string(item) + ": '" +
                 shown + "' is not " + expected);
  }

  const char* cursor_;
  const char* end_;
  const std::string& path_;
};

void read_ply_ascii(std::string_view bytes, const PlyHeader& header, const PlyLayout& layout,
                    const std::string& path, Mesh* mesh) {
  AsciiTokens tokens(bytes, header.data_offset, path);
  int64_t vertex_count = -1;
  FaceCollector faces(mesh);
  std::vector<int64_t> corners;
  std::vector<double> scalars;

  for (const PlyElement& element : header.elements) {
    const bool is_vertex = &element == layout.vertex;
    const bool is_face = &element == layout.face;
    const int face_list = is_face ? layout.face_indices : -1;
    if (element.properties.empty()) continue;
    // Each value takes at least one character and one separator.
    const size_t min_tokens = element.properties.size() + (face_list >= 0 ? 3 : 0);
    const size_t remaining = tokens.remaining();
    if (element.count > (remaining + 1) / (2 * min_tokens)) {
      throw Error(too_short_message(path, element, bytes.size(), remaining));
    }
    if (is_vertex) {
      mesh->vertices.resize(static_cast<Eigen::Index>(element.count), 3);
      if (layout.nx >= 0) mesh->normals.resize(static_cast<Eigen::Index>(element.count), 3);
      if (layout.red >= 0) mesh->colours.resize(static_cast<Eigen::Index>(element.count), 3);
    }
    scalars.assign(element.properties.size(), 0.0);

    for (uint64_t item = 0; item < element.count; ++item) {
      for (size_t k = 0; k < element.properties.size(); ++k) {
        const PlyProperty& property = element.properties[k];
        if (!property.is_list) {
          // Read every scalar as a number: some writers print integer colours as "255.0".
          scalars[k] = tokens.number(element, item);
          continue;
        }
        const int64_t count = tokens.integer(element, item);
        if (count < 0 || static_cast<uint64_t>(count) > tokens.remaining() / 2 + 1) {
          throw Error("'" + path + "': PLY '" + element.name + "' " + std::to_string(item) +
                      " has a list of " + std::to_string(count) +
                      " items that does not fit in the file (truncated or corrupt)");
        }
        const bool keep = static_cast<int>(k) == face_list;
        if (keep) corners.resize(static_cast<size_t>(count));
        for (int64_t i = 0; i < count; ++i) {
          if (keep) {
            corners[i] = tokens.integer(element, item);
          } else {
            tokens.number(element, item);
          }
        }
      }
      if (is_vertex) {
        const Eigen::Index row = static_cast<Eigen::Index>(item);
        mesh->vertices.row(row) << scalars[layout.x], scalars[layout.y], scalars[layout.z];
        if (layout.nx >= 0) {
          mesh->normals.row(row) << scalars[layout.nx], scalars[layout.ny], scalars[layout.nz];
        }
        if (layout.red >= 0) {
          set_colour(mesh, layout, row, scalars[layout.red], scalars[layout.green],
                     scalars[layout.blue]);
        }
      } else if (is_face) {
        faces.add(corners.data(), static_cast<int64_t>(corners.size()),
                  vertex_count < 0 ? kMaxIndex : vertex_count, item, path);
      }
    }
    if (is_vertex) vertex_count = static_cast<int64_t>(element.count);
  }
  faces.finish();
}

}  // namespace

// `path` only names the source in messages: the bytes may come from a file or from memory.
Mesh parse_ply(std::string_view bytes, const std::string& path) {
  const PlyHeader header = parse_ply_header(bytes, path);
  const PlyElement* vertex_element = nullptr;
  const PlyElement* face_element = nullptr;
  for (const PlyElement& element : header.elements) {
    if (element.name == "vertex" && !vertex_element) vertex_element = &element;
    if (element.name == "face" && !face_element) face_element = &element;
  }
  if (!vertex_element) throw Error("'" + path + "': PLY header has no 'vertex' element");
  if (vertex_element->count > static_cast<uint64_t>(kMaxIndex)) {
    throw Error("'" + path + "': PLY header says " + std::to_string(vertex_element->count) +
                " vertices, more than this reader supports (2^31 - 1)");
  }
  PlyLayout layout;
  layout.vertex = vertex_element;
  const auto scalar = [&](const char* name) {
    const int k = vertex_element->find(name);
    return k >= 0 && !vertex_element->properties[k].is_list ? k : -1;
  };
  layout.x = scalar("x");
  layout.y = scalar("y");
  layout.z = scalar("z");
  if (layout.x < 0 || layout.y < 0 || layout.z < 0) {
    throw Error("'" + path + "': PLY vertex element lacks scalar x, y, z properties");
  }
  layout.nx = scalar("nx");
  layout.ny = scalar("ny");
  layout.nz = scalar("nz");
  if (layout.nx < 0 || layout.ny < 0 || layout.nz < 0) layout.nx = layout.ny = layout.nz = -1;
  // Vertex colours: red green blue (or diffuse_red ...; r g b), integers scaled by their range.
  for (const char* prefix : {"", "diffuse_"}) {
    if (layout.red >= 0) break;
    layout.red = scalar((std::string(prefix) + "red").c_str());
    layout.green = scalar((std::string(prefix) + "green").c_str());
    layout.blue = scalar((std::string(prefix) + "blue").c_str());
    if (layout.red < 0 || layout.green < 0 || layout.blue < 0) layout.red = -1;
  }
  if (layout.red < 0) {
    layout.red = scalar("r"), layout.green = scalar("g"), layout.blue = scalar("b");
    if (layout.red < 0 || layout.green < 0 || layout.blue < 0) layout.red = -1;
  }
  if (layout.red >= 0) {
    const PlyType type = vertex_element->properties[layout.red].type;
    layout.colour_scale = type == PlyType::kUint8 || type == PlyType::kInt8     ? 1.0 / 255
                          : type == PlyType::kUint16 || type == PlyType::kInt16 ? 1.0 / 65535
                          : is_integer_type(type)                               ? 1.0 / 255
                                                                                : 1.0;
  }
  if (face_element && face_element->count > 0) {
    int k = face_element->find("vertex_indices");
    if (k < 0) k = face_element->find("vertex_index");
    if (k < 0 || !face_element->properties[k].is_list) {
      throw Error("'" + path + "': PLY face element lacks a 'vertex_indices' list property");
    }
    if (!is_integer_type(face_element->properties[k].type)) {
      throw Error("'" + path + "': PLY face vertex_indices must have an integer item type");
    }
    layout.face_indices = k;
    layout.face = face_element;
  }
  Mesh mesh;
  if (header.format == PlyFormat::kAscii) {
    read_ply_ascii(bytes, header, layout, path, &mesh);
  } else {
    read_ply_binary(bytes, header, layout, path, &mesh);
  }
  return mesh;
}

void write_ply(const std::string& path, const Mesh& mesh, PlyFormat format) {
  validate_mesh(mesh, "mesh for '" + path + "'");
  const bool with_normals = mesh.normals.rows() > 0;
  const Eigen::MatrixX4i faces = faces_to_write(mesh);
  const Eigen::Index n = mesh.vertices.rows();
  std::string out = "ply\nformat ";
  out += format == PlyFormat::kAscii                ? "ascii"
         : format == PlyFormat::kBinaryLittleEndian ? "binary_little_endian"
                                                    : "binary_big_endian";
  out += " 1.0\ncomment written by tsplinemm\nelement vertex " + std::to_string(n) + "\n";
  out += "property double x\nproperty double y\nproperty double z\n";
  if (with_normals) out += "property double nx\nproperty double ny\nproperty double nz\n";
  if (faces.rows() > 0) {
    out += "element face " + std::to_string(faces.rows()) + "\n";
    out += "property list uchar int vertex_indices\n";
  }
  out += "end_header\n";

  if (format == PlyFormat::kAscii) {
    out.reserve(out.size() + static_cast<size_t>(n) * (with_normals ? 120 : 60) +
                static_cast<size_t>(faces.rows()) * 30);
    for (Eigen::Index i = 0; i < n; ++i) {
      for (int k = 0; k < 3; ++k) {
        if (k) out += ' ';
        append_number(out, mesh.vertices(i, k));
      }
      for (int k = 0; with_normals && k < 3; ++k) {
        out += ' ';
        append_number(out, mesh.normals(i, k));
      }
      out += '\n';
    }
    for (Eigen::Index f = 0; f < faces.rows(); ++f) {
      const int corners = faces(f, 3) >= 0 ? 4 : 3;
      append_number(out, int64_t{corners});
      for (int k = 0; k < corners; ++k) {
        out += ' ';
        append_number(out, int64_t{faces(f, k)});
      }
      out += '\n';
    }
  } else {
    const bool swap = (format == PlyFormat::kBinaryLittleEndian) != kHostIsLittleEndian;
    out.reserve(out.size() + static_cast<size_t>(n) * (with_normals ? 48 : 24) +
                static_cast<size_t>(faces.rows()) * 17);
    for (Eigen::Index i = 0; i < n; ++i) {
      for (int k = 0; k < 3; ++k) store<double>(out, mesh.vertices(i, k), swap);
      for (int k = 0; with_normals && k < 3; ++k) store<double>(out, mesh.normals(i, k), swap);
    }
    for (Eigen::Index f = 0; f < faces.rows(); ++f) {
      const int corners = faces(f, 3) >= 0 ? 4 : 3;
      store<uint8_t>(out, static_cast<uint8_t>(corners), swap);
      for (int k = 0; k < corners; ++k) store<int32_t>(out, faces(f, k), swap);
    }
  }
  write_file_atomically(path, out);
}

}  // namespace tsplinemm::io
