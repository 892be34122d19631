#include "tsplinemm/io/mesh_io.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <tiny_obj_loader.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <istream>
#include <limits>
#include <optional>
#include <string_view>
#include <type_traits>
#include <vector>

#include "text_fields.h"
#include "tsplinemm/core/error.h"

namespace tsplinemm::io {
namespace {

namespace fs = std::filesystem;

constexpr bool kHostIsLittleEndian = __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__;
constexpr int64_t kMaxIndex = std::numeric_limits<int>::max();

std::string lowercase(std::string text) {
  for (char& c : text) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return text;
}

bool starts_with(std::string_view text, std::string_view prefix) {
  return text.size() >= prefix.size() && text.compare(0, prefix.size(), prefix) == 0;
}

inline bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\n';
}

// Shortest decimal that reads back to the same double (C++17 to_chars), so text files round-trip.
void append_number(std::string& out, double value) {
  char buffer[32];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  out.append(buffer, result.ptr);
}

void append_number(std::string& out, int64_t value) {
  char buffer[24];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  out.append(buffer, result.ptr);
}

std::string describe_row(const Eigen::RowVector3d& p) {
  std::string text = "(";
  for (int k = 0; k < 3; ++k) {
    if (k) text += ", ";
    append_number(text, p[k]);
  }
  return text + ")";
}

// ---------------------------------------------------------------------------------------------
// Byte order helpers for the binary formats.

template <typename T>
T byte_swapped(T value) {
  static_assert(std::is_trivially_copyable_v<T>);
  unsigned char bytes[sizeof(T)];
  std::memcpy(bytes, &value, sizeof(T));
  std::reverse(bytes, bytes + sizeof(T));
  std::memcpy(&value, bytes, sizeof(T));
  return value;
}

template <typename T>
T load(const char* p, bool swap) {
  T value;
  std::memcpy(&value, p, sizeof(T));
  return swap ? byte_swapped(value) : value;
}

template <typename T>
void store(std::string& out, T value, bool swap) {
  if (swap) value = byte_swapped(value);
  char bytes[sizeof(T)];
  std::memcpy(bytes, &value, sizeof(T));
  out.append(bytes, sizeof(T));
}

// A whole file as bytes, memory-mapped with MAP_POPULATE: one system call brings the pages in,
// where reading into a fresh buffer would fault once per 4 KB page (the dominant cost for
// large binary scans). Falls back to reading when the file cannot be mapped.
class MappedFile {
 public:
  explicit MappedFile(const std::string& path) {
    std::error_code ec;
    if (fs::is_directory(path, ec)) throw Error("'" + path + "' is a folder, not a file");
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
      throw Error("cannot read '" + path + "': " + std::strerror(errno));
    }
    struct stat info;
    if (::fstat(fd, &info) == 0 && S_ISREG(info.st_mode) && info.st_size > 0) {
      void* map = ::mmap(nullptr, static_cast<size_t>(info.st_size), PROT_READ,
                         MAP_PRIVATE | MAP_POPULATE, fd, 0);
      if (map != MAP_FAILED) {
        map_ = map;
        size_ = static_cast<size_t>(info.st_size);
      }
    }
    ::close(fd);
    if (!map_) fallback_ = read_file_bytes(path);
  }
  ~MappedFile() {
    if (map_) ::munmap(map_, size_);
  }
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;

  std::string_view bytes() const {
    return map_ ? std::string_view(static_cast<const char*>(map_), size_)
                : std::string_view(fallback_);
  }

 private:
  void* map_ = nullptr;
  size_t size_ = 0;
  std::string fallback_;
};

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

double load_ply_value(PlyType type, const char* p, bool swap) {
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
      return load<float>(p, swap);
    case PlyType::kFloat64:
      return load<double>(p, swap);
  }
  return 0;
}

// Integer-typed values only (list counts and vertex indices are checked to be integer types).
int64_t load_ply_integer(PlyType type, const char* p, bool swap) {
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
    default:
      return 0;
  }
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
  int face_indices = -1;                                  // face list property index
};

// Collects triangles (fan-triangulated) and, when some face is a quad and none is larger, the
// polygons (all-triangle meshes leave polygons empty: faces already say everything). When the
// sizes are known up front (plan), faces go straight into the mesh: large allocations cost a page
// fault per 4 KB on first touch, so skipping the staging vectors halves the read time.
class FaceCollector {
 public:
  explicit FaceCollector(Mesh* mesh) : mesh_(mesh) {}

  void plan(Eigen::Index triangles, Eigen::Index polygons) {
    planned_ = true;
    mesh_->faces.resize(triangles, 3);
    mesh_->polygons.resize(polygons, 4);
  }

  void add(const int64_t* corners, int64_t corner_count, int64_t vertex_count, uint64_t face,
           const std::string& path) {
    if (corner_count < 3) {
      throw Error("'" + path + "': face " + std::to_string(face) + " has " +
                  std::to_string(corner_count) + " corners (a face needs at least 3)");
    }
    for (int64_t k = 0; k < corner_count; ++k) {
      if (corners[k] < 0 || corners[k] >= vertex_count) {
        throw Error("'" + path + "': face " + std::to_string(face) + " refers to vertex " +
                    std::to_string(corners[k]) + " but the file has " +
                    std::to_string(vertex_count) + " vertices");
      }
    }
    for (int64_t k = 1; k + 1 < corner_count; ++k) {
      const int triangle[3] = {static_cast<int>(corners[0]), static_cast<int>(corners[k]),
                               static_cast<int>(corners[k + 1])};
      if (planned_) {
        mesh_->faces.row(triangle_count_) << triangle[0], triangle[1], triangle[2];
      } else {
        triangles_.insert(triangles_.end(), triangle, triangle + 3);
      }
      ++triangle_count_;
    }
    if (corner_count > 4) all_tris_or_quads_ = false;
    if (corner_count == 4) has_quads_ = true;
    if (planned_ && mesh_->polygons.rows() > 0) {
      for (int k = 0; k < 4; ++k) {
        mesh_->polygons(polygon_count_, k) = k < corner_count ? static_cast<int>(corners[k]) : -1;
      }
    } else if (!planned_ && all_tris_or_quads_) {
      for (int k = 0; k < 4; ++k) {
        polygons_.push_back(k < corner_count ? static_cast<int>(corners[k]) : -1);
      }
    }
    ++polygon_count_;
  }

  void finish() {
    if (planned_) return;
    mesh_->faces = Eigen::Map<const Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>>(
        triangles_.data(), triangle_count_, 3);
    if (all_tris_or_quads_ && has_quads_) {
      mesh_->polygons = Eigen::Map<const Eigen::Matrix<int, Eigen::Dynamic, 4, Eigen::RowMajor>>(
          polygons_.data(), polygon_count_, 4);
    }
  }

 private:
  Mesh* mesh_;
  bool planned_ = false;
  Eigen::Index triangle_count_ = 0, polygon_count_ = 0;
  std::vector<int> triangles_;
  std::vector<int> polygons_;
  bool all_tris_or_quads_ = true, has_quads_ = false;
};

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
      } else if (is_face) {
        faces.add(corners.data(), static_cast<int64_t>(corners.size()),
                  vertex_count < 0 ? kMaxIndex : vertex_count, item, path);
      }
    }
    if (is_vertex) vertex_count = static_cast<int64_t>(element.count);
  }
  faces.finish();
}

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

// ---------------------------------------------------------------------------------------------
// STL: a triangle soup, welded into an indexed mesh.

// Welds bit-identical corners into shared vertices with an open-addressing hash table (a flat
// array of vertex ids, linear probing): several times faster than std::unordered_map's nodes.
class VertexWelder {
 public:
  explicit VertexWelder(size_t corner_count) {
    corners_.reserve(corner_count);
    rehash(std::max<size_t>(1024, corner_count / 2));  // closed meshes: ~corner_count / 6 vertices
  }

  void add_corner(double x, double y, double z) {
    // +0.0 turns -0.0 into +0.0 so the two weld together.
    const Key key{x + 0.0, y + 0.0, z + 0.0};
    size_t slot = hash(key) & mask_;
    while (slots_[slot] >= 0 && !(positions_[slots_[slot]] == key)) slot = (slot + 1) & mask_;
    if (slots_[slot] < 0) {
      slots_[slot] = static_cast<int>(positions_.size());
      positions_.push_back(key);
      if (positions_.size() * 2 > slots_.size()) rehash(slots_.size() * 2);
      corners_.push_back(static_cast<int>(positions_.size() - 1));
    } else {
      corners_.push_back(slots_[slot]);
    }
  }

  size_t corner_count() const { return corners_.size(); }

  Mesh finish() const {
    Mesh mesh;
    mesh.vertices.resize(static_cast<Eigen::Index>(positions_.size()), 3);
    for (size_t i = 0; i < positions_.size(); ++i) {
      mesh.vertices.row(static_cast<Eigen::Index>(i)) << positions_[i].x, positions_[i].y,
          positions_[i].z;
    }
    mesh.faces = Eigen::Map<const Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>>(
        corners_.data(), static_cast<Eigen::Index>(corners_.size() / 3), 3);
    return mesh;
  }

 private:
  struct Key {
    double x, y, z;
    bool operator==(const Key& o) const { return x == o.x && y == o.y && z == o.z; }
  };

  static size_t hash(const Key& k) {
    uint64_t bits[3];
    std::memcpy(bits, &k, sizeof bits);
    uint64_t h = bits[0] * 0x9E3779B97F4A7C15ull;
    h = (h ^ (h >> 29) ^ bits[1]) * 0xBF58476D1CE4E5B9ull;
    h = (h ^ (h >> 31) ^ bits[2]) * 0x94D049BB133111EBull;
    return static_cast<size_t>(h ^ (h >> 32));
  }

  void rehash(size_t at_least) {
    size_t size = 1;
    while (size < at_least) size <<= 1;
    slots_.assign(size, -1);
    mask_ = size - 1;
    for (size_t i = 0; i < positions_.size(); ++i) {
      size_t slot = hash(positions_[i]) & mask_;
      while (slots_[slot] >= 0) slot = (slot + 1) & mask_;
      slots_[slot] = static_cast<int>(i);
    }
  }

  std::vector<Key> positions_;
  std::vector<int> slots_;  // vertex id per slot, -1 when empty
  size_t mask_ = 0;
  std::vector<int> corners_;
};

bool equals_ignoring_case(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (std::tolower(static_cast<unsigned char>(a[i])) != b[i]) return false;
  }
  return true;
}

Mesh read_stl_ascii(std::string_view bytes, const std::string& path) {
  VertexWelder welder(bytes.size() / 40);
  const char* cursor = bytes.data();
  const char* const end = bytes.data() + bytes.size();
  int line = 1;
  const auto next_token = [&]() -> std::string_view {
    while (cursor < end && is_space(*cursor)) {
      if (*cursor == '\n') ++line;
      ++cursor;
    }
    const char* start = cursor;
    while (cursor < end && !is_space(*cursor)) ++cursor;
    return std::string_view(start, static_cast<size_t>(cursor - start));
  };
  const auto skip_line = [&]() {
    while (cursor < end && *cursor != '\n') ++cursor;
  };
  int loop_corners = 0;
  int facet_line = 0;  // where the facet being read began; 0 between facets
  // A file cut off inside a facet may end anywhere, even inside a vertex's numbers: name the
  // facet rather than report whatever token came last.
  const auto truncated = [&]() {
    return Error("'" + path + "': ASCII STL ends inside a facet (truncated file?)" +
                 (facet_line
                      ? ": the facet on line " + std::to_string(facet_line) + " has no endfacet"
                      : std::string()));
  };
  for (std::string_view token = next_token(); !token.empty(); token = next_token()) {
    if (equals_ignoring_case(token, "solid") || equals_ignoring_case(token, "endsolid")) {
      skip_line();  // the solid's name may be any text
    } else if (equals_ignoring_case(token, "facet")) {
      facet_line = line;
    } else if (equals_ignoring_case(token, "endfacet")) {
      facet_line = 0;
    } else if (equals_ignoring_case(token, "vertex")) {
      double xyz[3];
      for (double& value : xyz) {
        const std::string_view number = next_token();
        if (number.empty()) throw truncated();
        if (!parse_whole(number, &value)) {
          throw Error("'" + path + "' line " + std::to_string(line) +
                      ": STL vertex needs 3 numbers, got '" + std::string(number.substr(0, 40)) +
                      "'");
        }
      }
      welder.add_corner(xyz[0], xyz[1], xyz[2]);
      ++loop_corners;
    } else if (equals_ignoring_case(token, "endloop")) {
      if (loop_corners != 3) {
        throw Error("'" + path + "' line " + std::to_string(line) + ": STL facet has " +
                    std::to_string(loop_corners) + " vertices (STL facets are triangles)");
      }
      loop_corners = 0;
    }
  }
  // Only a missing final endsolid is forgiven: every facet read must be complete.
  if (facet_line != 0 || welder.corner_count() % 3 != 0) throw truncated();
  return welder.finish();
}

Mesh parse_stl(std::string_view bytes, const std::string& path) {
  // A byte order mark can only begin an ascii file; the binary checks below see every byte.
  const std::string_view text = strip_utf8_bom(bytes);
  size_t first = 0;
  while (first < text.size() && is_space(text[first])) ++first;
  // Any case: the ascii reader takes its keywords in any case, so detection must too.
  const bool says_solid = equals_ignoring_case(text.substr(first, 5), "solid");
  if (bytes.size() >= 84) {
    const uint64_t triangles = load<uint32_t>(bytes.data() + 80, !kHostIsLittleEndian);
    const uint64_t needed = 84 + 50 * triangles;
    // Whole triangles past the count mean a wrong count, which would drop them silently; fewer
    // stray bytes are padding some writers leave. An ascii file cannot match: its bytes 80-83 are
    // text, a count of at least 0x09090909 triangles (over 7 GB).
    if (needed < bytes.size() && (bytes.size() - needed) % 50 == 0) {
      throw Error("'" + path + "': binary STL header says " + std::to_string(triangles) +
                  " triangles but the file holds " + std::to_string((bytes.size() - 84) / 50) +
                  " (wrong count in the header, or a damaged file)");
    }
    // Binary files may begin with "solid" too; the exact size tells them apart.
    if (needed == bytes.size() || (!says_solid && needed < bytes.size())) {
      VertexWelder welder(triangles * 3);
      for (uint64_t t = 0; t < triangles; ++t) {
        const char* facet = bytes.data() + 84 + 50 * t + 12;  // skip the stored normal
        for (int corner = 0; corner < 3; ++corner) {
          const char* p = facet + 12 * corner;
          welder.add_corner(load<float>(p, !kHostIsLittleEndian),
                            load<float>(p + 4, !kHostIsLittleEndian),
                            load<float>(p + 8, !kHostIsLittleEndian));
        }
      }
      return welder.finish();
    }
    if (!says_solid) {
      throw Error("'" + path + "': binary STL header says " + std::to_string(triangles) +
                  " triangles (" + std::to_string(needed) + " bytes) but the file holds " +
                  std::to_string(bytes.size()) + " bytes");
    }
  }
  if (!says_solid) {
    throw Error("'" + path + "' is not an STL file: too short for a binary STL and it does not " +
                "start with 'solid'");
  }
  return read_stl_ascii(text, path);
}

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

// The pass described above, in place. `path` only names the source in messages.
void prepare_obj_text(std::string* text_in, const std::string& path) {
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

// `path` only names the source in messages.
Mesh parse_obj(std::string_view bytes, const std::string& path) {
  std::string text(strip_utf8_bom(bytes));
  prepare_obj_text(&text, path);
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
  uint64_t face = 0;
  for (const tinyobj::shape_t& shape : shapes) {
    size_t offset = 0;
    for (const auto face_corners : shape.mesh.num_face_vertices) {
      const size_t corner_count = face_corners;
      if (offset + corner_count > shape.mesh.indices.size()) {
        throw Error("'" + path + "': OBJ face " + std::to_string(face) + " is incomplete");
      }
      corners.resize(corner_count);
      for (size_t k = 0; k < corner_count; ++k) {
        const tinyobj::index_t& index = shape.mesh.indices[offset + k];
        corners[k] = index.vertex_index;
        if (index.normal_index < 0 || index.normal_index >= normal_count) {
          every_corner_has_normal = false;
        } else if (index.vertex_index >= 0 && index.vertex_index < vertex_count) {
          for (int axis = 0; axis < 3; ++axis) {
            normals(index.vertex_index, axis) = attrib.normals[3 * index.normal_index + axis];
          }
        }
      }
      faces.add(corners.data(), static_cast<int64_t>(corner_count), vertex_count, face, path);
      offset += corner_count;
      ++face;
    }
  }
  faces.finish();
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

// ---------------------------------------------------------------------------------------------
// Writers.

// The faces a writer should store: the polygons when the mesh has them, else the triangles.
Eigen::MatrixX4i faces_to_write(const Mesh& mesh) {
  if (mesh.polygons.rows() > 0) return mesh.polygons;
  Eigen::MatrixX4i out(mesh.faces.rows(), 4);
  out.leftCols<3>() = mesh.faces;
  out.col(3).setConstant(-1);
  return out;
}

// What every reader promises: at least one vertex and a valid mesh.
Mesh checked_mesh(Mesh mesh, const std::string& path) {
  if (mesh.vertices.rows() == 0) {
    throw Error("scan '" + path + "' has 0 vertices: is the file a point cloud without a header?");
  }
  validate_mesh(mesh, "'" + path + "'");
  return mesh;
}

}  // namespace

void read_file_bytes(const std::string& path, std::string* bytes) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) throw Error("'" + path + "' is a folder, not a file");
  if (!fs::exists(path, ec)) throw Error("cannot read '" + path + "': no such file");
  std::FILE* file = std::fopen(path.c_str(), "rb");
  if (!file) throw Error("cannot read '" + path + "': " + std::strerror(errno));
  // Read straight into the buffer by the reported size, then on to the end: pipes and /proc
  // files report no size.
  const auto reported = fs::file_size(path, ec);
  bytes->resize(ec ? 0 : static_cast<size_t>(reported));
  size_t total = std::fread(bytes->data(), 1, bytes->size(), file);
  bytes->resize(total);
  char chunk[1 << 16];
  size_t got;
  while ((got = std::fread(chunk, 1, sizeof chunk, file)) > 0) bytes->append(chunk, got);
  const bool failed = std::ferror(file);
  std::fclose(file);
  if (failed) throw Error("cannot read '" + path + "': read error");
}

std::string read_file_bytes(const std::string& path) {
  std::string bytes;
  read_file_bytes(path, &bytes);
  return bytes;
}

std::string write_destination(const std::string& path) {
  std::error_code ec;
  const fs::file_status status = fs::status(path, ec);  // through links
  if (fs::exists(status)) {
    // A terminal or pipe keeps its own name (/dev/stdout leads to a pipe without a path).
    if (!fs::is_regular_file(status)) return path;
    const fs::path resolved = fs::canonical(path, ec);
    return ec ? path : resolved.string();
  }
  // Not there yet: links are followed by hand, so a link to a file to be written resolves too.
  fs::path p = path;
  for (int hops = 0; hops < 40 && fs::is_symlink(fs::symlink_status(p, ec)); ++hops) {
    const fs::path target = fs::read_symlink(p, ec);
    if (ec) break;
    p = target.is_absolute() ? target : p.parent_path() / target;
  }
  return p.string();
}

void remove_written(const std::string& path) {
  std::error_code ec;
  const std::string destination = write_destination(path);
  if (fs::is_regular_file(fs::symlink_status(destination, ec))) fs::remove(destination, ec);
}

void write_file_atomically(const std::string& path, const std::string& bytes) {
  std::error_code ec;
  // A symbolic link is written through (renaming onto it would replace the link itself), and
  // what is not a regular file (a terminal, a pipe, /dev/stdout) is written as it is: there is
  // nothing to rename onto and nothing a partial write could leave behind.
  const std::string destination = write_destination(path);
  const fs::file_status status = fs::status(destination, ec);
  if (fs::exists(status) && !fs::is_regular_file(status)) {
    if (fs::is_directory(status)) throw Error("cannot write '" + path + "': it is a folder");
    std::FILE* stream = std::fopen(destination.c_str(), "wb");
    if (!stream) throw Error("cannot write '" + path + "': " + std::strerror(errno));
    const bool ok = std::fwrite(bytes.data(), 1, bytes.size(), stream) == bytes.size();
    if (std::fclose(stream) != 0 || !ok) throw Error("writing '" + path + "' failed");
    return;
  }
  // The pid keeps two processes writing the same path from sharing a temp file.
  const std::string temp = destination + ".tmp-" + std::to_string(::getpid());
  std::FILE* file = std::fopen(temp.c_str(), "wb");
  if (!file) {
    throw Error("cannot write '" + path + "': " + std::strerror(errno) +
                " (is the folder there and writable?)");
  }
  const bool written = std::fwrite(bytes.data(), 1, bytes.size(), file) == bytes.size();
  const bool closed = std::fclose(file) == 0;
  if (!written || !closed) {
    std::remove(temp.c_str());
    throw Error("writing '" + path + "' failed (disk full?)");
  }
  if (std::rename(temp.c_str(), destination.c_str()) != 0) {
    const std::string reason = std::strerror(errno);
    std::remove(temp.c_str());
    throw Error("cannot move the output into place at '" + path + "': " + reason);
  }
}

void validate_mesh(const Mesh& mesh, const std::string& what) {
  const Eigen::Index n = mesh.vertices.rows();
  if (n == 0) throw Error(what + " has 0 vertices");
  if (n > kMaxIndex) throw Error(what + " has more vertices than int indices can address");
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!mesh.vertices.row(i).allFinite()) {
      throw Error(what + ": vertex " + std::to_string(i) + " has a non-finite coordinate " +
                  describe_row(mesh.vertices.row(i)));
    }
  }
  if (mesh.normals.rows() != 0 && mesh.normals.rows() != n) {
    throw Error(what + ": has " + std::to_string(mesh.normals.rows()) + " normals for " +
                std::to_string(n) + " vertices");
  }
  if (!mesh.normals.allFinite()) throw Error(what + ": normals contain non-finite values");
  if (mesh.faces.rows() > 0 && mesh.faces.cols() != 3) {
    throw Error(what + ": faces must be F x 3 triangles, got " + std::to_string(mesh.faces.cols()) +
                " columns");
  }
  for (Eigen::Index f = 0; f < mesh.faces.rows(); ++f) {
    for (Eigen::Index k = 0; k < mesh.faces.cols(); ++k) {
      const int v = mesh.faces(f, k);
      if (v < 0 || v >= n) {
        throw Error(what + ": face " + std::to_string(f) + " refers to vertex " +
                    std::to_string(v) + " but there are " + std::to_string(n) + " vertices");
      }
    }
  }
  for (Eigen::Index f = 0; f < mesh.polygons.rows(); ++f) {
    for (int k = 0; k < 4; ++k) {
      const int v = mesh.polygons(f, k);
      if ((k == 3 && v == -1)) continue;
      if (v < 0 || v >= n) {
        throw Error(what + ": polygon " + std::to_string(f) + " refers to vertex " +
                    std::to_string(v) + " but there are " + std::to_string(n) + " vertices" +
                    (k == 3 ? " (use -1 in the 4th column for a triangle)" : ""));
      }
    }
  }
}

Eigen::MatrixXi triangulate_polygons(const Eigen::MatrixX4i& polygons) {
  const Eigen::Index quads = (polygons.col(3).array() >= 0).count();
  Eigen::MatrixXi triangles(polygons.rows() + quads, 3);
  Eigen::Index t = 0;
  for (Eigen::Index f = 0; f < polygons.rows(); ++f) {
    triangles.row(t++) << polygons(f, 0), polygons(f, 1), polygons(f, 2);
    if (polygons(f, 3) >= 0) triangles.row(t++) << polygons(f, 0), polygons(f, 2), polygons(f, 3);
  }
  return triangles;
}

Mesh read_mesh(const std::string& path) {
  const std::string extension = lowercase(fs::path(path).extension().string());
  if (extension == ".obj" || extension == ".ply" || extension == ".stl") {
    const MappedFile file(path);
    const MeshFormat format = extension == ".obj"   ? MeshFormat::kObj
                              : extension == ".ply" ? MeshFormat::kPly
                                                    : MeshFormat::kStl;
    return parse_mesh(file.bytes(), format, path);
  }
  throw Error("cannot read '" + path + "': unknown mesh extension '" + extension +
              "' (use .obj, .ply or .stl)");
}

Mesh parse_mesh(std::string_view bytes, MeshFormat format, const std::string& name) {
  switch (format) {
    case MeshFormat::kObj:
      return checked_mesh(parse_obj(bytes, name), name);
    case MeshFormat::kPly:
      return checked_mesh(parse_ply(bytes, name), name);
    case MeshFormat::kStl:
      return checked_mesh(parse_stl(bytes, name), name);
  }
  throw Error("'" + name + "': unknown mesh format");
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

void write_stl(const std::string& path, const Mesh& mesh) {
  validate_mesh(mesh, "mesh for '" + path + "'");
  if (mesh.faces.rows() == 0) {
    throw Error("cannot write '" + path + "': STL holds triangles and this mesh has none (write " +
                "PLY for a point cloud)");
  }
  if (mesh.faces.rows() > std::numeric_limits<uint32_t>::max()) {
    throw Error("cannot write '" + path + "': too many triangles for binary STL");
  }
  const bool swap = !kHostIsLittleEndian;  // STL is little endian
  std::string out(80, '\0');
  std::memcpy(out.data(), "binary STL written by tsplinemm", 31);
  out.reserve(84 + 50 * static_cast<size_t>(mesh.faces.rows()));
  store<uint32_t>(out, static_cast<uint32_t>(mesh.faces.rows()), swap);
  for (Eigen::Index f = 0; f < mesh.faces.rows(); ++f) {
    const Eigen::RowVector3d a = mesh.vertices.row(mesh.faces(f, 0));
    const Eigen::RowVector3d b = mesh.vertices.row(mesh.faces(f, 1));
    const Eigen::RowVector3d c = mesh.vertices.row(mesh.faces(f, 2));
    Eigen::RowVector3d normal = (b - a).cross(c - a);
    const double length = normal.norm();
    normal = length > 0 ? Eigen::RowVector3d(normal / length) : Eigen::RowVector3d::Zero();
    for (const Eigen::RowVector3d& p : {normal, a, b, c}) {
      for (int k = 0; k < 3; ++k) store<float>(out, static_cast<float>(p[k]), swap);
    }
    store<uint16_t>(out, 0, swap);
  }
  write_file_atomically(path, out);
}

std::optional<MeshFormat> mesh_format_of(const std::string& path) {
  const std::string extension = lowercase(fs::path(path).extension().string());
  if (extension == ".obj") return MeshFormat::kObj;
  if (extension == ".ply") return MeshFormat::kPly;
  if (extension == ".stl") return MeshFormat::kStl;
  return std::nullopt;
}

void write_mesh(const std::string& path, const Mesh& mesh) {
  const std::optional<MeshFormat> format = mesh_format_of(path);
  if (!format)
    throw Error("cannot write '" + path + "': unknown mesh extension '" +
                fs::path(path).extension().string() + "' (use .obj, .ply or .stl)");
  switch (*format) {
    case MeshFormat::kObj:
      return write_obj(path, mesh);
    case MeshFormat::kPly:
      return write_ply(path, mesh);
    case MeshFormat::kStl: {
      // STL holds triangles only: quads are split.
      Mesh triangles = mesh;
      if (triangles.polygons.rows() > 0) triangles.faces = triangulate_polygons(mesh.polygons);
      return write_stl(path, triangles);
    }
  }
}

}  // namespace tsplinemm::io
