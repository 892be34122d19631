#include "tsplinemm/fit/fit_scan.h"

#include <algorithm>
#include <future>
#include <string>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/fit/align_scan.h"
#include "tsplinemm/fit/assess_fit.h"
#include "tsplinemm/fit/detail_rounds.h"
#include "tsplinemm/fit/expression_weights.h"
#include "tsplinemm/fit/feature_landmarks.h"
#include "tsplinemm/fit/measure_fit.h"
#include "tsplinemm/fit/neutral_face.h"
#include "tsplinemm/fit/prepare_scan.h"
#include "tsplinemm/fit/round_targets.h"
#include "tsplinemm/fit/separate_identity.h"
#include "tsplinemm/fit/start_shape.h"
#include "tsplinemm/fit/subspace_rounds.h"
#include "tsplinemm/geometry/normals.h"

namespace tsplinemm::fit {
namespace {

void check_scan_size(Eigen::Index points, const char* what) {
  if (points < 100)
    throw Error("the scan has only " + std::to_string(points) + what + ": too few to fit a face");
}

ScanSummary summarise(const PreparedScan& p) {
  return {p.input_points, p.welded_points, p.dropped_faces, p.points.rows(), p.subsampled};
}

// The first round's Laplacian edit (Sec. 3.3.3) moves the mean face's landmark samples: its
// normal matrix depends only on the mean face (up to the pose) and those samples, so it is
// factorised on a thread of its own while the scan is prepared and aligned. (Failures are left
// to the edit itself, which reports them.)
std::future<void> prepare_laplacian_edit(const FitProblem& problem, const io::Landmarks* landmarks,
                                         const FitOptions& options) {
  const registration::CorrespondOptions& co = options.targets.first_round;
  const std::shared_ptr<registration::LaplacianEditor> editor =
      co.editor ? co.editor : problem.laplacian_editor;
  if (!landmarks || !co.laplacian_edit || !editor) return {};
  return std::async(std::launch::async, [&problem, landmarks, editor] {
    try {
      io::validate_landmarks(*landmarks, "the landmarks");
      const std::vector<int> rows = modelled_landmarks(problem, *landmarks);
      if (rows.empty()) return;
      Eigen::VectorXi handles(rows.size());
      for (size_t k = 0; k < rows.size(); ++k)
        handles(k) = problem.landmark_samples(landmarks->indices(rows[k]));
      // A factorisation stored with the model for these handles spares the editor its own.
      Eigen::VectorXi sorted = handles;
      std::sort(sorted.begin(), sorted.end());
      for (const FitProblem::StoredLaplacianFactor& f : problem.stored_laplacian_factors)
        if (editor == problem.laplacian_editor && f.handles == sorted) {
          editor->adopt_prepared_factor(Eigen::Map<const Eigen::VectorXd>(f.data, f.size));
          break;
        }
      editor->prepare(problem.basis * problem.model->mean, handles);
    } catch (...) {
    }
  });
}

}  // namespace

// 1. The scan welded, normalised, subsampled, with normals, boundary flags (w = 0 at scan
// boundaries, Sec. 3.3.3) and its KD-tree; everything below works in its normalised frame.
PreparedScan prepare_fit_scan(const io::Mesh& scan, const FitOptions& options) {
  const auto t0 = Clock::now();
  validate(options);
  io::validate_mesh(scan, "the scan");
  check_scan_size(scan.vertices.rows(), " points");
  PrepareScanOptions prepare = options.prepare;
  prepare.forward = options.alignment.forward;
  PreparedScan prepared = prepare_scan(scan, prepare);
  check_scan_size(prepared.points.rows(), " distinct points");
  prepared.prepare_ms = ms_since(t0);
  return prepared;
}

namespace {

// fit_prepared_scan, with the Laplacian edit's preparation already started (it is waited for
// when the future goes).
FitResult fit_from_prepared(const FitProblem& problem, PreparedScan& prepared,
                            const io::Landmarks* landmarks, const FitOptions& options,
                            std::future<void> laplacian_ready) {
  const auto t_start = Clock::now();
  const model::Model& model = *problem.model;
  if (!prepared.index || prepared.points.rows() == 0)
    throw Error("fit_prepared_scan: the scan was not prepared (prepare_fit_scan)");
  FitResult out;
  FitReport& report = out.report;
  StageTimes& times = report.stages;
  report.method = fit_method_name(options.method);
  times.prepare_ms = prepared.prepare_ms;
  times.kdtree_ms = prepared.index_ms;
  report.scan = summarise(prepared);
  const bool separate = is_tspline_method(options.method) && options.expressions &&
                        options.separation.enabled && model.expression_modes() > 0;

  // 2. π (Sec. 3.3.1): landmarks or the automatic start, robust ICP, the "is it a face" check.
  report_progress(options, "aligning", 0.05);
  auto t0 = Clock::now();
  const ScanAlignment alignment = align_scan(problem, prepared, landmarks, options.alignment);
  times.align_ms = ms_since(t0);
  report.landmark_rms = alignment.landmark_rms;
  report.icp = alignment.icp_summary;
  report.auto_alignment = alignment.auto_alignment;

  // 3. The start surface: the mean face, or its best jaw opening and smile without landmarks.
  const StartShape start = choose_start(problem, prepared, alignment, options);
  times.jaw_start_ms = start.elapsed_ms;
  if (start.jaw_open) {
    report.auto_alignment->jaw_open = start.jaw_open;
    report.auto_alignment->smile = start.smile;
    report.auto_alignment->smile_expressions = start.smile_expressions;
    report.auto_alignment->jaw_scores = start.jaw_scores;
  }

  // 4. Algorithm 1: rounds of correspondences (Sec. 3.3.3), α and β per shape unit, π. The
  // first round's correspondences read only the problem's sample operators: a problem still
  // being set up (start_fit_problem) is waited for after them.
  TargetFinder targets(problem, prepared, alignment, options.targets);
  RoundsState rounds;
  rounds.pose = start.pose;
  const Eigen::MatrixX3d start_surface = problem.basis * start.control_points;
  // 3b. Landmarks the scan's own profile places near where the start puts them (not the given
  // ones), for nonrigid ICP.
  {
    std::vector<int> given;
    if (landmarks && alignment.with_landmarks)
      for (Eigen::Index k = 0; k < landmarks->indices.size(); ++k)
        given.push_back(landmarks->indices(k));
    const FeatureLandmarks features =
        find_feature_landmarks(problem, prepared, rounds.pose.apply(start_surface), given,
                               options.targets.feature_landmarks);
    targets.add_feature_landmarks(features);
    report.feature_landmarks = features.ibug;
  }
  t0 = Clock::now();
  report_progress(options, "fitting the shape units", 0.1);
  RoundTargets first;
  if (options.subspace_rounds > 0) first = targets.find(start_surface, rounds.pose, Round::first);
  problem.wait_complete();
  // The separation's factorisation meanwhile (its destructor waits, also when the fit throws).
  const std::future<void> separator_ready =
      separate ? factorise_separator_in_background(problem, options.subspace, options.separation)
               : std::future<void>();
  const SurfaceState subspace = run_subspace_rounds(problem, targets, start, std::move(first),
                                                    options, alignment.with_landmarks, rounds);
  times.subspace_ms = ms_since(t0);
  report.subspace_rounds = static_cast<int>(rounds.rounds.size());

  // 5. Algorithm 2: details ξ_id, ξ_ex with the contour term (tsmm-ref).
  t0 = Clock::now();
  Details details = run_detail_rounds(problem, targets, subspace, options, rounds);
  times.details_ms = ms_since(t0);

  report_progress(options, "finishing", 0.97);
  out.identity = subspace.alpha;
  out.expression = subspace.beta;
  if (is_tspline_method(options.method)) {
    out.control_points = subspace.control_points + details.identity + details.expression;
    out.identity_control_points = subspace.identity_control_points + details.identity;
  }
  // 6. The fit back in the scan's own frame and units, measured there and assessed (can it be
  // trusted?) on a thread of its own while the separation runs: neither writes what the other
  // reads.
  out.model_to_scan = prepared.to_scan.compose(rounds.pose);
  out.fitted = is_tspline_method(options.method)
                   ? out.model_to_scan.apply(Eigen::MatrixX3d(problem.basis * out.control_points))
                   : out.model_to_scan.apply(subspace.full);
  struct Assessment {
    FitMeasures measures;
    io::Landmarks landmarks;
    FitReliability reliability;
  };
  std::future<Assessment> assessed = std::async(std::launch::async, [&] {
    Assessment a;
    a.measures = measure_fit(prepared, targets.surface(), out.fitted, rounds.weights);
    a.landmarks = fitted_landmarks(problem, out.fitted);
    a.reliability =
        assess_fit(problem, prepared, out.fitted, a.measures.vertex_distance, rounds.weights,
                   alignment.with_landmarks ? landmarks : nullptr, options.reliability);
    return a;
  });

  // 7. The neutral face: the expression the separation finds taken away (the fit stays).
  t0 = Clock::now();
  if (separate) {
    const NeutralFace neutral = separate_neutral(problem, options, out.control_points, details);
    out.identity = neutral.identity;
    out.expression = neutral.expression;
    out.identity_control_points = neutral.identity_control_points;
    details = neutral.details;
  }
  times.separation_ms = ms_since(t0);
  out.identity_detail = details.identity;
  out.expression_detail = details.expression;
  out.neutral =
      is_tspline_method(options.method)
          ? out.model_to_scan.apply(Eigen::MatrixX3d(problem.basis * out.identity_control_points))
          : out.model_to_scan.apply(subspace.identity);

  Assessment assessment = assessed.get();
  const FitMeasures& measures = assessment.measures;
  out.vertex_distance = measures.vertex_distance;
  out.vertex_past_scan_edge = measures.past_scan_edge;
  out.vertex_weight = rounds.weights;
  out.converged = alignment.icp.inlier_fraction >= 0.5 && rounds.weights.mean() >= 0.3;
  report.landmarks = std::move(assessment.landmarks);
  report.reliability = std::move(assessment.reliability);

  const TargetTimes& target_times = targets.times();
  times.correspond_ms = target_times.correspond_ms;
  times.laplacian_edit_ms = target_times.laplacian_edit_ms;
  times.nicp_ms = target_times.nicp_ms;
  times.surface_projection_ms = target_times.surface_projection_ms;
  times.solve_ms = rounds.solve_ms;
  times.total_ms = prepared.prepare_ms + ms_since(t_start);
  report.rounds = rounds.rounds;
  report.model_to_scan = out.model_to_scan;
  report.mean_distance = measures.mean_distance;
  report.distance_to = measures.distance_to;
  report.inlier_fraction = rounds.weights.mean();
  report.mirrored_samples = rounds.mirrored_samples;
  report.converged = out.converged;
  if (options.expressions && out.expression.size() > 0) {
    const Eigen::VectorXd weights = expression_weights(model, out.expression);
    report.expression_weights.assign(weights.data(), weights.data() + weights.size());
  }
  report_progress(options, "done", 1.0);
  return out;
}

// Whether fit a is more to be trusted than fit b: not doubtful where b is, else the higher
// reliability score.
bool more_reliable(const FitResult& a, const FitResult& b) {
  const FitReliability &ra = a.report.reliability, &rb = b.report.reliability;
  if (ra.doubtful != rb.doubtful) return !ra.doubtful;
  return ra.score > rb.score;
}

// Not told the scan's axes (AlignmentOptions::try_common_axes), a landmark-free fit can come out
// doubtful because the default axes "found" a face on a scan in another convention: a Z-up
// export of a head with shoulders, turned onto its back, still meets the model. The other
// conventions are then aligned too, the fit is made again in the one whose alignment lies
// closest to the scan (if closer than the first's), and the more reliable of the two is kept.
FitResult fit_in_other_axes_if_doubtful(const FitProblem& problem, PreparedScan& prepared,
                                        const io::Landmarks* landmarks, const FitOptions& options,
                                        FitResult first) {
  const AlignmentOptions& given = options.alignment;
  const std::optional<AutoAlignmentSummary>& used = first.report.auto_alignment;
  if (!given.try_common_axes || !first.report.reliability.doubtful || !used ||
      (landmarks && landmarks->indices.size() > 0) || !used->up.isApprox(given.up) ||
      !used->forward.isApprox(given.forward))
    return first;
  const auto t0 = Clock::now();
  const std::vector<ScanAxes> axes = candidate_axes(given);
  std::optional<ScanAxes> closest;
  double closest_median = first.report.icp.median_distance_pct_of_eye_distance;
  for (size_t k = 1; k < axes.size(); ++k) {
    AlignmentOptions other = given;
    other.up = axes[k].up;
    other.forward = axes[k].forward;
    other.try_common_axes = false;
    try {
      const ScanAlignment a = align_scan(problem, prepared, nullptr, other);
      if (a.icp_summary.median_distance_pct_of_eye_distance < closest_median) {
        closest_median = a.icp_summary.median_distance_pct_of_eye_distance;
        closest = axes[k];
      }
    } catch (const Cancelled&) {
      throw;
    } catch (const Error&) {
      // No face in these axes.
    }
  }
  const auto spent = [&](FitResult& kept, double other_ms) {
    kept.report.stages.other_axes_ms = other_ms;
    kept.report.stages.total_ms += other_ms;
  };
  if (!closest) {
    spent(first, ms_since(t0));
    return first;
  }
  FitOptions in_closest = options;
  in_closest.alignment.up = closest->up;
  in_closest.alignment.forward = closest->forward;
  in_closest.alignment.try_common_axes = false;
  const double aligning_ms = ms_since(t0);
  FitResult second = fit_from_prepared(problem, prepared, nullptr, in_closest, {});
  if (more_reliable(second, first)) {
    second.report.auto_alignment->default_axes_doubtful = true;
    // (The second fit's total counts the preparation again: the first's counts it once.)
    spent(second, first.report.stages.total_ms + aligning_ms - prepared.prepare_ms);
    return second;
  }
  // Back to the first fit's axes: a point cloud's normals face its forward axis again.
  if (prepared.faces.rows() == 0) geometry::orient_normals(prepared.normals, used->forward);
  spent(first, aligning_ms + second.report.stages.total_ms - prepared.prepare_ms);
  return first;
}

}  // namespace

FitResult fit_scan(const FitProblem& problem, const io::Mesh& scan, const io::Landmarks* landmarks,
                   const FitOptions& options) {
  validate(options);
  // The Laplacian edit's factorisation on a thread of its own while the scan is prepared.
  std::future<void> laplacian_ready = prepare_laplacian_edit(problem, landmarks, options);
  report_progress(options, "preparing the scan", 0.0);
  PreparedScan prepared = prepare_fit_scan(scan, options);
  FitResult first =
      fit_from_prepared(problem, prepared, landmarks, options, std::move(laplacian_ready));
  return fit_in_other_axes_if_doubtful(problem, prepared, landmarks, options, std::move(first));
}

FitResult fit_prepared_scan(const FitProblem& problem, PreparedScan prepared,
                            const io::Landmarks* landmarks, const FitOptions& options) {
  validate(options);
  FitResult first = fit_from_prepared(problem, prepared, landmarks, options,
                                      prepare_laplacian_edit(problem, landmarks, options));
  return fit_in_other_axes_if_doubtful(problem, prepared, landmarks, options, std::move(first));
}

}  // namespace tsplinemm::fit
