#include "tsplinemm/fit/subspace_rounds.h"

#include <cmath>
#include <memory>
#include <string>

#include "tsplinemm/core/timing.h"
#include "tsplinemm/fit/baselines.h"
#include "tsplinemm/fit/fit_subspace.h"
#include "tsplinemm/registration/mirror_targets.h"

namespace tsplinemm::fit {
namespace {

double rms_change(const Eigen::MatrixX3d& a, const Eigen::MatrixX3d& b) {
  return std::sqrt((a - b).rowwise().squaredNorm().mean());
}

VertexBaseline::Segments baseline_segments(const FitOptions& options) {
  if (options.method != FitMethod::segments_3dmm) return VertexBaseline::Segments::none;
  return options.segments_as_shape_units ? VertexBaseline::Segments::shape_units
                                         : VertexBaseline::Segments::blanz_vetter;
}

}  // namespace

bool is_tspline_method(FitMethod method) {
  return method == FitMethod::tsmm_ref || method == FitMethod::tsmm_su;
}

SurfaceState run_subspace_rounds(const FitProblem& problem, TargetFinder& targets,
                                 const StartShape& start, RoundTargets first,
                                 const FitOptions& options, bool with_landmarks,
                                 RoundsState& rounds) {
  const model::Model& model = *problem.model;
  const bool tspline = is_tspline_method(options.method);
  std::unique_ptr<VertexBaseline> baseline;
  if (!tspline)
    baseline =
        std::make_unique<VertexBaseline>(problem, baseline_segments(options), options.expressions);
  SubspaceOptions so = options.subspace;
  so.expressions = options.expressions;
  // The coupling trades Algorithm 1's closeness for correspondence, which Algorithm 2 restores:
  // T-splineMM_SUs (Algorithm 1 alone) keeps the paper's independent units.
  if (options.method != FitMethod::tsmm_ref) so.identity_coupling = 0;
  std::unique_ptr<SubspaceFitter> subspace_fitter;
  if (tspline) subspace_fitter = std::make_unique<SubspaceFitter>(problem, so);
  SurfaceState state;
  state.full = problem.basis * start.control_points;
  state.identity = problem.basis * model.mean;
  state.control_points = start.control_points;
  state.identity_control_points = model.mean;
  for (int r = 0; r < options.subspace_rounds; ++r) {
    if (r > 0)
      report_progress(options, "fitting the shape units", 0.1 + 0.5 * r / options.subspace_rounds);
    const RoundTargets t =
        r == 0 ? std::move(first) : targets.find(state.full, rounds.pose, Round::subspace);
    rounds.weights = t.weights;
    Eigen::MatrixX3d target_points = rounds.pose.inverse().apply(t.pairs.points);
    Eigen::VectorXd solve_weights = rounds.weights;
    rounds.mirrored_samples =
        registration::add_mirrored_targets(problem.sample_mirror, options.targets.mirror_weight,
                                           state.full, target_points, solve_weights);
    // The alignment passed the check but the surface meets almost nothing it could match (the
    // back of a scan facing the other way, say).
    if (r == 0 && solve_weights.sum() < 0.05 * solve_weights.size())
      throw Error("the scan does not look like a face: after alignment only " +
                  std::to_string(static_cast<int>(100 * solve_weights.mean())) +
                  " % of the model found matching scan surface " + not_a_face_hint(with_landmarks));
    const auto ts = Clock::now();
    SurfaceState next;
    double data_energy = 0;
    int iterations = 0;
    if (tspline) {
      const SubspaceSolution sol =
          subspace_fitter->solve(target_points, solve_weights, state.control_points);
      iterations = sol.iterations;
      next.control_points = sol.control_points;
      next.identity_control_points = sol.identity_control_points;
      next.full = problem.basis * sol.control_points;
      next.identity = problem.basis * sol.identity_control_points;
      next.alpha = sol.identity;
      next.beta = sol.expression;
      data_energy = sol.data_energy;
    } else {
      next = baseline->solve(target_points, solve_weights, so.prior);
      data_energy =
          (solve_weights.asDiagonal() * (next.full - target_points).rowwise().squaredNorm()).sum();
    }
    rounds.solve_ms += ms_since(ts);
    const double change = rms_change(next.full, state.full);
    state = next;
    // π re-estimated from the new surface and its correspondences (Algorithm 1, step 2).
    rounds.pose = registration::umeyama(state.full, t.pairs.points, true, &rounds.weights);
    rounds.rounds.push_back(
        RoundReport{"subspace", data_energy, rounds.weights.mean(), change, iterations});
    if (change < options.tolerance) break;
  }
  return state;
}

}  // namespace tsplinemm::fit
