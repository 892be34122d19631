#include "tsplinemm/fit/fit_subspace.h"

#include <Eigen/Cholesky>
#include <Eigen/SparseCore>

#include "tsplinemm/error.h"

namespace tsplinemm::fit {
namespace {

// out = scale x the (groups · used) square block matrix made of the top-left used x used corners
// of the blocks of `full` (block size `modes`): the identity-only system from the all-modes one.
void scaled_leading_blocks(const Eigen::MatrixXd& full, int groups, int modes, int used,
                           double scale, Eigen::MatrixXd& out) {
  if (used == modes) {
    out.noalias() = scale * full;
    return;
  }
  out.resize(groups * used, groups * used);
  for (int g = 0; g < groups; ++g)
    for (int k = 0; k < groups; ++k)
      out.block(g * used, k * used, used, used) = scale * full.block(g * modes, k * modes, used, used);
}

}  // namespace

// Eq. (7): with P(x) = P̄ + Σ_g mask_g ⊙ (Y x_g), E_M is quadratic in x. Its normal matrix is
//   Σ_c (B mask ⊙ Y_c)ᵀ W (B mask ⊙ Y_c) + μ Σ_c (R mask ⊙ Y_c)ᵀ(R mask ⊙ Y_c)   (Q_s = RᵀR),
// whose operator rows are precomputed per model (FitProblem::data_modes, smoothness_gram); a
// round only re-weights the data rows.
SubspaceSolution fit_subspace(const FitProblem& problem, const Eigen::MatrixX3d& targets,
                              const Eigen::VectorXd& weights, const Eigen::MatrixX3d& reference,
                              const SubspaceOptions& options) {
  const model::Model& model = *problem.model;
  const int n = model.control_points();
  const int samples = static_cast<int>(problem.basis.rows());
  if (targets.rows() != samples || weights.size() != samples)
    throw Error("fit_subspace: one target and weight per sample are needed");
  if (reference.rows() != n) throw Error("fit_subspace: reference has the wrong size");
  if (!targets.allFinite() || !weights.allFinite()) throw Error("fit_subspace: non-finite targets");
  if (weights.sum() < 10) throw Error("too few scan correspondences to fit (is the scan a face?)");
  if (problem.data_modes.modes != model.identity_modes() + model.expression_modes())
    throw Error("fit_subspace: the fit problem was made for another model");

  const int n_id = model.identity_modes();
  const int n_ex = options.expressions ? model.expression_modes() : 0;
  const int modes = n_id + n_ex;

  // Groups: the shape units (precomputed) or one global group (computed here).
  MaskedModeRows global_data;
  Eigen::MatrixXd global_smoothness;
  std::vector<std::vector<int>> global_groups;
  std::vector<int> global_units{0};
  if (!options.per_unit) {
    global_groups.push_back({});
    for (int i = 0; i < n; ++i) global_groups.back().push_back(i);
    global_data = masked_mode_rows(problem.basis, problem.modes, global_groups);
    global_smoothness = Eigen::MatrixXd::Zero(problem.modes.cols(), problem.modes.cols());
    add_masked_gram(masked_mode_rows(problem.smoothness_rows, problem.modes, global_groups),
                    Eigen::VectorXd(), global_data.modes, 1.0, global_smoothness);
  }
  const auto& groups = options.per_unit ? problem.unit_groups : global_groups;
  const auto& group_unit = options.per_unit ? problem.group_unit : global_units;
  const MaskedModeRows& data_modes = options.per_unit ? problem.data_modes : global_data;
  const Eigen::MatrixXd& smoothness_gram =
      options.per_unit ? problem.smoothness_gram : global_smoothness;
  const int ng = static_cast<int>(groups.size());

  // μ balances E_s against E_f by their traces on the control points.
  const Eigen::SparseMatrix<double> b = problem.basis;
  const Eigen::VectorXd row_norms = Eigen::VectorXd(problem.basis.cwiseAbs2() * Eigen::VectorXd::Ones(n));
  const double data_trace = weights.dot(row_norms);
  const double mu = options.smoothness * data_trace /
                    std::max(1e-300, problem.smoothness.diagonal().sum());

  // The normal matrix lives in storage reused across rounds: a fresh 10-20 MB matrix per round
  // costs more in page faults than its Cholesky factorisation.
  static thread_local Eigen::MatrixXd a;
  scaled_leading_blocks(smoothness_gram, ng, data_modes.modes, modes, mu, a);
  add_masked_gram(data_modes, weights, modes, 1.0, a);
  const double mean_diagonal = a.diagonal().mean();
  for (int g = 0; g < ng; ++g) {
    a.diagonal().segment(g * modes, n_id).array() += options.prior * mean_diagonal;
    a.diagonal().segment(g * modes + n_id, n_ex).array() += options.expression_prior * mean_diagonal;
  }

  // Right-hand side Σ_c Y_gcᵀ (Bᵀ W (T - B P̄) + μ Q_s (P_ref - P̄))_c.
  const Eigen::MatrixX3d residual_rhs =
      Eigen::MatrixX3d(b.transpose() * (weights.asDiagonal() * (targets - b * model.mean))) +
      mu * (problem.smoothness * (reference - model.mean));
  Eigen::VectorXd rhs_x = Eigen::VectorXd::Zero(ng * modes);
  for (int g = 0; g < ng; ++g)
    for (int i : groups[g])
      for (int c = 0; c < 3; ++c)
        rhs_x.segment(g * modes, modes) +=
            residual_rhs(i, c) * problem.modes.row(3 * i + c).head(modes).transpose();

  // SPD (data + smoothness + prior): blocked Cholesky on the lower triangle.
  const Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>, Eigen::Lower> llt(a);  // in place
  if (llt.info() != Eigen::Success) throw Error("fit_subspace: the system is not positive definite");
  const Eigen::VectorXd x = llt.solve(rhs_x);
  if (!x.allFinite()) throw Error("fit_subspace: the system could not be solved");

  SubspaceSolution out;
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
  out.smoothness_energy = mu * (dp.transpose() * (problem.smoothness * dp)).trace();
  return out;
}

}  // namespace tsplinemm::fit
