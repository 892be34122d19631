#pragma once
// The whole fitting pipeline (paper Sec. 3.3): similarity alignment π, correspondences
// (Laplacian editing + nonrigid ICP, Sec. 3.3.3), Algorithm 1 (per-SU coefficients) and
// Algorithm 2 (detail refinement), plus the 3DMM baselines of Sec. 4 from the same code.
#include <Eigen/Core>
#include <functional>
#include <string>

#include "tsplinemm/core/error.h"
#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/fit_subspace.h"
#include "tsplinemm/fit/jaw_start.h"
#include "tsplinemm/fit/prepare_scan.h"
#include "tsplinemm/fit/refine_details.h"
#include "tsplinemm/fit/separate_identity.h"
#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/model/morphable_model.h"
#include "tsplinemm/registration/align.h"
#include "tsplinemm/registration/correspond.h"
#include "tsplinemm/registration/similarity.h"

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

struct FitOptions {
  FitMethod method = FitMethod::tsmm_ref;
  /// Segments of 3DMM_Segs: Blanz & Vetter's four (eyes, nose, mouth, the rest; their 1999
  /// paper, Sec. 3), the baseline the T-spline paper's Table 2 compares with, or the nine shape
  /// units themselves (the vertex model and the T-mesh compared on the same division).
  bool segments_as_shape_units = false;
  /// Scan axes for the landmark-free initialisation (default +Y up, +Z forward).
  Eigen::Vector3d up{0, 1, 0}, forward{0, 0, 1};
  /// Without landmarks, when `up` / `forward` find no face on a mesh scan, also try a depth
  /// camera's own frame (-Y up, -Z forward) and Z-up exports facing -Y or +Y (for callers that
  /// were not told the axes; the report's auto_alignment names the axes used).
  bool try_common_axes = false;
  /// Rounds of Algorithm 1 and of Algorithm 2 (each re-estimates π and correspondences). A
  /// second detail round lowers the surface error by ~2-3 % on the evaluation's clean and
  /// expression scans and on MeshMonk (not on depth-camera-like ones) and takes ~30 % longer.
  int subspace_rounds = 3, detail_rounds = 1;
  /// Algorithm 1 stops early when the control points move less than this (model units, RMS).
  double tolerance = 1e-3;
  /// Fit expression coefficients (false: identity only, for neutral scans).
  bool expressions = true;
  /// The fit stops with "not a face" when the aligned mean face's median distance to the scan
  /// exceeds this % of the eye-corner distance.
  double max_alignment_residual_pct = 6.0;
  /// After the first round, pairs farther than this many times the median pair distance get
  /// w = 0.
  double trim_factor = 12.0;
  /// Samples the scan does not reach, whose mirror samples it does, take those targets reflected
  /// in the scan's own symmetry plane, with this weight relative to real data
  /// (mirror_targets.h): a scan missing one side of the face gets that side from the other
  /// (`scripts/evaluate.py`'s half faces: Ref's error on the missing side 2.61 -> 0.91 % of the
  /// eye distance). 0: off (strongly asymmetric faces).
  double mirror_weight = 0.25;
  /// Targets on the scan's triangles (exact closest points) rather than on tangent planes at
  /// its vertices; only for meshes.
  bool project_to_scan_surface = true;
  /// Welding, normalisation and the point budget for large scans.
  PrepareScanOptions prepare;
  SubspaceOptions subspace;
  DetailOptions details;
  /// Which part of the fit is expression (expression fits of the T-spline methods).
  SeparationOptions separation;
  /// The first round's correspondences (Laplacian editing + nonrigid ICP with its full
  /// stiffness schedule). Later rounds start from a surface that already carries the scan's
  /// expression: no Laplacian editing, and the short schedules below.
  registration::CorrespondOptions correspond;
  /// Nonrigid ICP stiffness in Algorithm 1's later rounds and in Algorithm 2's rounds (measured
  /// on the evaluation and the MeshMonk scan: one loose step serves Algorithm 1 best, Algorithm 2's
  /// detail rounds are better with a stiffer step first).
  std::vector<double> subspace_stiffness = {0.02}, detail_stiffness = {0.05, 0.02};
  /// The similarity ICP after the initial alignment. Its scale may change by at most 2x from
  /// the start (landmarks or the unit candidate): a model facing away from the scan otherwise
  /// shrinks toward a point, whose residual in scan units is small.
  registration::IcpOptions icp = [] {
    registration::IcpOptions o;
    o.max_scale_change = 2;
    return o;
  }();
  registration::AutoAlignOptions auto_align;
  /// Without landmarks, an expression fit starts from the jaw opening of the mean face that
  /// best meets the scan (jaw_start.h; models with a "jawOpen" expression). Off: the mean face.
  bool jaw_start = true;
  JawStartOptions jaw;
  /// Called between stages with (stage, fraction done); returning false cancels (Cancelled).
  std::function<bool(const std::string&, double)> progress;
};

struct FitResult {
  /// The fitted face and its identity part (expression removed) at the template vertices, in
  /// the scan's frame and units.
  Eigen::MatrixX3d fitted, neutral;
  /// Per-vertex distance of the fitted face to the scan (scan units: to its surface when it has
  /// triangles, else to its nearest point) and validity (w).
  Eigen::VectorXd vertex_distance, vertex_weight;
  /// Coefficients α (N_id x 9, or x 1 for the global method) and β.
  Eigen::MatrixXd identity, expression;
  /// Control points of the fit, its identity part, and the detail terms (model frame).
  Eigen::MatrixX3d control_points, identity_control_points, identity_detail, expression_detail;
  /// π⁻¹: model frame -> scan frame.
  registration::Similarity model_to_scan;
  bool converged = false;
  /// Timings per stage, iterations, energies, residuals, π (JSON object).
  std::string report_json;
};

/// Fits a model to a scan.
/// @param problem   operators of the model (make_fit_problem), reused across scans
/// @param scan      the scan (any units and pose; points or triangles)
/// @param landmarks optional iBUG-68 landmarks on the scan (null: automatic initialisation)
FitResult fit_scan(const FitProblem& problem, const io::Mesh& scan, const io::Landmarks* landmarks,
                   const FitOptions& options = {});

}  // namespace tsplinemm::fit
