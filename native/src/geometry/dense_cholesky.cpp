#include "tsplinemm/geometry/dense_cholesky.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <utility>
#include <vector>

namespace tsplinemm::geometry {

// Right-looking blocked Cholesky (Golub & Van Loan, Alg. 4.2.2 by blocks): factor the diagonal
// block, solve the panel below it, subtract the panel's outer product from the trailing matrix.
bool llt_in_place(Eigen::Ref<Eigen::MatrixXd> a, int block) {
  const int n = static_cast<int>(a.rows());
  block = std::max(8, block);
  for (int k = 0; k < n; k += block) {
    const int b = std::min(block, n - k);
    auto diagonal = a.block(k, k, b, b);
    {
      Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>, Eigen::Lower> llt(diagonal);
      if (llt.info() != Eigen::Success) return false;
    }
    const int m = n - k - b;
    if (m == 0) break;
    const auto l11 = a.block(k, k, b, b).triangularView<Eigen::Lower>();
    // Panel: L21 = A21 L11⁻ᵀ, by row chunks in parallel.
#pragma omp parallel for schedule(static)
    for (int r = 0; r < m; r += block) {
      auto rows = a.block(k + b + r, k, std::min(block, m - r), b);
      l11.transpose().solveInPlace<Eigen::OnTheRight>(rows);
    }
    // Trailing update A22 -= L21 L21ᵀ (lower triangle), tile by tile in parallel.
    std::vector<std::pair<int, int>> tiles;
    for (int j = 0; j < m; j += block)
      for (int i = j; i < m; i += block) tiles.emplace_back(i, j);
    const auto l21 = a.block(k + b, k, m, b);
#pragma omp parallel for schedule(dynamic, 1)
    for (int t = 0; t < static_cast<int>(tiles.size()); ++t) {
      const auto [i, j] = tiles[t];
      const int h = std::min(block, m - i), w = std::min(block, m - j);
      auto tile = a.block(k + b + i, k + b + j, h, w);
      if (i == j)
        tile.selfadjointView<Eigen::Lower>().rankUpdate(l21.middleRows(i, h), -1.0);
      else
        tile.noalias() -= l21.middleRows(i, h) * l21.middleRows(j, w).transpose();
    }
  }
  return true;
}

}  // namespace tsplinemm::geometry
