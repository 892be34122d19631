#pragma once
// Surface normals for the fitting layer: area-weighted vertex normals of triangle meshes and PCA
// normals of point clouds (Hoppe et al., "Surface reconstruction from unorganized points",
// SIGGRAPH 1992), used to reject correspondences whose normals disagree (Amberg et al. 2007).
#include <Eigen/Core>

#include "tsplinemm/geometry/kdtree.h"

namespace tsplinemm::geometry {

/// Area-weighted vertex normals: the normalised sum of the (unnormalised) cross products of the
/// faces around each vertex, so they point to the side the counter-clockwise winding faces.
/// Vertices in no non-degenerate face get a zero row.
/// @param vertices V x 3 positions.
/// @param faces    F x 3 triangles, 0-based.
/// @return V x 3 unit (or zero) normals.
/// @throws tsplinemm::Error for a bad face index.
Eigen::MatrixX3d vertex_normals(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces);

/// PCA normals of a point cloud: the direction of least variance of each point's k nearest
/// neighbours (itself included). Sign: toward `orientation` when it is non-zero (e.g. the
/// scanner's viewing direction reversed, or the scan's forward axis); otherwise arbitrary.
/// @param index       the indexed points.
/// @param k           neighbours per point, 3..256; 12 by default.
/// @param orientation direction the normals should face (n . orientation >= 0), or zero.
/// @return N x 3 unit normals (zero rows where the neighbourhood is degenerate).
Eigen::MatrixX3d point_cloud_normals(const PointCloudIndex& index, int k = 12,
                                     const Eigen::Vector3d& orientation = Eigen::Vector3d::Zero());

/// Flips each normal whose side is not that of `orientation` (n . orientation < 0), in place:
/// a point cloud's normals have no side of their own, so a fit that tries another forward axis
/// turns them toward it.
void orient_normals(Eigen::MatrixX3d& normals, const Eigen::Vector3d& orientation);

}  // namespace tsplinemm::geometry
