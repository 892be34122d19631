#include "tsplinemm/registration/past_scan_edge.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/geometry/mesh_edges.h"

namespace tsplinemm::registration {

// A point on edge (a, b) lies within |b - a| / 2 of a or b, so only the boundary vertices within
// half the longest boundary edge of a point can end an edge through it.
Eigen::Matrix<bool, Eigen::Dynamic, 1> past_scan_edge(const Eigen::MatrixX3d& closest,
                                                      const Eigen::MatrixX3d& scan_vertices,
                                                      const Eigen::MatrixXi& scan_faces) {
  Eigen::Matrix<bool, Eigen::Dynamic, 1> past =
      Eigen::Matrix<bool, Eigen::Dynamic, 1>::Constant(closest.rows(), false);
  if (!closest.allFinite() || !scan_vertices.allFinite())
    throw Error("past_scan_edge: non-finite points");
  if (scan_faces.rows() == 0 || closest.rows() == 0) return past;
  const Eigen::MatrixX2i edges = geometry::boundary_edges(scan_faces, scan_vertices.rows());
  if (edges.rows() == 0) return past;
  // The boundary vertices, their index over them and the boundary edges at each (CSR).
  std::vector<int> local(scan_vertices.rows(), -1), vertex;
  for (Eigen::Index e = 0; e < edges.rows(); ++e)
    for (int end = 0; end < 2; ++end)
      if (local[edges(e, end)] < 0) {
        local[edges(e, end)] = static_cast<int>(vertex.size());
        vertex.push_back(edges(e, end));
      }
  std::vector<int> start(vertex.size() + 1, 0), at(2 * edges.rows());
  for (Eigen::Index e = 0; e < edges.rows(); ++e)
    ++start[local[edges(e, 0)] + 1], ++start[local[edges(e, 1)] + 1];
  for (size_t i = 0; i < vertex.size(); ++i) start[i + 1] += start[i];
  std::vector<int> fill(start.begin(), start.end() - 1);
  double longest = 0;
  for (Eigen::Index e = 0; e < edges.rows(); ++e) {
    at[fill[local[edges(e, 0)]]++] = static_cast<int>(e);
    at[fill[local[edges(e, 1)]]++] = static_cast<int>(e);
    longest =
        std::max(longest, (scan_vertices.row(edges(e, 1)) - scan_vertices.row(edges(e, 0))).norm());
  }
  Eigen::MatrixX3d points(vertex.size(), 3);
  for (size_t i = 0; i < vertex.size(); ++i) points.row(i) = scan_vertices.row(vertex[i]);
  const geometry::PointCloudIndex index(points);
  const double tolerance =
      1e-9 * (scan_vertices.colwise().maxCoeff() - scan_vertices.colwise().minCoeff()).norm();
  const double reach = 0.5 * longest + tolerance;
#pragma omp parallel for schedule(dynamic, 256) if (closest.rows() > 2048)
  for (Eigen::Index q = 0; q < closest.rows(); ++q) {
    const Eigen::Vector3d p = closest.row(q).transpose();
    double nearest = 0;
    index.nearest(p, &nearest);
    if (nearest > reach * reach) continue;
    for (const auto& [k, d2] : index.within_radius(p, reach)) {
      for (int j = start[k]; j < start[k + 1] && !past[q]; ++j) {
        const Eigen::Vector3d a = scan_vertices.row(edges(at[j], 0)).transpose();
        const Eigen::Vector3d b = scan_vertices.row(edges(at[j], 1)).transpose();
        const Eigen::Vector3d ab = b - a;
        const double t =
            std::clamp(ab.squaredNorm() > 0 ? (p - a).dot(ab) / ab.squaredNorm() : 0.0, 0.0, 1.0);
        past[q] = (a + t * ab - p).norm() <= tolerance;
      }
      if (past[q]) break;
    }
  }
  return past;
}

}  // namespace tsplinemm::registration
