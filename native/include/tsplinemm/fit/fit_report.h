#pragma once
// What a fit reports besides its surfaces: the scan as prepared, the alignment, the rounds of
// Algorithms 1 and 2 and their timings (typed; the CLI and the bindings serialise it).
#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/registration/similarity.h"

namespace tsplinemm::fit {

/// The scan as the fit used it (prepare_scan).
struct ScanSummary {
  Eigen::Index points = 0;             ///< vertices read
  Eigen::Index welded_duplicates = 0;  ///< vertices merged into another at the same position
  Eigen::Index dropped_faces = 0;      ///< degenerate or repeated triangles dropped
  Eigen::Index fitted_points = 0;      ///< points the fit matched against
  bool subsampled = false;             ///< fitted_points < points after welding
};

/// The robust similarity ICP after the initial alignment, and the "is it a face" figures.
struct IcpSummary {
  int iterations = 0;
  bool converged = false;
  double rms = 0;              ///< RMS inlier pair distance (normalised scan frame)
  double inlier_fraction = 0;  ///< inlier pairs / model samples used
  double median_distance_pct_of_eye_distance = 0;
  double scan_spacing_pct_of_eye_distance = 0;  ///< the scan's point spacing there
  /// The median over the model's samples whose nearest point is inside a mesh scan (not on its
  /// boundary), when they are at least 30 % of them: the face check reads the lower median.
  std::optional<double> median_inside_pct_of_eye_distance;
};

/// The landmark-free start: the automatic alignment and the jaw / smile start.
struct AutoAlignmentSummary {
  bool converged = false;
  double inlier_fraction = 0;
  int starts = 0;                   ///< coarse starts tried
  double scan_units_per_meter = 0;  ///< the scan's units as the found scale implies them
  Eigen::Vector3d up{0, 1, 0}, forward{0, 0, 1};  ///< the scan axes that found the face
  /// The fit in the default axes was doubtful and these, other common axes, gave a more
  /// reliable one (fit_scan: not told the scan's axes).
  bool default_axes_doubtful = false;
  /// The jaw / smile start (jaw_start.h), when it ran.
  std::optional<double> jaw_open, smile;
  std::vector<std::string> smile_expressions;  ///< the smile's expressions (ICT-FaceKit names)
  std::vector<double> jaw_scores;
};

/// One round of Algorithm 1 ("subspace") or Algorithm 2 ("details").
struct RoundReport {
  std::string stage;
  double data_energy = 0;        ///< weighted squared distance of the solve's targets
  double inliers = 0;            ///< mean correspondence weight
  std::optional<double> change;  ///< RMS change of the surface (subspace rounds)
  int iterations = 0;            ///< of the round's solver
};

/// Wall times of the stages in milliseconds (correspond_ms includes the three after it).
struct StageTimes {
  double prepare_ms = 0, kdtree_ms = 0, align_ms = 0;
  std::optional<double> jaw_start_ms;
  /// Not told the scan's axes, after a doubtful fit in the default axes: the other axes'
  /// alignments and the other fit (the one not returned); total_ms includes it.
  std::optional<double> other_axes_ms;
  double subspace_ms = 0, details_ms = 0, separation_ms = 0;
  double correspond_ms = 0, laplacian_edit_ms = 0, nicp_ms = 0, surface_projection_ms = 0;
  double solve_ms = 0, total_ms = 0;
};

/// How far the fit can be trusted (assess_fit.h): the figures, and why it is doubtful if it is.
struct FitReliability {
  /// 0..1: the smallest fraction of an eye, the nose or the mouth region that met the scan.
  double score = 0;
  bool doubtful = false;
  std::vector<std::string> reasons;  ///< one phrase each, for the user
  double face_matched_fraction = 0;  ///< of the face inside its contour (not the rest)
  /// Median distance of the face's matched samples to the scan, % of the eye-corner distance.
  double median_distance_pct = 0;
  /// With landmarks: mean distance of the fitted face's landmarks to the given ones, % of the
  /// eye-corner distance.
  std::optional<double> landmark_error_pct;
  /// The fitted nose tip's distance across the face from the scan's most prominent point, and
  /// the fitted lip line's height above or below the scan's (% of the eye-corner distance; none
  /// where the scan shows no such feature).
  std::optional<double> nose_tip_offset_pct, lip_line_offset_pct;
};

struct FitReport {
  std::string method;  ///< fit_method_name
  ScanSummary scan;
  std::optional<double> landmark_rms;  ///< Umeyama residual of the landmarks (with landmarks)
  /// The iBUG-68 landmarks found on the scan's own profile and matched (feature_landmarks.h).
  std::vector<int> feature_landmarks;
  IcpSummary icp;
  std::optional<AutoAlignmentSummary> auto_alignment;  ///< without landmarks
  StageTimes stages;
  std::vector<RoundReport> rounds;
  int subspace_rounds = 0;                 ///< rounds of Algorithm 1 run
  registration::Similarity model_to_scan;  ///< π⁻¹: model frame -> scan frame
  double mean_distance = 0;    ///< mean distance of the valid samples to the scan (scan units)
  std::string distance_to;     ///< "surface" (a mesh) or "points" (a cloud)
  double inlier_fraction = 0;  ///< mean correspondence weight of the last round
  int mirrored_samples = 0;    ///< samples given a mirrored target in the last round
  bool converged = false;
  /// One weight per model expression (model order): the identity-separated β's unit weights
  /// combined by expression_weights.h; empty for an identity-only fit.
  std::vector<double> expression_weights;
  /// The fitted face's iBUG-68 landmarks (those the model has a sample for), scan frame.
  io::Landmarks landmarks;
  FitReliability reliability;
};

}  // namespace tsplinemm::fit
