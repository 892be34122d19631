#include "tsplinemm/fit/measure_fit.h"

#include "tsplinemm/registration/past_scan_edge.h"

namespace tsplinemm::fit {

FitMeasures measure_fit(const PreparedScan& prepared, const geometry::MeshDistance* surface,
                        const Eigen::MatrixX3d& fitted, const Eigen::VectorXd& weights) {
  FitMeasures m;
  const Eigen::MatrixX3d normalised = prepared.to_scan.inverse().apply(fitted);
  if (surface) {
    const Eigen::MatrixX3d closest = surface->closest_points_near(normalised);
    m.vertex_distance = prepared.to_scan.scale * (closest - normalised).rowwise().norm();
    m.past_scan_edge = registration::past_scan_edge(closest, prepared.points, prepared.faces);
  } else {
    m.past_scan_edge.setConstant(fitted.rows(), false);
    m.vertex_distance =
        prepared.to_scan.scale * prepared.index->nearest(normalised).squared_distances.cwiseSqrt();
  }
  m.distance_to = surface ? "surface" : "points";
  double sum = 0, count = 0;
  for (int v = 0; v < weights.size(); ++v)
    if (weights(v) > 0) sum += m.vertex_distance(v), count += 1;
  m.mean_distance = count > 0 ? sum / count : 0;
  return m;
}

}  // namespace tsplinemm::fit
