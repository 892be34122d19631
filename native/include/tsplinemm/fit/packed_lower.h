#pragma once
// The lower triangle of a symmetric n x n matrix stored column by column in one column
// (a(j, j), ..., a(n-1, j) for j = 0, 1, ...): half the memory of the full matrix, and the
// layout the model file stores Algorithm 1's Gram matrices in (model::StoredOperators).
#include <Eigen/Core>

namespace tsplinemm::fit {

/// n (n + 1) / 2.
inline Eigen::Index packed_size(Eigen::Index n) {
  return n * (n + 1) / 2;
}

/// The lower triangle of a square matrix (the upper is not read).
Eigen::VectorXd packed_lower(const Eigen::MatrixXd& a);

/// The n x n matrix of a packed lower triangle (zero above the diagonal); empty when `packed`
/// is not one column of packed_size(n) entries.
Eigen::MatrixXd unpacked_lower(const Eigen::Ref<const Eigen::MatrixXd>& packed, Eigen::Index n);

/// The lower triangle of `a` (n x n, resized when it is not) set to scale · packed (+ added, a
/// second packed triangle of the same size, when not null), entry by entry; the upper part is
/// left as it is.
void assign_packed_lower(const Eigen::VectorXd& packed, double scale, const Eigen::VectorXd* added,
                         Eigen::Index n, Eigen::MatrixXd& a);

}  // namespace tsplinemm::fit
