#include "tsplinemm/fit/measure_fit.h"

namespace tsplinemm::fit {

FitMeasures measure_fit(const PreparedScan& prepared, const geometry::MeshDistance* surface,
                        const Eigen::MatrixX3d& fitted, const Eigen::VectorXd& weights) {
  FitMeasures m;
  const Eigen::MatrixX3d normalised = prepared.to_scan.inverse().apply(fitted);
  if (surface) {
    m.vertex_distance = prepared.to_scan.scale *
                        (surface->closest_points_near(normalised) - normalised).rowwise().norm();
  } else {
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
