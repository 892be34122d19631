#include "tsplinemm/fit/held_solve.h"

#include <Eigen/Cholesky>
#include <algorithm>

#include "tsplinemm/geometry/dense_cholesky.h"

namespace tsplinemm::fit {

bool HeldSolver::factorise() {
  held_inverse_.resize(0, 0);
  adopted_.reset();
  return geometry::llt_in_place(factor_);
}

void HeldSolver::adopt(std::shared_ptr<const Eigen::MatrixXd> factor,
                       Eigen::MatrixXd held_inverse) {
  factor_.resize(0, 0);
  adopted_ = std::move(factor);
  held_inverse_ = std::move(held_inverse);
}

Eigen::VectorXd HeldSolver::solve(const Eigen::VectorXd& b) const {
  return factor().transpose().triangularView<Eigen::Upper>().solve(
      Eigen::VectorXd(factor().triangularView<Eigen::Lower>().solve(b)));
}

Eigen::VectorXd HeldSolver::multiply(const Eigen::VectorXd& v) const {
  return factor().triangularView<Eigen::Lower>() *
         Eigen::VectorXd(factor().transpose().triangularView<Eigen::Upper>() * v);
}

const Eigen::MatrixXd& HeldSolver::held_inverse(const ExpressionLayout& layout) {
  const Eigen::Index count = static_cast<Eigen::Index>(layout.groups) * layout.count;
  if (held_inverse_.rows() == count) return held_inverse_;
  // Y = L⁻¹ E, then M = YᵀY (the lower triangle by a rank update, mirrored).
  Eigen::MatrixXd y = Eigen::MatrixXd::Zero(factor().rows(), count);
  for (int g = 0; g < layout.groups; ++g)
    for (int e = 0; e < layout.count; ++e)
      y(static_cast<Eigen::Index>(g) * layout.modes + layout.first + e,
        static_cast<Eigen::Index>(g) * layout.count + e) = 1;
  factor().triangularView<Eigen::Lower>().solveInPlace(y);
  held_inverse_.setZero(count, count);
  held_inverse_.selfadjointView<Eigen::Lower>().rankUpdate(y.transpose());
  held_inverse_.triangularView<Eigen::StrictlyUpper>() = held_inverse_.transpose();
  return held_inverse_;
}

Eigen::VectorXd HeldSolver::hold_expressions(const Eigen::VectorXd& x0,
                                             const ExpressionLayout& layout) {
  Eigen::VectorXd x = x0;
  std::vector<int> held;  // positions in M: g · count + e
  auto hold = [&](int k) {
    if (std::find(held.begin(), held.end(), k) == held.end()) held.push_back(k);
  };
  const int ng = layout.groups;
  auto at = [&](int g, int e) { return g * layout.modes + layout.first + e; };
  auto unknown = [&](int k) { return at(k / layout.count, k % layout.count); };
  for (int round = 0; round < 16; ++round) {
    const size_t before = held.size();
    for (int g = 0; g < ng; ++g)
      for (int e = 0; e < layout.count; ++e)
        if (x(at(g, e)) < 0) hold(g * layout.count + e);
    if (held.size() == before && layout.min_weight > 0)
      for (int e = 0; e < layout.count; ++e) {
        double mean = 0;
        for (int g = 0; g < ng; ++g) mean += x(at(g, e)) / ng;
        if (mean < layout.min_weight)
          for (int g = 0; g < ng; ++g) hold(g * layout.count + e);
      }
    if (held.size() == before) break;
    const Eigen::MatrixXd& inverse = held_inverse(layout);
    const int h = static_cast<int>(held.size());
    Eigen::MatrixXd m(h, h);  // E_hᵀ A⁻¹ E_h
    Eigen::VectorXd held_x0(h);
    for (int j = 0; j < h; ++j) {
      held_x0(j) = x0(unknown(held[j]));
      for (int i = 0; i < h; ++i) m(i, j) = inverse(held[i], held[j]);
    }
    const Eigen::VectorXd y = m.ldlt().solve(held_x0);
    Eigen::VectorXd spread = Eigen::VectorXd::Zero(x.size());  // E_h y
    for (int j = 0; j < h; ++j) spread(unknown(held[j])) = y(j);
    x = x0 - solve(spread);
    for (int k : held) x(unknown(k)) = 0;
  }
  return x;
}

}  // namespace tsplinemm::fit
