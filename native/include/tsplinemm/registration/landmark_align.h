#pragma once
// Similarity from landmark correspondences (model landmark positions <-> scan landmark positions,
// e.g. eye corners, nose tip, mouth corners): the initial pose pi of Peng et al. 2017 (Eq. 7)
// when the scan comes with landmarks, by Umeyama's method, with a check for mirrored sets (left
// and right swapped, a common labelling mistake).
#include <Eigen/Core>

#include "tsplinemm/registration/similarity.h"

namespace tsplinemm::registration {

/// What landmark_similarity does with a set that looks mirrored.
enum class MirrorPolicy {
  report,  ///< return the direct fit; LandmarkAlignReport::mirrored says so
  fail,    ///< throw tsplinemm::Error
  swap,    ///< use the left-right swapped assignment when it fits better (needs mirror_rows)
};

/// Options of landmark_similarity.
struct LandmarkAlignOptions {
  /// Estimate the scale (true) or keep it 1 (rigid).
  bool with_scale = true;
  /// L non-negative weights, or empty for all ones.
  Eigen::VectorXd weights;
  /// For each landmark row, the row of its left-right counterpart: itself for a midline landmark
  /// (nose tip, chin), -1 when the counterpart is not in the set. Empty: only the reflection test
  /// runs. For iBUG-68 subsets, ibug68_mirror_rows builds it.
  Eigen::VectorXi mirror_rows;
  /// A test flags the set as mirrored when its fit's RMS is below mirror_ratio times the direct
  /// fit's RMS; 0.5 by default.
  double mirror_ratio = 0.5;
  /// A set counts as planar (the reflection test is then inconclusive and skipped) when the
  /// smallest principal extent of the model landmarks is below this fraction of the largest;
  /// 0.05 by default.
  double planarity_tolerance = 0.05;
  /// What to do with a mirrored set; report by default.
  MirrorPolicy on_mirrored = MirrorPolicy::report;
};

/// What landmark_similarity found.
struct LandmarkAlignReport {
  int count = 0;                 ///< landmarks used (positive weight)
  double rms = 0;                ///< RMS residual of the returned transform (scan units)
  Eigen::VectorXd residuals;     ///< L distances |T(model_i) - scan_i| of the returned transform
  double direct_rms = 0;         ///< RMS of the fit with the assignment as given
  double reflected_rms = -1;     ///< RMS of the best fit allowing a reflection; -1 if planar
  double swapped_rms = -1;       ///< RMS with left-right counterparts swapped; -1 without rows
  bool reflection_test = false;  ///< the reflection fit was clearly better (det(R) < 0 preferred)
  bool swap_test = false;        ///< the swapped assignment was clearly better
  bool mirrored = false;         ///< reflection_test || swap_test
  bool swapped = false;          ///< the returned transform uses the swapped assignment
};

/// Similarity with T(model_i) ~ scan_i from L >= 3 landmark pairs (Umeyama 1991), plus two
/// mirror tests: (1) the best orthogonal fit is a reflection with a much lower residual (only for
/// non-planar sets, where a reflection is distinguishable), (2) with mirror_rows, the assignment
/// with left and right counterparts swapped fits much better.
/// @param model_landmarks L x 3 landmark positions on the model (model units).
/// @param scan_landmarks  L x 3 positions of the same landmarks on the scan, same order.
/// @param options         scale, weights, mirror test settings.
/// @param report          receives residuals and the test results when not null.
/// @return the transform model -> scan.
/// @throws tsplinemm::Error for fewer than 3 landmarks, mismatched sizes, non-finite values,
///         collinear or coincident landmarks, bad mirror_rows, or (MirrorPolicy::fail) a set that
///         looks mirrored.
Similarity landmark_similarity(const Eigen::MatrixX3d& model_landmarks,
                               const Eigen::MatrixX3d& scan_landmarks,
                               const LandmarkAlignOptions& options = {},
                               LandmarkAlignReport* report = nullptr);

/// The left-right counterpart of an iBUG-68 (Multi-PIE) landmark (0-based): e.g. 36 <-> 45 (outer
/// eye corners), 48 <-> 54 (mouth corners); midline landmarks (8, 27..30, 33, 51, 57, 62, 66) map
/// to themselves.
/// @param index 0..67.
/// @throws tsplinemm::Error for an index outside 0..67.
int ibug68_mirror(int index);

/// mirror_rows for a subset of iBUG-68 landmarks: row i gets the row holding
/// ibug68_mirror(indices[i]), or -1 when that landmark is not in the subset.
/// @param indices L distinct iBUG-68 indices (0-based).
Eigen::VectorXi ibug68_mirror_rows(const Eigen::VectorXi& indices);

}  // namespace tsplinemm::registration
