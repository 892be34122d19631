#include "tsplinemm/fit/fit_sequence.h"

#include <omp.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <exception>
#include <mutex>
#include <thread>

#include "tsplinemm/core/concurrent_jobs.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/fit/expression_weights.h"
#include "tsplinemm/fit/held_solve.h"
#include "tsplinemm/fit/separate_identity.h"
#include "tsplinemm/fit/subspace_rounds.h"
#include "tsplinemm/registration/similarity.h"

namespace tsplinemm::fit {
namespace {

void check_frames(const FitProblem& problem, const FitOptions& options,
                  const std::vector<FitResult>& frames, const std::vector<bool>& cuts,
                  const SequenceOptions& sequence) {
  if (frames.empty()) throw Error("the sequence has no frame");
  if (!is_tspline_method(options.method) || !options.expressions || !options.separation.enabled)
    throw Error(
        "a sequence is fitted by a T-spline method (tsmm-ref, tsmm-su) with expressions and the "
        "identity separation on");
  if (!cuts.empty() && cuts.size() != frames.size())
    throw Error("the sequence's cuts: one flag per frame is needed");
  if (!(sequence.smoothness >= 0) || !std::isfinite(sequence.smoothness))
    throw Error("the sequence's smoothness must be at least 0 (got " +
                std::to_string(sequence.smoothness) + ")");
  if (sequence.rounds < 1) throw Error("the sequence needs at least one round");
  const model::Model& model = *problem.model;
  for (size_t f = 0; f < frames.size(); ++f)
    if (frames[f].control_points.rows() != model.control_points() ||
        frames[f].expression.rows() != model.expression_modes() ||
        frames[f].expression.cols() != model::kShapeUnitCount ||
        frames[f].expression_detail.rows() != model.control_points())
      throw Error("frame " + std::to_string(f + 1) + " was not fitted by this model's " +
                  "T-spline method with expressions");
}

// The rows `rows` and columns `cols` of `a`.
Eigen::MatrixXd part(const Eigen::MatrixXd& a, const std::vector<int>& rows,
                     const std::vector<int>& cols) {
  Eigen::MatrixXd out(rows.size(), cols.size());
  for (size_t j = 0; j < cols.size(); ++j)
    for (size_t i = 0; i < rows.size(); ++i) out(i, j) = a(rows[i], cols[j]);
  return out;
}

Eigen::VectorXd part(const Eigen::VectorXd& v, const std::vector<int>& rows) {
  Eigen::VectorXd out(rows.size());
  for (size_t i = 0; i < rows.size(); ++i) out(i) = v(rows[i]);
  return out;
}

// u_e(i) (N_ex x control points): how far expression mode e moves control point i, of the most
// it moves any point.
Eigen::MatrixXd expression_reach(const model::Model& model) {
  const Eigen::Index n = model.control_points();
  Eigen::MatrixXd reach(model.expression_modes(), n);
  for (int e = 0; e < model.expression_modes(); ++e) {
    for (Eigen::Index i = 0; i < n; ++i)
      reach(e, i) = model.expression_basis.block<3, 1>(3 * i, e).norm();
    reach.row(e) /= std::max(1e-12, reach.row(e).maxCoeff());
  }
  return reach;
}

// Per control point and coordinate, the weighted median over the frames (the value where the
// frames' weight below and above it balance; weights: frames x control points).
Eigen::MatrixX3d weighted_median(const std::vector<Eigen::MatrixX3d>& frames,
                                 const Eigen::MatrixXd& weights) {
  Eigen::MatrixX3d out(frames[0].rows(), 3);
  std::vector<std::pair<double, double>> values(frames.size());
  for (Eigen::Index i = 0; i < out.rows(); ++i)
    for (int c = 0; c < 3; ++c) {
      const double half = 0.5 * weights.col(i).sum();
      for (size_t f = 0; f < frames.size(); ++f) values[f] = {frames[f](i, c), weights(f, i)};
      std::sort(values.begin(), values.end());
      double below = 0;
      size_t k = 0;
      while (k + 1 < values.size() && below + values[k].second < half) below += values[k++].second;
      out(i, c) = values[k].first;
    }
  return out;
}

// The similarity that maps `source` onto `target` (rows), robustly: Umeyama, then iteratively
// reweighted with the rows that disagree most (an expression one of them has and the other
// lacks) weighted down by 1 / (1 + (r / median r)²), r their distances after the last similarity
// (until no row moves by 1 % of the median r, at most 10 reweightings: a single one leaves the
// similarity part-way to the rows that agree).
registration::Similarity robust_similarity(const Eigen::MatrixX3d& source,
                                           const Eigen::MatrixX3d& target) {
  registration::Similarity t = registration::umeyama(source, target, true);
  Eigen::MatrixX3d moved = t.apply(source);
  std::vector<double> sorted(source.rows());
  for (int k = 0; k < 10; ++k) {
    const Eigen::VectorXd r = (moved - target).rowwise().norm();
    std::copy(r.data(), r.data() + r.size(), sorted.begin());
    std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
    const double scale = std::max(1e-12, sorted[sorted.size() / 2]);
    const Eigen::VectorXd weights = (1.0 + (r / scale).array().square()).inverse().matrix();
    t = registration::umeyama(source, target, true, &weights);
    const Eigen::MatrixX3d next = t.apply(source);
    const double step = (next - moved).rowwise().norm().maxCoeff();
    moved = next;
    if (step < 0.01 * scale) break;
  }
  return t;
}

// Similarities T_f that bring the frames' own neutral faces (samples) onto their mean: the
// frames' poses π_f carry what expression and noise leave in them, so their model frames differ
// a little.
std::vector<registration::Similarity> common_frame(const FitProblem& problem,
                                                   const std::vector<FitResult>& frames) {
  const size_t count = frames.size();
  std::vector<Eigen::MatrixX3d> own(count);
  Eigen::MatrixX3d mean = Eigen::MatrixX3d::Zero(problem.basis.rows(), 3);
  for (size_t f = 0; f < count; ++f) {
    own[f] = problem.basis * frames[f].identity_control_points;
    mean += own[f] / double(count);
  }
  std::vector<registration::Similarity> to_common(count);
  for (size_t f = 0; f < count; ++f) to_common[f] = robust_similarity(own[f], mean);
  return to_common;
}

}  // namespace

SequenceFit join_sequence(const FitProblem& problem, const FitOptions& options,
                          const std::vector<FitResult>& frames, const std::vector<bool>& cuts,
                          const SequenceOptions& sequence) {
  const auto t0 = Clock::now();
  check_frames(problem, options, frames, cuts, sequence);
  const model::Model& model = *problem.model;
  const int count = static_cast<int>(frames.size());
  const int samples = static_cast<int>(problem.basis.rows());
  SubspaceOptions so = separation_subspace(options.subspace, options.separation);
  so.expression_prior = sequence.expression_prior;
  SubspaceFitter fitter(problem, so);
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(samples);

  // 0. One model frame for every frame: P_f, ξ_ex,f and π_f moved by T_f (the basis sums to 1,
  // so B T(P) = T(B P) and each frame's fitted surface stays where it was in its scan).
  SequenceFit out;
  out.frames.resize(count);
  std::vector<Eigen::MatrixX3d> points(count), detail(count);
  for (int f = 0; f < count; ++f) {
    points[f] = frames[f].control_points;
    detail[f] = frames[f].expression_detail;
    out.frames[f].model_to_scan = frames[f].model_to_scan;
  }
  auto move_frames = [&](const std::vector<registration::Similarity>& moves) {
    for (int f = 0; f < count; ++f) {
      const registration::Similarity& t = moves[f];
      points[f] = t.apply(points[f]);
      detail[f] = t.scale * detail[f] * t.rotation.transpose();
      out.frames[f].model_to_scan = out.frames[f].model_to_scan.compose(t.inverse());
    }
  };
  move_frames(common_frame(problem, frames));

  // 1. The separation's normal matrix (every sample weighted 1: the same for every frame).
  const NormalEquations eq =
      fitter.normal_equations(problem.basis * points[0], ones, points[0], &points[0]);
  const int n_id = eq.identity_modes, n_ex = eq.expression_modes, ng = eq.groups;
  const int modes = n_id + n_ex;
  std::vector<int> alpha_index, beta_index;
  for (int g = 0; g < ng; ++g) {
    for (int i = 0; i < n_id; ++i) alpha_index.push_back(g * modes + i);
    for (int e = 0; e < n_ex; ++e) beta_index.push_back(g * modes + n_id + e);
  }
  const Eigen::MatrixXd a_ab = part(eq.matrix, alpha_index, beta_index);
  const Eigen::LLT<Eigen::MatrixXd> alpha_solver(part(eq.matrix, alpha_index, alpha_index));
  if (alpha_solver.info() != Eigen::Success)
    throw Error("the sequence's identity system is not positive definite");
  // A_ββ + d s for d = 0, 1, 2 neighbours in the shot.
  const double s = sequence.smoothness * eq.mean_diagonal;
  std::vector<int> neighbours(count, 0);
  for (int f = 0; f + 1 < count; ++f)
    if (cuts.empty() || !cuts[f + 1]) ++neighbours[f], ++neighbours[f + 1];
  HeldSolver beta_solver[3];
  const Eigen::MatrixXd a_bb = part(eq.matrix, beta_index, beta_index);
  for (int d = 0; d < 3; ++d) {
    if (std::find(neighbours.begin(), neighbours.end(), d) == neighbours.end()) continue;
    beta_solver[d].matrix() = a_bb;
    beta_solver[d].matrix().diagonal().array() += d * s;
    if (!beta_solver[d].factorise())
      throw Error("the sequence's expression system is not positive definite");
  }
  const ExpressionLayout layout{ng, n_ex, 0, n_ex, so.min_expression_weight};
  std::vector<Eigen::VectorXd> beta(count);
  for (int f = 0; f < count; ++f) {
    beta[f].resize(ng * n_ex);  // the frame's own separation as the start
    for (int g = 0; g < ng; ++g)
      beta[f].segment(g * n_ex, n_ex) = frames[f].expression.col(problem.group_unit[g]);
  }

  const Eigen::MatrixXd reach = expression_reach(model);
  Eigen::MatrixX3d neutral;
  std::vector<Eigen::MatrixX3d> targets(count), expression_offset(count);
  for (int pass = 0; pass < 2; ++pass) {
    if (pass > 0) {
      // The frames re-posed onto the model's explanation of them, the shared neutral and their
      // expression (their poses from the fits alone took part of the expression the model
      // lacks), and solved again.
      std::vector<registration::Similarity> moves(count);
      for (int f = 0; f < count; ++f)
        moves[f] = robust_similarity(targets[f], problem.basis * (neutral + expression_offset[f]));
      move_frames(moves);
    }
    // b_f of each frame: its fitted surface the targets, its contours without ξ_ex the gaps'.
    std::vector<Eigen::VectorXd> b_alpha(count), b_beta(count);
    for (int f = 0; f < count; ++f) {
      targets[f] = problem.basis * points[f];
      const Eigen::MatrixX3d gaps = points[f] - detail[f];
      const Eigen::VectorXd b = fitter.right_hand_side(targets[f], ones, points[f], &gaps);
      b_alpha[f] = part(b, alpha_index);
      b_beta[f] = part(b, beta_index);
    }

    // 2. Alternations: the shared α from every frame, then the frames' β in a Gauss–Seidel sweep.
    Eigen::VectorXd alpha;
    for (int round = 0; round < sequence.rounds; ++round) {
      Eigen::VectorXd rhs = Eigen::VectorXd::Zero(alpha_index.size());
      for (int f = 0; f < count; ++f) rhs += b_alpha[f] - a_ab * beta[f];
      alpha = alpha_solver.solve(rhs / count);
      const Eigen::VectorXd coupling = a_ab.transpose() * alpha;
      double change = 0;
      for (int f = 0; f < count; ++f) {
        Eigen::VectorXd r = b_beta[f] - coupling;
        if (f > 0 && (cuts.empty() || !cuts[f])) r += s * beta[f - 1];
        if (f + 1 < count && (cuts.empty() || !cuts[f + 1])) r += s * beta[f + 1];
        HeldSolver& solver = beta_solver[neighbours[f]];
        Eigen::VectorXd next = solver.solve(r);
        if (so.nonnegative_expressions) next = solver.hold_expressions(next, layout);
        change = std::max(change, (next - beta[f]).cwiseAbs().maxCoeff());
        beta[f] = next;
      }
      out.weight_change.push_back(change);
    }

    // 3. The surfaces of the coefficients, then the neutral face.
    std::vector<Eigen::MatrixX3d> neutral_of(count);
    Eigen::VectorXd x(ng * modes);
    for (int f = 0; f < count; ++f) {
      for (size_t k = 0; k < alpha_index.size(); ++k) x(alpha_index[k]) = alpha(k);
      for (size_t k = 0; k < beta_index.size(); ++k) x(beta_index[k]) = beta[f](k);
      const SubspaceSolution sol = fitter.solution(x, targets[f], ones, points[f]);
      if (f == 0) {
        out.identity = sol.identity;
        out.identity_control_points = sol.identity_control_points;
      }
      expression_offset[f] = sol.control_points - sol.identity_control_points;
      neutral_of[f] = points[f] - expression_offset[f] - detail[f];
      out.frames[f].expression = sol.expression;
      out.frames[f].weights = expression_weights(model, sol.expression);
    }
    // Frames nearer neutral leave less of their expression in their neutral (the separation
    // under-reads a weight more the stronger it is), and only where that expression moves the
    // face: frame f counts 1 / (0.3 + Σ_e w_f,e u_e(i)) at control point i (0.3: a gentle
    // preference, a sharper one leaves the median to the few frames nearest neutral).
    Eigen::MatrixXd trust(count, reach.cols());
    for (int f = 0; f < count; ++f)
      trust.row(f) = (0.3 + (out.frames[f].weights.transpose() * reach).array()).inverse().matrix();
    neutral = weighted_median(neutral_of, trust);
  }
  // The details: ξ_id shared, each frame's ξ_ex what is left of its fit.
  out.identity_detail = neutral - out.identity_control_points;
  out.identity_control_points = neutral;
  const Eigen::MatrixX3d neutral_samples = problem.basis * neutral;
  for (int f = 0; f < count; ++f) {
    SequenceFrame& frame = out.frames[f];
    frame.control_points = points[f];
    frame.expression_detail = points[f] - expression_offset[f] - neutral;
    frame.neutral = frame.model_to_scan.apply(neutral_samples);
  }
  out.join_ms = ms_since(t0);
  return out;
}

std::vector<FitResult> fit_frames(const FitProblem& problem, const std::vector<io::Mesh>& scans,
                                  const std::vector<const io::Landmarks*>& landmarks,
                                  const FitOptions& options, int jobs,
                                  const std::vector<std::string>& names) {
  const int count = static_cast<int>(scans.size());
  if (count == 0) throw Error("the sequence has no frame");
  if (landmarks.size() != scans.size()) throw Error("fit_frames: one landmark set per frame");
  if (jobs < 0) throw Error("jobs must be 0 (one per core) or more, not " + std::to_string(jobs));
  validate(options);
  std::vector<FitResult> out(count);
  std::atomic<int> next{0};
  std::atomic<bool> stop{false}, cancelled{false};
  std::mutex mutex;  // the first error, and the progress callback and its fractions
  // The sequence's fraction is the sum of the frames' (a finished frame's is 1): with frames
  // fitted at once it still only grows, as a progress bar needs.
  std::vector<double> frame_fraction(count, 0.0);
  double fraction_sum = 0;
  auto advance = [&](int f, double fraction) {
    fraction = std::max(frame_fraction[f], std::min(fraction, 1.0));
    fraction_sum += fraction - frame_fraction[f];
    frame_fraction[f] = fraction;
    return std::min(fraction_sum / count, 1.0);  // (the sum of the steps may round past 1)
  };
  std::exception_ptr error;
  int error_frame = count;
  Eigen::Index points = 0;
  for (const io::Mesh& scan : scans) points = std::max(points, scan.vertices.rows());
  const int cores = fit_cores();
  jobs = concurrent_jobs(jobs, count, fit_memory_bytes(static_cast<std::uint64_t>(points)), cores);
  const int threads = std::max(1, cores / jobs);
  auto worker = [&] {
    omp_set_num_threads(threads);
    for (int f; !stop && (f = next++) < count;) {
      FitOptions o = options;
      o.progress = [&](const std::string& stage, double fraction) {
        if (stop) return false;
        if (!options.progress) return true;
        const std::lock_guard<std::mutex> lock(mutex);
        if (stop) return false;  // (another frame's callback cancelled while this one waited)
        // A cancel stops every frame at once: no frame reports after the one that cancelled.
        if (!options.progress("frame " + std::to_string(f + 1) + ": " + stage,
                              advance(f, fraction)))
          cancelled = stop = true;
        return !stop;
      };
      try {
        out[f] = fit_scan(problem, scans[f], landmarks[f], o);
        const std::lock_guard<std::mutex> lock(mutex);
        advance(f, 1.0);
      } catch (const Cancelled&) {  // the user's cancel, or another frame's error
        stop = true;
      } catch (...) {
        const std::lock_guard<std::mutex> lock(mutex);
        stop = true;
        if (f < error_frame) error = std::current_exception(), error_frame = f;
      }
    }
  };
  std::vector<std::thread> pool;
  for (int j = 1; j < jobs; ++j) pool.emplace_back(worker);
  worker();
  for (std::thread& t : pool) t.join();
  omp_set_num_threads(cores);  // the calling thread's count as it was (worker() changed it)
  if (error) {
    try {
      std::rethrow_exception(error);
    } catch (const std::exception& e) {
      const std::string name =
          error_frame < static_cast<int>(names.size()) && !names[error_frame].empty()
              ? " ('" + names[error_frame] + "')"
              : std::string();
      throw Error("frame " + std::to_string(error_frame + 1) + name + ": " + e.what());
    }
  }
  if (cancelled) throw Cancelled();
  return out;
}

}  // namespace tsplinemm::fit
