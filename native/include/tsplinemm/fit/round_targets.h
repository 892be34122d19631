#pragma once
// The correspondences T(u_j), w(u_j) of each round of a fit (Sec. 3.3.3): Laplacian editing
// and nonrigid ICP from the current surface, targets projected onto a mesh scan's triangles,
// and after the first round far pairs dropped (w = 0).
#include <Eigen/Core>
#include <memory>
#include <vector>

#include "tsplinemm/fit/align_scan.h"
#include "tsplinemm/fit/crease_targets.h"
#include "tsplinemm/fit/feature_landmarks.h"
#include "tsplinemm/fit/fit_options.h"
#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/fit_report.h"
#include "tsplinemm/fit/prepare_scan.h"
#include "tsplinemm/geometry/mesh_distance.h"
#include "tsplinemm/registration/correspond.h"

namespace tsplinemm::fit {

/// Which round asks: the first (full nonrigid schedule, Laplacian editing), a later round of
/// Algorithm 1, or a round of Algorithm 2.
enum class Round { first, subspace, detail };

struct RoundTargets {
  registration::Correspondences pairs;  ///< scan points (normalised frame) and distances
  Eigen::VectorXd weights;              ///< w(u_j) after trimming
};

/// What the rounds of Algorithms 1 and 2 carry from one to the next.
struct RoundsState {
  registration::Similarity pose;  ///< π, model frame -> normalised scan frame
  Eigen::VectorXd weights;        ///< the last round's w(u_j)
  int mirrored_samples = 0;       ///< samples given a mirrored target in the last round
  std::vector<RoundReport> rounds;
  double solve_ms = 0;  ///< time in the rounds' solves
};

/// Time spent in the rounds' correspondences (correspond_ms includes the other three).
struct TargetTimes {
  double correspond_ms = 0, laplacian_edit_ms = 0, nicp_ms = 0, surface_projection_ms = 0;
};

class TargetFinder {
 public:
  TargetFinder(const FitProblem& problem, const PreparedScan& prepared,
               const ScanAlignment& alignment, const TargetOptions& options);

  /// Landmarks found on the scan (feature_landmarks.h) that nonrigid ICP matches from now on,
  /// after the alignment's (which alone are the Laplacian edit's handles).
  void add_feature_landmarks(const FeatureLandmarks& features);

  /// Correspondences for `surface` (samples x 3, model frame) posed by `pose`.
  RoundTargets find(const Eigen::MatrixX3d& surface, const registration::Similarity& pose,
                    Round round);

  /// The scan's surface for distances, when it has triangles (else null).
  const geometry::MeshDistance* surface() const { return surface_.get(); }
  const TargetTimes& times() const { return times_; }

 private:
  const FitProblem& problem_;
  const PreparedScan& prepared_;
  const ScanAlignment& alignment_;
  const TargetOptions& options_;
  std::unique_ptr<geometry::MeshDistance> surface_;
  FeatureLandmarks features_;  // found on the scan, matched after the alignment's landmarks
  // Prior weights of the first round and Algorithm 1 (0 at the model's interior samples; empty:
  // none held back).
  Eigen::VectorXd before_details_;
  // The template's creases, the model's lip-seam samples and, per scan vertex, its longest edge
  // (TargetOptions::crease_depth, lip_seam_bridge_edge).
  Creases creases_;
  std::vector<int> lip_seam_;
  std::vector<double> longest_edges_;
  double bridge_edge_ = 0, lip_seam_bridge_ = 0;               // scan units (normalised frame)
  std::shared_ptr<const registration::NicpGraph> nicp_graph_;  // the first round's
  TargetTimes times_;
};

}  // namespace tsplinemm::fit
