#include "flatten_mesh.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <numeric>
#include <sstream>
#include <tuple>
#include <utility>

#include "tsplinemm/core/error.h"

namespace tsplinemm::param::detail {
namespace {

class UnionFind {
 public:
  explicit UnionFind(int size) : parent_(size) { std::iota(parent_.begin(), parent_.end(), 0); }
  int find(int i) {
    while (parent_[i] != i) i = parent_[i] = parent_[parent_[i]];
    return i;
  }
  void unite(int a, int b) { parent_[find(a)] = find(b); }

 private:
  std::vector<int> parent_;
};

}  // namespace

LocalTriangle flatten_triangle(const Eigen::Vector3d& p1, const Eigen::Vector3d& p2,
                               const Eigen::Vector3d& p3) {
  const Eigen::Vector3d e12 = p2 - p1, e13 = p3 - p1, e23 = p3 - p2;
  const double longest_sq = std::max({e12.squaredNorm(), e13.squaredNorm(), e23.squaredNorm()});
  LocalTriangle local;
  local.double_area = e12.cross(e13).norm();
  local.degenerate = !(local.double_area > kDegenerateRelativeArea * longest_sq);
  if (local.degenerate) return local;
  local.x2 = e12.norm();
  local.x3 = e13.dot(e12) / local.x2;
  local.y3 = local.double_area / local.x2;
  return local;
}

std::string format_uv(const Eigen::Vector2d& uv) {
  std::ostringstream out;
  out << "(" << uv.x() << ", " << uv.y() << ")";
  return out.str();
}

void validate_mesh(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
                   const std::string& caller) {
  if (vertices.rows() == 0)
    throw Error(caller + ": vertices is empty; pass a V x 3 array of vertex positions");
  if (faces.rows() == 0)
    throw Error(caller + ": faces is empty; pass an F x 3 (triangles) or F x 4 (quads) array");
  if (faces.cols() != 3 && faces.cols() != 4)
    throw Error(caller + ": faces must have 3 (triangles) or 4 (quads) columns, got " +
                std::to_string(faces.cols()));
  for (Eigen::Index v = 0; v < vertices.rows(); ++v) {
    if (!vertices.row(v).allFinite())
      throw Error(caller + ": vertex " + std::to_string(v) +
                  " has a non-finite coordinate (NaN or infinity); fix or remove it");
  }
  const Eigen::Index vertex_count = vertices.rows();
  for (Eigen::Index f = 0; f < faces.rows(); ++f) {
    for (Eigen::Index c = 0; c < faces.cols(); ++c) {
      const int index = faces(f, c);
      if (index < 0)
        throw Error(caller + ": face " + std::to_string(f) + " has the negative vertex index " +
                    std::to_string(index) + " (indices are 0-based)");
      if (index >= vertex_count)
        throw Error(caller + ": face " + std::to_string(f) + " refers to vertex " +
                    std::to_string(index) + ", but there are " + std::to_string(vertex_count) +
                    " vertices (indices are 0-based)");
    }
  }
}

void validate_pins(Eigen::Index vertex_count, int pin_a, int pin_b, const std::string& caller) {
  if (vertex_count < 3)
    throw Error(caller + ": need at least 3 vertices, got " + std::to_string(vertex_count));
  for (const auto& [name, pin] : {std::pair{"pin_a", pin_a}, std::pair{"pin_b", pin_b}}) {
    if (pin < 0 || pin >= vertex_count)
      throw Error(caller + ": " + name + " = " + std::to_string(pin) + " is out of range for " +
                  std::to_string(vertex_count) + " vertices (indices are 0-based)");
  }
  if (pin_a == pin_b)
    throw Error(caller + ": pin_a and pin_b are both vertex " + std::to_string(pin_a) +
                "; pin two different vertices");
}

void validate_pin_positions(const Eigen::Vector2d& uv_a, const Eigen::Vector2d& uv_b,
                            const std::string& caller) {
  if (!uv_a.allFinite() || !uv_b.allFinite())
    throw Error(caller + ": uv_a and uv_b must be finite, got " + format_uv(uv_a) + " and " +
                format_uv(uv_b));
  if (uv_a == uv_b)
    throw Error(caller + ": uv_a and uv_b are both " + format_uv(uv_a) +
                "; the two pins need different uv positions");
}

Eigen::MatrixXi split_into_triangles(const Eigen::MatrixX3d& vertices,
                                     const Eigen::MatrixXi& faces) {
  if (faces.cols() == 3) return faces;
  Eigen::MatrixXi triangles(2 * faces.rows(), 3);
  for (Eigen::Index f = 0; f < faces.rows(); ++f) {
    const int q0 = faces(f, 0), q1 = faces(f, 1), q2 = faces(f, 2), q3 = faces(f, 3);
    const double diagonal_02 = (vertices.row(q2) - vertices.row(q0)).squaredNorm();
    const double diagonal_13 = (vertices.row(q3) - vertices.row(q1)).squaredNorm();
    if (diagonal_02 <= diagonal_13) {
      triangles.row(2 * f) << q0, q1, q2;
      triangles.row(2 * f + 1) << q0, q2, q3;
    } else {
      triangles.row(2 * f) << q0, q1, q3;
      triangles.row(2 * f + 1) << q1, q2, q3;
    }
  }
  return triangles;
}

void check_connectivity(Eigen::Index vertex_count, const Eigen::MatrixXi& faces,
                        const Eigen::MatrixXi& triangles, const std::vector<LocalTriangle>& local,
                        const std::string& caller, const std::string& method) {
  std::vector<char> used(vertex_count, 0), on_area(vertex_count, 0);
  UnionFind vertex_sets(static_cast<int>(vertex_count));
  for (Eigen::Index f = 0; f < faces.rows(); ++f) {
    for (Eigen::Index c = 0; c < faces.cols(); ++c) {
      used[faces(f, c)] = 1;
      vertex_sets.unite(faces(f, 0), faces(f, c));
    }
  }
  for (Eigen::Index v = 0; v < vertex_count; ++v) {
    if (!used[v])
      throw Error(caller + ": vertex " + std::to_string(v) +
                  " is not used by any face; remove unused vertices before flattening");
  }
  const int root = vertex_sets.find(0);
  for (Eigen::Index v = 1; v < vertex_count; ++v) {
    if (vertex_sets.find(static_cast<int>(v)) != root) {
      int components = 0;
      for (Eigen::Index w = 0; w < vertex_count; ++w)
        components += vertex_sets.find(static_cast<int>(w)) == static_cast<int>(w);
      throw Error(caller + ": the mesh is disconnected (" + std::to_string(components) +
                  " connected components; vertices 0 and " + std::to_string(v) +
                  " are in different ones); flatten one component at a time");
    }
  }

  // Edges of non-degenerate triangles, sorted so triangles sharing an edge are adjacent.
  struct Edge {
    int low, high, triangle;
    bool forward;  // the triangle runs low -> high
    bool operator<(const Edge& o) const {
      return std::tie(low, high, triangle) < std::tie(o.low, o.high, o.triangle);
    }
  };
  std::vector<Edge> edges;
  edges.reserve(3 * triangles.rows());
  for (Eigen::Index t = 0; t < triangles.rows(); ++t) {
    if (local[t].degenerate) continue;
    for (int c = 0; c < 3; ++c) {
      const int a = triangles(t, c), b = triangles(t, (c + 1) % 3);
      on_area[a] = 1;
      edges.push_back({std::min(a, b), std::max(a, b), static_cast<int>(t), a < b});
    }
  }
  for (Eigen::Index v = 0; v < vertex_count; ++v) {
    if (!on_area[v])
      throw Error(caller + ": vertex " + std::to_string(v) +
                  " lies only on zero-area faces, so its uv is undetermined; fix or remove those "
                  "faces");
  }
  std::sort(edges.begin(), edges.end());
  // Messages name input faces: a quad f owns triangles 2f and 2f + 1.
  const int triangles_per_face = faces.cols() == 4 ? 2 : 1;
  auto face_of = [&](int t) { return std::to_string(t / triangles_per_face); };
  auto edge_name = [](const Edge& e) {
    return "(" + std::to_string(e.low) + ", " + std::to_string(e.high) + ")";
  };
  UnionFind triangle_sets(static_cast<int>(triangles.rows()));
  size_t boundary_edges = 0;
  for (size_t begin = 0, end = 0; begin < edges.size(); begin = end) {
    while (end < edges.size() && edges[end].low == edges[begin].low &&
           edges[end].high == edges[begin].high)
      ++end;
    const Edge &first = edges[begin], &last = edges[end - 1];
    if (end - begin == 1) ++boundary_edges;
    if (end - begin > 2)
      throw Error(caller + ": edge " + edge_name(first) + " is shared by " +
                  std::to_string(end - begin) + " faces (non-manifold); " + method +
                  " needs a manifold surface, so remove the extra faces");
    if (end - begin == 2 && first.forward == last.forward)
      throw Error(caller + ": faces " + face_of(first.triangle) + " and " + face_of(last.triangle) +
                  " run along edge " + edge_name(first) +
                  " in the same direction, so the faces are not consistently oriented; flip one "
                  "side (e.g. Blender's Recalculate Normals)");
    if (end - begin == 2) triangle_sets.unite(first.triangle, last.triangle);
  }
  const int first_triangle = edges.front().triangle;
  const int first_root = triangle_sets.find(first_triangle);
  for (const Edge& edge : edges) {
    if (triangle_sets.find(edge.triangle) != first_root)
      throw Error(caller + ": faces " + face_of(first_triangle) + " and " + face_of(edge.triangle) +
                  " are joined only through single vertices or zero-area faces, so the map is "
                  "not unique; split the mesh at those vertices and flatten each piece");
  }
  if (boundary_edges == 0)
    throw Error(caller + ": the mesh is closed (it has no boundary edges), which " + method +
                " collapses; cut "
                "it open into a disc-like patch first");
}

FlatteningInput prepare_flattening(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
                                   const std::string& caller, const std::string& method) {
  FlatteningInput input;
  input.triangles = split_into_triangles(vertices, faces);
  input.local.resize(input.triangles.rows());
  for (Eigen::Index t = 0; t < input.triangles.rows(); ++t) {
    input.local[t] =
        flatten_triangle(vertices.row(input.triangles(t, 0)), vertices.row(input.triangles(t, 1)),
                         vertices.row(input.triangles(t, 2)));
    input.area_triangles += !input.local[t].degenerate;
  }
  if (input.area_triangles == 0)
    throw Error(caller + ": all " + std::to_string(input.triangles.rows()) +
                " triangles have zero area; the mesh has no surface to flatten");
  check_connectivity(vertices.rows(), faces, input.triangles, input.local, caller, method);
  return input;
}

}  // namespace tsplinemm::param::detail
