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

using RowMajorModes = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// O (mask_g ⊙ Y) for every group g, stored densely over the operator rows that reach g (or
/// only where they are: the rows are then computed from O and Y where needed).
struct MaskedModeRows {
  int modes = 0;  ///< columns: identity modes then expression modes
  /// Per group: the operator rows r that reach it (ascending).
  std::vector<std::vector<int>> rows;
  /// Per group: (3 · rows) x modes; row 3q + c is coordinate c of O_r (mask_g ⊙ Y), r = rows[q].
  /// Empty when made without values: masked_rows computes them, bit for bit the same.
  std::vector<Eigen::MatrixXd> values;
  std::vector<int> group_of;  ///< the group of each column of O (-1: none)
  /// Pairs of groups that share operator rows, with the shared rows' positions in each.
  struct SharedRows {
    int g = 0, k = 0;             ///< g > k
    std::vector<int> in_g, in_k;  ///< positions q in rows[g] and rows[k]
  };
  std::vector<SharedRows> shared;
};

/// Modes of the model as a row-major (3n x modes) matrix: row 3i + c is coordinate c of control
/// point i; identity modes first, then expression modes when `expressions`.
RowMajorModes stacked_modes(const model::Model& model, bool expressions);

/// What the rows of a MaskedModeRows are computed from: O and the stacked modes Y.
struct MaskedModeSource {
  const spline::SparseMatrixR& op;
  const RowMajorModes& modes;
};

/// Computes O (mask_g ⊙ Y) for the groups (without `values`: only which rows reach which group,
/// ~60 MB less for the default model's data rows).
/// @param op      sparse operator, rows x control points
/// @param modes   stacked_modes(model, ...)
/// @param groups  control points of each group (disjoint)
MaskedModeRows masked_mode_rows(const spline::SparseMatrixR& op, const RowMajorModes& modes,
                                const std::vector<std::vector<int>>& groups, bool values = true);

/// The rows of group g at positions `at` of rows.rows[g] (3 per position: coordinate rows), the
/// first `used_modes` columns, each scaled by √w of its operator row (weights empty: 1), into
/// the top 3 · at.size() rows of `out` (resized when smaller or of other columns; reused
/// across calls: no fresh pages per round). From rows.values, or computed from `source`.
void masked_rows(const MaskedModeRows& rows, const MaskedModeSource& source, int g,
                 const std::vector<int>& at, const Eigen::VectorXd& weights, int used_modes,
                 Eigen::MatrixXd& out);

/// Adds Σ_r w_r (O_r (mask ⊙ Y))ᵀ (O_r (mask ⊙ Y)) to the lower triangle of `gram`
/// ((groups · used_modes) square, group-major), using the first `used_modes` columns.
/// @param weights per operator row (empty: all 1)
void add_masked_gram(const MaskedModeRows& rows, const MaskedModeSource& source,
                     const Eigen::VectorXd& weights, int used_modes, double scale,
                     Eigen::MatrixXd& gram);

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
