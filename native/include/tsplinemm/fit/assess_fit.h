#pragma once
// Whether a fit can be trusted. A fit whose surface lies on the scan can still have slid over it
// (a landmark-free start that met the scan with the wrong part of the face, a crop the model
// overhangs): the regions that carry the features — eyes, nose, mouth — must have met the scan,
// closely, given landmarks must lie where the fitted face has them, and the features the scan's
// geometry defines (its nose tip, its lip line: scan_features.h) where the fitted face has them.
#include <Eigen/Core>

#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/fit_report.h"
#include "tsplinemm/fit/prepare_scan.h"
#include "tsplinemm/io/landmarks.h"

namespace tsplinemm::fit {

struct ReliabilityOptions {
  /// Doubtful when less than this fraction of an eye, the nose or the mouth met the scan.
  double min_feature_matched = 0.5;
  /// The same, when the scan's own nose tip and lip line lie where the fitted face has them
  /// (within max_nose_tip_offset_pct / max_lip_line_offset_pct): a single-view scan that
  /// bridges or shadows the eye openings, the nostrils and the lips meets less of each feature
  /// on a good fit.
  double min_feature_matched_confirmed = 0.2;
  /// Doubtful when less than this fraction of the face inside its contour met the scan.
  double min_face_matched = 0.4;
  /// Doubtful when the matched face lies farther from the scan than this (median, % of the
  /// eye-corner distance).
  double max_median_distance_pct = 2.0;
  /// Doubtful when the fitted landmarks lie farther than this from the given ones (mean, % of
  /// the eye-corner distance).
  double max_landmark_error_pct = 6.0;
  /// Doubtful when the fitted nose tip lies farther across the face from the scan's most
  /// prominent point than this (% of the eye-corner distance).
  double max_nose_tip_offset_pct = 12.0;
  /// Doubtful when the fitted lip line (iBUG 62 / 66) lies higher or lower than the scan's by
  /// more than this (% of the eye-corner distance).
  double max_lip_line_offset_pct = 10.0;
};

/// The fit's landmarks (every iBUG-68 point the model has a sample for) in the scan's frame.
io::Landmarks fitted_landmarks(const FitProblem& problem, const Eigen::MatrixX3d& fitted);

/// The reliability figures of a finished fit.
/// @param fitted           template vertices in the scan's frame
/// @param vertex_distance  their distance to the scan (scan units)
/// @param weights          the last round's w(u_j) per sample (template vertex)
/// @param given            the landmarks the fit was given (null: none)
/// @param prepared         the scan the features are found on
FitReliability assess_fit(const FitProblem& problem, const PreparedScan& prepared,
                          const Eigen::MatrixX3d& fitted, const Eigen::VectorXd& vertex_distance,
                          const Eigen::VectorXd& weights, const io::Landmarks* given,
                          const ReliabilityOptions& options = {});

}  // namespace tsplinemm::fit
