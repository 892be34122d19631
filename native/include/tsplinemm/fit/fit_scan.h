#pragma once
// The whole fit of a scan (paper Sec. 3.3) as a sequence of named stages: prepare the scan →
// align (π) → choose the start → rounds of Algorithm 1 → rounds of Algorithm 2 → separate the
// neutral face → measure → assess. The 3DMM baselines of Sec. 4 run through the same stages.
#include <Eigen/Core>

#include "tsplinemm/fit/fit_options.h"
#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/fit_report.h"
#include "tsplinemm/fit/prepare_scan.h"
#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/registration/similarity.h"

namespace tsplinemm::fit {

struct FitResult {
  /// The fitted face and its identity part (expression removed) at the template vertices, in
  /// the scan's frame and units.
  Eigen::MatrixX3d fitted, neutral;
  /// Per-vertex distance of the fitted face to the scan (scan units: to its surface when it has
  /// triangles, else to its nearest point) and validity (w).
  Eigen::VectorXd vertex_distance, vertex_weight;
  /// Per vertex: past the scan's own edge (registration::past_scan_edge): no data there, so its
  /// distance is not fit error (the heat map greys it); all false when the distances are to the
  /// scan's points.
  Eigen::Matrix<bool, Eigen::Dynamic, 1> vertex_past_scan_edge;
  /// Coefficients α (N_id x 9, or x 1 for the global method) and β.
  Eigen::MatrixXd identity, expression;
  /// Control points of the fit, its identity part, and the detail terms (model frame).
  Eigen::MatrixX3d control_points, identity_control_points, identity_detail, expression_detail;
  /// π⁻¹: model frame -> scan frame.
  registration::Similarity model_to_scan;
  bool converged = false;
  /// Stages, timings, energies, residuals, π.
  FitReport report;
};

/// Fits a model to a scan.
/// @param problem   operators of the model (make_fit_problem), reused across scans
/// @param scan      the scan (any units and pose; points or triangles)
/// @param landmarks optional iBUG-68 landmarks on the scan (null: automatic initialisation)
/// @param options   validated first (validate()); see FitOptions
FitResult fit_scan(const FitProblem& problem, const io::Mesh& scan, const io::Landmarks* landmarks,
                   const FitOptions& options = {});

/// fit_scan's first stage alone (needs no model): the scan validated and prepared as `options`
/// say, e.g. while the model loads; fit_prepared_scan goes on from there.
/// @throws tsplinemm::Error for a scan or options fit_scan refuses
PreparedScan prepare_fit_scan(const io::Mesh& scan, const FitOptions& options = {});

/// fit_scan of a scan prepare_fit_scan prepared with the same options: the same result (the
/// alignment may turn a point cloud's normals: the prepared scan is the fit's own).
FitResult fit_prepared_scan(const FitProblem& problem, PreparedScan prepared,
                            const io::Landmarks* landmarks, const FitOptions& options = {});

}  // namespace tsplinemm::fit
