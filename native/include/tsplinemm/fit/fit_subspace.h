#pragma once
// Algorithm 1, step 3 (paper Sec. 3.3.1, Eq. 7): per-shape-unit coefficients α^j_i, β^j_i that
// minimise E_M = λ1 E_f + λ2 E_s for fixed correspondences.
#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "tsplinemm/fit/fit_problem.h"

namespace tsplinemm::fit {

struct SubspaceOptions {
  /// λ2/λ1: weight of E_s relative to E_f (both normalised by their traces on control points).
  double smoothness = 1e-2;
  /// Tikhonov prior on the coefficients, relative to the system's mean diagonal; keeps the
  /// 9(N_id + N_ex) coefficients stable where data are missing.
  double prior = 1e-4;
  /// The same for the expression coefficients β. Larger than `prior`, so that β explains what
  /// looks like an expression and not the identity detail the identity modes cannot supply
  /// (which would then be subtracted from the neutral face).
  double expression_prior = 3e-2;
  /// Coupling of the units' expression coefficients, relative to the mean diagonal like the
  /// priors: c Σ_g |β_g - β̄|² (β̄ the mean over the units). A model's expressions are whole-face
  /// blend shapes, so units that disagree about an expression's weight are more likely fitting
  /// something else (used by the identity separation; 0 in Algorithm 1).
  double expression_coupling = 0.0;
  /// The same for the identity coefficients α: c Σ_g |α_g - ᾱ|² (ᾱ over the coupled units).
  /// Independent units slide their part of the face along a scan whose surface does not say
  /// where it lies (the nose unit narrows the inner eye corners, docs/evaluation.md); coupled,
  /// they fit less closely what the modes lack, which Algorithm 2 takes up: used by tsmm-ref
  /// only (T-splineMM_SUs keeps the paper's independent units).
  double identity_coupling = 0.1;
  /// The shape units (by name, model::shape_unit_names) whose α the coupling leaves free.
  /// Coupled, the mouth unit E tucks a closed mouth's lip seam up to 2 mm behind the scan,
  /// where its normals face across the slit and no pair pulls it out.
  std::vector<std::string> free_identity_units = {"E"};
  /// Weight of a contour-opening term |G (P - P_g)|² (FitProblem::contour_gaps = GᵀG; P_g given
  /// to solve), relative to E_f by their traces like `smoothness`: the identity separation holds
  /// the neutral's mouth and eye openings to its identity part's (0: no such term).
  double contour_gaps = 0.0;
  /// Hold the expression coefficients β >= 0 (blend-shape weights), for a factorised round's
  /// weights only (the identity separation); negative ones are set to 0 and the rest re-solved.
  bool nonnegative_expressions = false;
  /// With nonnegative_expressions: an expression whose weight (mean over the units) comes out
  /// below this is held at 0 in every unit too, and the rest re-solved (0: only negative ones).
  double min_expression_weight = 0.0;
  /// Per shape unit (Eq. 3, T-splineMM_SUs) or one global set (Eq. 2, the 3DMM_Glb baseline).
  bool per_unit = true;
  /// Fit expression coefficients β too (false: identity only, for neutral scans).
  bool expressions = true;
  /// Later rounds of a SubspaceFitter reuse the first round's Cholesky factor as the
  /// preconditioner of conjugate gradients while at most this fraction of the samples changed
  /// weight (w is 0 or 1: the change is a low-rank update); beyond it they refactorise.
  double max_changed_weights = 0.1;
  /// Relative residual at which those conjugate gradients stop.
  double tolerance = 1e-5;
  int max_iterations = 40;
};

struct SubspaceSolution {
  /// α: N_id x 9 (per unit) or N_id x 1 (global); β likewise (0 columns when not fitted).
  Eigen::MatrixXd identity, expression;
  /// Control points S(u; α, β) and the identity part S(u; α) (expression removed).
  Eigen::MatrixX3d control_points, identity_control_points;
  double data_energy = 0, smoothness_energy = 0;
  /// Conjugate-gradient iterations (0: solved by a fresh factorisation).
  int iterations = 0;
};

/// Eq. (7)'s normal equations A x = b unsolved, for solvers that couple several fits
/// (fit_sequence.h). x is group-major: per shape unit (group, in FitProblem::unit_groups' order)
/// its N_id α, then its N_ex β.
struct NormalEquations {
  Eigen::MatrixXd matrix;  ///< A (symmetric, both triangles)
  Eigen::VectorXd rhs;     ///< b
  /// A's mean diagonal without the priors and the contour-gap term: the scale of the priors.
  double mean_diagonal = 0;
  int identity_modes = 0, expression_modes = 0, groups = 0;
};

/// A factorised normal matrix of Eq. (7) as a SubspaceFitter keeps it (to store and adopt).
struct StoredFactor {
  std::shared_ptr<const Eigen::MatrixXd> factor;  ///< L of A = L Lᵀ, in the lower triangle
  Eigen::MatrixXd held_inverse;  ///< HeldSolver::held_inverse (empty: made when needed)
  double mean_diagonal = 0;      ///< A's mean diagonal without priors and gap term
};

/// Eq. (7) for the rounds of Algorithm 1 (fixed model, changing correspondences). The first
/// round builds the normal matrix and factorises it; a later round differs from it only in the
/// samples whose weight changed (and in the targets), so it is solved by conjugate gradients
/// preconditioned with that factor, in a few iterations of O(N²) instead of a new Gram matrix and
/// an O(N³) factorisation (N = 9 (N_id + N_ex) coefficients). The smoothness weight μ and the
/// prior are fixed at the factorised round's values so the factor stays exact for them.
class SubspaceFitter {
 public:
  SubspaceFitter(const FitProblem& problem, const SubspaceOptions& options = {});
  ~SubspaceFitter();

  /// Solves Eq. (7) for fixed correspondences.
  /// @param targets    T(u_j) per sample, in the model's frame (π already applied)
  /// @param weights    w(u_j) per sample (0 = missing)
  /// @param reference  control points of the reference S̄1 in E_s
  /// @param gap_reference  P_g of the contour-gap term (needed when options.contour_gaps > 0)
  SubspaceSolution solve(const Eigen::MatrixX3d& targets, const Eigen::VectorXd& weights,
                         const Eigen::MatrixX3d& reference,
                         const Eigen::MatrixX3d* gap_reference = nullptr);

  /// The normal equations solve() would solve for these correspondences, unsolved (arguments as
  /// solve()'s). Discards the fitter's factorisation: the next solve() factorises again.
  NormalEquations normal_equations(const Eigen::MatrixX3d& targets, const Eigen::VectorXd& weights,
                                   const Eigen::MatrixX3d& reference,
                                   const Eigen::MatrixX3d* gap_reference = nullptr);

  /// The surface and energies of coefficients x (NormalEquations' layout) for these
  /// correspondences; iterations 0.
  /// The right-hand side b of the normal equations last assembled (normal_equations() or
  /// solve()) for other targets (arguments as solve()'s; the weights as assembled).
  Eigen::VectorXd right_hand_side(const Eigen::MatrixX3d& targets, const Eigen::VectorXd& weights,
                                  const Eigen::MatrixX3d& reference,
                                  const Eigen::MatrixX3d* gap_reference) const;

  /// Takes a factor made before for these weights with the same options (factor()), instead
  /// of assembling and factorising at the next solve().
  void adopt_factor(const Eigen::VectorXd& weights, const StoredFactor& stored);
  /// The factor for these weights (the one kept when it is for them, else made now).
  StoredFactor factor(const Eigen::VectorXd& weights);

  SubspaceSolution solution(const Eigen::VectorXd& x, const Eigen::MatrixX3d& targets,
                            const Eigen::VectorXd& weights,
                            const Eigen::MatrixX3d& reference) const;

 private:
  struct State;
  void set_scales(const Eigen::VectorXd& weights);
  void assemble(const Eigen::VectorXd& weights);
  const FitProblem& problem_;
  SubspaceOptions options_;
  std::unique_ptr<State> state_;
};

/// Solves Eq. (7) once (a SubspaceFitter used once).
/// @param problem    operators of the model (make_fit_problem)
/// @param targets    T(u_j) per sample, in the model's frame (π already applied)
/// @param weights    w(u_j) per sample (0 = missing)
/// @param reference  control points of the reference S̄1 in E_s
SubspaceSolution fit_subspace(const FitProblem& problem, const Eigen::MatrixX3d& targets,
                              const Eigen::VectorXd& weights, const Eigen::MatrixX3d& reference,
                              const SubspaceOptions& options = {});

}  // namespace tsplinemm::fit
