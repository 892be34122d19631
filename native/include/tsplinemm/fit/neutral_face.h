#pragma once
// The neutral face of an expression fit: the finished fit minus the expression the identity
// separation finds in it (Σ β P_ex) and minus ξ_ex (separate_identity.h). The fit itself stays.
#include <Eigen/Core>

#include "tsplinemm/fit/detail_rounds.h"
#include "tsplinemm/fit/fit_options.h"
#include "tsplinemm/fit/fit_problem.h"

namespace tsplinemm::fit {

struct NeutralFace {
  Eigen::MatrixXd identity, expression;      ///< α, β per shape unit
  Eigen::MatrixX3d identity_control_points;  ///< the neutral face's control points
  Details details;                           ///< ξ_id, ξ_ex after the split
};

/// Separates the fit's control points (Algorithms 1 + 2, details included) into a neutral face
/// and an expression.
NeutralFace separate_neutral(const FitProblem& problem, const FitOptions& options,
                             const Eigen::MatrixX3d& control_points, const Details& details);

}  // namespace tsplinemm::fit
