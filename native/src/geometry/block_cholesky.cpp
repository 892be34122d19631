#include "tsplinemm/geometry/block_cholesky.h"

#include <Eigen/Cholesky>
#include <string>

#include "tsplinemm/core/error.h"
#include "tsplinemm/geometry/elimination_tree.h"

namespace tsplinemm::geometry {
namespace {

// The pattern of row k of L in topological order (stack[top..n)), by walking the elimination
// tree up from each nonzero of A's column k (cs_ereach). `marked` is all false on entry and exit.
int row_pattern(int k, const std::vector<int>& offsets, const std::vector<int>& rows,
                const std::vector<int>& parent, std::vector<char>& marked, std::vector<int>& stack,
                std::vector<int>& path) {
  const int n = static_cast<int>(parent.size());
  int top = n;
  marked[k] = 1;
  for (int p = offsets[k]; p < offsets[k + 1]; ++p) {
    int len = 0;
    for (int i = rows[p]; !marked[i]; i = parent[i]) {
      path[len++] = i;
      marked[i] = 1;
    }
    while (len > 0) stack[--top] = path[--len];
  }
  for (int p = top; p < n; ++p) marked[stack[p]] = 0;
  marked[k] = 0;
  return top;
}

}  // namespace

void BlockCholesky::analyse(const std::vector<int>& offsets, const std::vector<int>& rows) {
  if (offsets.empty() || offsets.front() != 0 || offsets.back() != static_cast<int>(rows.size()))
    throw Error("BlockCholesky: the column offsets do not match the rows");
  const int n = static_cast<int>(offsets.size()) - 1;
  for (int c = 0; c < n; ++c) {
    if (offsets[c + 1] <= offsets[c] || rows[offsets[c + 1] - 1] != c)
      throw Error("BlockCholesky: block column " + std::to_string(c) +
                  " does not end with its diagonal block");
    for (int p = offsets[c]; p + 1 < offsets[c + 1]; ++p)
      if (rows[p] < 0 || rows[p] >= rows[p + 1])
        throw Error("BlockCholesky: the rows of block column " + std::to_string(c) +
                    " are not ascending above the diagonal");
  }
  nodes_ = n;
  offsets_ = offsets;
  rows_ = rows;
  parent_ = elimination_tree(offsets, rows);
  // Column counts of L, then its row indices (each column's in ascending order, as rows come).
  std::vector<int> count(n, 1);  // the diagonal
  std::vector<char> marked(n, 0);
  std::vector<int> stack(n), path(n);
  for (int k = 0; k < n; ++k)
    for (int top = row_pattern(k, offsets, rows, parent_, marked, stack, path); top < n; ++top)
      ++count[stack[top]];
  factor_offsets_.assign(n + 1, 0);
  for (int j = 0; j < n; ++j) factor_offsets_[j + 1] = factor_offsets_[j] + count[j];
  factor_rows_.assign(factor_offsets_[n], 0);
  std::vector<int> fill(factor_offsets_.begin(), factor_offsets_.end() - 1);
  for (int k = 0; k < n; ++k) {
    factor_rows_[fill[k]++] = k;
    for (int top = row_pattern(k, offsets, rows, parent_, marked, stack, path); top < n; ++top)
      factor_rows_[fill[stack[top]]++] = k;
  }
  factor_.assign(factor_rows_.size(), Block::Zero());
}

// Row k of L from column k of A: X = A(:, k) over the row's pattern; for each i of it in
// topological order L_kiᵀ = L_ii⁻¹ X_i, then X_r -= L_ri L_kiᵀ for the rows r > i of column i
// (those below k are not there yet), and L_kk = chol(A_kk - Σ_i L_ki L_kiᵀ).
bool BlockCholesky::factorise(const std::vector<Block>& blocks) {
  const int n = nodes_;
  if (blocks.size() != rows_.size())
    throw Error("BlockCholesky: " + std::to_string(blocks.size()) + " blocks for a pattern of " +
                std::to_string(rows_.size()));
  std::vector<Block> x(n, Block::Zero());
  std::vector<int> next(factor_offsets_.begin(), factor_offsets_.end() - 1);  // next free slot
  std::vector<char> marked(n, 0);
  std::vector<int> stack(n), path(n);
  for (int k = 0; k < n; ++k) {
    const int top = row_pattern(k, offsets_, rows_, parent_, marked, stack, path);
    for (int p = offsets_[k]; p + 1 < offsets_[k + 1]; ++p) x[rows_[p]] = blocks[p];
    Block d = blocks[offsets_[k + 1] - 1];
    for (int t = top; t < n; ++t) {
      const int i = stack[t];
      const Block lki_t = factor_[factor_offsets_[i]] * x[i];  // L_kiᵀ
      x[i].setZero();
      for (int p = factor_offsets_[i] + 1; p < next[i]; ++p)
        x[factor_rows_[p]].noalias() -= factor_[p] * lki_t;
      d.noalias() -= lki_t.transpose() * lki_t;
      factor_[next[i]++] = lki_t.transpose();
    }
    const Eigen::LLT<Block> llt(d);
    if (llt.info() != Eigen::Success) return false;
    const Block l = llt.matrixL();
    factor_[next[k]++] = l.triangularView<Eigen::Lower>().solve(Block::Identity());
  }
  return true;
}

// L y = b forward (y_j = L_jj⁻¹ b_j, b_r -= L_rj y_j), then Lᵀ x = y backward.
Eigen::MatrixXd BlockCholesky::solve(const Eigen::MatrixXd& b) const {
  const int n = nodes_;
  if (b.rows() != 4 * n)
    throw Error("BlockCholesky::solve: " + std::to_string(b.rows()) + " rows for " +
                std::to_string(4 * n) + " unknowns");
  Eigen::MatrixXd x = b;
  Eigen::Matrix<double, 4, Eigen::Dynamic> y(4, b.cols());
  for (int j = 0; j < n; ++j) {
    y.noalias() = factor_[factor_offsets_[j]] * x.middleRows<4>(4 * j);
    x.middleRows<4>(4 * j) = y;
    for (int p = factor_offsets_[j] + 1; p < factor_offsets_[j + 1]; ++p)
      x.middleRows<4>(4 * factor_rows_[p]).noalias() -= factor_[p] * y;
  }
  for (int j = n - 1; j >= 0; --j) {
    y = x.middleRows<4>(4 * j);
    for (int p = factor_offsets_[j] + 1; p < factor_offsets_[j + 1]; ++p)
      y.noalias() -= factor_[p].transpose() * x.middleRows<4>(4 * factor_rows_[p]);
    x.middleRows<4>(4 * j).noalias() = factor_[factor_offsets_[j]].transpose() * y;
  }
  return x;
}

}  // namespace tsplinemm::geometry
