#include "tsplinemm/fit/detail_rounds.h"

#include "tsplinemm/core/timing.h"
#include "tsplinemm/fit/refine_details.h"
#include "tsplinemm/registration/mirror_targets.h"

namespace tsplinemm::fit {

Details run_detail_rounds(const FitProblem& problem, TargetFinder& targets,
                          const SurfaceState& subspace, const FitOptions& options,
                          RoundsState& rounds) {
  Details xi;
  xi.identity = Eigen::MatrixX3d::Zero(problem.model->control_points(), 3);
  xi.expression = xi.identity;
  if (options.method != FitMethod::tsmm_ref) return xi;
  Eigen::MatrixX3d reference_full = subspace.control_points;
  Eigen::MatrixX3d reference_identity = subspace.identity_control_points;
  DetailOptions detail_options = options.details;
  detail_options.expressions = options.expressions;
  DetailRefiner refiner(problem, detail_options);
  DetailSolution d;
  for (int r = 0; r < options.detail_rounds; ++r) {
    report_progress(options, "refining details", 0.6 + 0.35 * r / options.detail_rounds);
    const Eigen::MatrixX3d surface =
        problem.basis * (subspace.control_points + xi.identity + xi.expression);
    const RoundTargets t = targets.find(surface, rounds.pose, Round::detail);
    rounds.weights = t.weights;
    Eigen::MatrixX3d target_points = rounds.pose.inverse().apply(t.pairs.points);
    Eigen::VectorXd solve_weights = rounds.weights;
    rounds.mirrored_samples =
        registration::add_mirrored_targets(problem.sample_mirror, options.targets.mirror_weight,
                                           surface, target_points, solve_weights);
    const auto ts = Clock::now();
    d = refiner.solve(target_points, solve_weights, subspace.control_points,
                      subspace.identity_control_points, reference_full, reference_identity,
                      r > 0 ? &d : nullptr);
    rounds.solve_ms += ms_since(ts);
    xi.identity = d.identity_detail;
    xi.expression = d.expression_detail;
    reference_full = subspace.control_points + xi.identity + xi.expression;
    reference_identity = subspace.identity_control_points + xi.identity;
    const Eigen::MatrixX3d fitted = problem.basis * reference_full;
    const double data_energy =
        (rounds.weights.asDiagonal() * (fitted - target_points).rowwise().squaredNorm()).sum();
    rounds.rounds.push_back(
        RoundReport{"details", data_energy, rounds.weights.mean(), std::nullopt, d.iterations});
  }
  return xi;
}

}  // namespace tsplinemm::fit
