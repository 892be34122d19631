#pragma once
// How far the jaw is open where a landmark-free fit starts. Nonrigid ICP (Sec. 3.3.3) needs a
// start close to the scan; without landmarks nothing but the surface places the mouth, and
// from the closed mean face an open jaw's lips and chin slide. A few jaw
// openings of the mean face are aligned to the scan and the one that meets it best wins; then
// a few smiles (both sides, and each side alone), with the mouth closed and with the best
// opening, each judged on the samples it moves: a smile's mouth corners move up and back along
// the surface, which closest points do not see, and from the mean face they stayed where a
// neutral mouth has them.
#include <Eigen/Core>
#include <vector>

#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/registration/align.h"
#include "tsplinemm/registration/nonrigid_icp.h"

namespace tsplinemm::fit {

struct JawStartOptions {
  /// Weights of the jaw-opening expression tried besides 0 (the mean face).
  std::vector<double> weights = {0.2, 0.4, 0.6, 0.8, 1.0};
  /// Each sample's distance to the scan counts up to this fraction of the eye-corner distance
  /// (so what the scan lacks weighs as much for every candidate).
  double clamp = 0.1;
  /// An opening wins over the mean face only if it meets the scan this much better (relative):
  /// enough that a closed mouth with a scanner's hole between the lips (where open lips pair
  /// with the hole's rim) keeps the closed start.
  double margin = 0.1;
  /// Robust ICP steps per opening, from the mean face's pose (more change the choice little).
  int icp_iterations = 3;
  /// Weights of the smile (the model's mouthSmile_L and mouthSmile_R together, and each alone)
  /// tried with the mouth closed and with the best opening. A smile wins over the jaw's choice
  /// if it meets the scan better by smile_margin on the samples smiles move (and no worse over
  /// the whole face). Empty: no smile start.
  std::vector<double> smile_weights = {0.5, 1.0};
  /// Smiles are compared with the unsmiling mouth on the samples that the largest smile of any
  /// side moves by more than this fraction of the eye-corner distance (one set for every side).
  double smile_moved = 0.05;
  /// A smile wins only if it meets the scan this much better (relative) where smiles move.
  double smile_margin = 0.25;
};

struct JawStart {
  double weight = 0;              ///< the winning jaw-opening weight (0: the mean face)
  double smile = 0;               ///< the winning smile weight (0: none)
  int smile_side = -1;            ///< its entry of smile_sides (-1: none)
  registration::Similarity pose;  ///< its pose, refined by robust ICP
  /// Per candidate (the mean face, options.weights, then per smile side options.smile_weights
  /// with the mouth closed and, if it is not 0, with the best opening): mean clamped distance in
  /// eye distances.
  std::vector<double> scores;
};

/// Picks the jaw opening of the mean face that best meets the scan (landmark-free fits).
/// @param problem         the model's sampling (mean, basis, sample faces, landmark samples).
/// @param jaw_mode        index of the jaw-opening expression (ARKit "jawOpen") in the model.
/// @param smile_sides     the smiles tried, each a set of expression indices moved together
///                        (ARKit mouthSmile_L and mouthSmile_R; each alone), or empty: no smile
///                        candidates.
/// @param index           KD-tree over scan_points.
/// @param scan_points     M x 3 scan points (the frame the pose maps the model into).
/// @param scan_normals    M x 3 scan normals or empty.
/// @param scan_boundary   M boundary flags or empty.
/// @param pose            the mean face's aligned pose (the candidates' ICP starts there).
/// @param icp             options of the candidates' robust similarity ICP.
/// @param pairing         closest-point pairing rules for the scores (distance, normals).
/// @param options         see JawStartOptions.
JawStart choose_jaw_start(const FitProblem& problem, int jaw_mode,
                          const std::vector<std::vector<int>>& smile_sides,
                          const geometry::PointCloudIndex& index,
                          const Eigen::MatrixX3d& scan_points, const Eigen::MatrixX3d& scan_normals,
                          const Eigen::Matrix<bool, Eigen::Dynamic, 1>& scan_boundary,
                          const registration::Similarity& pose, const registration::IcpOptions& icp,
                          const registration::NicpOptions& pairing,
                          const JawStartOptions& options = {});

}  // namespace tsplinemm::fit
