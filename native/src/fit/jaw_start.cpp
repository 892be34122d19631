#include "tsplinemm/fit/jaw_start.h"

#include <Eigen/QR>
#include <algorithm>
#include <cmath>

#include "tsplinemm/core/ibug.h"
#include "tsplinemm/geometry/normals.h"
#include "tsplinemm/model/morphable_model.h"

namespace tsplinemm::fit {

namespace {

// One start candidate: its pose, and each sample's clamped distance to the scan (in eye-corner
// distances; an unpaired sample counts the clamp).
struct Candidate {
  double jaw = 0, smile = 0;
  int smile_side = -1;  // index into the smile sides; -1: no smile
  Eigen::MatrixX3d surface;
  registration::Similarity pose;
  Eigen::VectorXd clamped;
  double score() const { return clamped.mean(); }
};

// Mean of `values` over the samples in `mask` (0 when there are none).
double masked_mean(const Eigen::VectorXd& values, const std::vector<int>& mask) {
  if (mask.empty()) return 0;
  double sum = 0;
  for (int j : mask) sum += values(j);
  return sum / static_cast<double>(mask.size());
}

}  // namespace

JawStart choose_jaw_start(const FitProblem& problem, int jaw_mode,
                          const std::vector<std::vector<int>>& smile_sides,
                          const geometry::PointCloudIndex& index,
                          const Eigen::MatrixX3d& scan_points, const Eigen::MatrixX3d& scan_normals,
                          const Eigen::Matrix<bool, Eigen::Dynamic, 1>& scan_boundary,
                          const registration::Similarity& pose, const registration::IcpOptions& icp,
                          const registration::NicpOptions& pairing,
                          const JawStartOptions& options) {
  const model::Model& m = *problem.model;
  const Eigen::MatrixX3d mean = problem.basis * m.mean;
  const Eigen::MatrixX3d jaw = problem.basis * model::basis_mode(m.expression_basis, jaw_mode);
  std::vector<Eigen::MatrixX3d> smiles;
  for (const std::vector<int>& side : smile_sides) {
    Eigen::MatrixX3d smile = Eigen::MatrixX3d::Zero(mean.rows(), 3);
    for (int k : side) smile += problem.basis * model::basis_mode(m.expression_basis, k);
    smiles.push_back(std::move(smile));
  }
  const double mean_eye = (mean.row(problem.landmark_samples(ibug::kRightEyeOuter)) -
                           mean.row(problem.landmark_samples(ibug::kLeftEyeOuter)))
                              .norm();
  registration::IcpOptions quick = icp;
  quick.max_iterations = options.icp_iterations;
  JawStart best;
  // The mean face with this jaw opening and smile, aligned and measured against the scan.
  auto evaluate = [&](double jaw_weight, double smile_weight, int side) {
    Candidate c;
    c.jaw = jaw_weight;
    c.smile = smile_weight;
    c.smile_side = side;
    c.surface = mean + jaw_weight * jaw;
    if (side >= 0) c.surface += smile_weight * smiles[side];
    // The mean face's pose is already converged; an opening moves the face a little (the chin
    // pulls it down), which a few ICP steps follow.
    c.pose = jaw_weight == 0 && side < 0
                 ? pose
                 : registration::icp_similarity(
                       c.surface, geometry::vertex_normals(c.surface, problem.sample_faces), index,
                       scan_points, scan_normals, pose, quick);
    const registration::Correspondences pairs = registration::closest_correspondences(
        c.pose.apply(c.surface), problem.sample_faces, index, scan_points, scan_normals,
        scan_boundary, Eigen::VectorXd(), pairing);
    // Every sample clamped (unpaired ones count the clamp): an opening that puts the lips into
    // the mouth's gap, or the chin beyond the scan's, pays for it.
    const double eye = c.pose.scale * mean_eye;
    c.clamped.resize(pairs.distances.size());
    for (int j = 0; j < pairs.distances.size(); ++j)
      c.clamped(j) = (pairs.weights(j) > 0 ? std::min(pairs.distances(j), options.clamp * eye)
                                           : options.clamp * eye) /
                     eye;
    best.scores.push_back(c.score());
    return c;
  };
  auto choose = [&](const Candidate& c) {
    best.weight = c.jaw;
    best.smile = c.smile;
    best.smile_side = c.smile_side;
    best.pose = c.pose;
  };

  // The jaw: over the whole face, the best opening if it beats the mean face by the margin.
  const Candidate mean_face = evaluate(0, 0, -1);
  Candidate opened = mean_face;  // the best opening, whether it won its margin or not
  for (double w : options.weights) {
    Candidate c = evaluate(w, 0, -1);
    if (c.score() < opened.score()) opened = std::move(c);
  }
  const Candidate& base =
      opened.score() < (1 - options.margin) * mean_face.score() ? opened : mean_face;
  choose(base);

  // Then the smiles (each side and both), with the mouth closed and with the best opening (which
  // may not have won its margin), each judged against the same mouth without it on the samples
  // smiles move: a smile moves the mouth corners and cheeks only, and over the whole face its
  // better match there is lost in the rest (a one-sided smile of 0.8 met the scan 4 % better than
  // the mean face, short of the margin, and the fit then kept a neutral mouth corner 10-15 % of
  // the eye distance off).
  double best_gain = 0;
  const double moved = options.smile_moved * mean_eye;
  // A smile c on the mouth `plain` (closed, or the best opening): its gain where smiles move
  // wins if it beats the margin and the best so far, and c is no worse over the whole face than
  // the start the jaw chose (or, on an opening that has not won its margin, better than the mean
  // face by it).
  auto consider = [&](const Candidate& c, const Candidate& plain,
                      const std::vector<int>& smile_region) {
    const double here = masked_mean(c.clamped, smile_region),
                 there = masked_mean(plain.clamped, smile_region);
    const double gain = there > 0 ? 1 - here / there : 0;
    const double overall = plain.jaw == base.jaw || plain.jaw == 0
                               ? base.score()
                               : (1 - options.margin) * mean_face.score();
    if (gain > options.smile_margin && gain > best_gain && c.score() <= overall) {
      best_gain = gain;
      choose(c);
    }
    return there > 0 ? here / there : 1.0;
  };
  std::vector<const Candidate*> unsmiling = {&mean_face};
  if (opened.jaw != 0) unsmiling.push_back(&opened);
  const std::vector<double>& weights = options.smile_weights;
  // Every smile is judged on the same samples: those the largest smile of any side moves (a
  // smile of one side judged on its own half would beat both sides on a smile of both).
  std::vector<int> smile_region;
  if (!weights.empty()) {
    const double largest_weight = *std::max_element(weights.begin(), weights.end());
    for (int j = 0; j < mean.rows(); ++j)
      if (std::any_of(smiles.begin(), smiles.end(), [&](const Eigen::MatrixX3d& smile) {
            return largest_weight * smile.row(j).norm() > moved;
          }))
        smile_region.push_back(j);
  }
  for (const Candidate* plain : unsmiling)
    for (size_t side = 0; side < smiles.size() && !weights.empty(); ++side) {
      const double jaw_weight = plain->jaw;
      std::vector<Candidate> tried;
      for (double s : weights) tried.push_back(evaluate(jaw_weight, s, static_cast<int>(side)));
      const Candidate& largest =
          *std::max_element(tried.begin(), tried.end(),
                            [](const auto& a, const auto& b) { return a.smile < b.smile; });
      // The match over the smile's weight, the start at 0: a parabola's lowest point between
      // the weights tried (a fit started from a smile too weak stays about as weak).
      Eigen::MatrixXd a(weights.size() + 1, 3);
      Eigen::VectorXd f(weights.size() + 1);
      a.row(0) << 1, 0, 0;
      f(0) = 1;
      for (size_t k = 0; k < tried.size(); ++k) {
        a.row(k + 1) << 1, tried[k].smile, tried[k].smile * tried[k].smile;
        f(k + 1) = consider(tried[k], *plain, smile_region);
      }
      if (weights.size() < 2) continue;
      const Eigen::Vector3d q = a.colPivHouseholderQr().solve(f);
      if (q(2) <= 0) continue;
      const double lowest = std::clamp(-q(1) / (2 * q(2)), 0.0, largest.smile);
      if (std::none_of(weights.begin(), weights.end(),
                       [&](double w) { return std::abs(w - lowest) < 0.05; }) &&
          lowest > 0.05)
        consider(evaluate(jaw_weight, lowest, static_cast<int>(side)), *plain, smile_region);
    }
  return best;
}

}  // namespace tsplinemm::fit
