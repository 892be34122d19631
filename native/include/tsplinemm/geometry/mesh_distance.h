#pragma once
// Exact distance from points to a triangle mesh (the figure fits are scored by: "mean surface
// distance"), by a KD-tree over triangle centroids and exact point-triangle distances.
#include <Eigen/Core>
#include <memory>
#include <vector>

#include "tsplinemm/geometry/kdtree.h"

namespace tsplinemm::geometry {

/// Closest point x on triangle (a, b, c) to p as (v, w): x = a + v (b - a) + w (c - a), so its
/// barycentric coordinates are (1 - v - w, v, w) (Ericson, Real-Time Collision Detection, 5.1.5).
Eigen::Vector2d closest_point_coordinates(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                          const Eigen::Vector3d& b, const Eigen::Vector3d& c);

/// Closest point on triangle (a, b, c) to p (closest_point_coordinates' point).
Eigen::Vector3d closest_point_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                          const Eigen::Vector3d& b, const Eigen::Vector3d& c);

/// A triangle mesh prepared for exact point-to-surface distance queries.
class MeshDistance {
 public:
  /// @param vertices V x 3 finite positions
  /// @param faces    F x 3 vertex indices (F >= 1); degenerate triangles are allowed
  /// @throws tsplinemm::Error for no faces or indices out of range
  MeshDistance(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces);
  ~MeshDistance();

  /// Exact Euclidean distance of every query point to the mesh surface, in parallel.
  /// Exact because a triangle holding the closest point has its centroid within
  /// (distance to the nearest vertex + the largest centroid-to-corner radius) of the query.
  Eigen::VectorXd distances(const Eigen::MatrixX3d& queries) const;

  /// The closest point on the surface to every query point (exact, as distances()), in
  /// parallel.
  Eigen::MatrixX3d closest_points(const Eigen::MatrixX3d& queries) const;

  /// The closest point among the triangles around the `k` nearest vertices of each query: the
  /// same as closest_points() except near very large or sliver triangles, and much faster on
  /// meshes with a few huge triangles (the fitting's projection of targets onto the scan).
  Eigen::MatrixX3d closest_points_near(const Eigen::MatrixX3d& queries, int k = 6) const;

 private:
  Eigen::Vector3d closest_point(const Eigen::Vector3d& p) const;

  Eigen::MatrixX3d vertices_;
  Eigen::MatrixXi faces_;
  double max_radius_ = 0;
  std::vector<int> vertex_face_start_, vertex_faces_;  ///< faces around each vertex (CSR)
  std::unique_ptr<PointCloudIndex> vertex_index_, centroid_index_;
};

}  // namespace tsplinemm::geometry
