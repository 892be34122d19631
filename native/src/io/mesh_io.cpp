#include "tsplinemm/io/mesh_io.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <tiny_obj_loader.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>
#include <optional>
#include <string_view>
#include <type_traits>
#include <vector>

#include "tsplinemm/error.h"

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
  if (!starts_with(bytes, "ply\n") && !starts_with(bytes, "ply\r\n")) {
    throw Error("'" + path + "' is not a PLY file: it does not start with 'ply'");
  }
  PlyHeader header;
  bool have_format = false;
  size_t pos = bytes.find('\n') + 1;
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
    std::string_view token = next(element, item);
    if (!token.empty() && token[0] == '+') token.remove_prefix(1);  // from_chars rejects '+'
    double value = 0;
    const auto [end, error] = std::from_chars(token.data(), token.data() + token.size(), value);
    if (error != std::errc() || end != token.data() + token.size()) {
      throw bad_token(token, element, item, "a number");
    }
    return value;
  }

  int64_t integer(const PlyElement& element, uint64_t item) {
    std::string_view token = next(element, item);
    if (!token.empty() && token[0] == '+') token.remove_prefix(1);
    int64_t value = 0;
    const auto [end, error] = std::from_chars(token.data(), token.data() + token.size(), value);
    if (error != std::errc() || end != token.data() + token.size()) {
      throw bad_token(token, element, item, "a whole number");
    }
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
  for (std::string_view token = next_token(); !token.empty(); token = next_token()) {
    if (equals_ignoring_case(token, "solid") || equals_ignoring_case(token, "endsolid")) {
      skip_line();  // the solid's name may be any text
    } else if (equals_ignoring_case(token, "vertex")) {
      double xyz[3];
      for (double& value : xyz) {
        std::string_view number = next_token();
        if (!number.empty() && number[0] == '+') number.remove_prefix(1);
        const auto [stop, error] =
            std::from_chars(number.data(), number.data() + number.size(), value);
        if (number.empty() || error != std::errc() || stop != number.data() + number.size()) {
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
  if (welder.corner_count() % 3 != 0) {
    throw Error("'" + path + "': ASCII STL ends inside a facet (truncated file?)");
  }
  return welder.finish();
}

Mesh parse_stl(std::string_view bytes, const std::string& path) {
  size_t first = 0;
  while (first < bytes.size() && is_space(bytes[first])) ++first;
  // Any case: the ascii reader takes its keywords in any case, so detection must too.
  const bool says_solid = equals_ignoring_case(bytes.substr(first, 5), "solid");
  if (bytes.size() >= 84) {
    const uint64_t triangles = load<uint32_t>(bytes.data() + 80, !kHostIsLittleEndian);
    const uint64_t needed = 84 + 50 * triangles;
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
  return read_stl_ascii(bytes, path);
}

// ---------------------------------------------------------------------------------------------
// OBJ through tinyobjloader (its double-precision build).

// tinyobjloader 2.0.0rc10 has undefined behaviour on inputs a scan never needs (found by
// fuzz_obj): a signed overflow on number exponents of 9+ digits, and float-to-int casts of
// `vw` (vertex weight) joint ids. Only v, vn, vt and f lines matter here, so every other line
// becomes a comment (line numbers stay as they were: tinyobjloader's line breaks are \n, \r
// and \r\n), and numbers whose exponent is beyond any double are refused before parsing.
void keep_only_geometry_lines(std::string& text, const std::string& path) {
  const auto is_blank = [](char c) { return c == ' ' || c == '\t'; };
  int line = 1;
  for (size_t pos = 0; pos < text.size(); ++line) {
    size_t end = text.find_first_of("\r\n", pos);
    if (end == std::string::npos) end = text.size();
    size_t first = pos;
    while (first < end && is_blank(text[first])) ++first;
    size_t word_end = first;
    while (word_end < end && !is_blank(text[word_end]) && text[word_end] != '\0') ++word_end;
    const std::string_view word(text.data() + first, word_end - first);
    const bool geometry = word_end < end && is_blank(text[word_end]) &&
                          (word == "v" || word == "vn" || word == "vt" || word == "f");
    if (!geometry && first < end && text[first] != '#' && text[first] != '\0') {
      text[first] = '#';
    }
    if (geometry && word != "f") {
      for (size_t i = word_end; i < end && text[i] != '\0'; ++i) {
        if (text[i] != 'e' && text[i] != 'E') continue;
        size_t d = i + 1;
        if (d < end && (text[d] == '+' || text[d] == '-')) ++d;
        while (d < end && text[d] == '0') ++d;
        size_t digits = 0;
        while (d + digits < end && std::isdigit(static_cast<unsigned char>(text[d + digits]))) {
          ++digits;
        }
        if (digits >= 6) {
          throw Error("'" + path + "' line " + std::to_string(line) +
                      ": OBJ number with an exponent beyond the range of double");
        }
      }
    }
    pos = end;
    if (pos < text.size() && text[pos] == '\r') ++pos;
    if (pos < text.size() && text[pos] == '\n') ++pos;
  }
}

Mesh parse_obj(std::string text, const std::string& path) {
  keep_only_geometry_lines(text, path);
  tinyobj::ObjReaderConfig config;
  config.triangulate = false;  // keep quads; we fan-triangulate ourselves
  config.vertex_color = false;
  tinyobj::ObjReader reader;
  if (!reader.ParseFromString(text, "", config)) {
    std::string message = reader.Error();
    message.erase(std::remove(message.begin(), message.end(), '\n'), message.end());
    throw Error("'" + path + "': OBJ parse failed: " + message);
  }
  // tinyobjloader skips faces of fewer than 3 corners with a warning; refuse them as the PLY
  // and STL readers do rather than lose them silently.
  if (reader.Warning().find("Degenerated face") != std::string::npos) {
    throw Error("'" + path +
                "': OBJ has a face with fewer than 3 corners (a face needs at least 3)");
  }
  // It also stores each face's corner count in one byte: a face of 256+ corners would shift
  // every later face, so the counts must add up to the corners stored.
  for (const tinyobj::shape_t& shape : reader.GetShapes()) {
    size_t corners = 0;
    for (const auto count : shape.mesh.num_face_vertices) corners += count;
    if (corners != shape.mesh.indices.size()) {
      throw Error("'" + path + "': OBJ has a face with more than 255 corners (not supported)");
    }
  }
  const tinyobj::attrib_t& attrib = reader.GetAttrib();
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
  for (const tinyobj::shape_t& shape : reader.GetShapes()) {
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
  if (extension == ".obj") {
    // tinyobjloader parses a std::string, so read into one instead of mapping.
    return checked_mesh(parse_obj(read_file_bytes(path), path), path);
  }
  if (extension == ".ply" || extension == ".stl") {
    const MappedFile file(path);
    return parse_mesh(file.bytes(), extension == ".ply" ? MeshFormat::kPly : MeshFormat::kStl,
                      path);
  }
  throw Error("cannot read '" + path + "': unknown mesh extension '" + extension +
              "' (use .obj, .ply or .stl)");
}

Mesh parse_mesh(std::string_view bytes, MeshFormat format, const std::string& name) {
  switch (format) {
    case MeshFormat::kObj:
      return checked_mesh(parse_obj(std::string(bytes), name), name);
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
