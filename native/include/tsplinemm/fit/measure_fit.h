#pragma once
// How well the fitted face meets the scan: per-vertex distances in the scan's units and
// whether the fit can be trusted.
#include <Eigen/Core>
#include <string>

#include "tsplinemm/fit/prepare_scan.h"
#include "tsplinemm/geometry/mesh_distance.h"

namespace tsplinemm::fit {

struct FitMeasures {
  Eigen::VectorXd vertex_distance;  ///< per template vertex, scan units
  double mean_distance = 0;         ///< over the vertices with w > 0
  std::string distance_to;          ///< "surface" (to the scan's triangles) or "points"
  /// Per template vertex: past the scan's own edge (registration::past_scan_edge), where the
  /// scan has no data and the distance is not fit error.
  Eigen::Matrix<bool, Eigen::Dynamic, 1> past_scan_edge;
};

/// Distances of `fitted` (template vertices, scan frame) to the scan's surface when it has
/// triangles (the nearest vertex of a 10k-vertex scan is ~2 mm away even from a perfect fit),
/// else to its nearest point; the mean over the vertices whose weight is > 0; and which
/// vertices lie past the scan's own edge.
FitMeasures measure_fit(const PreparedScan& prepared, const geometry::MeshDistance* surface,
                        const Eigen::MatrixX3d& fitted, const Eigen::VectorXd& weights);

}  // namespace tsplinemm::fit
