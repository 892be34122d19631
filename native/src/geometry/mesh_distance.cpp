#include "tsplinemm/geometry/mesh_distance.h"

#include <cmath>

#include "tsplinemm/core/error.h"

namespace tsplinemm::geometry {

Eigen::Vector2d closest_point_coordinates(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                          const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  // Voronoi regions of the vertices, edges and face, in that order.
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return {0, 0};
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return {1, 0};
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return {d1 / (d1 - d3), 0};
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return {0, 1};
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return {0, d2 / (d2 - d6)};
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return {1 - t, t};
  }
  const double sum = va + vb + vc;
  if (!(std::abs(sum) > 0)) return {0, 0};  // degenerate triangle: its vertices were tried above
  return {vb / sum, vc / sum};
}

Eigen::Vector3d closest_point_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                          const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const Eigen::Vector2d vw = closest_point_coordinates(p, a, b, c);
  return a + (b - a) * vw[0] + (c - a) * vw[1];
}

MeshDistance::MeshDistance(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces)
    : vertices_(vertices), faces_(faces) {
  if (faces.rows() == 0 || faces.cols() != 3)
    throw Error("MeshDistance: the mesh has no triangles");
  if (faces.minCoeff() < 0 || faces.maxCoeff() >= vertices.rows())
    throw Error("MeshDistance: a face refers to a vertex that does not exist");
  Eigen::MatrixX3d centroids(faces.rows(), 3);
  for (int f = 0; f < faces.rows(); ++f) {
    centroids.row(f) =
        (vertices.row(faces(f, 0)) + vertices.row(faces(f, 1)) + vertices.row(faces(f, 2))) / 3.0;
    for (int k = 0; k < 3; ++k)
      max_radius_ = std::max(max_radius_, (vertices.row(faces(f, k)) - centroids.row(f)).norm());
  }
  vertex_face_start_.assign(vertices.rows() + 1, 0);
  for (int f = 0; f < faces.rows(); ++f)
    for (int k = 0; k < 3; ++k) ++vertex_face_start_[faces(f, k) + 1];
  for (int v = 0; v < vertices.rows(); ++v) vertex_face_start_[v + 1] += vertex_face_start_[v];
  vertex_faces_.resize(vertex_face_start_.back());
  std::vector<int> fill(vertex_face_start_.begin(), vertex_face_start_.end() - 1);
  for (int f = 0; f < faces.rows(); ++f)
    for (int k = 0; k < 3; ++k) vertex_faces_[fill[faces(f, k)]++] = f;
  vertex_index_ = std::make_unique<PointCloudIndex>(vertices);
  centroid_index_ = std::make_unique<PointCloudIndex>(centroids);
}

MeshDistance::~MeshDistance() = default;

Eigen::Vector3d MeshDistance::closest_point(const Eigen::Vector3d& p) const {
  double nearest_sq = 0;
  const int v = vertex_index_->nearest(p, &nearest_sq);
  Eigen::Vector3d best = vertices_.row(v).transpose();
  double best_sq = nearest_sq;
  for (const auto& [f, unused] :
       centroid_index_->within_radius(p, std::sqrt(nearest_sq) + max_radius_)) {
    const Eigen::Vector3d x = closest_point_on_triangle(p, vertices_.row(faces_(f, 0)).transpose(),
                                                        vertices_.row(faces_(f, 1)).transpose(),
                                                        vertices_.row(faces_(f, 2)).transpose());
    const double d = (x - p).squaredNorm();
    if (d < best_sq) best_sq = d, best = x;
  }
  return best;
}

Eigen::VectorXd MeshDistance::distances(const Eigen::MatrixX3d& queries) const {
  Eigen::VectorXd out(queries.rows());
#pragma omp parallel for schedule(dynamic, 256)
  for (int q = 0; q < static_cast<int>(queries.rows()); ++q) {
    const Eigen::Vector3d p = queries.row(q).transpose();
    out(q) = (closest_point(p) - p).norm();
  }
  return out;
}

Eigen::MatrixX3d MeshDistance::closest_points(const Eigen::MatrixX3d& queries) const {
  Eigen::MatrixX3d out(queries.rows(), 3);
#pragma omp parallel for schedule(dynamic, 256)
  for (int q = 0; q < static_cast<int>(queries.rows()); ++q)
    out.row(q) = closest_point(queries.row(q).transpose()).transpose();
  return out;
}

Eigen::MatrixX3d MeshDistance::closest_points_near(const Eigen::MatrixX3d& queries, int k) const {
  const KNearestNeighbors near = vertex_index_->k_nearest(queries, k);
  Eigen::MatrixX3d out(queries.rows(), 3);
#pragma omp parallel for schedule(dynamic, 256)
  for (int q = 0; q < static_cast<int>(queries.rows()); ++q) {
    const Eigen::Vector3d p = queries.row(q).transpose();
    Eigen::Vector3d best = p;
    double best_sq = 1e300;
    for (int j = 0; j < near.indices.cols() && near.indices(q, j) >= 0; ++j) {
      const int v = near.indices(q, j);
      if (near.squared_distances(q, j) < best_sq)
        best_sq = near.squared_distances(q, j), best = vertices_.row(v).transpose();
      for (int i = vertex_face_start_[v]; i < vertex_face_start_[v + 1]; ++i) {
        const int f = vertex_faces_[i];
        // A triangle around a nearer neighbour was tried there (most are shared by 2-3).
        bool tried = false;
        for (int e = 0; e < j && !tried; ++e) {
          const int u = near.indices(q, e);
          tried = faces_(f, 0) == u || faces_(f, 1) == u || faces_(f, 2) == u;
        }
        if (tried) continue;
        const Eigen::Vector3d x = closest_point_on_triangle(
            p, vertices_.row(faces_(f, 0)).transpose(), vertices_.row(faces_(f, 1)).transpose(),
            vertices_.row(faces_(f, 2)).transpose());
        const double d = (x - p).squaredNorm();
        if (d < best_sq) best_sq = d, best = x;
      }
    }
    out.row(q) = best.transpose();
  }
  return out;
}

}  // namespace tsplinemm::geometry
