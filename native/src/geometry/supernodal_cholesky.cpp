#include "tsplinemm/geometry/supernodal_cholesky.h"

#include <omp.h>

#include <Eigen/Cholesky>
#include <Eigen/OrderingMethods>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <type_traits>

#include "tsplinemm/core/error.h"
#include "tsplinemm/geometry/elimination_tree.h"

namespace tsplinemm::geometry {
namespace {

using Sparse = Eigen::SparseMatrix<double>;
using Rows3 = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

// `a` in compressed storage (the pattern and the values read as plain arrays).
const Sparse& compressed(const Sparse& a, Sparse& copy) {
  if (a.isCompressed()) return a;
  copy = a;
  copy.makeCompressed();
  return copy;
}

bool same_pattern(const Sparse& a, const std::vector<int>& outer, const std::vector<int>& inner) {
  const int n = static_cast<int>(a.cols());
  return static_cast<int>(outer.size()) == n + 1 && a.rows() == n &&
         std::equal(outer.begin(), outer.end(), a.outerIndexPtr()) &&
         static_cast<int64_t>(inner.size()) == a.nonZeros() &&
         std::equal(inner.begin(), inner.end(), a.innerIndexPtr());
}

// Eigen runs a product of more than ~50,000 multiply-adds on every OpenMP thread. The panels'
// products are too small to gain from it, and the factorisations and solves run beside other
// work (Algorithm 2 factorises one matrix per core): one thread, for the calling thread only
// (the setting is per thread).
class OneEigenThread {
 public:
  OneEigenThread() : saved_(omp_get_max_threads()) { omp_set_num_threads(1); }
  ~OneEigenThread() { omp_set_num_threads(saved_); }
  OneEigenThread(const OneEigenThread&) = delete;
  OneEigenThread& operator=(const OneEigenThread&) = delete;

 private:
  int saved_;
};

}  // namespace

void SupernodalCholesky::analyse(const Sparse& input) {
  if (input.rows() != input.cols()) throw Error("SupernodalCholesky: the matrix is not square");
  Sparse copy;
  const Sparse& a = compressed(input, copy);
  const int n = static_cast<int>(a.rows());
  n_ = n;
  factorised_ = false;
  pattern_outer_.assign(a.outerIndexPtr(), a.outerIndexPtr() + n + 1);
  pattern_inner_.assign(a.innerIndexPtr(), a.innerIndexPtr() + a.nonZeros());
  // Eigen's AMD on the whole symmetric pattern, as SimplicialLLT orders (it gives the inverse).
  {
    const Sparse full = a.selfadjointView<Eigen::Lower>();
    Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> inverse;
    Eigen::AMDOrdering<int>()(full, inverse);
    const Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> p = inverse.inverse();
    permutation_.assign(p.indices().data(), p.indices().data() + n);
  }
  // The permuted matrix's strict upper triangle by columns: above[k] the rows i < k.
  std::vector<int> above_begin(n + 1, 0), above;
  const auto for_lower_entries = [&](auto&& visit) {
    for (int j = 0; j < n; ++j)
      for (int k = a.outerIndexPtr()[j]; k < a.outerIndexPtr()[j + 1]; ++k) {
        const int i = a.innerIndexPtr()[k];
        if (i < j) continue;
        const int pi = permutation_[i], pj = permutation_[j];
        visit(k, std::max(pi, pj), std::min(pi, pj));
      }
  };
  for_lower_entries([&](int, int row, int col) {
    if (row != col) ++above_begin[row + 1];
  });
  for (int k = 0; k < n; ++k) above_begin[k + 1] += above_begin[k];
  above.resize(above_begin[n]);
  {
    std::vector<int> at(above_begin.begin(), above_begin.end() - 1);
    for_lower_entries([&](int, int row, int col) {
      if (row != col) above[at[row]++] = col;
    });
  }
  const std::vector<int> parent = elimination_tree(above_begin, above);
  // L's pattern by columns: row k of L is the subtree of the elimination tree that the rows
  // above[k] reach (cs_ereach); counted first, then filled in ascending row order.
  std::vector<int> mark(n, -1);
  const auto for_row_of_l = [&](int k, auto&& visit) {
    mark[k] = k;
    for (int p = above_begin[k]; p < above_begin[k + 1]; ++p)
      for (int i = above[p]; mark[i] != k; i = parent[i]) {
        mark[i] = k;
        visit(i);
      }
  };
  std::vector<int> count(n, 1);
  for (int k = 0; k < n; ++k) for_row_of_l(k, [&](int j) { ++count[j]; });
  // Supernodes: column j + 1 joins j's when it is j's parent and j's pattern is its own plus j.
  first_.clear();
  for (int j = 0; j < n; ++j)
    if (j == 0 || parent[j - 1] != j || count[j - 1] != count[j] + 1) first_.push_back(j);
  first_.push_back(n);
  const int supernodes = static_cast<int>(first_.size()) - 1;
  supernode_of_.resize(n);
  row_begin_.assign(supernodes + 1, 0);
  value_begin_.assign(supernodes + 1, 0);
  for (int s = 0; s < supernodes; ++s) {
    const int f = first_[s], width = first_[s + 1] - f;
    for (int j = f; j < first_[s + 1]; ++j) supernode_of_[j] = s;
    row_begin_[s + 1] = row_begin_[s] + count[f];
    value_begin_[s + 1] = value_begin_[s] + static_cast<int64_t>(count[f]) * width;
  }
  // A supernode's rows are its first column's pattern: filled in ascending row order.
  rows_.resize(row_begin_[supernodes]);
  {
    std::vector<int> at(row_begin_.begin(), row_begin_.end() - 1);
    for (int s = 0; s < supernodes; ++s) rows_[at[s]++] = first_[s];
    std::fill(mark.begin(), mark.end(), -1);
    for (int k = 0; k < n; ++k)
      for_row_of_l(k, [&](int j) {
        const int s = supernode_of_[j];
        if (first_[s] == j) rows_[at[s]++] = k;
      });
  }
  // Where each entry of a on or below the diagonal goes in the panels: the entries taken by
  // supernode, each supernode's rows numbered once.
  target_.assign(a.nonZeros(), -1);
  {
    std::vector<int> bucket_begin(supernodes + 1, 0);
    for_lower_entries([&](int, int, int col) { ++bucket_begin[supernode_of_[col] + 1]; });
    for (int s = 0; s < supernodes; ++s) bucket_begin[s + 1] += bucket_begin[s];
    std::vector<int> at(bucket_begin.begin(), bucket_begin.end() - 1);
    std::vector<std::array<int, 3>> bucket(bucket_begin[supernodes]);  // entry, row, column
    for_lower_entries([&](int k, int row, int col) {
      bucket[at[supernode_of_[col]]++] = {k, row, col};
    });
    std::vector<int> relative(n, 0);
    for (int s = 0; s < supernodes; ++s) {
      const int m = row_begin_[s + 1] - row_begin_[s];
      for (int i = 0; i < m; ++i) relative[rows_[row_begin_[s] + i]] = i;
      for (int e = bucket_begin[s]; e < bucket_begin[s + 1]; ++e) {
        const auto [k, row, col] = bucket[e];
        target_[k] = value_begin_[s] + static_cast<int64_t>(col - first_[s]) * m + relative[row];
      }
    }
  }
  values_.assign(value_begin_.back(), 0.0);
}

bool SupernodalCholesky::factorise(const Sparse& input) {
  Sparse copy;
  const Sparse& a = compressed(input, copy);
  if (!same_pattern(a, pattern_outer_, pattern_inner_)) analyse(a);
  factorised_ = false;
  const OneEigenThread one_thread;
  std::fill(values_.begin(), values_.end(), 0.0);
  const double* value = a.valuePtr();
  for (size_t k = 0; k < target_.size(); ++k)
    if (target_[k] >= 0) values_[target_[k]] += value[k];
  // Left-looking: before panel s is factorised, every panel d with rows in s's columns adds
  // -L_d[rows ≥ s's first] L_d[rows in s's columns]ᵀ. The panels waiting for s are linked from
  // head[s]; after its update d moves on to the supernode of its next row below s's columns.
  const int supernodes = this->supernodes();
  std::vector<int> head(supernodes, -1), next(supernodes, -1), position(supernodes, 0);
  std::vector<int> relative(n_, 0);
  std::vector<double> scratch;
  const auto link = [&](int d, int row_index) {
    position[d] = row_index;
    const int t = supernode_of_[rows_[row_begin_[d] + row_index]];
    next[d] = head[t];
    head[t] = d;
  };
  for (int s = 0; s < supernodes; ++s) {
    const int f = first_[s], width = first_[s + 1] - f;
    const int* rs = rows_.data() + row_begin_[s];
    const int m = row_begin_[s + 1] - row_begin_[s];
    Eigen::Map<Eigen::MatrixXd> panel(values_.data() + value_begin_[s], m, width);
    for (int i = 0; i < m; ++i) relative[rs[i]] = i;
    for (int d = head[s]; d != -1;) {
      const int after = next[d];
      const int* rd = rows_.data() + row_begin_[d];
      const int md = row_begin_[d + 1] - row_begin_[d];
      const int p = position[d];
      int q = p;
      while (q < md && rd[q] < f + width) ++q;
      const Eigen::Map<const Eigen::MatrixXd> ld(values_.data() + value_begin_[d], md,
                                                 first_[d + 1] - first_[d]);
      const int below = md - p, columns = q - p;
      if (scratch.size() < static_cast<size_t>(below) * columns)
        scratch.resize(static_cast<size_t>(below) * columns);
      Eigen::Map<Eigen::MatrixXd> update(scratch.data(), below, columns);
      update.noalias() = ld.bottomRows(below) * ld.middleRows(p, columns).transpose();
      for (int c = 0; c < columns; ++c) {
        double* target = panel.col(rd[p + c] - f).data();
        for (int r = c; r < below; ++r) target[relative[rd[p + r]]] -= update(r, c);
      }
      if (q < md) link(d, q);
      d = after;
    }
    Eigen::Ref<Eigen::MatrixXd> top = panel.topRows(width);
    const Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>> llt(top);
    if (llt.info() != Eigen::Success) return false;
    if (m > width) {
      auto rest = panel.bottomRows(m - width);
      top.transpose().triangularView<Eigen::Upper>().solveInPlace<Eigen::OnTheRight>(rest);
      link(s, width);
    }
  }
  factorised_ = true;
  return true;
}

Eigen::MatrixX3d SupernodalCholesky::solve(const Eigen::MatrixX3d& b) const {
  if (!factorised_) throw Error("SupernodalCholesky: solve before a successful factorisation");
  if (b.rows() != n_) throw Error("SupernodalCholesky: the right-hand side has the wrong size");
  // Column by column through each panel, as a simplicial solve, the three right-hand sides of a
  // row side by side: the solves read L once each way, and memory, not arithmetic, bounds them.
  Rows3 rows(n_, 3);
  for (int i = 0; i < n_; ++i) rows.row(permutation_[i]) = b.row(i);
  double* x = rows.data();
  const int supernodes = this->supernodes();
  // L y = P b.
  for (int s = 0; s < supernodes; ++s) {
    const int f = first_[s], width = first_[s + 1] - f;
    const int m = row_begin_[s + 1] - row_begin_[s];
    const int* rs = rows_.data() + row_begin_[s];
    for (int j = 0; j < width; ++j) {
      const double* column = values_.data() + value_begin_[s] + static_cast<int64_t>(j) * m;
      double* xj = x + 3 * (f + j);
      const double y0 = xj[0] / column[j], y1 = xj[1] / column[j], y2 = xj[2] / column[j];
      xj[0] = y0;
      xj[1] = y1;
      xj[2] = y2;
      for (int i = j + 1; i < m; ++i) {
        double* xi = x + 3 * rs[i];
        xi[0] -= column[i] * y0;
        xi[1] -= column[i] * y1;
        xi[2] -= column[i] * y2;
      }
    }
  }
  // Lᵀ z = y, from the last column back.
  for (int s = supernodes - 1; s >= 0; --s) {
    const int f = first_[s], width = first_[s + 1] - f;
    const int m = row_begin_[s + 1] - row_begin_[s];
    const int* rs = rows_.data() + row_begin_[s];
    for (int j = width - 1; j >= 0; --j) {
      const double* column = values_.data() + value_begin_[s] + static_cast<int64_t>(j) * m;
      double* xj = x + 3 * (f + j);
      double s0 = xj[0], s1 = xj[1], s2 = xj[2];
      for (int i = j + 1; i < m; ++i) {
        const double* xi = x + 3 * rs[i];
        s0 -= column[i] * xi[0];
        s1 -= column[i] * xi[1];
        s2 -= column[i] * xi[2];
      }
      xj[0] = s0 / column[j];
      xj[1] = s1 / column[j];
      xj[2] = s2 / column[j];
    }
  }
  Eigen::MatrixX3d out(n_, 3);
  for (int i = 0; i < n_; ++i) out.row(i) = rows.row(permutation_[i]);
  return out;
}

int64_t SupernodalCholesky::factor_nonzeros() const {
  int64_t total = 0;
  for (int s = 0; s < supernodes(); ++s) {
    const int64_t width = first_[s + 1] - first_[s], m = row_begin_[s + 1] - row_begin_[s];
    total += width * (width + 1) / 2 + (m - width) * width;
  }
  return total;
}

namespace {

// packed(): a format number, the unknowns, whether factorised, then each array as its length
// and its entries.
constexpr double kPackedFormat = 1;

template <typename T>
void put(std::vector<double>& out, const std::vector<T>& values) {
  out.push_back(static_cast<double>(values.size()));
  out.insert(out.end(), values.begin(), values.end());
}

template <typename T>
std::vector<T> take(const Eigen::Ref<const Eigen::VectorXd>& in, Eigen::Index& at) {
  const auto fail = [] { throw Error("SupernodalCholesky: the packed solver is damaged"); };
  if (at >= in.size()) fail();
  const double count = in(at++);
  if (!(count >= 0) || count > static_cast<double>(in.size() - at)) fail();
  std::vector<T> values(static_cast<size_t>(count));
  for (T& v : values) {
    const double x = in(at++);
    // Integers only where they fit (a cast of anything else is undefined).
    if constexpr (std::is_integral_v<T>)
      if (!(x >= -1 && x <= static_cast<double>(std::numeric_limits<T>::max()) &&
            x == std::floor(x)))
        fail();
    v = static_cast<T>(x);
  }
  return values;
}

}  // namespace

// Every index a solve or a factorisation follows stays inside its array: the permutation is
// one, the supernodes tile the columns in order, each panel's rows are its columns' and rows
// below them, its values sit where its size says, and the entries of a land inside the factor.
bool SupernodalCholesky::indices_fit() const {
  const int n = n_, supernodes = static_cast<int>(first_.size()) - 1;
  std::vector<char> seen(n, 0);
  for (int p : permutation_) {
    if (p < 0 || p >= n || seen[p]) return false;
    seen[p] = 1;
  }
  if (first_.front() != 0 || first_.back() != n || row_begin_.front() != 0 ||
      value_begin_.front() != 0)
    return false;
  for (int sn = 0; sn < supernodes; ++sn) {
    const int width = first_[sn + 1] - first_[sn], m = row_begin_[sn + 1] - row_begin_[sn];
    if (width < 1 || m < width ||
        value_begin_[sn + 1] - value_begin_[sn] != static_cast<int64_t>(m) * width)
      return false;
    for (int k = row_begin_[sn]; k < row_begin_[sn + 1]; ++k) {
      const int row = rows_[k];
      if (row < 0 || row >= n || (k > row_begin_[sn] && row <= rows_[k - 1])) return false;
      if (k - row_begin_[sn] < width && row != first_[sn] + (k - row_begin_[sn])) return false;
    }
  }
  for (int c = 0; c < n; ++c)
    if (supernode_of_[c] < 0 || supernode_of_[c] >= supernodes || c < first_[supernode_of_[c]] ||
        c >= first_[supernode_of_[c] + 1])
      return false;
  for (int64_t t : target_)
    if (t < -1 || t >= static_cast<int64_t>(values_.size())) return false;
  for (size_t j = 0; j + 1 < pattern_outer_.size(); ++j)
    if (pattern_outer_[j] < 0 || pattern_outer_[j] > pattern_outer_[j + 1]) return false;
  for (int i : pattern_inner_)
    if (i < 0 || i >= n) return false;
  return true;
}

Eigen::VectorXd SupernodalCholesky::packed(bool with_pattern) const {
  std::vector<double> out{kPackedFormat, static_cast<double>(n_), factorised_ ? 1.0 : 0.0};
  const std::vector<int> none;
  put(out, with_pattern ? pattern_outer_ : none);
  put(out, with_pattern ? pattern_inner_ : none);
  put(out, permutation_);
  put(out, first_);
  put(out, row_begin_);
  put(out, rows_);
  put(out, supernode_of_);
  put(out, value_begin_);
  put(out, with_pattern ? target_ : std::vector<int64_t>());
  put(out, factorised_ ? values_ : std::vector<double>());
  return Eigen::Map<const Eigen::VectorXd>(out.data(), static_cast<Eigen::Index>(out.size()));
}

SupernodalCholesky SupernodalCholesky::unpacked(const Eigen::Ref<const Eigen::VectorXd>& packed) {
  if (packed.size() < 3 || packed(0) != kPackedFormat)
    throw Error("SupernodalCholesky: the packed solver is of another format");
  if (!(packed(1) >= 0 && packed(1) <= std::numeric_limits<int>::max() &&
        packed(1) == std::floor(packed(1))))
    throw Error("SupernodalCholesky: the packed solver is damaged");
  SupernodalCholesky s;
  s.n_ = static_cast<int>(packed(1));
  s.factorised_ = packed(2) != 0;
  Eigen::Index at = 3;
  s.pattern_outer_ = take<int>(packed, at);
  s.pattern_inner_ = take<int>(packed, at);
  s.permutation_ = take<int>(packed, at);
  s.first_ = take<int>(packed, at);
  s.row_begin_ = take<int>(packed, at);
  s.rows_ = take<int>(packed, at);
  s.supernode_of_ = take<int>(packed, at);
  s.value_begin_ = take<int64_t>(packed, at);
  s.target_ = take<int64_t>(packed, at);
  s.values_ = take<double>(packed, at);
  if (!s.factorised_ && s.values_.empty() && !s.value_begin_.empty())
    s.values_.assign(static_cast<size_t>(std::max<int64_t>(0, s.value_begin_.back())), 0.0);
  const size_t n = static_cast<size_t>(s.n_), supernodes = s.first_.size();
  // (Without the pattern, a factorise() analyses again: its pattern is never the empty one.)
  const bool with_pattern = !s.pattern_outer_.empty();
  const bool consistent =
      at == packed.size() && s.n_ >= 0 && (!with_pattern || s.pattern_outer_.size() == n + 1) &&
      s.permutation_.size() == n && s.supernode_of_.size() == n && supernodes >= 1 &&
      s.row_begin_.size() == supernodes && s.value_begin_.size() == supernodes &&
      (with_pattern ? static_cast<int64_t>(s.pattern_inner_.size()) == s.pattern_outer_.back()
                    : s.pattern_inner_.empty()) &&
      s.target_.size() == s.pattern_inner_.size() &&
      static_cast<int64_t>(s.rows_.size()) == s.row_begin_.back() &&
      static_cast<int64_t>(s.values_.size()) == s.value_begin_.back();
  if (!consistent || !s.indices_fit())
    throw Error("SupernodalCholesky: the packed solver is damaged");
  return s;
}

}  // namespace tsplinemm::geometry
