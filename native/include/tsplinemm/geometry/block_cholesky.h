#pragma once
// Sparse Cholesky factorisation A = L Lᵀ of a symmetric positive definite matrix made of 4 x 4
// blocks (nonrigid ICP's normal equations: 4 unknowns per deformation-graph node), up-looking
// over block rows as in Davis, "Direct Methods for Sparse Linear Systems" (SIAM 2006, cs_chol)
// with 4 x 4 blocks for scalars: the same arithmetic as a scalar factorisation in the same
// order, in fixed-size block products instead of one indexed scalar update at a time. The blocks
// are taken in the given order (no fill-reducing reordering: order the nodes beforehand).
#include <Eigen/Core>
#include <vector>

namespace tsplinemm::geometry {

class BlockCholesky {
 public:
  using Block = Eigen::Matrix4d;

  /// Symbolic analysis (elimination tree, the factor's block pattern) of a block pattern given
  /// as the upper triangle by block columns: the blocks of column c are at rows[offsets[c]] ..
  /// rows[offsets[c + 1] - 1], rows ascending and each column ending with its diagonal block.
  /// @throws tsplinemm::Error for a malformed pattern.
  void analyse(const std::vector<int>& offsets, const std::vector<int>& rows);

  /// Numeric factorisation of the analysed pattern's blocks (blocks[p] = A(rows[p], c), the
  /// diagonal blocks whole and symmetric). @return false when A is not positive definite.
  bool factorise(const std::vector<Block>& blocks);

  /// x = A⁻¹ b for the factorised A (b: 4 · nodes rows, any number of columns).
  Eigen::MatrixXd solve(const Eigen::MatrixXd& b) const;

  int nodes() const { return nodes_; }
  /// Blocks of L (the diagonal included).
  int factor_blocks() const { return static_cast<int>(factor_rows_.size()); }

 private:
  int nodes_ = 0;
  std::vector<int> offsets_, rows_;  // A's upper block pattern
  std::vector<int> parent_;          // elimination tree
  // L by block columns: column j's blocks from factor_offsets_[j]; its first is L_jj⁻¹ (the
  // inverse of the lower triangular diagonal block), the others L_rj for rows r > j ascending.
  std::vector<int> factor_offsets_, factor_rows_;
  std::vector<Block> factor_;
};

}  // namespace tsplinemm::geometry
