#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <string_view>
#include <vector>

#include "mesh_formats.h"
#include "text_fields.h"
#include "tsplinemm/core/error.h"

namespace tsplinemm::io {
namespace {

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

}  // namespace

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

}  // namespace tsplinemm::io
