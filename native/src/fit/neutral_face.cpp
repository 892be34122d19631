#include "tsplinemm/fit/neutral_face.h"

#include "tsplinemm/fit/separate_identity.h"

namespace tsplinemm::fit {

NeutralFace separate_neutral(const FitProblem& problem, const FitOptions& options,
                             const Eigen::MatrixX3d& control_points, const Details& details) {
  NeutralFace out;
  out.details = details;
  const IdentitySeparation sep = identity_separator(problem, options.subspace, options.separation)
                                     ->separate(control_points, &out.details.expression);
  out.identity = sep.identity;
  out.expression = sep.expression;
  out.identity_control_points = control_points - sep.expression_offset - out.details.expression;
  out.details.identity = out.identity_control_points - sep.identity_control_points;
  return out;
}

}  // namespace tsplinemm::fit
