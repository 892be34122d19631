#pragma once
// Algorithm 2's rounds (Sec. 3.3.2, Eq. 8): correspondences from the refined surface, then the
// identity and expression details ξ_id, ξ_ex with the contour term (refine_details.h).
#include <Eigen/Core>

#include "tsplinemm/fit/fit_options.h"
#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/round_targets.h"
#include "tsplinemm/fit/surface_state.h"

namespace tsplinemm::fit {

struct Details {
  Eigen::MatrixX3d identity, expression;  ///< ξ_id, ξ_ex (control points x 3, model frame)
};

/// Runs options.detail_rounds rounds on Algorithm 1's result (zero details for other methods
/// than tsmm-ref).
Details run_detail_rounds(const FitProblem& problem, TargetFinder& targets,
                          const SurfaceState& subspace, const FitOptions& options,
                          RoundsState& rounds);

}  // namespace tsplinemm::fit
