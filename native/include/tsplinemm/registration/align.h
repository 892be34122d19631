#pragma once
// Rigid + scale alignment of a source surface onto a target point set: robust (trimmed) ICP
// (Besl & McKay 1992; trimming as in Chetverikov et al. 2002; normal compatibility as in
// Amberg et al. 2007) with Umeyama steps or point-to-plane steps (Chen & Medioni 1992), and an
// automatic, landmark-free initial alignment of a face model to a roughly front-facing scan.
// Both estimate the pose pi of Peng et al. 2017 (Eq. 7, Algorithm 1 step 2).
#include <Eigen/Core>
#include <vector>

#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/registration/similarity.h"

namespace tsplinemm::registration {

/// The error an ICP step minimises.
enum class IcpMetric {
  /// point_to_plane when source or target normals are given, else point_to_point
  automatic,
  point_to_point,  ///< sum |T(x) - q|^2, closed form (Umeyama)
  /// sum ((T(x) - q) . n)^2, linearised, n the target normal at q (or, without target normals,
  /// the rotated source normal at x); converges in far fewer iterations on smooth surfaces
  point_to_plane,
};

/// Options of icp_similarity.
struct IcpOptions {
  /// Most iterations; 100 by default (point-to-point ICP converges linearly, often slowly on
  /// smooth faces; point_to_plane typically needs 10-20).
  int max_iterations = 100;
  /// Converged when one iteration moves the source points by an RMS below this fraction of the
  /// source's RMS radius (scale free); 1e-5 by default.
  double tolerance = 1e-5;
  /// Estimate the scale (true) or keep it (rigid ICP).
  bool with_scale = true;
  /// Error per step; automatic by default (point-to-plane whenever normals are given: on smooth
  /// surfaces such as faces, point-to-point creeps along the surface and may stop early).
  IcpMetric metric = IcpMetric::automatic;
  /// Pairs farther apart than trim_factor x the median pair distance are rejected each
  /// iteration; 2.5 by default (> 0).
  double trim_factor = 2.5;
  /// Pairs farther apart than this (target units) are always rejected; 0 (default): no limit.
  double max_distance = 0;
  /// Pairs whose normals differ by more than this angle are rejected when source and target
  /// both have normals; 60 by default, >= 180 disables the test.
  double max_normal_angle_degrees = 60;
  /// When more than half of the close pairs have opposite normals, treat the target normals as
  /// flipped (scanners differ in winding); true by default.
  bool auto_flip_normals = true;
  /// Use at most this many source points (a fixed pseudo-random subset, the same on every call);
  /// 0: all. 4000 by default: plenty for 7 parameters, and the cost does not grow with the
  /// source.
  int max_source_points = 4000;
  /// The scale may change by at most this factor from the initial one (> 1); 0 (default): free.
  double max_scale_change = 0;
  /// Run the closest-point queries in parallel (OpenMP); true by default.
  bool parallel = true;
};

/// What icp_similarity did.
struct IcpReport {
  int iterations = 0;          ///< iterations run
  bool converged = false;      ///< the tolerance was reached within max_iterations
  double rms = 0;              ///< RMS inlier pair distance at the result (target units)
  double median_distance = 0;  ///< median pair distance at the result (target units)
  double inlier_fraction = 0;  ///< inlier pairs / source points used (of those the scan surrounds,
                               ///< in the automatic alignment), at the result
  int source_points_used = 0;  ///< size of the source subset
  bool target_normals_flipped = false;  ///< auto_flip_normals turned the target normals over
  double elapsed_ms = 0;                ///< wall time
};

/// Robust similarity ICP (Besl & McKay 1992; trimmed as Chetverikov et al. 2002; pose pi of
/// Peng et al. 2017, Eq. 7): refines `initial` (source -> target) by alternating closest points
/// (each transformed source point to its nearest target point), trimming (distance > trim_factor
/// x median or > max_distance, normals apart by more than max_normal_angle_degrees) and a
/// weighted least-squares step.
/// @param source         N x 3 source surface points (e.g. model samples).
/// @param source_normals N x 3 unit normals of the source, or empty.
/// @param target         index over target_points.
/// @param target_points  M x 3, the points `target` was built from.
/// @param target_normals M x 3 unit normals of the target, or empty (point_to_plane needs
///                       target or source normals).
/// @param initial        the starting transform source -> target.
/// @param options        see IcpOptions.
/// @param report         receives statistics when not null.
/// @return the refined transform source -> target.
/// @throws tsplinemm::Error for mismatched sizes, fewer than 3 source points, non-finite input,
///         bad options, or a point_to_plane request without any normals.
Similarity icp_similarity(const Eigen::MatrixX3d& source, const Eigen::MatrixX3d& source_normals,
                          const geometry::PointCloudIndex& target,
                          const Eigen::MatrixX3d& target_points,
                          const Eigen::MatrixX3d& target_normals, const Similarity& initial,
                          const IcpOptions& options = {}, IcpReport* report = nullptr);

/// Options of auto_initial_alignment. Defaults suit a face model in cm (ICT-FaceKit: Y up, face
/// toward +Z) and scans in mm, cm, inches or m holding a face and possibly much more (hair,
/// shoulders).
struct AutoAlignOptions {
  /// Model units per metre: 100 for a model in cm (ICT-FaceKit), 1000 for mm.
  double model_units_per_meter = 100;
  /// Candidate scan units, as units per metre: mm, cm, inches (STL files often are), m by
  /// default. A candidate is tried when
  /// it makes the scan's robust lateral extent between min_extent_ratio and max_extent_ratio
  /// times the model's width.
  std::vector<double> scan_units_per_meter = {1000, 100, 1000 / 25.4, 1};
  double min_extent_ratio = 0.6;  ///< a scan holds at least most of a face
  double max_extent_ratio = 12;   ///< a scene at most ~12 face widths wide
  /// Extra scale factors tried around each unit (faces differ in size; ICP refines the rest).
  std::vector<double> scale_factors = {1.0};
  /// Head turns (yaw about up, pitch about the model's x axis, degrees) of the face search: the
  /// model's depth map so turned is matched against the scan's at every place.
  std::vector<double> search_yaw_degrees = {-50, -25, 0, 25, 50};
  std::vector<double> search_pitch_degrees = {-30, -15, 0, 15, 30};
  /// Yaw and pitch offsets tried around each place's best-matching turn, degrees.
  std::vector<double> yaw_degrees = {0, -15, 15};
  std::vector<double> pitch_degrees = {0};
  /// How many of the best-matching places of the face search (at least a third of a face width
  /// apart) are tried as the nose position; 3 by default.
  int max_anchors = 3;
  /// A scan at most this many model widths wide (at a candidate unit) also gets a start with the
  /// model centred on it, facing forward: a face-only crop, where the depth-map search ranks a
  /// turned model on one cheek about as well as the face. 1.5 by default.
  double face_crop_extent_ratio = 1.5;
  /// An anchor needs more than anchor_support_points scan points within anchor_support_radius x
  /// (model width at the candidate scale), so isolated outliers are never anchors; 0.06 and 4.
  double anchor_support_radius = 0.06;
  int anchor_support_points = 4;
  /// Model points used by the coarse ICP runs (one per start) and their iterations.
  int coarse_points = 400;
  int coarse_iterations = 20;
  /// At most this many coarse starts are refined with `icp`: the best, and distinct others whose
  /// coarse score is within refine_score_ratio of the best; 3 and 1.3 by default.
  int refine_candidates = 3;
  double refine_score_ratio = 1.3;
  /// Model points used by the refinement (stops at tolerance 1e-4 at the finest: it is an
  /// initialisation, refine further with icp_similarity); 2000 by default.
  int refine_points = 2000;
  /// ICP settings for the refinement. Its max_distance, when 0, becomes
  /// neighbourhood x (model width at the candidate scale).
  IcpOptions icp = {};
  /// Refine with point-to-plane steps on PCA normals of the model points (oriented toward +Z):
  /// converges in a few iterations and more precisely; true by default. False: point-to-point.
  bool refine_point_to_plane = true;
  /// Pairs farther than this fraction of the (scaled) model width are never matched: the model
  /// only looks at its own neighbourhood of the scan. 0.3 by default.
  double neighbourhood = 0.3;
  /// Fraction of model points with the closest distances that enter the score (trimmed RMS in
  /// model units); 0.7 by default.
  double score_fraction = 0.7;
  /// Larger scans are aligned on a fixed subset of this many points (a pose needs far fewer,
  /// and queries stay cheap); 60000 by default, >= 1000.
  int max_scan_points = 60000;
  /// Success needs an inlier fraction of at least this; 0.5 by default.
  double min_inlier_fraction = 0.5;
};

/// What auto_initial_alignment did.
struct AutoAlignReport {
  bool converged = false;           ///< the refinement converged with enough inliers
  double inlier_fraction = 0;       ///< of the final ICP
  double rms = 0;                   ///< of the final ICP, scan units
  double score = 0;                 ///< trimmed RMS of the best start, model units
  double scan_units_per_meter = 0;  ///< implied by the found scale
  int starts = 0;                   ///< coarse starts tried
  int refined = 0;                  ///< starts refined
  int units_tried = 0;              ///< plausible unit hypotheses
  IcpReport icp;                    ///< the final ICP
  double elapsed_ms = 0;            ///< wall time
};

/// Landmark-free initial pose pi of a face model (Peng et al. 2017, Algorithm 1 step 2, without
/// landmarks) on a roughly front-facing scan in any units that may hold much more than the face.
/// Rotates the model so its up (+Y) and forward (+Z) match scan_up and scan_forward, tries the
/// plausible unit scales, finds where and how turned the face is by matching the model's depth
/// map against the scan's (so a shoulder or chest further forward than the nose is no decoy),
/// starts there with yaw and pitch offsets, runs a coarse trimmed ICP from every start (model
/// points to their nearest scan points within the model's neighbourhood, so hair and shoulders are
/// ignored; model points beyond the scan's edge in its front view are left out of the pairs and of
/// the score, so a face-only crop does not pull the model onto itself), refines the best and
/// keeps the lowest trimmed residual.
/// @param model_points N x 3 face surface points in the model frame (Y up, face toward +Z).
/// @param scan         index over the scan points.
/// @param scan_up      the scan's up direction (need not be unit).
/// @param scan_forward the direction the scanned face looks to (made orthogonal to up).
/// @param options      see AutoAlignOptions.
/// @param report       receives the result's quality when not null.
/// @return the similarity model -> scan.
/// @throws tsplinemm::Error for too few or non-finite points, parallel or zero directions, bad
///         options, or when no unit candidate is plausible.
Similarity auto_initial_alignment(const Eigen::MatrixX3d& model_points,
                                  const geometry::PointCloudIndex& scan,
                                  const Eigen::Vector3d& scan_up,
                                  const Eigen::Vector3d& scan_forward,
                                  const AutoAlignOptions& options = {},
                                  AutoAlignReport* report = nullptr);

/// As above, building the index over scan_points first.
Similarity auto_initial_alignment(const Eigen::MatrixX3d& model_points,
                                  const Eigen::MatrixX3d& scan_points,
                                  const Eigen::Vector3d& scan_up,
                                  const Eigen::Vector3d& scan_forward,
                                  const AutoAlignOptions& options = {},
                                  AutoAlignReport* report = nullptr);

}  // namespace tsplinemm::registration
