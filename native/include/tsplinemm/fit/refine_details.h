#pragma once
// Algorithm 2, step 3 (paper Sec. 3.3.2, Eq. 8): the detail terms ξ_id, ξ_ex that the subspace
// cannot supply, with the contour term E_c that keeps identity and expression apart.
#include <Eigen/Core>
#include <Eigen/SparseCholesky>
#include <memory>
#include <vector>

#include "tsplinemm/fit/fit_problem.h"

namespace tsplinemm::fit {

struct DetailOptions {
  /// λ2/λ1: E_s of the full surface S(u; α, β, ξ_id, ξ_ex) against S̄1.
  double smoothness = 2e-3;
  /// λ3/λ1: E_s of the identity part S(u; α, ξ_id) against S̄2.
  double identity_smoothness = 2e-2;
  /// λ4/λ1: E_c, second-order shape of the eye and mouth contours of the identity part.
  double contour = 1.0;
  /// E_c's reference C̄ (Eq. 8): the mean face's contours, as in the paper (neutral faces are
  /// alike there in second order), so contour shape the expression gave Algorithm 1's per-unit α
  /// moves to ξ_ex; false: the identity part S(u; α) itself (E_c then only keeps ξ_id from
  /// bending the contours further). Expression fits only: a neutral scan's identity part is the
  /// whole fit.
  bool contour_reference_mean = true;
  /// Small ridge on ξ_id and ξ_ex (relative to the data term's mean diagonal): details stay
  /// zero where nothing constrains them.
  double ridge = 1e-6;
  /// Extra ridge, at full strength where a control point's basis meets no valid
  /// correspondence (relative to the data term's mean diagonal).
  double unobserved_ridge = 1.0;
  /// The unobserved ridge grows as (unmatched share)^power on the face itself: above 1, control
  /// points matched in part keep more of their detail, unmatched ones all of the ridge.
  double unobserved_power = 1.0;
  /// The same power around the face (ears, neck, scalp: FitProblem::sample_in_face = 0), where
  /// a scan's ragged edges and creases leave points matched in part and no feature can slide;
  /// a control point between the two gets the mean of the powers weighted by its basis mass.
  double outer_unobserved_power = 4.0;
  /// Ridge on ξ_ex where the model's expressions do not move the face
  /// (FitProblem::expression_activity = 0), fading to `ridge` where they do: detail on the
  /// forehead, nose or cheekbones is identity, detail at the mouth and eyes may be either.
  double expression_ridge = 2.0;
  /// Ridge on ξ_ex where the expressions move the face most (activity 1): the detail there
  /// goes to identity unless the contour term E_c pushes it to expression.
  double active_expression_ridge = 0.1;
  /// Solve for ξ_ex too (false: neutral scan, ξ_ex = 0).
  bool expressions = true;
  /// Relative residual at which the conjugate-gradient solve of the coupled system stops.
  double tolerance = 1e-3;
  int max_iterations = 200;
};

/// The sparsity pattern shared by Algorithm 2's matrices (BᵀWB, Q_s, Q_c, the ridges) and where
/// each term lands in it, made once per model (FitProblem::detail_operators): a round fills the
/// values in one pass over the samples instead of forming sparse products and sums.
struct DetailSolvers;
struct DetailSolverPool;

struct DetailOperators {
  Eigen::SparseMatrix<double> pattern;  ///< n x n, union of the terms' patterns (values 0)
  Eigen::VectorXd smoothness_values;    ///< Q_s on the pattern's value slots
  Eigen::VectorXd contour_values;       ///< Q_c likewise
  std::vector<int> diagonal_at;         ///< slot of (i, i)
  /// Per sample j, pair_at from pair_offset[j] on: slot of (a_k, a_l) for each pair k, l of the
  /// basis functions nonzero at u_j, in the order of row j of B (k-major); samples with the same
  /// basis functions share one block.
  std::vector<int> pair_offset, pair_at;
  /// Sparse Cholesky solvers whose symbolic analysis (ordering, elimination tree) is done for
  /// these patterns: DetailRefiners take one and give it back, so only a model's first fit (or
  /// the first of fits running at once) pays for the analysis.
  std::shared_ptr<DetailSolverPool> solver_pool;
};

/// Builds the operators for a problem (its basis, smoothness and contour).
DetailOperators make_detail_operators(const FitProblem& problem);

struct DetailSolution {
  Eigen::MatrixX3d identity_detail, expression_detail;  ///< ξ_id, ξ_ex (n x 3)
  /// ξ_ex of the solve before the split toward the mean face's contours (the next round's
  /// starting point: the conjugate gradients solve for it).
  Eigen::MatrixX3d unsplit_expression_detail;
  int iterations = 0;  ///< conjugate-gradient iterations
};

/// Eq. (8) for a sequence of correspondence sets: keeps the sparse factorisations' symbolic
/// analysis (the pattern is fixed by the model) so each round only factorises numerically.
class DetailRefiner {
 public:
  DetailRefiner(const FitProblem& problem, const DetailOptions& options = {});
  ~DetailRefiner();

  /// Solves Eq. (8) for fixed correspondences.
  /// @param targets, weights  T(u_j), w(u_j) in the model's frame
  /// @param full_base         control points S(u; α, β) from Algorithm 1
  /// @param identity_base     control points S(u; α)
  /// @param reference_full    S̄1 (control points), reference of the full surface's E_s
  /// @param reference_identity S̄2, reference of the identity part's E_s
  /// @param start             previous round's solution (warm start) or null
  DetailSolution solve(const Eigen::MatrixX3d& targets, const Eigen::VectorXd& weights,
                       const Eigen::MatrixX3d& full_base, const Eigen::MatrixX3d& identity_base,
                       const Eigen::MatrixX3d& reference_full,
                       const Eigen::MatrixX3d& reference_identity,
                       const DetailSolution* start = nullptr);

 private:
  const FitProblem& problem_;
  DetailOptions options_;
  std::shared_ptr<const DetailOperators> operators_;
  std::unique_ptr<DetailSolvers> solvers_;
};

/// One solve of Eq. (8) (a DetailRefiner used once).
DetailSolution refine_details(const FitProblem& problem, const Eigen::MatrixX3d& targets,
                              const Eigen::VectorXd& weights, const Eigen::MatrixX3d& full_base,
                              const Eigen::MatrixX3d& identity_base,
                              const Eigen::MatrixX3d& reference_full,
                              const Eigen::MatrixX3d& reference_identity,
                              const DetailOptions& options = {});

}  // namespace tsplinemm::fit
