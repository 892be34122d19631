#include "tsplinemm/fit/jaw_start.h"

#include <algorithm>

#include "tsplinemm/fit/normals.h"
#include "tsplinemm/model/morphable_model.h"

namespace tsplinemm::fit {

JawStart choose_jaw_start(const FitProblem& problem, int jaw_mode, const PointCloudIndex& index,
                          const Eigen::MatrixX3d& scan_points, const Eigen::MatrixX3d& scan_normals,
                          const Eigen::Matrix<bool, Eigen::Dynamic, 1>& scan_boundary,
                          const Similarity& pose, const IcpOptions& icp, const NicpOptions& pairing,
                          const JawStartOptions& options) {
  const model::Model& m = *problem.model;
  const Eigen::MatrixX3d mean = problem.basis * m.mean;
  const Eigen::MatrixX3d jaw = problem.basis * model::basis_mode(m.expression_basis, jaw_mode);
  std::vector<double> weights = {0.0};
  weights.insert(weights.end(), options.weights.begin(), options.weights.end());
  IcpOptions quick = icp;
  quick.max_iterations = options.icp_iterations;
  JawStart best;
  double best_score = 0, mean_face_score = 0;
  Similarity mean_face_pose;
  for (size_t k = 0; k < weights.size(); ++k) {
    const Eigen::MatrixX3d surface = mean + weights[k] * jaw;
    // The mean face's pose is already converged; an opening moves the face a little (the chin
    // pulls it down), which a few ICP steps follow.
    const Similarity p =
        k == 0 ? pose
               : icp_similarity(surface, vertex_normals(surface, problem.sample_faces), index,
                                scan_points, scan_normals, pose, quick);
    const Correspondences c =
        closest_correspondences(p.apply(surface), problem.sample_faces, index, scan_points,
                                scan_normals, scan_boundary, Eigen::VectorXd(), pairing);
    // Mean distance with every sample clamped (unpaired ones count the clamp): an opening that
    // puts the lips into the mouth's gap, or the chin beyond the scan's, pays for it.
    const double eye = p.scale * (surface.row(problem.landmark_samples(36)) -
                                  surface.row(problem.landmark_samples(45)))
                                     .norm();
    const double clamp = options.clamp * eye;
    double sum = 0;
    for (int j = 0; j < c.distances.size(); ++j)
      sum += c.weights(j) > 0 ? std::min(c.distances(j), clamp) : clamp;
    const double score = sum / (static_cast<double>(c.distances.size()) * eye);
    best.scores.push_back(score);
    if (k == 0) {
      mean_face_score = score;
      mean_face_pose = p;
    }
    if (k == 0 || score < best_score) {
      best_score = score;
      best.weight = weights[k];
      best.pose = p;
    }
  }
  if (best.weight != 0 && best_score > (1 - options.margin) * mean_face_score) {
    best.weight = 0;
    best.pose = mean_face_pose;
  }
  return best;
}

}  // namespace tsplinemm::fit
