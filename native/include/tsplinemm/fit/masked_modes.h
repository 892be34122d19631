#pragma once
// The per-shape-unit subspace of Eq. (3) seen through a linear operator: for a sparse operator
// O (rows = samples, columns = control points) and the model's modes Y masked to unit g,
// the rows of O (mask_g ⊙ Y). Algorithm 1's normal equations are Gram matrices of these rows
// (data term: O = B; smoothness term: O = the rows of E_s), so they are computed once per model
// and each round only re-weights them.
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <vector>

#include "tsplinemm/model/morphable_model.h"
#include "tsplinemm/spline/basis.h"

namespace tsplinemm::fit {

/// O (mask_g ⊙ Y) for every group g, stored densely over the operator rows that reach g.
struct MaskedModeRows {
  int modes = 0;  ///< columns: identity modes then expression modes
  /// Per group: the operator rows r that reach it (ascending).
  std::vector<std::vector<int>> rows;
  /// Per group: (3 · rows) x modes; row 3q + c is coordinate c of O_r (mask_g ⊙ Y), r = rows[q].
  std::vector<Eigen::MatrixXd> values;
  /// Pairs of groups that share operator rows, with the shared rows' positions in each.
  struct SharedRows {
    int g = 0, k = 0;             ///< g > k
    std::vector<int> in_g, in_k;  ///< positions q in rows[g] and rows[k]
  };
  std::vector<SharedRows> shared;
};

/// Modes of the model as a row-major (3n x modes) matrix: row 3i + c is coordinate c of control
/// point i; identity modes first, then expression modes when `expressions`.
Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> stacked_modes(
    const model::Model& model, bool expressions);

/// Computes O (mask_g ⊙ Y) for the groups.
/// @param op      sparse operator, rows x control points
/// @param modes   stacked_modes(model, ...)
/// @param groups  control points of each group (disjoint)
MaskedModeRows masked_mode_rows(
    const spline::SparseMatrixR& op,
    const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>& modes,
    const std::vector<std::vector<int>>& groups);

/// Adds Σ_r w_r (O_r (mask ⊙ Y))ᵀ (O_r (mask ⊙ Y)) to the lower triangle of `gram`
/// ((groups · used_modes) square, group-major), using the first `used_modes` columns.
/// @param weights per operator row (empty: all 1)
void add_masked_gram(const MaskedModeRows& rows, const Eigen::VectorXd& weights, int used_modes,
                     double scale, Eigen::MatrixXd& gram);

/// Adds Σ_c (mask_g ⊙ Y_c)ᵀ Q (mask_h ⊙ Y_c) to the lower triangle of `gram` for every pair of
/// groups: the Gram matrix of O (mask ⊙ Y) for Q = OᵀO, from the n x n form instead of the rows
/// of O (for E_s's many rows: cheaper than masked_mode_rows + add_masked_gram).
/// @param q       symmetric n x n sparse form (control points)
/// @param modes   stacked_modes(model, ...)
/// @param groups  control points of each group (disjoint)
void add_masked_quadratic_gram(
    const Eigen::SparseMatrix<double>& q,
    const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>& modes,
    const std::vector<std::vector<int>>& groups, Eigen::MatrixXd& gram);

}  // namespace tsplinemm::fit
