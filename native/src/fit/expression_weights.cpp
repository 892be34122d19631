#include "tsplinemm/fit/expression_weights.h"

#include "tsplinemm/core/error.h"

namespace tsplinemm::fit {

Eigen::VectorXd expression_weights(const model::Model& model, const Eigen::MatrixXd& beta) {
  const int n_ex = model.expression_modes();
  if (beta.rows() != n_ex)
    throw Error("expression weights: " + std::to_string(beta.rows()) + " rows of β for " +
                std::to_string(n_ex) + " expressions");
  if (beta.cols() == 1) return beta.col(0);
  if (beta.cols() != model::kShapeUnitCount) return beta.rowwise().mean();  // other segments
  Eigen::VectorXd weights(n_ex);
  for (int e = 0; e < n_ex; ++e) {
    Eigen::VectorXd energy = Eigen::VectorXd::Zero(model::kShapeUnitCount);
    for (int j = 0; j < model.control_points(); ++j)
      energy(model.shape_unit(j)) += model.expression_basis.col(e).segment<3>(3 * j).squaredNorm();
    const double total = energy.sum();
    weights(e) = total > 0 ? beta.row(e).dot(energy) / total : beta.row(e).mean();
  }
  return weights;
}

}  // namespace tsplinemm::fit
