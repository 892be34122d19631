#include "tsplinemm/fit/held_solve.h"

#include <Eigen/Cholesky>
#include <algorithm>

#include "tsplinemm/geometry/dense_cholesky.h"

namespace tsplinemm::fit {

bool HeldSolver::factorise() {
  inverse_columns_.resize(factor_.rows(), 0);
  inverse_slot_.assign(factor_.rows(), -1);
  return geometry::llt_in_place(factor_);
}

Eigen::VectorXd HeldSolver::solve(const Eigen::VectorXd& b) const {
  return factor_.transpose().triangularView<Eigen::Upper>().solve(
      Eigen::VectorXd(factor_.triangularView<Eigen::Lower>().solve(b)));
}

Eigen::VectorXd HeldSolver::multiply(const Eigen::VectorXd& v) const {
  return factor_.triangularView<Eigen::Lower>() *
         Eigen::VectorXd(factor_.transpose().triangularView<Eigen::Upper>() * v);
}

Eigen::VectorXd HeldSolver::hold_expressions(const Eigen::VectorXd& x0,
                                             const ExpressionLayout& layout) {
  Eigen::VectorXd x = x0;
  std::vector<int> held;
  auto hold = [&](int k) {
    if (std::find(held.begin(), held.end(), k) == held.end()) held.push_back(k);
  };
  const int ng = layout.groups;
  auto at = [&](int g, int e) { return g * layout.modes + layout.first + e; };
  for (int round = 0; round < 16; ++round) {
    const size_t before = held.size();
    for (int g = 0; g < ng; ++g)
      for (int e = 0; e < layout.count; ++e)
        if (x(at(g, e)) < 0) hold(at(g, e));
    if (held.size() == before && layout.min_weight > 0)
      for (int e = 0; e < layout.count; ++e) {
        double mean = 0;
        for (int g = 0; g < ng; ++g) mean += x(at(g, e)) / ng;
        if (mean < layout.min_weight)
          for (int g = 0; g < ng; ++g) hold(at(g, e));
      }
    if (held.size() == before) break;
    const int h = static_cast<int>(held.size());
    std::vector<int> missing;
    for (int k : held)
      if (inverse_slot_[k] < 0) missing.push_back(k);
    if (!missing.empty()) {
      Eigen::MatrixXd fresh = Eigen::MatrixXd::Zero(x.size(), missing.size());
      for (size_t j = 0; j < missing.size(); ++j) fresh(missing[j], j) = 1;
      factor_.triangularView<Eigen::Lower>().solveInPlace(fresh);
      factor_.transpose().triangularView<Eigen::Upper>().solveInPlace(fresh);
      const Eigen::Index first = inverse_columns_.cols();
      inverse_columns_.conservativeResize(Eigen::NoChange, first + fresh.cols());
      inverse_columns_.rightCols(fresh.cols()) = fresh;
      for (size_t j = 0; j < missing.size(); ++j)
        inverse_slot_[missing[j]] = static_cast<int>(first + j);
    }
    Eigen::MatrixXd columns(x.size(), h);  // A⁻¹E
    for (int j = 0; j < h; ++j) columns.col(j) = inverse_columns_.col(inverse_slot_[held[j]]);
    Eigen::MatrixXd m(h, h);
    Eigen::VectorXd held_x0(h);
    for (int j = 0; j < h; ++j) {
      held_x0(j) = x0(held[j]);
      for (int i = 0; i < h; ++i) m(i, j) = columns(held[i], j);
    }
    x = x0 - columns * m.ldlt().solve(held_x0);
    for (int k : held) x(k) = 0;
  }
  return x;
}

}  // namespace tsplinemm::fit
