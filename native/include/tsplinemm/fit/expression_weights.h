#pragma once
// One weight per model expression from a fit's per-shape-unit β (Eq. 3), the number a rig or an
// ARKit consumer takes: the single weight whose mode best reproduces the fitted expression.
#include <Eigen/Core>

#include "tsplinemm/model/morphable_model.h"

namespace tsplinemm::fit {

/// w_i = Σ_k β_ik ‖P_ex(i)|_k‖² / Σ_k ‖P_ex(i)|_k‖² (least squares of w_i P_ex(i) against
/// Σ_k β_ik P_ex(i)|_k, where |_k keeps the control points of shape unit k): the mean of the
/// unit weights, each weighted by how much the mode moves that unit. beta is N_ex x 9; N_ex x 1
/// (one weight for every unit) is returned as it is, other segmentations (a baseline's) and an
/// expression that moves no control point get the plain mean of their columns.
Eigen::VectorXd expression_weights(const model::Model& model, const Eigen::MatrixXd& beta);

}  // namespace tsplinemm::fit
