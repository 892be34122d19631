#include "tsplinemm/registration/mirror_targets.h"

#include <cmath>
#include <optional>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/registration/similarity.h"

namespace tsplinemm::registration {

Eigen::VectorXi sample_mirrors(const Eigen::MatrixX3d& positions, double plane_x,
                               double tolerance) {
  if (positions.rows() == 0) return Eigen::VectorXi();
  if (!positions.allFinite() || !std::isfinite(plane_x) || !(tolerance >= 0))
    throw Error("sample_mirrors: non-finite positions, plane or tolerance");
  Eigen::MatrixX3d reflected = positions;
  reflected.col(0) = (2 * plane_x - positions.col(0).array()).matrix();
  const geometry::PointCloudIndex index(positions);
  const geometry::NearestNeighbors nearest = index.nearest(reflected);
  Eigen::VectorXi mirror = nearest.indices;
  for (Eigen::Index j = 0; j < mirror.size(); ++j)
    if (!(nearest.squared_distances(j) <= tolerance * tolerance)) mirror(j) = -1;
  return mirror;
}

int add_mirrored_targets(const Eigen::VectorXi& mirror, double weight,
                         const Eigen::MatrixX3d& surface, Eigen::MatrixX3d& targets,
                         Eigen::VectorXd& weights, int min_pairs) {
  if (mirror.size() != targets.rows() || weights.size() != targets.rows() ||
      surface.rows() != targets.rows())
    throw Error(
        "add_mirrored_targets: one mirror, surface point, target and weight per sample "
        "are needed");
  if (!(weight >= 0 && weight <= 1)) throw Error("add_mirrored_targets: weight must be in [0, 1]");
  if (weight == 0) return 0;
  const Eigen::VectorXd seen = weights;  // the scan's own weights decide, not mirrored ones
  std::vector<int> missing, pairs;
  for (Eigen::Index j = 0; j < mirror.size(); ++j) {
    const int m = mirror(j);
    if (m < 0) continue;
    if (seen(j) == 0 && m != j && seen(m) > 0) missing.push_back(static_cast<int>(j));
    if (seen(j) > 0 && seen(m) > 0) pairs.push_back(static_cast<int>(j));
  }
  if (missing.empty()) return 0;
  const auto reflect = [](Eigen::RowVector3d p) {
    p(0) = -p(0);
    return p;
  };
  // The scan's own symmetry G M (M: x -> -x, G rigid), from the samples seen on both sides:
  // G M T_m ~ T_j, whatever the pose or a face's plane.
  std::optional<Similarity> symmetry;
  if (static_cast<int>(pairs.size()) >= min_pairs) {
    Eigen::MatrixX3d from(pairs.size(), 3), to(pairs.size(), 3);
    for (size_t k = 0; k < pairs.size(); ++k) {
      from.row(k) = reflect(targets.row(mirror(pairs[k])));
      to.row(k) = targets.row(pairs[k]);
    }
    try {
      symmetry = umeyama(from, to, false);
    } catch (const Error&) {
      // degenerate pairs (all on a line): fall back to the mirrored corrections
    }
  }
  for (int j : missing) {
    const int m = mirror(j);
    if (symmetry) {
      targets.row(j) =
          symmetry->apply(Eigen::Vector3d(reflect(targets.row(m)).transpose())).transpose();
    } else {
      // Too little seen on both sides to find the plane: move as the mirror is asked to.
      targets.row(j) = surface.row(j) + reflect(targets.row(m) - surface.row(m));
    }
    weights(j) = weight * seen(m);
  }
  return static_cast<int>(missing.size());
}

}  // namespace tsplinemm::registration
