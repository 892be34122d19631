#pragma once
// Sparse Cholesky factorisation P A Pᵀ = L Lᵀ by supernodes (Algorithm 2's systems: 3,369
// unknowns, a factor of 530,000 nonzeros). Columns of L with the same row pattern below their
// diagonal block (a supernode) are stored and updated together as one dense panel, left-looking
// as in Ng & Peyton, "Block sparse Cholesky algorithms on advanced uniprocessor computers" (SIAM
// J. Sci. Comput. 1993): each panel gathers the updates of the panels below it as dense matrix
// products and is then factorised densely, so the work runs in Eigen's blocked kernels instead
// of one indexed scalar update at a time (Eigen::SimplicialLLT). The ordering is Eigen's AMD,
// as SimplicialLLT's, so the factor has the same nonzeros; the sums are taken in another order.
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <cstdint>
#include <vector>

namespace tsplinemm::geometry {

class SupernodalCholesky {
 public:
  /// Symbolic analysis of a's pattern (the ordering, the elimination tree, the supernodes and
  /// their row patterns, and where each entry of a goes in the factor). Only the entries on and
  /// below the diagonal are read: give both triangles or the lower one.
  void analyse(const Eigen::SparseMatrix<double>& a);

  /// Numeric factorisation; a matrix of another pattern than the analysed one is analysed first.
  /// @return false when a is not (numerically) positive definite
  bool factorise(const Eigen::SparseMatrix<double>& a);

  /// x = A⁻¹ b for the factorised A, the three columns of b solved together.
  Eigen::MatrixX3d solve(const Eigen::MatrixX3d& b) const;

  int rows() const { return n_; }
  int supernodes() const { return static_cast<int>(first_.size()) - 1; }
  /// Nonzeros of L (the diagonal included; a panel's zeros above its diagonal not counted).
  int64_t factor_nonzeros() const;
  /// Whether a matrix has been factorised (and solve() may be called).
  bool factorised() const { return factorised_; }

  /// The analysis and the factor (if any) as one array (the integers held exactly as doubles),
  /// to store with a model and adopt later. Without `with_pattern` the analysed pattern is left
  /// out (about a fifth of it): the unpacked solver solves, and analyses again if it factorises.
  Eigen::VectorXd packed(bool with_pattern = true) const;
  /// A solver equal, bit for bit, to the one that packed `packed`.
  /// @throws tsplinemm::Error for an array that packed() did not make (sizes that disagree).
  static SupernodalCholesky unpacked(const Eigen::Ref<const Eigen::VectorXd>& packed);

 private:
  int n_ = 0;
  // The analysed pattern (compressed column storage), to tell a matrix of another pattern.
  std::vector<int> pattern_outer_, pattern_inner_;
  std::vector<int> permutation_;  // new index of each original row
  // Supernode s: columns first_[s] .. first_[s + 1] - 1 of the permuted matrix, rows
  // rows_[row_begin_[s] .. row_begin_[s + 1]) (its own columns first, then those below, all
  // ascending), its dense panel (rows x columns, column major) from values_[value_begin_[s]].
  std::vector<int> first_, row_begin_, rows_, supernode_of_;
  std::vector<int64_t> value_begin_;
  std::vector<int64_t> target_;  // per entry of a: its place in values_ (-1: above the diagonal)
  std::vector<double> values_;
  bool factorised_ = false;

  // For unpacked(): every stored index inside the array it indexes.
  bool indices_fit() const;
};

}  // namespace tsplinemm::geometry
