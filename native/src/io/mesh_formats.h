#pragma once
// What the mesh format readers and writers (obj.cpp, ply.cpp, stl.cpp) share: byte order, number
// printing, the face collector, and the readers mesh_io.cpp dispatches to.
#include <Eigen/Core>
#include <algorithm>
#include <charconv>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/io/mesh_io.h"

namespace tsplinemm::io {

constexpr bool kHostIsLittleEndian = __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__;
constexpr int64_t kMaxIndex = std::numeric_limits<int>::max();

inline bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\n';
}

// Shortest decimal that reads back to the same double (C++17 to_chars), so text files round-trip.
inline void append_number(std::string& out, double value) {
  char buffer[32];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  out.append(buffer, result.ptr);
}

inline void append_number(std::string& out, int64_t value) {
  char buffer[24];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  out.append(buffer, result.ptr);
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

// The faces a writer should store: the polygons when the mesh has them, else the triangles.
inline Eigen::MatrixX4i faces_to_write(const Mesh& mesh) {
  if (mesh.polygons.rows() > 0) return mesh.polygons;
  Eigen::MatrixX4i out(mesh.faces.rows(), 4);
  out.leftCols<3>() = mesh.faces;
  out.col(3).setConstant(-1);
  return out;
}

// The readers (`path` only names the source in messages: the bytes may come from a file or from
// memory). They return the mesh as read; parse_mesh validates it.
Mesh parse_obj(std::string_view bytes, const std::string& path);
Mesh parse_ply(std::string_view bytes, const std::string& path);
Mesh parse_stl(std::string_view bytes, const std::string& path);

}  // namespace tsplinemm::io
