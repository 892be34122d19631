#pragma once
// The current surface at the model's samples: what each round of a fit produces.
#include <Eigen/Core>

namespace tsplinemm::fit {

struct SurfaceState {
  Eigen::MatrixX3d full, identity;                           ///< samples x 3, model frame
  Eigen::MatrixX3d control_points, identity_control_points;  ///< T-spline methods only
  Eigen::MatrixXd alpha, beta;                               ///< coefficients α, β
};

}  // namespace tsplinemm::fit
