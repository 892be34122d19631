#include "tsplinemm/fit/fit_subspace.h"

#include <Eigen/Cholesky>
#include <Eigen/SparseCore>
#include <algorithm>

#include "tsplinemm/core/error.h"
#include "tsplinemm/fit/held_solve.h"
#include "tsplinemm/fit/packed_lower.h"
#include "tsplinemm/model/morphable_model.h"

namespace tsplinemm::fit {
namespace {

// One flag per shape unit: whether it is named in `names` (validate() has checked the names).
std::vector<bool> unit_flags(const std::vector<std::string>& names) {
  const std::vector<std::string>& units = model::shape_unit_names();
  std::vector<bool> out(units.size(), false);
  for (size_t u = 0; u < units.size(); ++u)
    out[u] = std::find(names.begin(), names.end(), units[u]) != names.end();
  return out;
}

// out += scale x the (groups · used) square block matrix made of the top-left used x used
// corners of the blocks of `full` (block size `modes`): the identity-only system from the
// all-modes one. Only lower triangles are read and written.
void add_leading_blocks(const Eigen::MatrixXd& full, int groups, int modes, int used, double scale,
                        Eigen::MatrixXd& out) {
  if (used == modes) {
    out.triangularView<Eigen::Lower>() += scale * full;  // (the upper part is never read)
    return;
  }
  for (int g = 0; g < groups; ++g)
    for (int k = 0; k < groups; ++k)
      out.block(g * used, k * used, used, used) +=
          scale * full.block(g * modes, k * modes, used, used);
}

// The same from a packed lower triangle (packed_lower.h) of order groups · modes.
void add_leading_blocks(const PackedLower& packed_lower, int groups, int modes, int used,
                        double scale, Eigen::MatrixXd& out) {
  const auto packed = packed_lower.values();
  const Eigen::Index n = static_cast<Eigen::Index>(groups) * modes;
  for (int k = 0; k < groups; ++k)
    for (int c = 0; c < used; ++c) {
      const Eigen::Index col = static_cast<Eigen::Index>(k) * modes + c;
      const Eigen::Index at = col * n - col * (col - 1) / 2;  // entry (col, col)
      for (int g = k; g < groups; ++g)
        for (int r = g == k ? c : 0; r < used; ++r)
          out(g * used + r, k * used + c) +=
              scale * packed(at + static_cast<Eigen::Index>(g) * modes + r - col);
    }
}

}  // namespace

struct SubspaceFitter::State {
  // Groups: the shape units (precomputed in the problem) or one global group (computed here).
  MaskedModeRows global_data;
  PackedLower global_smoothness;
  std::vector<std::vector<int>> global_groups;
  std::vector<int> global_units{0};
  const std::vector<std::vector<int>>* groups = nullptr;
  const std::vector<int>* group_unit = nullptr;
  const MaskedModeRows* data_modes = nullptr;
  const PackedLower* smoothness_gram = nullptr;
  const PackedLower* full_data_gram = nullptr;  // per unit only (null: not precomputed)
  Eigen::MatrixXd gap_gram;  // Σ_c (G mask ⊙ Y_c)ᵀ(G mask ⊙ Y_c), lower (contour_gaps > 0)
  double gap_mu = 0;
  int n_id = 0, n_ex = 0, modes = 0, ng = 0;
  /// Each sample's data rows: (group, position in the group's rows).
  std::vector<std::vector<std::pair<int, int>>> sample_rows;

  // The factorised round: its factor (and the A⁻¹ columns of the unknowns held at 0 so far, kept
  // as long as the factor: the identity separation's factor never changes, so later fits mostly
  // find theirs there), its weights, μ and prior, and the last solution (the next round's start).
  HeldSolver held;
  bool factored = false;
  double mu = 0, mean_diagonal = 0;
  Eigen::VectorXd factored_weights, prior_diagonal, x;

  Eigen::VectorXd precondition(const Eigen::VectorXd& r) const { return held.solve(r); }
};

SubspaceFitter::SubspaceFitter(const FitProblem& problem, const SubspaceOptions& options)
    : problem_(problem), options_(options), state_(std::make_unique<State>()) {
  const model::Model& model = *problem.model;
  State& st = *state_;
  if (problem.data_modes.modes != model.identity_modes() + model.expression_modes())
    throw Error("fit_subspace: the fit problem was made for another model");
  st.n_id = model.identity_modes();
  st.n_ex = options.expressions ? model.expression_modes() : 0;
  st.modes = st.n_id + st.n_ex;
  if (!options.per_unit) {
    st.global_groups.push_back({});
    for (int i = 0; i < model.control_points(); ++i) st.global_groups.back().push_back(i);
    st.global_data = masked_mode_rows(problem.basis, problem.modes, st.global_groups);
    Eigen::MatrixXd gram = Eigen::MatrixXd::Zero(problem.modes.cols(), problem.modes.cols());
    add_masked_quadratic_gram(problem.smoothness, problem.modes, st.global_groups, gram);
    st.global_smoothness = packed_lower(gram);
  }
  st.groups = options.per_unit ? &problem.unit_groups : &st.global_groups;
  st.group_unit = options.per_unit ? &problem.group_unit : &st.global_units;
  st.data_modes = options.per_unit ? &problem.data_modes : &st.global_data;
  st.smoothness_gram = options.per_unit ? &problem.smoothness_gram : &st.global_smoothness;
  if (options.per_unit && problem.data_gram.size() == problem.smoothness_gram.size())
    st.full_data_gram = &problem.data_gram;
  st.ng = static_cast<int>(st.groups->size());
  st.sample_rows.resize(problem.basis.rows());
  for (int g = 0; g < st.ng; ++g)
    for (size_t q = 0; q < st.data_modes->rows[g].size(); ++q)
      st.sample_rows[st.data_modes->rows[g][q]].emplace_back(g, static_cast<int>(q));
}

SubspaceFitter::~SubspaceFitter() = default;

// μ balances E_s against E_f by their traces on the control points (and μ_g E_g likewise).
void SubspaceFitter::set_scales(const Eigen::VectorXd& weights) {
  const FitProblem& problem = problem_;
  State& st = *state_;
  const int n = problem.model->control_points();
  const Eigen::VectorXd row_norms =
      Eigen::VectorXd(problem.basis.cwiseAbs2() * Eigen::VectorXd::Ones(n));
  st.mu = options_.smoothness * weights.dot(row_norms) /
          std::max(1e-300, problem.smoothness.diagonal().sum());
  st.gap_mu = options_.contour_gaps > 0
                  ? options_.contour_gaps * weights.dot(row_norms) /
                        std::max(1e-300, problem.contour_gaps.diagonal().sum())
                  : 0.0;
}

// The lower triangle of Eq. (7)'s normal matrix for these weights, in st.held.matrix() (μ, the
// gap weight, the priors and their scale in the state): see solve() below.
void SubspaceFitter::assemble(const Eigen::VectorXd& weights) {
  const FitProblem& problem = problem_;
  const SubspaceOptions& options = options_;
  State& st = *state_;
  const int samples = static_cast<int>(problem.basis.rows());
  const bool gaps = options.contour_gaps > 0;
  const MaskedModeRows& data_modes = *st.data_modes;
  const int ng = st.ng, modes = st.modes, n_id = st.n_id, n_ex = st.n_ex;
  set_scales(weights);
  if (gaps && st.gap_gram.rows() == 0) {
    const int unknowns = st.ng * static_cast<int>(problem.modes.cols());
    st.gap_gram = Eigen::MatrixXd::Zero(unknowns, unknowns);
    add_masked_quadratic_gram(problem.contour_gaps, problem.modes, *st.groups, st.gap_gram);
  }
  Eigen::MatrixXd& a = st.held.matrix();
  // Data term: the all-samples Gram matrix minus the part of the samples with w < 1 when they
  // are the minority (the usual scan: 5-20 % missing), else built from the weighted rows.
  const Eigen::VectorXd shortfall = Eigen::VectorXd::Ones(samples) - weights;
  const bool subtract = st.full_data_gram && weights.minCoeff() >= 0 && weights.maxCoeff() <= 1 &&
                        (shortfall.array() > 0).count() < samples / 2;
  if (data_modes.modes == modes) {
    // One pass over the lower triangle: the factorisation reads nothing else.
    assign_packed_lower(*st.smoothness_gram, st.mu, subtract ? st.full_data_gram : nullptr,
                        ng * modes, a);
  } else {
    a.setZero(ng * modes, ng * modes);
    add_leading_blocks(*st.smoothness_gram, ng, data_modes.modes, modes, st.mu, a);
    if (subtract) add_leading_blocks(*st.full_data_gram, ng, data_modes.modes, modes, 1.0, a);
  }
  const MaskedModeSource source{problem.basis, problem.modes};
  if (subtract) {
    add_masked_gram(data_modes, source, shortfall, modes, -1.0, a);
  } else {
    add_masked_gram(data_modes, source, weights, modes, 1.0, a);
  }
  const double mean_diagonal = st.mean_diagonal = a.diagonal().mean();
  // (After the mean diagonal: the priors stay what they are without the gap term.)
  if (gaps) add_leading_blocks(st.gap_gram, ng, data_modes.modes, modes, st.gap_mu, a);
  st.prior_diagonal.resize(ng * modes);
  for (int g = 0; g < ng; ++g) {
    st.prior_diagonal.segment(g * modes, n_id).setConstant(options.prior * mean_diagonal);
    st.prior_diagonal.segment(g * modes + n_id, n_ex)
        .setConstant(options.expression_prior * mean_diagonal);
  }
  a.diagonal() += st.prior_diagonal;
  // c Σ_g |x_g - x̄|² over a range of each group's coefficients (x̄ their mean over the coupled
  // groups: those of the units not free).
  auto couple = [&](double strength, int first, int count, const std::vector<bool>& free_unit) {
    std::vector<int> coupled;
    for (int g = 0; g < ng; ++g)
      if (!free_unit[(*st.group_unit)[g]]) coupled.push_back(g);
    const int m = static_cast<int>(coupled.size());
    if (strength <= 0 || count == 0 || m < 2) return;
    const double c = strength * mean_diagonal;
    for (int gi = 0; gi < m; ++gi)
      for (int ki = 0; ki <= gi; ++ki)
        for (int e = first; e < first + count; ++e)
          a(coupled[gi] * modes + e, coupled[ki] * modes + e) +=
              c * ((gi == ki ? 1.0 : 0.0) - 1.0 / m);
  };
  const std::vector<bool> none_free(model::kShapeUnitCount, false);
  couple(options.expression_coupling, n_id, n_ex, none_free);
  couple(options.identity_coupling, 0, n_id,
         options.per_unit ? unit_flags(options.free_identity_units) : none_free);
}

// Eq. (7): with P(x) = P̄ + Σ_g mask_g ⊙ (Y x_g), E_M is quadratic in x. Its normal matrix is
//   Σ_c (B mask ⊙ Y_c)ᵀ W (B mask ⊙ Y_c) + μ Σ_c (R mask ⊙ Y_c)ᵀ(R mask ⊙ Y_c)   (Q_s = RᵀR),
// whose operator rows are precomputed per model (FitProblem::data_modes, smoothness_gram); a
// round only re-weights the data rows: by the rows of the samples whose weight changed since the
// factorised round, A = L Lᵀ + Σ_s Δw_s D_sᵀ D_s.
SubspaceSolution SubspaceFitter::solve(const Eigen::MatrixX3d& targets,
                                       const Eigen::VectorXd& weights,
                                       const Eigen::MatrixX3d& reference,
                                       const Eigen::MatrixX3d* gap_reference) {
  const FitProblem& problem = problem_;
  const SubspaceOptions& options = options_;
  State& st = *state_;
  const model::Model& model = *problem.model;
  const int n = model.control_points();
  const int samples = static_cast<int>(problem.basis.rows());
  if (targets.rows() != samples || weights.size() != samples)
    throw Error("fit_subspace: one target and weight per sample are needed");
  if (reference.rows() != n) throw Error("fit_subspace: reference has the wrong size");
  if (!targets.allFinite() || !weights.allFinite()) throw Error("fit_subspace: non-finite targets");
  const bool gaps = options.contour_gaps > 0;
  if (gaps && (!gap_reference || gap_reference->rows() != n))
    throw Error("fit_subspace: the contour-gap term needs its reference control points");
  if (weights.sum() < 10) throw Error("too few scan correspondences to fit (is the scan a face?)");
  const MaskedModeRows& data_modes = *st.data_modes;
  const int ng = st.ng, modes = st.modes, n_id = st.n_id, n_ex = st.n_ex;

  std::vector<int> changed;
  if (st.factored)
    for (int j = 0; j < samples; ++j)
      if (weights(j) != st.factored_weights(j)) changed.push_back(j);

  auto factorise = [&] {
    assemble(weights);
    // SPD (data + smoothness + prior): blocked Cholesky on the lower triangle, in place.
    if (!st.held.factorise()) throw Error("fit_subspace: the system is not positive definite");
    st.factored = true;
    st.factored_weights = weights;
    changed.clear();
  };
  const bool refactor = !st.factored || changed.size() > options.max_changed_weights * samples;
  if (refactor) factorise();

  const Eigen::VectorXd rhs_x = right_hand_side(targets, weights, reference, gap_reference);

  // A v = L Lᵀ v + Σ_s Δw_s Σ_c D_sc (D_sc · v), D_sc = the data row of sample s, coordinate c.
  // The changed samples' rows are gathered per group into contiguous matrices first (the stored
  // rows are columns apart), so each product is two dense matrix-vector products per group.
  struct ChangedRows {
    std::vector<int> sample;  // position in `changed` of each gathered sample
    Eigen::MatrixXd rows;     // (3 · samples) x modes
  };
  std::vector<ChangedRows> gathered(ng);
  Eigen::VectorXd delta(3 * changed.size());
  for (size_t k = 0; k < changed.size(); ++k) {
    delta.segment<3>(3 * k).setConstant(weights(changed[k]) - st.factored_weights(changed[k]));
    for (auto [g, q] : st.sample_rows[changed[k]])
      gathered[g].sample.push_back(static_cast<int>(k));
  }
  for (int g = 0; g < ng; ++g) {
    ChangedRows& cg = gathered[g];
    std::vector<int> position;  // the changed sample's position among the group's rows
    for (int k : cg.sample)
      for (auto [h, q] : st.sample_rows[changed[k]])
        if (h == g) position.push_back(q);
    cg.rows.resize(3 * cg.sample.size(), modes);
    if (!position.empty())
      masked_rows(data_modes, {problem.basis, problem.modes}, g, position, Eigen::VectorXd(), modes,
                  cg.rows);
  }
  auto apply = [&](const Eigen::VectorXd& v) -> Eigen::VectorXd {
    Eigen::VectorXd y = st.held.multiply(v);
    if (changed.empty()) return y;
    Eigen::VectorXd dv = Eigen::VectorXd::Zero(delta.size());  // D v, then ΔW D v
    for (int g = 0; g < ng; ++g) {
      const ChangedRows& cg = gathered[g];
      if (cg.sample.empty()) continue;
      const Eigen::VectorXd part = cg.rows * v.segment(g * modes, modes);
      for (size_t i = 0; i < cg.sample.size(); ++i)
        dv.segment<3>(3 * cg.sample[i]) += part.segment<3>(3 * i);
    }
    dv.array() *= delta.array();
    for (int g = 0; g < ng; ++g) {
      const ChangedRows& cg = gathered[g];
      if (cg.sample.empty()) continue;
      Eigen::VectorXd part(3 * cg.sample.size());
      for (size_t i = 0; i < cg.sample.size(); ++i)
        part.segment<3>(3 * i) = dv.segment<3>(3 * cg.sample[i]);
      y.segment(g * modes, modes).noalias() += cg.rows.transpose() * part;
    }
    return y;
  };

  SubspaceSolution out;
  Eigen::VectorXd x;
  if (changed.empty()) {
    x = st.precondition(rhs_x);
  } else {
    // Conjugate gradients preconditioned with the factorised round's L Lᵀ, from the last solution.
    x = st.x.size() == rhs_x.size() ? st.x : Eigen::VectorXd::Zero(rhs_x.size());
    Eigen::VectorXd r = rhs_x - apply(x);
    Eigen::VectorXd z = st.precondition(r);
    Eigen::VectorXd d = z;
    double rz = r.dot(z);
    const double rhs_norm = std::max(1e-300, rhs_x.norm());
    int it = 0;
    for (; it < options.max_iterations && r.norm() > options.tolerance * rhs_norm; ++it) {
      const Eigen::VectorXd q = apply(d);
      const double step = rz / d.dot(q);
      x += step * d;
      r -= step * q;
      z = st.precondition(r);
      const double rz_next = r.dot(z);
      d = z + (rz_next / rz) * d;
      rz = rz_next;
    }
    out.iterations = it;
    if (r.norm() > options.tolerance * rhs_norm) {
      // Too far from the factorised round: start afresh from this round's weights.
      factorise();
      x = st.precondition(rhs_x);
      out.iterations = 0;
    }
  }
  if (!x.allFinite()) throw Error("fit_subspace: the system could not be solved");
  // Blend-shape weights are >= 0: the negative ones (then those below the smallest weight taken
  // for an expression, in every unit) are held at 0 and the rest re-solved.
  if (options.nonnegative_expressions && n_ex > 0 && changed.empty())
    x = st.held.hold_expressions(x, {ng, modes, n_id, n_ex, options.min_expression_weight});
  st.x = x;

  const int iterations = out.iterations;
  out = solution(x, targets, weights, reference);
  out.iterations = iterations;
  return out;
}

// Eq. (7)'s right-hand side Σ_c Y_gcᵀ (Bᵀ W (T - B P̄) + μ Q_s (P_ref - P̄))_c
// (+ μ_g Q_g (P_g - P̄) of the contour-gap term), for the assembled μ.
Eigen::VectorXd SubspaceFitter::right_hand_side(const Eigen::MatrixX3d& targets,
                                                const Eigen::VectorXd& weights,
                                                const Eigen::MatrixX3d& reference,
                                                const Eigen::MatrixX3d* gap_reference) const {
  const FitProblem& problem = problem_;
  const State& st = *state_;
  const model::Model& model = *problem.model;
  const auto& groups = *st.groups;
  const int ng = st.ng, modes = st.modes;
  const bool gaps = options_.contour_gaps > 0;
  const Eigen::SparseMatrix<double> b = problem.basis;
  Eigen::MatrixX3d residual_rhs =
      Eigen::MatrixX3d(b.transpose() * (weights.asDiagonal() * (targets - b * model.mean))) +
      st.mu * (problem.smoothness * (reference - model.mean));
  if (gaps) residual_rhs += st.gap_mu * (problem.contour_gaps * (*gap_reference - model.mean));
  Eigen::VectorXd rhs_x = Eigen::VectorXd::Zero(ng * modes);
  for (int g = 0; g < ng; ++g)
    for (int i : groups[g])
      for (int c = 0; c < 3; ++c)
        rhs_x.segment(g * modes, modes) +=
            residual_rhs(i, c) * problem.modes.row(3 * i + c).head(modes).transpose();
  return rhs_x;
}

SubspaceSolution SubspaceFitter::solution(const Eigen::VectorXd& x, const Eigen::MatrixX3d& targets,
                                          const Eigen::VectorXd& weights,
                                          const Eigen::MatrixX3d& reference) const {
  const FitProblem& problem = problem_;
  const SubspaceOptions& options = options_;
  const State& st = *state_;
  const model::Model& model = *problem.model;
  const auto& groups = *st.groups;
  const int ng = st.ng, modes = st.modes, n_id = st.n_id, n_ex = st.n_ex;
  if (x.size() != ng * modes) throw Error("fit_subspace: the coefficients have the wrong size");
  SubspaceSolution out;
  const auto& group_unit = *st.group_unit;
  const int cols = options.per_unit ? model::kShapeUnitCount : 1;
  out.identity = Eigen::MatrixXd::Zero(n_id, cols);
  out.expression = Eigen::MatrixXd::Zero(n_ex, cols);
  out.control_points = model.mean;
  out.identity_control_points = model.mean;
  for (int g = 0; g < ng; ++g) {
    const Eigen::VectorXd xg = x.segment(g * modes, modes);
    out.identity.col(group_unit[g]) = xg.head(n_id);
    if (n_ex) out.expression.col(group_unit[g]) = xg.tail(n_ex);
    for (int i : groups[g])
      for (int c = 0; c < 3; ++c) {
        const double id = problem.modes.row(3 * i + c).head(n_id).dot(xg.head(n_id));
        out.identity_control_points(i, c) += id;
        out.control_points(i, c) +=
            id + (n_ex ? problem.modes.row(3 * i + c).segment(n_id, n_ex).dot(xg.tail(n_ex)) : 0.0);
      }
  }
  const Eigen::MatrixX3d diff = problem.basis * out.control_points - targets;
  out.data_energy = (weights.asDiagonal() * diff.rowwise().squaredNorm()).sum();
  const Eigen::MatrixX3d dp = out.control_points - reference;
  out.smoothness_energy = st.mu * (dp.transpose() * (problem.smoothness * dp)).trace();
  return out;
}

NormalEquations SubspaceFitter::normal_equations(const Eigen::MatrixX3d& targets,
                                                 const Eigen::VectorXd& weights,
                                                 const Eigen::MatrixX3d& reference,
                                                 const Eigen::MatrixX3d* gap_reference) {
  State& st = *state_;
  if (options_.contour_gaps > 0 && !gap_reference)
    throw Error("fit_subspace: the contour-gap term needs its reference control points");
  assemble(weights);
  st.factored = false;  // (the factor's place now holds the matrix)
  NormalEquations out;
  out.matrix = st.held.matrix();
  out.matrix.triangularView<Eigen::StrictlyUpper>() = out.matrix.transpose();
  out.rhs = right_hand_side(targets, weights, reference, gap_reference);
  out.mean_diagonal = st.mean_diagonal;
  out.identity_modes = st.n_id;
  out.expression_modes = st.n_ex;
  out.groups = st.ng;
  return out;
}

void SubspaceFitter::adopt_factor(const Eigen::VectorXd& weights, const StoredFactor& stored) {
  State& st = *state_;
  const int unknowns = st.ng * st.modes;
  if (!stored.factor || stored.factor->rows() != unknowns || stored.factor->cols() != unknowns ||
      weights.size() != problem_.basis.rows())
    throw Error("fit_subspace: the stored factor does not fit this system");
  set_scales(weights);
  st.held.adopt(stored.factor, stored.held_inverse);
  st.mean_diagonal = stored.mean_diagonal;
  st.factored = true;
  st.factored_weights = weights;
  st.x.resize(0);
}

StoredFactor SubspaceFitter::factor(const Eigen::VectorXd& weights) {
  State& st = *state_;
  if (!st.factored || st.factored_weights != weights) {
    assemble(weights);
    if (!st.held.factorise()) throw Error("fit_subspace: the system is not positive definite");
    st.factored = true;
    st.factored_weights = weights;
  }
  StoredFactor out;
  out.factor = std::make_shared<const Eigen::MatrixXd>(st.held.factor());
  if (options_.nonnegative_expressions && st.n_ex > 0)
    out.held_inverse = st.held.held_inverse({st.ng, st.modes, st.n_id, st.n_ex});
  out.mean_diagonal = st.mean_diagonal;
  return out;
}

SubspaceSolution fit_subspace(const FitProblem& problem, const Eigen::MatrixX3d& targets,
                              const Eigen::VectorXd& weights, const Eigen::MatrixX3d& reference,
                              const SubspaceOptions& options) {
  return SubspaceFitter(problem, options).solve(targets, weights, reference);
}

}  // namespace tsplinemm::fit
