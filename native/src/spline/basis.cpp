#include "tsplinemm/spline/basis.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <string>

#include "tsplinemm/core/error.h"

namespace tsplinemm::spline {
namespace {

constexpr int kLocatorLeafCells = 8;
constexpr int kLocatorMaxDepth = 24;

// Half-open containment [lo, hi), closed at the domain's upper end.
inline bool in_interval(double x, double lo, double hi, double domain_hi) {
  return x >= lo && (x < hi || (x == hi && hi == domain_hi));
}

inline bool overlaps(const Rect& a, const Rect& b) {
  return a.s0 < b.s1 && b.s0 < a.s1 && a.t0 < b.t1 && b.t0 < a.t1;
}

int derivative_order(BasisQuantity q) {
  switch (q) {
    case BasisQuantity::value:
    case BasisQuantity::raw_value:
      return 0;
    case BasisQuantity::d_s:
    case BasisQuantity::d_t:
      return 1;
    default:
      return 2;
  }
}

// Raw tensor-product values B, B_s, B_t, B_ss, B_tt, B_st of one blending function.
struct RawTerms {
  double b, bs, bt, bss, btt, bst;
};

// Rational basis b_i = B_i / W, W = sum_k B_k (paper Eq. 1), by the quotient rule.
double rational(BasisQuantity q, const RawTerms& r, const RawTerms& w) {
  const double iw = 1.0 / w.b;
  switch (q) {
    case BasisQuantity::raw_value:
      return r.b;
    case BasisQuantity::value:
      return r.b * iw;
    case BasisQuantity::d_s:
      return (r.bs - r.b * w.bs * iw) * iw;
    case BasisQuantity::d_t:
      return (r.bt - r.b * w.bt * iw) * iw;
    case BasisQuantity::d_ss:
      return (r.bss - (2 * r.bs * w.bs + r.b * w.bss) * iw + 2 * r.b * w.bs * w.bs * iw * iw) * iw;
    case BasisQuantity::d_tt:
      return (r.btt - (2 * r.bt * w.bt + r.b * w.btt) * iw + 2 * r.b * w.bt * w.bt * iw * iw) * iw;
    case BasisQuantity::d_st:
      return (r.bst - (r.bs * w.bt + r.bt * w.bs + r.b * w.bst) * iw +
              2 * r.b * w.bs * w.bt * iw * iw) *
             iw;
    case BasisQuantity::laplacian:
      return rational(BasisQuantity::d_ss, r, w) + rational(BasisQuantity::d_tt, r, w);
  }
  return 0;
}

}  // namespace

Basis::Basis(const TMesh& tmesh) : tmesh_(tmesh) {
  if (tmesh_.cells.empty() || tmesh_.knots.rows() == 0) throw Error("the T-mesh is empty");
  build_locator();
  for (int i = 0; i < tmesh_.control_points(); ++i) {
    poly_s_.emplace_back(tmesh_.local_s(i));
    poly_t_.emplace_back(tmesh_.local_t(i));
  }
  // Candidates of a cell: the control points whose support rectangle overlaps it.
  candidates_.assign(tmesh_.cells.size(), {});
  std::vector<int> stack;
  for (int i = 0; i < tmesh_.control_points(); ++i) {
    const Rect support{tmesh_.knot_s(i, 0), tmesh_.knot_t(i, 0), tmesh_.knot_s(i, 4),
                       tmesh_.knot_t(i, 4)};
    stack.assign(1, 0);
    while (!stack.empty()) {
      const LocatorNode& node = nodes_[stack.back()];
      stack.pop_back();
      if (!overlaps(node.box, support)) continue;
      if (node.first_child >= 0) {
        for (int k = 0; k < 4; ++k) stack.push_back(node.first_child + k);
        continue;
      }
      for (int c : node.cells) {
        if (overlaps(tmesh_.cells[c], support) &&
            (candidates_[c].empty() || candidates_[c].back() != i))
          candidates_[c].push_back(i);
      }
    }
  }
}

// A quad-tree over the cells (for hand-made meshes as well as quad-tree ones): point location
// in O(depth) instead of a scan over all cells.
void Basis::build_locator() {
  nodes_.clear();
  nodes_.push_back({tmesh_.domain, -1, {}});
  nodes_[0].cells.resize(tmesh_.cells.size());
  for (size_t c = 0; c < tmesh_.cells.size(); ++c) nodes_[0].cells[c] = static_cast<int>(c);
  std::vector<std::pair<int, int>> todo{{0, 0}};
  while (!todo.empty()) {
    const auto [index, depth] = todo.back();
    todo.pop_back();
    if (static_cast<int>(nodes_[index].cells.size()) <= kLocatorLeafCells ||
        depth >= kLocatorMaxDepth)
      continue;
    const Rect b = nodes_[index].box;
    const double sm = 0.5 * (b.s0 + b.s1), tm = 0.5 * (b.t0 + b.t1);
    const Rect boxes[4] = {
        {b.s0, b.t0, sm, tm}, {sm, b.t0, b.s1, tm}, {b.s0, tm, sm, b.t1}, {sm, tm, b.s1, b.t1}};
    const int first = static_cast<int>(nodes_.size());
    std::vector<int> cells = std::move(nodes_[index].cells);
    nodes_[index].cells.clear();
    nodes_[index].first_child = first;
    for (const Rect& box : boxes) {
      LocatorNode child{box, -1, {}};
      for (int c : cells)
        if (overlaps(tmesh_.cells[c], box)) child.cells.push_back(c);
      nodes_.push_back(std::move(child));
    }
    for (int k = 0; k < 4; ++k) todo.push_back({first + k, depth + 1});
  }
}

int Basis::locate(double s, double t) const {
  const Rect& d = tmesh_.domain;
  if (!in_interval(s, d.s0, d.s1, d.s1) || !in_interval(t, d.t0, d.t1, d.t1)) return -1;
  int index = 0;
  while (nodes_[index].first_child >= 0) {
    const Rect& b = nodes_[index].box;
    const double sm = 0.5 * (b.s0 + b.s1), tm = 0.5 * (b.t0 + b.t1);
    index = nodes_[index].first_child + (s >= sm ? 1 : 0) + (t >= tm ? 2 : 0);
  }
  for (int c : nodes_[index].cells) {
    const Rect& r = tmesh_.cells[c];
    if (in_interval(s, r.s0, r.s1, d.s1) && in_interval(t, r.t0, r.t1, d.t1)) return c;
  }
  return -1;
}

std::vector<SparseMatrixR> Basis::matrices(const Eigen::MatrixX2d& params,
                                           const std::vector<BasisQuantity>& quantities) const {
  std::vector<SparseMatrixR> out;
  matrices_into(params, quantities, out);
  return out;
}

namespace {
// Per-thread rows of a basis matrix under construction; kept between calls (thread_local) so
// repeated builds reuse memory instead of faulting in fresh pages.
struct RowBlock {
  std::vector<int> cols, counts;
  std::vector<double> vals;
};
}  // namespace

void Basis::matrices_into(const Eigen::MatrixX2d& params,
                          const std::vector<BasisQuantity>& quantities,
                          std::vector<SparseMatrixR>& out) const {
  const int m = static_cast<int>(params.rows());
  const int nq = static_cast<int>(quantities.size());
  const int n = tmesh_.control_points();
  out.resize(nq);
  if (nq == 0) return;
  int order = 0;
  for (BasisQuantity q : quantities) order = std::max(order, derivative_order(q));
  if (!params.allFinite()) throw Error("parameter points contain NaN or infinite values");
  const bool value_only = (nq == 1 && quantities[0] == BasisQuantity::value);

  // Each thread fills a contiguous block of rows; blocks are concatenated in order, so the
  // result is deterministic and needs no sorting.
  const int threads = std::max(1, std::min(omp_get_max_threads(), m / 2048 + 1));
  std::vector<RowBlock*> blocks(threads);
  std::string failure;
#pragma omp parallel num_threads(threads)
  {
    const int tid = omp_get_thread_num();
    const int begin = static_cast<int>(static_cast<long>(m) * tid / threads);
    const int end = static_cast<int>(static_cast<long>(m) * (tid + 1) / threads);
    static thread_local RowBlock block;
    blocks[tid] = &block;
    auto& cols = block.cols;
    auto& vals = block.vals;
    auto& counts = block.counts;
    cols.clear();
    vals.clear();
    counts.clear();
    static thread_local std::vector<RawTerms> raw;
    static thread_local std::vector<int> idx;
    const Rect& d = tmesh_.domain;
    for (int j = begin; j < end; ++j) {
      const double s = params(j, 0), t = params(j, 1);
      const int cell = locate(s, t);
      if (cell < 0) {
#pragma omp critical
        failure = "parameter point " + std::to_string(j) + " (" + std::to_string(s) + ", " +
                  std::to_string(t) + ") lies outside the T-mesh domain";
        counts.push_back(0);
        continue;
      }
      raw.clear();
      idx.clear();
      RawTerms w{0, 0, 0, 0, 0, 0};
      const bool s_end = (s == d.s1), t_end = (t == d.t1);
      if (order == 0) {
        // Fast path for values only (the common case: fitting and surface evaluation).
        for (int i : candidates_[cell]) {
          const double b = poly_s_[i](s, s_end, 0).value;
          if (b == 0) continue;
          const double bt = b * poly_t_[i](t, t_end, 0).value;
          if (bt == 0) continue;
          w.b += bt;
          raw.push_back({bt, 0, 0, 0, 0, 0});
          idx.push_back(i);
        }
      } else {
        for (int i : candidates_[cell]) {
          const BSplineValue ns = poly_s_[i](s, s_end, order);
          if (ns.value == 0 && ns.d1 == 0 && ns.d2 == 0) continue;
          const BSplineValue nt = poly_t_[i](t, t_end, order);
          if (nt.value == 0 && nt.d1 == 0 && nt.d2 == 0) continue;
          const RawTerms r{ns.value * nt.value, ns.d1 * nt.value, ns.value * nt.d1,
                           ns.d2 * nt.value,    ns.value * nt.d2, ns.d1 * nt.d1};
          w.b += r.b;
          w.bs += r.bs;
          w.bt += r.bt;
          w.bss += r.bss;
          w.btt += r.btt;
          w.bst += r.bst;
          raw.push_back(r);
          idx.push_back(i);
        }
      }
      if (!(w.b > 0)) {
#pragma omp critical
        failure = "no blending function covers parameter point " + std::to_string(j) +
                  ": the T-mesh is not valid there";
        counts.push_back(0);
        continue;
      }
      counts.push_back(static_cast<int>(idx.size()));
      const double inv_w = 1.0 / w.b;
      for (size_t k = 0; k < idx.size(); ++k) {
        cols.push_back(idx[k]);
        if (value_only) {
          vals.push_back(raw[k].b * inv_w);
        } else {
          for (BasisQuantity q : quantities) vals.push_back(rational(q, raw[k], w));
        }
      }
    }
  }
  if (!failure.empty()) throw Error(failure);

  long nnz = 0;
  for (RowBlock* b : blocks) nnz += static_cast<long>(b->cols.size());
  for (auto& mat : out) {
    if (mat.rows() != m || mat.cols() != n || !mat.isCompressed()) mat = SparseMatrixR(m, n);
    mat.resizeNonZeros(nnz);
    mat.outerIndexPtr()[0] = 0;
  }
  long at = 0;
  int row = 0;
  for (int b = 0; b < threads; ++b) {
    long k = 0;
    const RowBlock& block = *blocks[b];
    for (int count : block.counts) {
      for (int e = 0; e < count; ++e, ++k, ++at) {
        for (int q = 0; q < nq; ++q) {
          out[q].innerIndexPtr()[at] = block.cols[k];
          out[q].valuePtr()[at] = block.vals[k * nq + q];
        }
      }
      ++row;
      for (int q = 0; q < nq; ++q) out[q].outerIndexPtr()[row] = static_cast<int>(at);
    }
  }
}

SparseMatrixR Basis::matrix(const Eigen::MatrixX2d& params, BasisQuantity quantity) const {
  return std::move(matrices(params, {quantity})[0]);
}

Eigen::MatrixX3d evaluate(const SparseMatrixR& basis_matrix,
                          const Eigen::MatrixX3d& control_points) {
  if (basis_matrix.cols() != control_points.rows())
    throw Error("basis matrix has " + std::to_string(basis_matrix.cols()) + " columns but " +
                std::to_string(control_points.rows()) + " control points were given");
  const int m = static_cast<int>(basis_matrix.rows());
  // Row-major copy of P so one row (x, y, z) is one cache line read per basis entry.
  const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> p = control_points;
  Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> out(m, 3);
  const int* outer = basis_matrix.outerIndexPtr();
  const int* inner = basis_matrix.innerIndexPtr();
  const double* val = basis_matrix.valuePtr();
#pragma omp parallel for schedule(static) if (m > 4096)
  for (int j = 0; j < m; ++j) {
    double x = 0, y = 0, z = 0;
    for (int k = outer[j]; k < outer[j + 1]; ++k) {
      const double* q = p.data() + 3 * inner[k];
      x += val[k] * q[0];
      y += val[k] * q[1];
      z += val[k] * q[2];
    }
    out(j, 0) = x;
    out(j, 1) = y;
    out(j, 2) = z;
  }
  return out;
}

}  // namespace tsplinemm::spline
