#include "tsplinemm/model/morphable_model.h"

#include "tsplinemm/core/error.h"

namespace tsplinemm::model {

const std::vector<std::string>& shape_unit_names() {
  static const std::vector<std::string> names{"A", "B1", "B2", "C", "D1", "D2", "E", "F", "G"};
  return names;
}

Eigen::MatrixX3d basis_mode(const Eigen::MatrixXd& basis, int mode) {
  if (mode < 0 || mode >= basis.cols()) throw Error("mode index out of range");
  const int n = static_cast<int>(basis.rows() / 3);
  Eigen::MatrixX3d out(n, 3);
  for (int i = 0; i < n; ++i) out.row(i) = basis.block<3, 1>(3 * i, mode).transpose();
  return out;
}

namespace {

// Adds basis * coefficients (flattened 3n vector) to P.
void add_modes(const Eigen::MatrixXd& basis, const Eigen::VectorXd& coefficients,
               Eigen::MatrixX3d& p, const char* what) {
  if (coefficients.size() > basis.cols())
    throw Error(std::string("got ") + std::to_string(coefficients.size()) + " " + what +
                " coefficients but the model has " + std::to_string(basis.cols()) + " modes");
  if (coefficients.size() == 0) return;
  const Eigen::VectorXd flat = basis.leftCols(coefficients.size()) * coefficients;
  p += Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>>(flat.data(),
                                                                                   p.rows(), 3);
}

}  // namespace

// Eq. (2): P = P̄ + Σ α_i P_id(i) + Σ β_i P_ex(i).
Eigen::MatrixX3d Model::control_points_for(const Eigen::VectorXd& identity,
                                           const Eigen::VectorXd& expression) const {
  Eigen::MatrixX3d p = mean;
  add_modes(identity_basis, identity, p, "identity");
  add_modes(expression_basis, expression, p, "expression");
  return p;
}

// Eq. (3) without the detail terms: P = P̄ + Σ_i Σ_j α_i^j P^j_id(i) + Σ_i Σ_j β_i^j P^j_ex(i),
// where P^j(i) is P(i) masked to the control points of shape unit j.
Eigen::MatrixX3d Model::control_points_for_units(const Eigen::MatrixXd& identity,
                                                 const Eigen::MatrixXd& expression) const {
  if ((identity.size() && identity.cols() != kShapeUnitCount) ||
      (expression.size() && expression.cols() != kShapeUnitCount))
    throw Error("per-shape-unit coefficients need 9 columns (A, B1, B2, C, D1, D2, E, F, G)");
  Eigen::MatrixX3d p = mean;
  for (int j = 0; j < kShapeUnitCount; ++j) {
    Eigen::MatrixX3d unit = Eigen::MatrixX3d::Zero(p.rows(), 3);
    if (identity.size()) add_modes(identity_basis, identity.col(j), unit, "identity");
    if (expression.size()) add_modes(expression_basis, expression.col(j), unit, "expression");
    for (int i = 0; i < p.rows(); ++i)
      if (shape_unit(i) == j) p.row(i) += unit.row(i);
  }
  return p;
}

}  // namespace tsplinemm::model
