#include "tsplinemm/fit/jaw_start.h"

#include <algorithm>

#include "tsplinemm/core/ibug.h"
#include "tsplinemm/geometry/normals.h"
#include "tsplinemm/model/morphable_model.h"

namespace tsplinemm::fit {

JawStart choose_jaw_start(const FitProblem& problem, int jaw_mode,
                          const std::vector<int>& smile_modes,
                          const geometry::PointCloudIndex& index,
                          const Eigen::MatrixX3d& scan_points, const Eigen::MatrixX3d& scan_normals,
                          const Eigen::Matrix<bool, Eigen::Dynamic, 1>& scan_boundary,
                          const registration::Similarity& pose, const registration::IcpOptions& icp,
                          const registration::NicpOptions& pairing,
                          const JawStartOptions& options) {
  const model::Model& m = *problem.model;
  const Eigen::MatrixX3d mean = problem.basis * m.mean;
  const Eigen::MatrixX3d jaw = problem.basis * model::basis_mode(m.expression_basis, jaw_mode);
  Eigen::MatrixX3d smile = Eigen::MatrixX3d::Zero(mean.rows(), 3);
  for (int k : smile_modes) smile += problem.basis * model::basis_mode(m.expression_basis, k);
  registration::IcpOptions quick = icp;
  quick.max_iterations = options.icp_iterations;
  JawStart best;
  double best_score = 0, mean_face_score = 0;
  registration::Similarity mean_face_pose;
  // Scores the mean face with this jaw opening and smile; the best so far wins.
  auto try_start = [&](double jaw_weight, double smile_weight) {
    const bool mean_face = jaw_weight == 0 && smile_weight == 0;
    const Eigen::MatrixX3d surface = mean + jaw_weight * jaw + smile_weight * smile;
    // The mean face's pose is already converged; an opening moves the face a little (the chin
    // pulls it down), which a few ICP steps follow.
    const registration::Similarity p =
        mean_face ? pose
                  : registration::icp_similarity(
                        surface, geometry::vertex_normals(surface, problem.sample_faces), index,
                        scan_points, scan_normals, pose, quick);
    const registration::Correspondences c = registration::closest_correspondences(
        p.apply(surface), problem.sample_faces, index, scan_points, scan_normals, scan_boundary,
        Eigen::VectorXd(), pairing);
    // Mean distance with every sample clamped (unpaired ones count the clamp): an opening that
    // puts the lips into the mouth's gap, or the chin beyond the scan's, pays for it.
    const double eye = p.scale * (surface.row(problem.landmark_samples(ibug::kRightEyeOuter)) -
                                  surface.row(problem.landmark_samples(ibug::kLeftEyeOuter)))
                                     .norm();
    const double clamp = options.clamp * eye;
    double sum = 0;
    for (int j = 0; j < c.distances.size(); ++j)
      sum += c.weights(j) > 0 ? std::min(c.distances(j), clamp) : clamp;
    const double score = sum / (static_cast<double>(c.distances.size()) * eye);
    best.scores.push_back(score);
    if (mean_face) {
      mean_face_score = score;
      mean_face_pose = p;
    }
    if (mean_face || score < best_score) {
      best_score = score;
      best.weight = jaw_weight;
      best.smile = smile_weight;
      best.pose = p;
    }
  };
  try_start(0, 0);
  for (double w : options.weights) try_start(w, 0);
  // Then the smile, with the mouth closed and with the best opening (which may not have won
  // its margin yet): a few more candidates instead of every smile with every opening.
  const double best_jaw = best.weight;
  if (!smile_modes.empty()) {
    for (double s : options.smile_weights) try_start(0, s);
    if (best_jaw != 0)
      for (double s : options.smile_weights) try_start(best_jaw, s);
  }
  if ((best.weight != 0 || best.smile != 0) &&
      best_score > (1 - options.margin) * mean_face_score) {
    best.weight = 0;
    best.smile = 0;
    best.pose = mean_face_pose;
  }
  return best;
}

}  // namespace tsplinemm::fit
