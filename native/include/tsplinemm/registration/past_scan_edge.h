#pragma once
// Where a template goes on past the scan's own edge (a crop ending at the chin, a neck cut off
// behind the jaw): the closest point of the scan's surface to such a vertex lies on the scan's
// boundary, so no scan data is under it and its distance to the scan is not fit error.
#include <Eigen/Core>

namespace tsplinemm::registration {

/// Per point: whether `closest` (its closest point on the scan's surface, as
/// geometry::MeshDistance gives it) lies on a boundary edge of the scan (an edge used by one
/// triangle), to within 1e-9 of the scan's bounding-box diagonal.
/// @param closest        n x 3 closest points on the scan's surface.
/// @param scan_vertices  V x 3.
/// @param scan_faces     F x 3 triangles (0 rows: a point cloud, all false).
/// @throws tsplinemm::Error for a face index out of range or non-finite points.
Eigen::Matrix<bool, Eigen::Dynamic, 1> past_scan_edge(const Eigen::MatrixX3d& closest,
                                                      const Eigen::MatrixX3d& scan_vertices,
                                                      const Eigen::MatrixXi& scan_faces);

}  // namespace tsplinemm::registration
