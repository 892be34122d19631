#include "tsplinemm/geometry/mesh_edges.h"

#include <algorithm>
#include <cstdint>
#include <numeric>
#include <string>
#include <vector>

#include "tsplinemm/core/error.h"

namespace tsplinemm::geometry {
namespace {

// Directed-edge keys (min << 32 | max), one per face side, sorted: equal keys are one edge.
// Counted out by the smaller vertex, then each (short) run sorted by the larger: std::sort's
// order in linear time (the faces are checked, so every index lies in 0..max).
std::vector<uint64_t> sorted_edge_keys(const Eigen::MatrixXi& faces) {
  const Eigen::Index vertices = faces.size() ? faces.maxCoeff() + 1 : 0;
  std::vector<int> begin(static_cast<size_t>(vertices) + 1, 0);
  const auto for_each_side = [&](auto&& visit) {
    for (Eigen::Index f = 0; f < faces.rows(); ++f)
      for (int c = 0; c < 3; ++c) {
        const int a = faces(f, c), b = faces(f, (c + 1) % 3);
        if (a != b) visit(std::min(a, b), std::max(a, b));
      }
  };
  for_each_side([&](int lo, int) { ++begin[lo + 1]; });
  for (Eigen::Index v = 0; v < vertices; ++v) begin[v + 1] += begin[v];
  std::vector<uint32_t> larger(begin.back());
  std::vector<int> at(begin.begin(), begin.end() - 1);
  for_each_side([&](int lo, int hi) { larger[at[lo]++] = static_cast<uint32_t>(hi); });
  std::vector<uint64_t> keys(larger.size());
  for (Eigen::Index v = 0; v < vertices; ++v) {
    std::sort(larger.begin() + begin[v], larger.begin() + begin[v + 1]);
    for (int k = begin[v]; k < begin[v + 1]; ++k)
      keys[k] = static_cast<uint64_t>(static_cast<uint32_t>(v)) << 32 | larger[k];
  }
  return keys;
}

}  // namespace

void check_triangles(const Eigen::MatrixXi& faces, Eigen::Index vertex_count, const char* what) {
  if (faces.rows() == 0) return;
  if (faces.cols() != 3)
    throw Error(std::string(what) + " must have 3 columns (triangles), got " +
                std::to_string(faces.cols()));
  if (faces.minCoeff() >= 0 && faces.maxCoeff() < vertex_count) return;
  for (Eigen::Index f = 0; f < faces.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      if (faces(f, c) < 0 || faces(f, c) >= vertex_count)
        throw Error(std::string(what) + ": face " + std::to_string(f) + " refers to vertex " +
                    std::to_string(faces(f, c)) + ", outside 0.." +
                    std::to_string(vertex_count - 1));
    }
  }
}

Eigen::MatrixX2i mesh_edges(const Eigen::MatrixXi& faces, Eigen::Index vertex_count) {
  check_triangles(faces, vertex_count, "mesh_edges: faces");
  std::vector<uint64_t> keys = sorted_edge_keys(faces);
  keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  Eigen::MatrixX2i edges(static_cast<Eigen::Index>(keys.size()), 2);
  for (size_t e = 0; e < keys.size(); ++e) {
    edges(static_cast<Eigen::Index>(e), 0) = static_cast<int>(keys[e] >> 32);
    edges(static_cast<Eigen::Index>(e), 1) = static_cast<int>(keys[e] & 0xffffffffu);
  }
  return edges;
}

Eigen::MatrixX2i boundary_edges(const Eigen::MatrixXi& faces, Eigen::Index vertex_count) {
  check_triangles(faces, vertex_count, "boundary_edges: faces");
  const std::vector<uint64_t> keys = sorted_edge_keys(faces);
  std::vector<uint64_t> once;
  for (size_t i = 0; i < keys.size();) {
    size_t j = i + 1;
    while (j < keys.size() && keys[j] == keys[i]) ++j;
    if (j - i == 1) once.push_back(keys[i]);
    i = j;
  }
  Eigen::MatrixX2i edges(static_cast<Eigen::Index>(once.size()), 2);
  for (size_t e = 0; e < once.size(); ++e) {
    edges(static_cast<Eigen::Index>(e), 0) = static_cast<int>(once[e] >> 32);
    edges(static_cast<Eigen::Index>(e), 1) = static_cast<int>(once[e] & 0xffffffffu);
  }
  return edges;
}

Eigen::Matrix<bool, Eigen::Dynamic, 1> boundary_vertex_mask(const Eigen::MatrixXi& faces,
                                                            Eigen::Index vertex_count) {
  const Eigen::MatrixX2i edges = boundary_edges(faces, vertex_count);
  Eigen::Matrix<bool, Eigen::Dynamic, 1> boundary =
      Eigen::Matrix<bool, Eigen::Dynamic, 1>::Constant(vertex_count, false);
  for (Eigen::Index e = 0; e < edges.rows(); ++e)
    boundary[edges(e, 0)] = boundary[edges(e, 1)] = true;
  return boundary;
}

Eigen::VectorXi outer_boundary_rings(const Eigen::MatrixXi& faces, Eigen::Index vertex_count) {
  const Eigen::MatrixX2i loops = boundary_edges(faces, vertex_count);
  // Boundary loops: components of the boundary edges (union-find), the longest by edge count.
  std::vector<int> parent(static_cast<size_t>(vertex_count));
  std::iota(parent.begin(), parent.end(), 0);
  auto root = [&](int v) {
    while (parent[v] != v) v = parent[v] = parent[parent[v]];
    return v;
  };
  for (Eigen::Index e = 0; e < loops.rows(); ++e) parent[root(loops(e, 0))] = root(loops(e, 1));
  std::vector<int> edges_of(static_cast<size_t>(vertex_count), 0);
  int outer = -1;
  for (Eigen::Index e = 0; e < loops.rows(); ++e) {
    const int r = root(loops(e, 0));
    if (++edges_of[r] > (outer < 0 ? 0 : edges_of[outer])) outer = r;
  }
  // Breadth-first search over the mesh edges from the outer loop.
  Eigen::VectorXi ring = Eigen::VectorXi::Constant(vertex_count, -1);
  std::vector<int> front;
  for (Eigen::Index e = 0; e < loops.rows(); ++e) {
    if (root(loops(e, 0)) != outer) continue;
    for (int c = 0; c < 2; ++c) {
      if (ring[loops(e, c)] < 0) front.push_back(loops(e, c));
      ring[loops(e, c)] = 0;
    }
  }
  const Eigen::MatrixX2i edges = mesh_edges(faces, vertex_count);
  std::vector<int> offset(static_cast<size_t>(vertex_count) + 1, 0), neighbor(2 * edges.rows());
  for (Eigen::Index e = 0; e < edges.rows(); ++e)
    ++offset[edges(e, 0) + 1], ++offset[edges(e, 1) + 1];
  for (Eigen::Index v = 0; v < vertex_count; ++v) offset[v + 1] += offset[v];
  std::vector<int> fill(offset.begin(), offset.end() - 1);
  for (Eigen::Index e = 0; e < edges.rows(); ++e) {
    neighbor[fill[edges(e, 0)]++] = edges(e, 1);
    neighbor[fill[edges(e, 1)]++] = edges(e, 0);
  }
  for (int r = 1; !front.empty(); ++r) {
    std::vector<int> next;
    for (int v : front)
      for (int a = offset[v]; a < offset[v + 1]; ++a)
        if (ring[neighbor[a]] < 0) {
          ring[neighbor[a]] = r;
          next.push_back(neighbor[a]);
        }
    front.swap(next);
  }
  return ring;
}

}  // namespace tsplinemm::geometry
