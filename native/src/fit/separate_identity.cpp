#include "tsplinemm/fit/separate_identity.h"

#include <omp.h>

namespace tsplinemm::fit {
SubspaceOptions separation_subspace(const SubspaceOptions& subspace,
                                    const SeparationOptions& options) {
  SubspaceOptions o = subspace;
  o.prior = options.prior;
  o.expression_prior = options.expression_prior;
  o.expression_coupling = options.expression_coupling;
  o.nonnegative_expressions = options.nonnegative_expressions;
  o.min_expression_weight = options.min_expression_weight;
  o.contour_gaps = options.contour_gaps;
  o.identity_coupling = 0;  // its targets are the fitted surface itself: nothing slides
  o.per_unit = true;
  o.expressions = true;
  return o;
}

Eigen::VectorXd separator_stamp(const SubspaceOptions& o) {
  Eigen::VectorXd stamp(5);
  stamp << o.smoothness, o.prior, o.expression_prior, o.expression_coupling, o.contour_gaps;
  return stamp;
}

IdentitySeparator::IdentitySeparator(const FitProblem& problem, const SubspaceOptions& subspace,
                                     const SeparationOptions& options)
    : problem_(&problem),
      subspace_(separation_subspace(subspace, options)),
      fitter_(problem, subspace_) {
  // The factor stored with the model when it was made for these options.
  const Eigen::VectorXd stamp = separator_stamp(subspace_);
  const Eigen::VectorXd& stored = problem.separator_stamp;
  if (stored.size() == stamp.size() + 1 && stored.head(stamp.size()) == stamp) {
    fitter_.adopt_factor(
        Eigen::VectorXd::Ones(problem.basis.rows()),
        {problem.separator_factor, problem.separator_held_inverse, stored(stamp.size())});
    factorised_ = true;
  }
}

StoredFactor IdentitySeparator::stored_factor() {
  const std::lock_guard<std::mutex> lock(mutex_);
  factorised_ = true;
  return fitter_.factor(Eigen::VectorXd::Ones(problem_->basis.rows()));
}

bool IdentitySeparator::made_for(const FitProblem& problem, const SubspaceOptions& subspace,
                                 const SeparationOptions& options) const {
  const SubspaceOptions o = separation_subspace(subspace, options);
  return problem_ == &problem && o.smoothness == subspace_.smoothness &&
         o.prior == subspace_.prior && o.expression_prior == subspace_.expression_prior &&
         o.expression_coupling == subspace_.expression_coupling &&
         o.nonnegative_expressions == subspace_.nonnegative_expressions &&
         o.min_expression_weight == subspace_.min_expression_weight &&
         o.contour_gaps == subspace_.contour_gaps;
}

void IdentitySeparator::factorise() {
  if (!factorised_) separate(problem_->model->mean);  // (the solution is not needed)
}

IdentitySeparation IdentitySeparator::separate(const Eigen::MatrixX3d& control_points,
                                               const Eigen::MatrixX3d* expression_detail) {
  const FitProblem& p = *problem_;
  const Eigen::MatrixX3d targets = p.basis * control_points;
  const Eigen::VectorXd weights = Eigen::VectorXd::Ones(targets.rows());
  const Eigen::MatrixX3d gap_reference =
      expression_detail ? Eigen::MatrixX3d(control_points - *expression_detail) : control_points;
  SubspaceSolution sol;
  {
    // The fitter keeps its factor (all weights 1: every call reuses it) and its last solution.
    const std::lock_guard<std::mutex> lock(mutex_);
    sol = fitter_.solve(targets, weights, control_points, &gap_reference);
    factorised_ = true;
  }
  IdentitySeparation out;
  out.identity = sol.identity;
  out.expression = sol.expression;
  out.identity_control_points = sol.identity_control_points;
  out.expression_offset = sol.control_points - sol.identity_control_points;
  return out;
}

std::shared_ptr<IdentitySeparator> identity_separator(const FitProblem& problem,
                                                      const SubspaceOptions& subspace,
                                                      const SeparationOptions& options) {
  if (!problem.separator_slot)
    return std::make_shared<IdentitySeparator>(problem, subspace, options);
  SeparatorSlot& slot = *problem.separator_slot;
  const std::lock_guard<std::mutex> lock(slot.mutex);
  if (!slot.separator || !slot.separator->made_for(problem, subspace, options))
    slot.separator = std::make_shared<IdentitySeparator>(problem, subspace, options);
  return slot.separator;
}

std::future<void> factorise_separator_in_background(const FitProblem& problem,
                                                    const SubspaceOptions& subspace,
                                                    const SeparationOptions& options) {
  if (problem.separator_slot) {
    SeparatorSlot& slot = *problem.separator_slot;
    const std::lock_guard<std::mutex> lock(slot.mutex);
    if (slot.separator && slot.separator->made_for(problem, subspace, options) &&
        slot.separator->factorised())
      return {};
  }
  return std::async(std::launch::async, [&problem, subspace, options] {
    // One thread: the fit's own parallel regions have the cores.
    omp_set_num_threads(1);
    identity_separator(problem, subspace, options)->factorise();
  });
}

}  // namespace tsplinemm::fit
