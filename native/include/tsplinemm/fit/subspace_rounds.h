#pragma once
// Algorithm 1's rounds (Sec. 3.3.2): correspondences, the per-shape-unit coefficients α, β
// (fit_subspace.h; or a baseline's, baselines.h), then π re-estimated from the new surface,
// until the surface stops moving.
#include "tsplinemm/fit/fit_options.h"
#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/round_targets.h"
#include "tsplinemm/fit/start_shape.h"
#include "tsplinemm/fit/surface_state.h"

namespace tsplinemm::fit {

/// Runs up to options.subspace_rounds rounds from `start`; `rounds.pose` must hold the start's
/// pose and `first` the first round's targets (targets.find of the start's surface B P_start in
/// that pose, Round::first). Throws Error when the first round finds almost nothing of the scan
/// to match.
SurfaceState run_subspace_rounds(const FitProblem& problem, TargetFinder& targets,
                                 const StartShape& start, RoundTargets first,
                                 const FitOptions& options, bool with_landmarks,
                                 RoundsState& rounds);

/// The T-spline methods (tsmm-ref, tsmm-su) as opposed to the vertex baselines.
bool is_tspline_method(FitMethod method);

}  // namespace tsplinemm::fit
