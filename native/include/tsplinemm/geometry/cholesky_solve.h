#pragma once
// Three right-hand sides (x, y, z) through a simplicial Cholesky factor in one pass over L.
// Eigen's sparse triangular solves take a dense right-hand side one column at a time, i.e. read
// L (index and value) three times; Algorithm 2's conjugate gradients spend most of their time
// there. Internal to the fitting code.
#include <Eigen/Core>
#include <Eigen/SparseCholesky>

namespace tsplinemm::geometry {

/// x = A⁻¹ b for A = Pᵀ L Lᵀ P factorised by `llt`, the three columns of b solved together.
template <typename Llt>
Eigen::MatrixX3d solve_three(const Llt& llt, const Eigen::MatrixX3d& b) {
  using Rows = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
  const auto& l = llt.matrixL().nestedExpression();  // CSC, diagonal first in each column
  const int n = static_cast<int>(l.cols());
  const int* outer = l.outerIndexPtr();
  const int* inner = l.innerIndexPtr();
  const double* value = l.valuePtr();
  // The layout below (diagonal first in each column) is Eigen's SimplicialLLT's; should another
  // Eigen store it otherwise, take its own (slower) solve.
  for (int j = 0; j < n; ++j)
    if (outer[j] == outer[j + 1] || inner[outer[j]] != j) return llt.solve(b);
  Rows x(n, 3);
  if (llt.permutationP().size() > 0) {
    const auto& perm = llt.permutationP().indices();
    for (int i = 0; i < n; ++i) x.row(perm(i)) = b.row(i);
  } else {
    x = b;
  }
  // L y = P b, column by column (each column scatters into the rows below the diagonal).
  for (int j = 0; j < n; ++j) {
    const int begin = outer[j], end = outer[j + 1];
    const Eigen::RowVector3d xj = x.row(j) / value[begin];
    x.row(j) = xj;
    for (int k = begin + 1; k < end; ++k) x.row(inner[k]) -= value[k] * xj;
  }
  // Lᵀ z = y, from the last column back (each column gathers from the rows below).
  for (int j = n - 1; j >= 0; --j) {
    const int begin = outer[j], end = outer[j + 1];
    Eigen::RowVector3d s = x.row(j);
    for (int k = begin + 1; k < end; ++k) s -= value[k] * x.row(inner[k]);
    x.row(j) = s / value[begin];
  }
  Eigen::MatrixX3d out(n, 3);
  if (llt.permutationP().size() > 0) {
    const auto& perm = llt.permutationP().indices();
    for (int i = 0; i < n; ++i) out.row(i) = x.row(perm(i));
  } else {
    out = x;
  }
  return out;
}

}  // namespace tsplinemm::geometry
