#include "tsplinemm/fit/masked_modes.h"

#include <algorithm>

#include "tsplinemm/core/error.h"

namespace tsplinemm::fit {

using RowMajorMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

RowMajorMatrix stacked_modes(const model::Model& model, bool expressions) {
  const int n_id = model.identity_modes();
  const int n_ex = expressions ? model.expression_modes() : 0;
  RowMajorMatrix y(3 * model.control_points(), n_id + n_ex);
  y.leftCols(n_id) = model.identity_basis;
  if (n_ex) y.rightCols(n_ex) = model.expression_basis;
  return y;
}

namespace {

// Adds the coordinate rows of O_r (mask_g ⊙ Y) to rows at_row.. at_row + 2 of `tile` (zero
// beforehand): one accumulation order for the stored and the computed rows.
void accumulate_masked_row(const MaskedModeSource& source, const std::vector<int>& group_of, int g,
                           int r, RowMajorMatrix& tile, Eigen::Index at_row) {
  for (spline::SparseMatrixR::InnerIterator it(source.op, r); it; ++it) {
    if (group_of[it.col()] != g) continue;
    for (int c = 0; c < 3; ++c)
      tile.row(at_row + c) += it.value() * source.modes.row(3 * it.col() + c);
  }
}

constexpr int kTileRows = 32;  // operator rows per tile (3 coordinate rows each)

}  // namespace

MaskedModeRows masked_mode_rows(const spline::SparseMatrixR& op, const RowMajorMatrix& modes,
                                const std::vector<std::vector<int>>& groups, bool values) {
  const int n = static_cast<int>(op.cols());
  if (modes.rows() != 3 * n) throw Error("masked_mode_rows: modes do not match the operator");
  MaskedModeRows out;
  out.group_of.assign(n, -1);
  for (size_t g = 0; g < groups.size(); ++g)
    for (int i : groups[g]) out.group_of[i] = static_cast<int>(g);
  const std::vector<int>& group_of = out.group_of;

  const int ng = static_cast<int>(groups.size());
  out.modes = static_cast<int>(modes.cols());
  out.rows.assign(ng, {});
  // Position of each (row, group) entry in its group, found in one pass over the operator.
  std::vector<std::vector<std::pair<int, int>>> entries(op.rows());  // (group, position)
  for (int r = 0; r < op.rows(); ++r) {
    for (spline::SparseMatrixR::InnerIterator it(op, r); it; ++it) {
      const int g = group_of[it.col()];
      if (g < 0) continue;
      auto& e = entries[r];
      if (std::none_of(e.begin(), e.end(), [&](auto p) { return p.first == g; })) {
        e.emplace_back(g, static_cast<int>(out.rows[g].size()));
        out.rows[g].push_back(r);
      }
    }
  }
  // Per group, a tile of its rows at a time: accumulated row-major (each update is a
  // contiguous row of modes), then copied into the column-major result the Gram products want.
  // (No group-sized row-major copy: on this scale, first touches of fresh pages cost as much as
  // the arithmetic.)
  if (values) {
    out.values.resize(ng);
    const MaskedModeSource source{op, modes};
#pragma omp parallel for schedule(dynamic, 1)
    for (int g = 0; g < ng; ++g) {
      const std::vector<int>& group_rows = out.rows[g];
      const Eigen::Index count = static_cast<Eigen::Index>(group_rows.size());
      Eigen::MatrixXd& v = out.values[g];
      v.resize(3 * count, out.modes);
      RowMajorMatrix tile(3 * kTileRows, out.modes);
      for (Eigen::Index q0 = 0; q0 < count; q0 += kTileRows) {
        const Eigen::Index q1 = std::min(count, q0 + kTileRows);
        tile.setZero();
        for (Eigen::Index q = q0; q < q1; ++q)
          accumulate_masked_row(source, group_of, g, group_rows[q], tile, 3 * (q - q0));
        v.middleRows(3 * q0, 3 * (q1 - q0)) = tile.topRows(3 * (q1 - q0));
      }
    }
  }

  // Shared rows of each pair of groups (borders between units).
  std::vector<std::vector<int>> pair_index(ng, std::vector<int>(ng, -1));
  for (int r = 0; r < op.rows(); ++r) {
    const auto& e = entries[r];
    for (size_t a = 0; a < e.size(); ++a)
      for (size_t b = 0; b < e.size(); ++b) {
        if (e[a].first <= e[b].first) continue;
        int& idx = pair_index[e[a].first][e[b].first];
        if (idx < 0) {
          idx = static_cast<int>(out.shared.size());
          out.shared.push_back({e[a].first, e[b].first, {}, {}});
        }
        out.shared[idx].in_g.push_back(e[a].second);
        out.shared[idx].in_k.push_back(e[b].second);
      }
  }
  return out;
}

namespace {

// Positions q of a group's rows whose weight is not 0 (all of them without weights).
std::vector<int> weighted_positions(const std::vector<int>& group_rows,
                                    const Eigen::VectorXd& weights) {
  std::vector<int> at;
  at.reserve(group_rows.size());
  for (size_t q = 0; q < group_rows.size(); ++q)
    if (weights.size() == 0 || weights(group_rows[q]) != 0) at.push_back(static_cast<int>(q));
  return at;
}

// The shared rows of two groups whose weight is not 0.
void weighted_shared(const MaskedModeRows& rows, const MaskedModeRows::SharedRows& s,
                     const Eigen::VectorXd& weights, std::vector<int>& in_g,
                     std::vector<int>& in_k) {
  in_g.clear();
  in_k.clear();
  for (size_t q = 0; q < s.in_g.size(); ++q)
    if (weights.size() == 0 || weights(rows.rows[s.g][s.in_g[q]]) != 0) {
      in_g.push_back(s.in_g[q]);
      in_k.push_back(s.in_k[q]);
    }
}

}  // namespace

void masked_rows(const MaskedModeRows& rows, const MaskedModeSource& source, int g,
                 const std::vector<int>& at, const Eigen::VectorXd& weights, int used_modes,
                 Eigen::MatrixXd& out) {
  if (out.rows() < static_cast<Eigen::Index>(3 * at.size()) || out.cols() != used_modes)
    out.resize(3 * at.size(), used_modes);
  const std::vector<int>& group_rows = rows.rows[g];
  const auto weight = [&](size_t q) {
    return weights.size() ? std::sqrt(weights(group_rows[at[q]])) : 1.0;
  };
  if (!rows.values.empty()) {
    const Eigen::MatrixXd& values = rows.values[g];
    for (size_t q = 0; q < at.size(); ++q)
      out.middleRows<3>(3 * q) = weight(q) * values.block(3 * at[q], 0, 3, used_modes);
    return;
  }
  static thread_local RowMajorMatrix tile;
  tile.resize(3 * kTileRows, rows.modes);
  for (size_t q0 = 0; q0 < at.size(); q0 += kTileRows) {
    const size_t q1 = std::min(at.size(), q0 + kTileRows);
    tile.setZero();
    for (size_t q = q0; q < q1; ++q)
      accumulate_masked_row(source, rows.group_of, g, group_rows[at[q]], tile,
                            static_cast<Eigen::Index>(3 * (q - q0)));
    for (size_t q = q0; q < q1; ++q)
      out.middleRows<3>(3 * q) =
          weight(q) * tile.block(static_cast<Eigen::Index>(3 * (q - q0)), 0, 3, used_modes);
  }
}

void add_masked_gram(const MaskedModeRows& rows, const MaskedModeSource& source,
                     const Eigen::VectorXd& weights, int used_modes, double scale,
                     Eigen::MatrixXd& gram) {
  const int ng = static_cast<int>(rows.rows.size());
  if (gram.rows() != ng * used_modes || gram.cols() != ng * used_modes || used_modes > rows.modes)
    throw Error("add_masked_gram: the Gram matrix has the wrong size");
    // Diagonal blocks: a symmetric rank update (half the work of a full product).
#pragma omp parallel for schedule(dynamic, 1)
  for (int g = 0; g < ng; ++g) {
    static thread_local Eigen::MatrixXd x, block;
    block.setZero(used_modes, used_modes);
    if (weights.size() == 0 && used_modes == rows.modes) {
      // Every row: the group's rows as stored, or computed into a matrix of their size (the
      // product's blocking, hence its rounding, follows the operand's shape).
      const std::vector<int> at = weighted_positions(rows.rows[g], weights);
      if (rows.values.empty()) x.resize(3 * static_cast<Eigen::Index>(at.size()), used_modes);
      if (rows.values.empty()) masked_rows(rows, source, g, at, weights, used_modes, x);
      block.selfadjointView<Eigen::Lower>().rankUpdate(
          (rows.values.empty() ? x : rows.values[g]).transpose(), scale);
    } else {
      // Rows of weight 0 add nothing: skipped (a scan's missing parts, or the few rows whose
      // weight changed when the caller updates a Gram matrix).
      const std::vector<int> at = weighted_positions(rows.rows[g], weights);
      if (at.empty()) continue;  // (an empty product would trip Eigen's blocking heuristic)
      masked_rows(rows, source, g, at, weights, used_modes, x);
      block.selfadjointView<Eigen::Lower>().rankUpdate(
          x.topRows(3 * static_cast<Eigen::Index>(at.size())).transpose(), scale);
    }
    gram.block(g * used_modes, g * used_modes, used_modes, used_modes)
        .triangularView<Eigen::Lower>() += block;
  }
  // Off-diagonal blocks (g > k): only the rows the two units share (each pair its own block).
#pragma omp parallel for schedule(dynamic, 1)
  for (size_t p = 0; p < rows.shared.size(); ++p) {
    const MaskedModeRows::SharedRows& s = rows.shared[p];
    static thread_local Eigen::MatrixXd xg, xk;
    static thread_local std::vector<int> in_g, in_k;
    weighted_shared(rows, s, weights, in_g, in_k);
    if (in_g.empty()) continue;
    masked_rows(rows, source, s.g, in_g, weights, used_modes, xg);
    masked_rows(rows, source, s.k, in_k, weights, used_modes, xk);
    const Eigen::Index count = 3 * static_cast<Eigen::Index>(in_g.size());
    gram.block(s.g * used_modes, s.k * used_modes, used_modes, used_modes).noalias() +=
        scale * xg.topRows(count).transpose() * xk.topRows(count);
  }
}

void add_masked_quadratic_gram(const Eigen::SparseMatrix<double>& q, const RowMajorMatrix& modes,
                               const std::vector<std::vector<int>>& groups, Eigen::MatrixXd& gram) {
  const int n = static_cast<int>(q.cols());
  const int ng = static_cast<int>(groups.size());
  const int m = static_cast<int>(modes.cols());
  if (q.rows() != n || modes.rows() != 3 * n)
    throw Error("add_masked_quadratic_gram: the form does not match the modes");
  if (gram.rows() != ng * m || gram.cols() != ng * m)
    throw Error("add_masked_quadratic_gram: the Gram matrix has the wrong size");
  std::vector<int> group_of(n, -1);
  for (int g = 0; g < ng; ++g)
    for (int i : groups[g]) group_of[i] = g;
      // Per group h and coordinate c: Z = Q (mask_h ⊙ Y_c), kept on the rows it reaches; then
      // block (g, h) += Σ over those rows i in g of Y_c[i]ᵀ Z[i] (g ≥ h: the lower triangle).
#pragma omp parallel for schedule(dynamic, 1)
  for (int h = 0; h < ng; ++h) {
    std::vector<int> reached;
    std::vector<int> slot(n, -1);
    for (int j : groups[h])
      for (Eigen::SparseMatrix<double>::InnerIterator it(q, j); it; ++it)
        if (slot[it.row()] < 0 && group_of[it.row()] >= h) {
          slot[it.row()] = static_cast<int>(reached.size());
          reached.push_back(static_cast<int>(it.row()));
        }
    Eigen::MatrixXd z(reached.size(), m), y(reached.size(), m);
    for (int c = 0; c < 3; ++c) {
      z.setZero();
      for (int j : groups[h])
        for (Eigen::SparseMatrix<double>::InnerIterator it(q, j); it; ++it)
          if (slot[it.row()] >= 0) z.row(slot[it.row()]) += it.value() * modes.row(3 * j + c);
      for (size_t k = 0; k < reached.size(); ++k) y.row(k) = modes.row(3 * reached[k] + c);
      // Rows grouped by their unit g: one product per (g, h).
      for (int g = h; g < ng; ++g) {
        std::vector<int> rows;
        for (size_t k = 0; k < reached.size(); ++k)
          if (group_of[reached[k]] == g) rows.push_back(static_cast<int>(k));
        if (rows.empty()) continue;
        const Eigen::MatrixXd block = y(rows, Eigen::all).transpose() * z(rows, Eigen::all);
        if (g == h)
          gram.block(g * m, h * m, m, m).triangularView<Eigen::Lower>() += block;
        else
          gram.block(g * m, h * m, m, m) += block;
      }
    }
  }
}

}  // namespace tsplinemm::fit
