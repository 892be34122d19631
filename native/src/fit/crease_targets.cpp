#include "tsplinemm/fit/crease_targets.h"

#include <algorithm>

#include "tsplinemm/core/median.h"
#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/geometry/normals.h"

namespace tsplinemm::fit {

Creases find_creases(const Eigen::MatrixX3d& mean, const Eigen::MatrixXi& faces, int nose_tip,
                     int candidates, double radius, double concavity) {
  Creases out;
  if (!(radius > 0) || nose_tip < 0 || nose_tip >= mean.rows()) return out;
  const Eigen::MatrixX3d normals = geometry::vertex_normals(mean, faces);
  out.outward = normals(nose_tip, 2) >= 0 ? 1.0 : -1.0;
  const geometry::PointCloudIndex index(mean);
  const int count = std::min(candidates, static_cast<int>(mean.rows()));
  for (int j = 0; j < count; ++j) {
    const Eigen::Vector3d at = mean.row(j).transpose();
    const auto near = index.within_radius(at, radius);
    if (near.size() < 2) continue;
    Eigen::Vector3d centre = Eigen::Vector3d::Zero();
    for (const auto& neighbour : near) centre += mean.row(neighbour.first).transpose();
    centre /= static_cast<double>(near.size());
    if (out.outward * normals.row(j).dot(centre - at) > concavity * radius)
      out.samples.push_back(j);
  }
  return out;
}

double median_edge_length(const Eigen::MatrixX3d& points, const Eigen::MatrixXi& faces) {
  std::vector<double> lengths;
  lengths.reserve(static_cast<size_t>(faces.size()));
  for (Eigen::Index f = 0; f < faces.rows(); ++f)
    for (int k = 0; k < faces.cols(); ++k)
      lengths.push_back(
          (points.row(faces(f, k)) - points.row(faces(f, (k + 1) % faces.cols()))).norm());
  return lengths.empty() ? 0.0 : median(lengths);
}

std::vector<double> longest_vertex_edges(const Eigen::MatrixX3d& points,
                                         const Eigen::MatrixXi& faces) {
  std::vector<double> longest(static_cast<size_t>(points.rows()), 0.0);
  for (Eigen::Index f = 0; f < faces.rows(); ++f)
    for (int k = 0; k < faces.cols(); ++k) {
      const int a = faces(f, k), b = faces(f, (k + 1) % faces.cols());
      const double length = (points.row(a) - points.row(b)).norm();
      longest[a] = std::max(longest[a], length);
      longest[b] = std::max(longest[b], length);
    }
  return longest;
}

void cap_crease_targets(const Creases& creases, const Eigen::MatrixX3d& surface,
                        const Eigen::MatrixXi& faces, const Eigen::VectorXi& target_indices,
                        const Eigen::VectorXd& weights, const std::vector<double>& longest_edges,
                        double bridge_edge, double depth, Eigen::MatrixX3d& points) {
  if (creases.samples.empty() || longest_edges.empty()) return;
  const Eigen::MatrixX3d normals = geometry::vertex_normals(surface, faces);
  for (const int j : creases.samples) {
    if (weights(j) <= 0) continue;
    const int t = target_indices(j);
    if (t < 0 || t >= static_cast<int>(longest_edges.size()) || longest_edges[t] <= bridge_edge)
      continue;
    const Eigen::RowVector3d n = creases.outward * normals.row(j);
    const double front = n.dot(points.row(j) - surface.row(j));
    if (front > depth) points.row(j) -= (front - depth) * n;
  }
}

void drop_bridged_pairs(const std::vector<int>& samples, const Eigen::VectorXi& target_indices,
                        const std::vector<double>& longest_edges, double bridge_edge,
                        Eigen::VectorXd& weights) {
  if (longest_edges.empty()) return;
  for (const int j : samples) {
    if (j < 0 || j >= weights.size() || !(weights(j) > 0)) continue;
    const int k = target_indices(j);
    if (k >= 0 && static_cast<size_t>(k) < longest_edges.size() && longest_edges[k] > bridge_edge)
      weights(j) = 0;
  }
}

}  // namespace tsplinemm::fit
