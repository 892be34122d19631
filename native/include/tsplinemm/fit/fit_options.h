#pragma once
// Every setting of a fit in one tree of typed structs (FitOptions), each field with its default,
// a one-line doc and the values it may take. The tree is described once, by the
// describe_options() tables below: validate() checks a FitOptions against them, and the JSON
// form (json/options_json.h), the Python classes and the CLI's --options walk the same tables,
// so a field is named the same everywhere ("details.contour", o.details.contour).
#include <Eigen/Core>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/fit/assess_fit.h"
#include "tsplinemm/fit/fit_subspace.h"
#include "tsplinemm/fit/jaw_start.h"
#include "tsplinemm/fit/prepare_scan.h"
#include "tsplinemm/fit/refine_details.h"
#include "tsplinemm/fit/separate_identity.h"
#include "tsplinemm/registration/align.h"
#include "tsplinemm/registration/correspond.h"

namespace tsplinemm::fit {

enum class FitMethod {
  tsmm_ref,       ///< Algorithms 1 + 2 (T-splineMM_Ref)
  tsmm_su,        ///< Algorithm 1 only (T-splineMM_SUs)
  global_3dmm,    ///< global coefficients on the vertex surface (3DMM_Glb)
  segments_3dmm,  ///< Blanz-Vetter segments on the surface, blended at the borders (3DMM_Segs)
};

/// Parses "tsmm-ref", "tsmm-su", "3dmm-global", "3dmm-segments".
FitMethod fit_method_from_name(const std::string& name);
std::string fit_method_name(FitMethod method);

/// Thrown when the progress callback asks to stop; the caller's state is untouched.
class Cancelled : public Error {
 public:
  Cancelled() : Error("fit cancelled") {}
};

struct FitOptions;
/// Calls options.progress; throws Cancelled when it asks to stop.
void report_progress(const FitOptions& options, const std::string& stage, double fraction);

/// Placing the model on the scan: π from landmarks or the automatic start, then robust ICP.
struct AlignmentOptions {
  /// Scan axes for the landmark-free start (default +Y up, +Z forward).
  Eigen::Vector3d up{0, 1, 0}, forward{0, 0, 1};
  /// Without landmarks, when `up` / `forward` find no face, also try a depth camera's own frame
  /// (-Y up, -Z forward) and Z-up exports facing -Y or +Y (align_scan.h: candidate_axes); when
  /// they find one but the fit is doubtful, fit_scan aligns those too and fits again in the
  /// closest.
  bool try_common_axes = false;
  /// "Not a face" when the aligned mean face's median distance to the scan exceeds this % of
  /// the eye-corner distance.
  double max_residual_pct = 6.0;
  /// The similarity ICP after the initial alignment; its scale may change at most 2x from the
  /// start (a model facing away from the scan otherwise shrinks toward a point).
  registration::IcpOptions icp = [] {
    registration::IcpOptions o;
    o.max_scale_change = 2;
    return o;
  }();
  /// The landmark-free initial alignment (unit candidates, orientation search).
  registration::AutoAlignOptions automatic;
};

/// Correspondences T(u_j), w(u_j) of each round (Sec. 3.3.3) and what the solves take of them.
/// Landmarks found on the scan's own midline profile (feature_landmarks.h), matched by nonrigid
/// ICP in every round (not Laplacian-edit handles: the edit stays the user's landmarks').
struct FeatureLandmarkOptions {
  /// The nose tip, iBUG 30: the scan's most prominent point near the start's.
  bool nose_tip = false;
  /// The subnasale, iBUG 33: a tall upper lip otherwise lets the template's nose base slide down
  /// it.
  bool subnasale = true;
  /// The upper lip's apex on the profile (labrale superius) as 51, height only: with the subnasale
  /// it sets how tall the upper lip is, which the template otherwise keeps. Off: the apex lies
  /// about 0.6 % of the eye distance below ICT-FaceKit's 51 (generated scans' 51 moved that far
  /// down), and on a tall upper lip it draws the nose base down with it.
  bool upper_lip = false;
  /// A feature counts only within this of where the start puts it (eye-corner distances): farther,
  /// the profile found is not the face's (a hole, hair, a hand in front of the mouth).
  double max_shift = 0.15;
  /// The lip line, as both inner lips' height (62 and 66), where the start's inner lips meet. Off:
  /// ICT-FaceKit's inner lips need not lie at the crease's height (generated scans' 62 / 66 moved
  /// 1-2.5 % of the eye distance off when it was matched).
  bool lip_line = false;
  /// The inner lips meet when they lie within this (outer-eye-corner distances).
  double closed_lips_gap = 0.02;
  /// The lip line counts only within this height of the start's inner lips (eye-corner
  /// distances): farther, the profile's crease is another one (the mentolabial sulcus below a
  /// crease a scanner bridged).
  double max_lip_line_shift = 0.04;
  /// The last round that matches them: 0 the first round (the default: later rounds start from
  /// a surface already on the feature, and keeping it there in them loosened the MeshMonk scan's
  /// skin), 1 Algorithm 1's rounds, 2 Algorithm 2's too.
  int last_round = 0;
};

struct TargetOptions {
  /// The first round's correspondences (Laplacian editing + nonrigid ICP); later rounds start
  /// from a surface that already carries the scan's expression.
  /// Nonrigid ICP takes one stiffness, 0.1: the Laplacian edit (or, without landmarks, the
  /// aligned start) already puts the template near the scan, and the soft end of a decreasing
  /// schedule (down to 0.02) lets the template slide along the scan, onto the skin a scanner
  /// stretches over the nostrils, eyes and lips (docs/method.md).
  /// Within two rings of the template's outer boundary (the neck's edge) any pair facing the
  /// same way passes the normal test: a scan going on past that edge turns away from it
  /// while the edge is still off, and the 60° test would leave the edge without data for good.
  registration::CorrespondOptions first_round = [] {
    registration::CorrespondOptions o;
    o.nicp.stiffness = {0.1};
    o.nicp.edge_normal_angle_degrees = 90;
    return o;
  }();
  /// Nonrigid ICP stiffness schedule of Algorithm 1's later rounds and of Algorithm 2's rounds.
  std::vector<double> subspace_stiffness = {0.02}, detail_stiffness = {0.05, 0.02};
  /// After the first round, pairs farther than this many times the median pair distance get
  /// w = 0.
  double trim_factor = 12.0;
  /// Weight of targets mirrored in the scan's symmetry plane for samples the scan misses but
  /// whose mirror samples it reaches (mirror_targets.h), relative to real data (0: off).
  double mirror_weight = 0.25;
  /// On a mesh, targets on its triangles (exact closest points) rather than on tangent planes
  /// at its vertices.
  bool project_to_scan_surface = true;
  /// The model's nose-interior samples (Model::interior_vertices: the nasal passage, which no
  /// scan sees) take no part in the first round and Algorithm 1, only in Algorithm 2's rounds,
  /// where the surface is close and the trimming drops what they meet on a scan that bridges the
  /// nostrils. Matched from the start, they pull the nostril walls onto that bridge, and the
  /// nose unit's coefficients with them (folded nostril wings, the face sliding along the scan).
  bool interior_in_details_only = true;
  /// There, a nose-interior sample keeps its pair only where the scan's normal lies within this
  /// of its own: the passage's walls face sideways, a bridge over the nostrils faces out.
  double interior_normal_angle_degrees = 20;
  /// After the first round, at the template's creases (crease_targets.h: the inner eye corners,
  /// the alar creases) a target on a bridge (crease_bridge_edge) further in front of the surface
  /// than this (eye-corner distances) pulls it out only this far: a scanner spans a crease from
  /// outside (0: off).
  double crease_depth = 0.002;
  /// A crease: a sample of the mean face whose neighbours within crease_radius (eye-corner
  /// distances) have their centroid crease_concavity x crease_radius in front of it.
  double crease_radius = 0.035;
  double crease_concavity = 0.08;  ///< see crease_radius
  /// A bridge: the scan vertex nearest the target has an edge longer than this many times the
  /// scan's median edge (a single view's triangles over a pit; 0: every target of a mesh
  /// counts). A point cloud has none.
  double crease_bridge_edge = 1.75;
  /// In Algorithm 1's later rounds, a sample of the model's lip seam (Model::lip_seam_vertices:
  /// where ICT's lips roll in toward the slit) drops its pair when the scan vertex nearest its
  /// target has an edge longer than this many median edges: a single view's triangles across
  /// the parted lips, whose pairs pull the mouth forward onto them and fold the seam (0: off).
  /// Algorithm 2 matches the seam again, and a point cloud has no bridges.
  double lip_seam_bridge_edge = 1.5;
  FeatureLandmarkOptions feature_landmarks = {};
};

struct FitOptions {
  FitMethod method = FitMethod::tsmm_ref;
  /// 3DMM_Segs on the nine shape units instead of Blanz & Vetter's four segments.
  bool segments_as_shape_units = false;
  /// Fit expression coefficients (false: identity only, for neutral scans).
  bool expressions = true;
  /// Rounds of Algorithm 1 and of Algorithm 2 (each re-estimates π and correspondences).
  int subspace_rounds = 3, detail_rounds = 1;
  /// Algorithm 1 stops early when the surface moves less than this (model units, RMS).
  double tolerance = 1e-3;
  PrepareScanOptions prepare;
  AlignmentOptions alignment;
  /// Without landmarks, start an expression fit from the jaw opening (and smile) of the mean
  /// face that best meets the scan (models with a "jawOpen" expression).
  bool jaw_start = true;
  JawStartOptions jaw;
  TargetOptions targets;
  SubspaceOptions subspace;
  DetailOptions details;
  SeparationOptions separation;
  ReliabilityOptions reliability;
  /// Called between stages with (stage, fraction done); returning false cancels (Cancelled).
  std::function<bool(const std::string&, double)> progress;
};

/// "at least 0", "in [0, 1]": how errors and docs state a range.
struct Range;
std::string range_description(const Range& range);

/// Throws Error naming the first field outside its range ("fit option 'details.contour' must be
/// at least 0 (got -1)").
void validate(const FitOptions& options);

/// Inclusive range of a number (each element of a list).
struct Range {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
};
inline constexpr Range kAny{}, kNonNegative{0, std::numeric_limits<double>::infinity()},
    kFraction{0, 1},
    kPositive{std::numeric_limits<double>::min(), std::numeric_limits<double>::infinity()};
inline constexpr Range at_least(double min) {
  return {min, std::numeric_limits<double>::infinity()};
}

template <class T>
struct Of {};  ///< selects a describe_options() table

// The tables. For each user-settable field: v.field(name, &Struct::member, range, doc); for a
// nested options struct: v.group(name, &Struct::member, doc). Fields a fit sets itself (the
// KD-tree, the problem's editor, the progress callback) are not listed.
template <class V>
void describe_options(V& v, Of<PrepareScanOptions>) {
  using T = PrepareScanOptions;
  v.field("max_points", &T::max_points, at_least(1000),
          "most points kept for fitting; larger scans are subsampled evenly");
  v.field("normal_neighbors", &T::normal_neighbors, Range{3, 1000},
          "neighbours for a point cloud's normals");
}

template <class V>
void describe_options(V& v, Of<registration::IcpOptions>) {
  using T = registration::IcpOptions;
  v.field("max_iterations", &T::max_iterations, Range{1, 10000}, "ICP iterations at most");
  v.field("tolerance", &T::tolerance, kFraction, "relative change of the RMS at which ICP stops");
  v.field("with_scale", &T::with_scale, kAny, "estimate the scale too");
  v.field("trim_factor", &T::trim_factor, at_least(1),
          "pairs farther than this many times the median pair distance are dropped");
  v.field("max_distance", &T::max_distance, kNonNegative,
          "pairs farther than this are dropped (0: no limit)");
  v.field("max_normal_angle_degrees", &T::max_normal_angle_degrees, Range{0, 180},
          "pairs whose normals differ by more are dropped");
  v.field("auto_flip_normals", &T::auto_flip_normals, kAny,
          "turn the scan's normals over when most pairs face away");
  v.field("max_source_points", &T::max_source_points, at_least(10),
          "model samples used at most (evenly spread)");
  v.field("max_scale_change", &T::max_scale_change, kNonNegative,
          "the scale may change at most by this factor from the start (0: no limit)");
}

template <class V>
void describe_options(V& v, Of<registration::AutoAlignOptions>) {
  using T = registration::AutoAlignOptions;
  v.field("model_units_per_meter", &T::model_units_per_meter, kPositive, "the model's units");
  v.field("scan_units_per_meter", &T::scan_units_per_meter, kPositive,
          "unit candidates of the scan (mm, cm, inches, m)");
  v.field("min_extent_ratio", &T::min_extent_ratio, kPositive,
          "a scan is at least this many face widths across");
  v.field("max_extent_ratio", &T::max_extent_ratio, kPositive,
          "a scan is at most this many face widths across");
  v.field("search_yaw_degrees", &T::search_yaw_degrees, Range{-180, 180},
          "yaw angles of the coarse orientation search");
  v.field("search_pitch_degrees", &T::search_pitch_degrees, Range{-180, 180},
          "pitch angles of the coarse orientation search");
  v.field("yaw_degrees", &T::yaw_degrees, Range{-180, 180}, "yaw angles of the starts");
  v.field("pitch_degrees", &T::pitch_degrees, Range{-180, 180}, "pitch angles of the starts");
  v.field("max_anchors", &T::max_anchors, Range{1, 100}, "anchor points tried per start");
  v.field("coarse_points", &T::coarse_points, at_least(10), "model points of the coarse search");
  v.field("coarse_iterations", &T::coarse_iterations, Range{1, 1000}, "ICP steps per coarse start");
  v.field("refine_candidates", &T::refine_candidates, Range{1, 100}, "best coarse starts refined");
  v.field("refine_points", &T::refine_points, at_least(10), "model points of the refinement");
  v.field("max_scan_points", &T::max_scan_points, at_least(100),
          "scan points of the search at most");
  v.field("min_inlier_fraction", &T::min_inlier_fraction, kFraction,
          "a start needs at least this fraction of inliers");
}

template <class V>
void describe_options(V& v, Of<registration::NicpOptions>) {
  using T = registration::NicpOptions;
  v.field("stiffness", &T::stiffness, kNonNegative, "stiffness schedule, one step per value");
  v.field("max_inner_iterations", &T::max_inner_iterations, Range{1, 100},
          "correspondence updates per stiffness step");
  v.field("landmark_weight", &T::landmark_weight, kNonNegative, "weight of the landmark terms");
  v.field("max_distance_relative", &T::max_distance_relative, kNonNegative,
          "pairs farther than this fraction of the template's size are dropped");
  v.field("max_normal_angle_degrees", &T::max_normal_angle_degrees, Range{0, 180},
          "pairs whose normals differ by more are dropped");
  v.field("compatible_neighbors", &T::compatible_neighbors, Range{0, 64},
          "a pair failing the normal test takes the nearest compatible of this many closest points "
          "(0: off)");
  v.field("compatible_boundary_rings", &T::compatible_boundary_rings, Range{-1, 1000},
          "only vertices within this many edge rings of the template's outer boundary search for "
          "a compatible point (-1: all)");
  v.field("edge_normal_angle_degrees", &T::edge_normal_angle_degrees, Range{0, 180},
          "the normal test's angle within edge_normal_rings of the template's outer boundary "
          "(0: max_normal_angle_degrees)");
  v.field("edge_normal_rings", &T::edge_normal_rings, Range{-1, 1000},
          "edge rings of the template's outer boundary edge_normal_angle_degrees holds for");
  v.field("max_nodes", &T::max_nodes, at_least(1), "deformation-graph nodes at most");
}

template <class V>
void describe_options(V& v, Of<registration::CorrespondOptions>) {
  using T = registration::CorrespondOptions;
  v.field("laplacian_edit", &T::laplacian_edit, kAny,
          "move the template onto the landmarks by Laplacian editing first");
  v.field("nonrigid", &T::nonrigid, kAny, "nonrigid ICP (false: closest points only)");
  v.group("nicp", &T::nicp, "the nonrigid ICP");
}

template <class V>
void describe_options(V& v, Of<JawStartOptions>) {
  using T = JawStartOptions;
  v.field("weights", &T::weights, kFraction, "jaw-opening weights tried besides 0");
  v.field("clamp", &T::clamp, kPositive,
          "a sample's distance counts up to this fraction of the eye-corner distance");
  v.field("margin", &T::margin, kFraction,
          "a start wins over the mean face only if it meets the scan this much better");
  v.field("icp_iterations", &T::icp_iterations, Range{0, 100}, "robust ICP steps per candidate");
  v.field("smile_weights", &T::smile_weights, kFraction,
          "smile weights tried, both sides and each alone (empty: no smile start)");
  v.field("smile_margin", &T::smile_margin, kFraction,
          "a smile wins only if it meets the scan this much better where smiles move");
  v.field("smile_moved", &T::smile_moved, kFraction,
          "smiles are judged on the samples the largest smile of any side moves more than this "
          "fraction of the eye distance");
}

template <class V>
void describe_options(V& v, Of<SubspaceOptions>) {
  using T = SubspaceOptions;
  v.field("smoothness", &T::smoothness, kNonNegative, "λ2/λ1: weight of E_s against E_f (Eq. 6)");
  v.field("prior", &T::prior, kNonNegative, "Tikhonov prior on the coefficients");
  v.field("expression_prior", &T::expression_prior, kNonNegative,
          "Tikhonov prior on the expression coefficients β");
  v.field("identity_coupling", &T::identity_coupling, kNonNegative,
          "how strongly the shape units agree on the identity coefficients α");
  v.field("free_identity_units", &T::free_identity_units, kAny,
          "shape units whose α the identity coupling leaves free (the features' units)");
  v.field("tolerance", &T::tolerance, kFraction,
          "relative residual at which the conjugate gradients stop");
  v.field("max_iterations", &T::max_iterations, Range{1, 10000}, "conjugate-gradient steps");
}

template <class V>
void describe_options(V& v, Of<DetailOptions>) {
  using T = DetailOptions;
  v.field("smoothness", &T::smoothness, kNonNegative, "λ2/λ1: E_s of the full surface (Eq. 8)");
  v.field("identity_smoothness", &T::identity_smoothness, kNonNegative,
          "λ3/λ1: E_s of the identity part");
  v.field("contour", &T::contour, kNonNegative, "λ4/λ1: E_c, the eye and mouth contours");
  v.field("contour_reference_mean", &T::contour_reference_mean, kAny,
          "E_c toward the mean face's contours (false: toward Algorithm 1's identity part)");
  v.field("ridge", &T::ridge, kNonNegative, "small ridge on ξ_id and ξ_ex");
  v.field("unobserved_ridge", &T::unobserved_ridge, kNonNegative,
          "ridge where a control point meets no valid correspondence");
  v.field("unobserved_power", &T::unobserved_power, Range{1, 8},
          "the unobserved ridge grows as the unmatched share to this power (on the face)");
  v.field("outer_unobserved_power", &T::outer_unobserved_power, Range{1, 8},
          "the same power around the face (ears, neck, scalp)");
  v.field("expression_ridge", &T::expression_ridge, kNonNegative,
          "ridge on ξ_ex where the expressions do not move the face");
  v.field("active_expression_ridge", &T::active_expression_ridge, kNonNegative,
          "ridge on ξ_ex where the expressions move the face most");
  v.field("tolerance", &T::tolerance, kFraction,
          "relative residual at which the conjugate gradients stop");
  v.field("max_iterations", &T::max_iterations, Range{1, 100000}, "conjugate-gradient steps");
}

template <class V>
void describe_options(V& v, Of<SeparationOptions>) {
  using T = SeparationOptions;
  v.field("enabled", &T::enabled, kAny, "separate the neutral face from the expression");
  v.field("prior", &T::prior, kNonNegative, "prior on the identity coefficients α");
  v.field("expression_prior", &T::expression_prior, kNonNegative,
          "prior on the expression coefficients β");
  v.field("expression_coupling", &T::expression_coupling, kNonNegative,
          "how strongly the shape units agree on each expression's weight");
  v.field("nonnegative_expressions", &T::nonnegative_expressions, kAny,
          "blend-shape weights β >= 0");
  v.field("min_expression_weight", &T::min_expression_weight, kFraction,
          "weaker expressions stay in the neutral face");
  v.field("contour_gaps", &T::contour_gaps, kNonNegative,
          "weight holding the neutral's mouth and eye openings to the fit's");
}

template <class V>
void describe_options(V& v, Of<ReliabilityOptions>) {
  using T = ReliabilityOptions;
  v.field("min_feature_matched", &T::min_feature_matched, kFraction,
          "doubtful when less of an eye, the nose or the mouth met the scan");
  v.field("min_feature_matched_confirmed", &T::min_feature_matched_confirmed, kFraction,
          "the same, when the scan's nose tip and lip line lie where the fitted face has them");
  v.field("min_face_matched", &T::min_face_matched, kFraction,
          "doubtful when less of the face inside its contour met the scan");
  v.field("max_median_distance_pct", &T::max_median_distance_pct, kPositive,
          "doubtful when the face lies farther from the scan (median, % of the eye distance)");
  v.field("max_landmark_error_pct", &T::max_landmark_error_pct, kPositive,
          "doubtful when the fitted landmarks lie farther from the given ones (mean, %)");
  v.field(
      "max_nose_tip_offset_pct", &T::max_nose_tip_offset_pct, kPositive,
      "doubtful when the fitted nose tip lies farther from the scan's most prominent point (%)");
  v.field("max_lip_line_offset_pct", &T::max_lip_line_offset_pct, kPositive,
          "doubtful when the fitted lip line lies farther above or below the scan's (%)");
}

template <class V>
void describe_options(V& v, Of<AlignmentOptions>) {
  using T = AlignmentOptions;
  v.field("up", &T::up, kAny, "scan up axis for the landmark-free start");
  v.field("forward", &T::forward, kAny, "scan forward axis (toward the viewer)");
  v.field("try_common_axes", &T::try_common_axes, kAny,
          "without landmarks, also try other axis conventions when these find no face or a "
          "doubtful fit");
  v.field("max_residual_pct", &T::max_residual_pct, kPositive,
          "'not a face' beyond this median distance, % of the eye-corner distance");
  v.group("icp", &T::icp, "the robust similarity ICP after the start");
  v.group("automatic", &T::automatic, "the landmark-free initial alignment");
}

template <class V>
void describe_options(V& v, Of<FeatureLandmarkOptions>) {
  using T = FeatureLandmarkOptions;
  v.field("nose_tip", &T::nose_tip, kAny, "the scan's most prominent point as landmark 30");
  v.field("subnasale", &T::subnasale, kAny, "the scan profile's subnasale as landmark 33");
  v.field("upper_lip", &T::upper_lip, kAny,
          "the scan profile's upper-lip apex as landmark 51, height only");
  v.field("max_shift", &T::max_shift, kPositive,
          "a feature counts within this of the start's, in eye-corner distances");
  v.field("lip_line", &T::lip_line, kAny,
          "the scan profile's lip line as landmarks 62 and 66 where the start's lips meet");
  v.field("closed_lips_gap", &T::closed_lips_gap, kFraction,
          "the start's lips meet within this, in eye-corner distances");
  v.field("max_lip_line_shift", &T::max_lip_line_shift, kFraction,
          "the lip line counts within this height of the start's lips, in eye-corner distances");
  v.field("last_round", &T::last_round, Range{0, 2},
          "the last round matching them: 0 the first, 1 Algorithm 1's, 2 Algorithm 2's too");
}

template <class V>
void describe_options(V& v, Of<TargetOptions>) {
  using T = TargetOptions;
  v.group("first_round", &T::first_round, "the first round's correspondences");
  v.field("subspace_stiffness", &T::subspace_stiffness, kNonNegative,
          "nonrigid ICP stiffness of Algorithm 1's later rounds");
  v.field("detail_stiffness", &T::detail_stiffness, kNonNegative,
          "nonrigid ICP stiffness of Algorithm 2's rounds");
  v.field("trim_factor", &T::trim_factor, at_least(1),
          "after the first round, pairs beyond this many median distances get w = 0");
  v.field("mirror_weight", &T::mirror_weight, kFraction,
          "weight of mirrored targets where the scan misses one side (0: off)");
  v.field("project_to_scan_surface", &T::project_to_scan_surface, kAny,
          "targets on a mesh scan's triangles rather than tangent planes");
  v.field("interior_in_details_only", &T::interior_in_details_only, kAny,
          "the model's nose-interior samples matched only in Algorithm 2's rounds");
  v.field("interior_normal_angle_degrees", &T::interior_normal_angle_degrees, Range{0, 90},
          "there, the largest angle between such a sample's normal and the scan's");
  v.field("crease_depth", &T::crease_depth, kNonNegative,
          "at the template's creases, how far in front a bridge's target pulls the surface out "
          "(eye-corner distances; 0: off)");
  v.field("crease_radius", &T::crease_radius, kNonNegative,
          "the mean-face neighbourhood that finds a crease (eye-corner distances)");
  v.field("crease_concavity", &T::crease_concavity, kNonNegative,
          "how far in front, in radii, a crease's neighbourhood lies");
  v.field("crease_bridge_edge", &T::crease_bridge_edge, kNonNegative,
          "a bridge: the target's scan vertex has an edge this many median edges long (0: any)");
  v.field("lip_seam_bridge_edge", &T::lip_seam_bridge_edge, kNonNegative,
          "in Algorithm 1's later rounds the lip seam's pairs on edges this many median edges "
          "long are dropped (0: off)");
  v.group("feature_landmarks", &T::feature_landmarks,
          "landmarks found on the scan's midline profile, for nonrigid ICP");
}

template <class V>
void describe_options(V& v, Of<FitOptions>) {
  using T = FitOptions;
  v.field("method", &T::method, kAny, "tsmm-ref | tsmm-su | 3dmm-global | 3dmm-segments");
  v.field("segments_as_shape_units", &T::segments_as_shape_units, kAny,
          "3dmm-segments on the nine shape units instead of Blanz & Vetter's four");
  v.field("expressions", &T::expressions, kAny,
          "fit expressions (false: identity only, for neutral scans)");
  v.field("subspace_rounds", &T::subspace_rounds, Range{1, 100}, "rounds of Algorithm 1");
  v.field("detail_rounds", &T::detail_rounds, Range{0, 10}, "rounds of Algorithm 2");
  v.field("tolerance", &T::tolerance, kFraction,
          "Algorithm 1 stops when the surface moves less (model units, RMS)");
  v.group("prepare", &T::prepare, "welding, normalisation and the point budget");
  v.group("alignment", &T::alignment, "π: landmarks or the automatic start, then robust ICP");
  v.field("jaw_start", &T::jaw_start, kAny,
          "without landmarks, start from the jaw opening and smile that meet the scan best");
  v.group("jaw", &T::jaw, "the jaw and smile start");
  v.group("targets", &T::targets, "correspondences and what the solves take of them");
  v.group("subspace", &T::subspace, "Algorithm 1 (per-shape-unit coefficients)");
  v.group("details", &T::details, "Algorithm 2 (details ξ_id, ξ_ex, contour term)");
  v.group("separation", &T::separation, "the neutral face's separation from the expression");
  v.group("reliability", &T::reliability, "when the report calls the fit doubtful");
}

}  // namespace tsplinemm::fit
