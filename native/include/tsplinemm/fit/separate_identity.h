#pragma once
// Separating identity from expression in a fitted face (the goal of paper Sec. 3.3.2 and its
// Table 3): which part of the fitted control points is the expression to take away for the
// neutral face S(u; α, ξ_id).
#include <Eigen/Core>
#include <atomic>
#include <future>
#include <memory>
#include <mutex>

#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/fit_subspace.h"

namespace tsplinemm::fit {

/// Priors of the separation, relative to its system's mean diagonal (as SubspaceOptions').
/// Algorithm 1 needs weak priors to follow a scan far from the subspace, and then its per-unit
/// α and β both bend to whatever the modes can reach: expressions outside the model go partly
/// into β of the wrong expressions (with negative or > 1 weights) and partly into α. Fitting
/// the finished surface once more with MAP-strength priors on both leaves the fit itself
/// untouched and takes away only the expression the model's expressions explain at plausible
/// weights, about alike in every unit, and never negative: the identity detail the identity
/// modes lack otherwise leaks into negative weights of the expressions.
struct SeparationOptions {
  bool enabled = true;
  double prior = 0.1;             ///< on the identity coefficients α
  double expression_prior = 0.1;  ///< on the expression coefficients β
  /// Of the units' β (SubspaceOptions::expression_coupling): strong enough that the units agree
  /// on each whole-face blend shape's weight (a weak coupling lets one unit's β of an open jaw
  /// fall short of what the mouth shows, the rest of the opening left in the neutral face).
  double expression_coupling = 1000;
  bool nonnegative_expressions = true;  ///< β >= 0 (SubspaceOptions::nonnegative_expressions)
  /// The smallest weight taken for an expression (SubspaceOptions::min_expression_weight): one the
  /// separation finds weaker than this is identity detail or an expression the model lacks read
  /// as one of its own far more often than a real expression, so it stays in the neutral face.
  /// The prior shrinks the weights found, so a weak true expression is left in the neutral face
  /// too.
  double min_expression_weight = 0.15;
  /// A neutral face has its mouth closed and its eyes at rest (paper Sec. 3.3.2): the identity
  /// detail (fit - identity part - expression) must not open or close them, so the gaps between
  /// facing inner-lip and eyelid landmarks of the identity part + expression match the fit's
  /// (SubspaceOptions::contour_gaps). Without it an open jaw the least-squares β underrates stays
  /// in the neutral face as an open mouth.
  double contour_gaps = 0.3;
};

/// Algorithm 1's options with the separation's priors, coupling, constraints and gap term.
SubspaceOptions separation_subspace(const SubspaceOptions& subspace,
                                    const SeparationOptions& options);

/// What a stored separation factor was made for (FitProblem::separator_stamp without its last
/// entry): the options of `separation_subspace`'s result its normal matrix depends on.
Eigen::VectorXd separator_stamp(const SubspaceOptions& separation);

struct IdentitySeparation {
  /// α and β per shape unit (N_id x 9, N_ex x 9) of the separating fit.
  Eigen::MatrixXd identity, expression;
  /// Its identity part P̄ + Σ α P_id (control points).
  Eigen::MatrixX3d identity_control_points;
  /// The expression part Σ β P_ex (control point offsets): fitted - this = neutral.
  Eigen::MatrixX3d expression_offset;
};

/// Eq. (7) with the separation's priors, every sample weighted 1 and the targets on the fitted
/// surface itself: the normal matrix is the same for every fit of a model, so it is factorised
/// once and a separation costs a right-hand side and two triangular solves.
class IdentitySeparator {
 public:
  /// @param problem   operators of the model (make_fit_problem)
  /// @param subspace  Algorithm 1's options (smoothness); priors from `options`
  IdentitySeparator(const FitProblem& problem, const SubspaceOptions& subspace,
                    const SeparationOptions& options);

  /// Splits fitted control points into identity and expression (thread-safe).
  /// @param control_points     P of the fitted face S(u; α, β, ξ_id, ξ_ex), model frame
  /// @param expression_detail  its ξ_ex (the contour gaps of P - ξ_ex are the ones to explain);
  ///                           null: zero
  IdentitySeparation separate(const Eigen::MatrixX3d& control_points,
                              const Eigen::MatrixX3d* expression_detail = nullptr);

  /// Whether this separator was made for `problem` with these options.
  bool made_for(const FitProblem& problem, const SubspaceOptions& subspace,
                const SeparationOptions& options) const;

  /// Factorises the separation's normal matrix now (the first separate() does it otherwise).
  void factorise();

  /// The factorised normal matrix with the held inverse of its expressions, for storing
  /// (FitProblem::separator_factor); factorises now if it is not yet.
  StoredFactor stored_factor();
  /// Whether the normal matrix is factorised (a separate() costs only solves).
  bool factorised() const { return factorised_; }

 private:
  const FitProblem* problem_;
  SubspaceOptions subspace_;
  std::mutex mutex_;
  SubspaceFitter fitter_;
  std::atomic<bool> factorised_{false};
};

/// Where a FitProblem keeps its separator (FitProblem::separator_slot).
struct SeparatorSlot {
  std::mutex mutex;
  std::shared_ptr<IdentitySeparator> separator;
};

/// The problem's shared separator for these options: made at the first fit that needs it (so a
/// model's first fit pays the factorisation), replaced when a fit asks for other options.
std::shared_ptr<IdentitySeparator> identity_separator(const FitProblem& problem,
                                                      const SubspaceOptions& subspace,
                                                      const SeparationOptions& options);

/// Makes and factorises the problem's separator on a thread of its own while a fit runs, when
/// it is not factorised yet: a model's first fit (a one-shot command line call) then finds it
/// ready instead of paying for it at the end. The fit does not keep every core busy, so the
/// extra thread mostly uses what the fit leaves.
/// @returns the thread's future (wait on it before returning from the fit, also on errors);
///          invalid when there is nothing to do
std::future<void> factorise_separator_in_background(const FitProblem& problem,
                                                    const SubspaceOptions& subspace,
                                                    const SeparationOptions& options);

}  // namespace tsplinemm::fit
