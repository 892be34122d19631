#include "tsplinemm/geometry/normals.h"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <cmath>
#include <string>

#include "tsplinemm/core/error.h"
#include "tsplinemm/geometry/mesh_edges.h"

namespace tsplinemm::geometry {

Eigen::MatrixX3d vertex_normals(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces) {
  check_triangles(faces, vertices.rows(), "vertex_normals: faces");
  Eigen::MatrixX3d normals = Eigen::MatrixX3d::Zero(vertices.rows(), 3);
  for (Eigen::Index f = 0; f < faces.rows(); ++f) {
    const int a = faces(f, 0), b = faces(f, 1), c = faces(f, 2);
    const Eigen::Vector3d n = (vertices.row(b) - vertices.row(a))
                                  .transpose()
                                  .cross((vertices.row(c) - vertices.row(a)).transpose());
    normals.row(a) += n.transpose();
    normals.row(b) += n.transpose();
    normals.row(c) += n.transpose();
  }
  for (Eigen::Index v = 0; v < normals.rows(); ++v) {
    const double length = normals.row(v).norm();
    if (length > 0 && std::isfinite(length)) {
      normals.row(v) /= length;
    } else {
      normals.row(v).setZero();
    }
  }
  return normals;
}

Eigen::MatrixX3d point_cloud_normals(const PointCloudIndex& index, int k,
                                     const Eigen::Vector3d& orientation) {
  if (k < 3 || k > 256)
    throw Error("point_cloud_normals: k must be in 3..256, got " + std::to_string(k));
  if (!orientation.allFinite()) throw Error("point_cloud_normals: orientation is not finite");
  const RowPoints& points = index.points();
  const Eigen::MatrixX3d queries = points;
  const KNearestNeighbors neighbors = index.k_nearest(queries, k);
  Eigen::MatrixX3d normals = Eigen::MatrixX3d::Zero(points.rows(), 3);
#pragma omp parallel for schedule(static)
  for (Eigen::Index i = 0; i < points.rows(); ++i) {
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    const int count = static_cast<int>(neighbors.indices.cols());  // min(k, N)
    for (int j = 0; j < count; ++j) mean += points.row(neighbors.indices(i, j)).transpose();
    if (count < 3) continue;
    mean /= count;
    Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
    for (int j = 0; j < count; ++j) {
      const Eigen::Vector3d d = points.row(neighbors.indices(i, j)).transpose() - mean;
      scatter += d * d.transpose();
    }
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(scatter);
    const Eigen::Vector3d values = eigen.eigenvalues();  // ascending
    // A neighbourhood without a plane (all points on a line or one spot) has no normal.
    if (!(values[1] > 1e-12 * values[2])) continue;
    normals.row(i) = eigen.eigenvectors().col(0).transpose();
  }
  orient_normals(normals, orientation);
  return normals;
}

void orient_normals(Eigen::MatrixX3d& normals, const Eigen::Vector3d& orientation) {
  for (Eigen::Index i = 0; i < normals.rows(); ++i)
    if (normals.row(i).dot(orientation) < 0) normals.row(i) *= -1;
}

}  // namespace tsplinemm::geometry
