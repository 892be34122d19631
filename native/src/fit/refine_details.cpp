#include "tsplinemm/fit/refine_details.h"

#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <exception>
#include <future>
#include <mutex>
#include <unordered_map>

#include "tsplinemm/core/error.h"
#include "tsplinemm/geometry/supernodal_cholesky.h"

namespace tsplinemm::fit {
namespace {

using Sparse = Eigen::SparseMatrix<double>;
using Solver = geometry::SupernodalCholesky;

// Column-wise inner products of two n x 3 matrices.
Eigen::RowVector3d dots(const Eigen::MatrixX3d& a, const Eigen::MatrixX3d& b) {
  return a.cwiseProduct(b).colwise().sum();
}

void factorize(Solver& solver, bool& analysed, const Sparse& m) {
  if (!analysed) solver.analyse(m);
  analysed = true;
  if (!solver.factorise(m)) throw Error("refine_details: factorisation failed");
}

}  // namespace

struct DetailSolvers {
  Solver total, preconditioner, split;
  bool total_analysed = false, preconditioner_analysed = false, split_analysed = false;
};

struct DetailSolverPool {
  std::mutex mutex;
  std::vector<std::unique_ptr<DetailSolvers>> idle;

  std::unique_ptr<DetailSolvers> take() {
    const std::lock_guard<std::mutex> lock(mutex);
    if (idle.empty()) return std::make_unique<DetailSolvers>();
    std::unique_ptr<DetailSolvers> s = std::move(idle.back());
    idle.pop_back();
    return s;
  }
  void give_back(std::unique_ptr<DetailSolvers> s) {
    const std::lock_guard<std::mutex> lock(mutex);
    idle.push_back(std::move(s));
  }
};

DetailOperators make_detail_operators(const FitProblem& problem) {
  const spline::SparseMatrixR& b = problem.basis;
  const int n = static_cast<int>(b.cols());
  DetailOperators ops;
  // Union of the patterns (sums of absolute values: no entry cancels out).
  const Sparse abs_b = Sparse(b).cwiseAbs();
  Sparse identity(n, n);
  identity.setIdentity();
  ops.pattern = Sparse(abs_b.transpose() * abs_b) + Sparse(problem.smoothness.cwiseAbs()) +
                Sparse(problem.contour.cwiseAbs()) + identity;
  ops.pattern.makeCompressed();
  const int* outer = ops.pattern.outerIndexPtr();
  const int* inner = ops.pattern.innerIndexPtr();
  auto slot = [&](int row, int col) {
    return static_cast<int>(std::lower_bound(inner + outer[col], inner + outer[col + 1], row) -
                            inner);
  };
  auto scatter = [&](const Sparse& m) {
    Eigen::VectorXd values = Eigen::VectorXd::Zero(ops.pattern.nonZeros());
    for (int col = 0; col < m.outerSize(); ++col)
      for (Sparse::InnerIterator it(m, col); it; ++it)
        values(slot(static_cast<int>(it.row()), col)) += it.value();
    return values;
  };
  ops.smoothness_values = scatter(problem.smoothness);
  ops.contour_values = scatter(problem.contour);
  ops.diagonal_at.resize(n);
  for (int i = 0; i < n; ++i) ops.diagonal_at[i] = slot(i, i);
  // Samples in the same T-mesh cell have the same basis functions: their slots are found once
  // (the first sample with a set of basis functions, found by the set's hash).
  ops.pair_offset.assign(b.rows(), 0);
  const auto row = [&](int j) {
    return std::pair(b.innerIndexPtr() + b.outerIndexPtr()[j],
                     b.innerIndexPtr() + b.outerIndexPtr()[j + 1]);
  };
  std::unordered_multimap<uint64_t, int> first_with;  // hash of the basis functions -> sample
  first_with.reserve(b.rows());
  for (int j = 0; j < b.rows(); ++j) {
    const auto [begin, end] = row(j);
    uint64_t h = 1469598103934665603ull;
    for (const int* k = begin; k < end; ++k) h = (h ^ static_cast<uint32_t>(*k)) * 1099511628211ull;
    const auto [from, to] = first_with.equal_range(h);
    const auto same = std::find_if(from, to, [&](const auto& entry) {
      const auto [other_begin, other_end] = row(entry.second);
      return std::equal(begin, end, other_begin, other_end);
    });
    if (same != to) {
      ops.pair_offset[j] = ops.pair_offset[same->second];
      continue;
    }
    first_with.emplace(h, j);
    ops.pair_offset[j] = static_cast<int>(ops.pair_at.size());
    if (!std::is_sorted(begin, end)) {
      for (const int* k = begin; k < end; ++k)
        for (const int* l = begin; l < end; ++l) ops.pair_at.push_back(slot(*k, *l));
      continue;
    }
    // Pair (k, l)'s slot, column l walked once for the ascending k (the pattern holds every
    // pair of a sample's basis functions, so each k is there).
    const int count = static_cast<int>(end - begin);
    const size_t first = ops.pair_at.size();
    ops.pair_at.resize(first + static_cast<size_t>(count) * count);
    for (int l = 0; l < count; ++l) {
      const int* at = inner + outer[begin[l]];
      for (int k = 0; k < count; ++k) {
        while (*at < begin[k]) ++at;
        ops.pair_at[first + static_cast<size_t>(k) * count + l] = static_cast<int>(at - inner);
      }
    }
  }
  std::fill(ops.pattern.valuePtr(), ops.pattern.valuePtr() + ops.pattern.nonZeros(), 0.0);
  ops.solver_pool = std::make_shared<DetailSolverPool>();
  // The first fit's solvers analysed here (the orderings and elimination trees read only the
  // patterns: that of the total and the split systems, and Q_s's with its diagonal for the
  // preconditioner), so a one-shot fit does not pay for it.
  auto solvers = std::make_unique<DetailSolvers>();
  solvers->total.analyse(ops.pattern);
  solvers->split = solvers->total;  // (the same pattern)
  Sparse preconditioner = 0.0 * problem.smoothness;
  preconditioner.diagonal() += Eigen::VectorXd::Ones(n);
  solvers->preconditioner.analyse(preconditioner);
  solvers->total_analysed = solvers->split_analysed = solvers->preconditioner_analysed = true;
  ops.solver_pool->give_back(std::move(solvers));
  return ops;
}

DetailRefiner::DetailRefiner(const FitProblem& problem, const DetailOptions& options)
    : problem_(problem),
      options_(options),
      operators_(problem.detail_operators()
                     ? problem.detail_operators()
                     : std::make_shared<const DetailOperators>(make_detail_operators(problem))),
      solvers_(operators_->solver_pool->take()) {}

DetailRefiner::~DetailRefiner() {
  // A refiner whose factorisation failed hands back solvers that are still analysed for the
  // same patterns: their next factorize() starts afresh.
  try {
    if (solvers_) operators_->solver_pool->give_back(std::move(solvers_));
  } catch (...) {  // out of memory: the solvers are simply dropped
  }
}

// Eq. (8) in the unknowns s = ξ_id + ξ_ex (total detail) and e = ξ_ex (per coordinate):
//   |W½(B(P_αβ + s) - T)|² + μ2 |P_αβ + s - S̄1|²_Qs + μ3 |P_α + s - e - S̄2|²_Qs
//   + μ4 |s - e|²_Qc + |s - e|²_Ra + |e|²_Re,
// where the ridges R_a, R_e (diagonal) make the split unique. With C = μ3 Qs + μ4 Qc + R_a the
// normal equations are [[A1, -C], [-C, C + R_e]] [s; e] = [b1 + b2; -b2], A1 = BᵀWB + μ2 Qs + C.
// Instead of factorising that 2n x 2n system (its factor is ~8x as costly as an n x n one) we
// factorise A1 and C + R_e and solve the Schur complement
//   (C + R_e - C A1⁻¹ C) e = -b2 + C A1⁻¹ (b1 + b2)
// by conjugate gradients. The preconditioner approximates the Schur complement by
//   R_e + R_a ∥ diag(BᵀWB + μ2 Qs) + (μ2 ∥ μ3) Qs        (a ∥ b = ab / (a + b)):
// where the data pin s, C A1⁻¹ C is small and the complement is ≈ R_e + C; where they do not
// (unseen points, rough components the smooth basis hardly sees) A1 ≈ μ2 Qs + C and C - C A1⁻¹ C
// is the parallel sum of the full surface's and the identity part's terms. The contour term acts
// on a few hundred rows and is left out (it costs an iteration and keeps the pattern Q_s's).
// (Reusing the first round's factor for the later rounds costs as many iterations as it saves.)
DetailSolution DetailRefiner::solve(const Eigen::MatrixX3d& targets, const Eigen::VectorXd& weights,
                                    const Eigen::MatrixX3d& full_base,
                                    const Eigen::MatrixX3d& identity_base,
                                    const Eigen::MatrixX3d& reference_full,
                                    const Eigen::MatrixX3d& reference_identity,
                                    const DetailSolution* start) {
  const FitProblem& p = problem_;
  const DetailOptions& o = options_;
  const int n = p.model->control_points();
  if (targets.rows() != p.basis.rows() || weights.size() != p.basis.rows())
    throw Error("refine_details: one target and weight per sample are needed");
  if (!targets.allFinite() || !weights.allFinite())
    throw Error("refine_details: non-finite targets");
  // BᵀWB on the shared pattern, and per control point the share of its basis mass that meets
  // valid correspondences.
  const DetailOperators& ops = *operators_;
  const spline::SparseMatrixR& b = p.basis;
  Eigen::VectorXd data_values = Eigen::VectorXd::Zero(ops.pattern.nonZeros());
  Eigen::VectorXd all = Eigen::VectorXd::Zero(n), seen = Eigen::VectorXd::Zero(n);
  Eigen::VectorXd on_face = Eigen::VectorXd::Zero(n);
  const bool faced = p.sample_in_face.size() == b.rows();
  for (int j = 0; j < b.rows(); ++j) {
    const int begin = b.outerIndexPtr()[j], end = b.outerIndexPtr()[j + 1];
    const double* value = b.valuePtr();
    const int* col = b.innerIndexPtr();
    const double face = faced ? p.sample_in_face(j) : 1.0;
    for (int k = begin; k < end; ++k) {
      all(col[k]) += value[k] * value[k];
      seen(col[k]) += weights(j) * value[k] * value[k];
      on_face(col[k]) += face * value[k] * value[k];
    }
    if (weights(j) == 0) continue;
    const int* at = ops.pair_at.data() + ops.pair_offset[j];
    for (int k = begin; k < end; ++k) {
      const double wk = weights(j) * value[k];
      for (int l = begin; l < end; ++l) data_values(*at++) += wk * value[l];
    }
  }
  double data_scale = 0;
  for (int i = 0; i < n; ++i) data_scale += data_values(ops.diagonal_at[i]);
  const Eigen::VectorXd& qs = ops.smoothness_values;
  const double qs_scale = std::max(1e-300, p.smoothness.diagonal().sum());
  const double qc_scale = std::max(1e-300, p.contour.diagonal().sum());
  const double mu2 = o.smoothness * data_scale / qs_scale;
  const double mu3 = o.identity_smoothness * data_scale / qs_scale;
  const double mu4 = o.contour * data_scale / qc_scale;
  const double unit = data_scale / n;
  // Details only where there are data: a control point whose basis functions meet few valid
  // correspondences (holes, unseen sides, eye sockets) gets a strong ridge, so the surface
  // there stays the subspace fit instead of drifting.
  seen = seen.cwiseQuotient(all.cwiseMax(1e-300));
  on_face = on_face.cwiseQuotient(all.cwiseMax(1e-300));
  Eigen::VectorXd ridge_a(n), ridge_e(n);
  for (int i = 0; i < n; ++i) {
    const double unseen = std::clamp(1.0 - seen(i), 0.0, 1.0);
    const double face = std::clamp(on_face(i), 0.0, 1.0);
    const double power = face * o.unobserved_power + (1.0 - face) * o.outer_unobserved_power;
    ridge_a(i) = unit * (o.ridge + o.unobserved_ridge * std::pow(unseen, power));
    const double active = p.expression_activity.size() ? p.expression_activity(i) : 0.0;
    ridge_e(i) = ridge_a(i) +
                 unit * (o.expression_ridge * (1.0 - active) + o.active_expression_ridge * active);
  }
  // The matrices of the system, all on the shared pattern.
  auto on_pattern = [&](const Eigen::VectorXd& values, const Eigen::VectorXd& diagonal) {
    Sparse m = ops.pattern;
    Eigen::Map<Eigen::VectorXd> v(m.valuePtr(), m.nonZeros());
    v = values;
    for (int i = 0; i < n; ++i) v(ops.diagonal_at[i]) += diagonal(i);
    return m;
  };
  const Eigen::VectorXd c_values = mu3 * qs + mu4 * ops.contour_values;
  const Sparse c = on_pattern(c_values, ridge_a);
  const Sparse a1 = on_pattern(data_values + mu2 * qs + c_values, ridge_a);

  const Eigen::MatrixX3d b1 = b.transpose() * (weights.asDiagonal() * (targets - b * full_base)) +
                              mu2 * (p.smoothness * (reference_full - full_base));
  const Eigen::MatrixX3d b2 = mu3 * (p.smoothness * (reference_identity - identity_base));
  const Solver& s1 = solvers_->total;
  const Solver& s2 = solvers_->preconditioner;

  DetailSolution out;
  if (!o.expressions) {
    factorize(solvers_->total, solvers_->total_analysed, a1);
    // Neutral scan: ξ_ex = 0, so the system is A1 s = b1 + b2.
    out.identity_detail = s1.solve(Eigen::MatrixX3d(b1 + b2));
    out.expression_detail = Eigen::MatrixX3d::Zero(n, 3);
    if (!out.identity_detail.allFinite())
      throw Error("refine_details: the system could not be solved");
    return out;
  }

  Eigen::VectorXd data_diagonal(n);
  for (int i = 0; i < n; ++i)
    data_diagonal(i) = data_values(ops.diagonal_at[i]) + mu2 * qs(ops.diagonal_at[i]);
  const Eigen::VectorXd unseen_ridge =
      ridge_a.cwiseProduct(data_diagonal).cwiseQuotient((data_diagonal + ridge_a).cwiseMax(1e-300));
  // (On Q_s's own pattern: the contour rows' entries would only add fill.)
  Sparse preconditioner = (mu2 + mu3 > 0 ? mu2 * mu3 / (mu2 + mu3) : 0.0) * p.smoothness;
  preconditioner.diagonal() += ridge_e + unseen_ridge;
  // The two factorisations are independent: one per core when there are two.
  std::exception_ptr failure;
  auto factorize_guarded = [&](Solver& solver, bool& analysed, const Sparse& m) {
    try {
      factorize(solver, analysed, m);
    } catch (...) {  // (an exception must not leave an OpenMP section)
#pragma omp critical(refine_details_failure)
      failure = std::current_exception();
    }
  };
#pragma omp parallel sections if (omp_get_max_threads() > 1)
  {
#pragma omp section
    factorize_guarded(solvers_->total, solvers_->total_analysed, a1);
#pragma omp section
    factorize_guarded(solvers_->preconditioner, solvers_->preconditioner_analysed, preconditioner);
  }
  if (failure) std::rethrow_exception(failure);
  // The split's factorisation is read only after the conjugate gradients: made meanwhile, on a
  // thread of its own when there are two (its future waits for it, also when they throw).
  std::future<void> split_ready;
  if (o.contour_reference_mean)
    split_ready = std::async(omp_get_max_threads() > 1 ? std::launch::async : std::launch::deferred,
                             [this, m = on_pattern(c_values, ridge_a + ridge_e)] {
                               factorize(solvers_->split, solvers_->split_analysed, m);
                             });
  auto schur = [&](const Eigen::MatrixX3d& v) -> Eigen::MatrixX3d {
    // (C + R_e) v - C A1⁻¹ C v, C v computed once.
    const Eigen::MatrixX3d cv = c * v;
    return cv + ridge_e.asDiagonal() * v - c * s1.solve(cv);
  };
  const Eigen::MatrixX3d rhs = -b2 + c * s1.solve(Eigen::MatrixX3d(b1 + b2));

  // Preconditioned conjugate gradients, one independent run per coordinate (column).
  Eigen::MatrixX3d e = Eigen::MatrixX3d::Zero(n, 3);
  if (start)
    e = start->unsplit_expression_detail.rows() == n ? start->unsplit_expression_detail
                                                     : start->expression_detail;
  Eigen::MatrixX3d r = rhs - schur(e);
  Eigen::MatrixX3d z = s2.solve(r);
  Eigen::MatrixX3d d = z;
  Eigen::RowVector3d rz = dots(r, z);
  const Eigen::RowVector3d rhs_norm = rhs.colwise().norm().cwiseMax(1e-300);
  int it = 0;
  for (; it < o.max_iterations; ++it) {
    if ((r.colwise().norm().array() / rhs_norm.array()).maxCoeff() < o.tolerance) break;
    const Eigen::MatrixX3d q = schur(d);
    const Eigen::RowVector3d dq = dots(d, q);
    const Eigen::RowVector3d step = (dq.array() > 0).select(rz.array() / dq.array(), 0.0);
    e += d * step.asDiagonal();
    r -= q * step.asDiagonal();
    z = s2.solve(r);
    const Eigen::RowVector3d rz_next = dots(r, z);
    const Eigen::RowVector3d beta = (rz.array() > 0).select(rz_next.array() / rz.array(), 0.0);
    d = z + d * beta.asDiagonal();
    rz = rz_next;
  }
  const Eigen::MatrixX3d s = s1.solve(Eigen::MatrixX3d(b1 + b2 + c * e));
  out.unsplit_expression_detail = e;
  if (o.contour_reference_mean) {
    split_ready.get();
    // For the fitted detail s, the split minimising Eq. (8) solves (C + R_e) ξ_ex = C s - b2.
    // With E_c's C̄ the mean face's contours instead of the identity part's own, b2 gains
    // μ4 Q_c (P̄ - P_α): the fit stays the same (a real scan's contours are not pulled to the
    // mean face's) and only which part of it is expression moves.
    e -= solvers_->split.solve(
        Eigen::MatrixX3d(mu4 * (p.contour * (p.model->mean - identity_base))));
  }
  out.identity_detail = s - e;
  out.expression_detail = e;
  out.iterations = it;
  if (!s.allFinite() || !e.allFinite())
    throw Error("refine_details: the system could not be solved");
  return out;
}

DetailSolution refine_details(const FitProblem& problem, const Eigen::MatrixX3d& targets,
                              const Eigen::VectorXd& weights, const Eigen::MatrixX3d& full_base,
                              const Eigen::MatrixX3d& identity_base,
                              const Eigen::MatrixX3d& reference_full,
                              const Eigen::MatrixX3d& reference_identity,
                              const DetailOptions& options) {
  DetailRefiner refiner(problem, options);
  return refiner.solve(targets, weights, full_base, identity_base, reference_full,
                       reference_identity);
}

}  // namespace tsplinemm::fit
