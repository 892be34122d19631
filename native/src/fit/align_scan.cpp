#include "tsplinemm/fit/align_scan.h"

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/ibug.h"
#include "tsplinemm/core/median.h"
#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/geometry/normals.h"
#include "tsplinemm/registration/landmark_align.h"

namespace tsplinemm::fit {
namespace {

using registration::Similarity;

// Landmarks every fit with landmarks needs: nose tip and mouth corners, plus the outer (36, 45)
// or the inner (39, 42) eye corners.
constexpr int kRequiredLandmarks[] = {ibug::kNoseTip, ibug::kMouthRight, ibug::kMouthLeft};

// The scan's typical point spacing where the posed samples meet it: the median distance from
// the scan points nearest to (a subset of) the samples to their own nearest neighbours.
double point_spacing(const Eigen::MatrixX3d& posed_samples,
                     const geometry::PointCloudIndex& index) {
  const Eigen::Index step = std::max<Eigen::Index>(1, posed_samples.rows() / 1000);
  Eigen::MatrixX3d queries((posed_samples.rows() + step - 1) / step, 3);
  for (Eigen::Index i = 0; i < queries.rows(); ++i) queries.row(i) = posed_samples.row(i * step);
  const geometry::NearestNeighbors near = index.nearest(queries);
  Eigen::MatrixX3d scan_points(queries.rows(), 3);
  for (Eigen::Index i = 0; i < queries.rows(); ++i)
    scan_points.row(i) = index.point(near.indices(i)).transpose();
  const geometry::KNearestNeighbors neighbours = index.k_nearest(scan_points, 2);
  if (neighbours.squared_distances.cols() < 2) return 0;
  std::vector<double> d(neighbours.squared_distances.rows());
  for (size_t i = 0; i < d.size(); ++i) d[i] = std::sqrt(neighbours.squared_distances(i, 1));
  return median(d);
}

// Landmarks must lie on (or near) the scan: a landmark far from every scan point is a wrong file,
// wrong units or a typo, and would drag the alignment away.
void check_landmarks_on_scan(const io::Landmarks& landmarks, const Similarity& from_scan,
                             const geometry::PointCloudIndex& index) {
  auto position = [&](int ibug) -> std::optional<Eigen::Vector3d> {
    for (int k = 0; k < landmarks.indices.size(); ++k)
      if (landmarks.indices(k) == ibug)
        return Eigen::Vector3d(landmarks.positions.row(k).transpose());
    return std::nullopt;
  };
  const bool outer = position(ibug::kRightEyeOuter) && position(ibug::kLeftEyeOuter);
  const double eye = (*position(outer ? ibug::kRightEyeOuter : ibug::kRightEyeInner) -
                      *position(outer ? ibug::kLeftEyeOuter : ibug::kLeftEyeInner))
                         .norm();
  if (!(eye > 0)) throw Error("the eye-corner landmarks are at the same position");
  for (int k = 0; k < landmarks.indices.size(); ++k) {
    double d2 = 0;
    index.nearest(from_scan.apply(Eigen::Vector3d(landmarks.positions.row(k).transpose())), &d2);
    const double pct = 100.0 * std::sqrt(d2) / from_scan.scale / eye;  // in the scan's units
    if (pct > 25.0)
      throw Error("landmark " + std::to_string(landmarks.indices(k)) + " is " +
                  std::to_string(static_cast<int>(pct)) +
                  " % of the eye-corner distance away from the scan: is it from another scan or "
                  "in other units?");
  }
}

void check_required_landmarks(const io::Landmarks& landmarks) {
  std::vector<int> missing;
  auto has = [&](int i) { return (landmarks.indices.array() == i).any(); };
  for (int required : kRequiredLandmarks)
    if (!has(required)) missing.push_back(required);
  if (!(has(ibug::kRightEyeOuter) && has(ibug::kLeftEyeOuter)) &&
      !(has(ibug::kRightEyeInner) && has(ibug::kLeftEyeInner))) {
    if (!has(ibug::kRightEyeOuter)) missing.push_back(ibug::kRightEyeOuter);
    if (!has(ibug::kLeftEyeOuter)) missing.push_back(ibug::kLeftEyeOuter);
  }
  if (missing.empty()) return;
  std::string list;
  for (int m : missing) list += (list.empty() ? "" : ", ") + std::to_string(m);
  throw Error(
      "the landmarks must include iBUG 30, 48, 54 and the eye corners 36, 45 (or 39, 42)"
      " (missing: " +
      list + ")");
}

// The mean face and what the alignment compares with it.
struct MeanFace {
  Eigen::MatrixX3d surface, normals;
  double eye_distance = 0;
};

}  // namespace

std::vector<int> modelled_landmarks(const FitProblem& problem, const io::Landmarks& landmarks) {
  std::vector<int> rows;
  for (int k = 0; k < landmarks.indices.size(); ++k)
    if (problem.landmark_samples(landmarks.indices(k)) >= 0) rows.push_back(k);
  return rows;
}

namespace {

// π from the landmarks (Umeyama, with a check that they are not mirrored).
Similarity landmark_start(const FitProblem& problem, const MeanFace& mean,
                          const PreparedScan& prepared, const io::Landmarks& landmarks,
                          ScanAlignment& out) {
  io::validate_landmarks(landmarks, "the landmarks");
  check_required_landmarks(landmarks);
  const Similarity from_scan = prepared.to_scan.inverse();
  const std::vector<int> rows = modelled_landmarks(problem, landmarks);
  out.landmark_samples.resize(rows.size());
  out.landmark_targets.resize(rows.size(), 3);
  Eigen::MatrixX3d model_landmarks(rows.size(), 3);
  Eigen::VectorXi ibug(rows.size());
  for (size_t k = 0; k < rows.size(); ++k) {
    ibug(k) = landmarks.indices(rows[k]);
    out.landmark_samples(k) = problem.landmark_samples(ibug(k));
    out.landmark_targets.row(k) =
        from_scan.apply(Eigen::Vector3d(landmarks.positions.row(rows[k]).transpose())).transpose();
    model_landmarks.row(k) = mean.surface.row(out.landmark_samples(k));
  }
  check_landmarks_on_scan(landmarks, from_scan, *prepared.index);
  registration::LandmarkAlignOptions lo;
  lo.mirror_rows = registration::ibug68_mirror_rows(ibug);
  registration::LandmarkAlignReport lr;
  const Similarity pose =
      registration::landmark_similarity(model_landmarks, out.landmark_targets, lo, &lr);
  if (lr.mirrored)
    throw Error(
        "the landmarks look mirrored (left and right swapped?): iBUG 36 is the "
        "subject's right outer eye corner, 45 the left");
  out.landmark_rms = lr.rms;
  return pose;
}

// The least share of the model's samples whose nearest scan point is inside a mesh scan (not
// on its boundary) for the face check to read their median.
constexpr double kInsideShare = 0.3;

// Robust ICP from `start`, then the "is it a face" check: a face scan meets the aligned mean
// face within a few % of the eye-corner distance (identity differences); anything else is not
// a face, or the alignment failed.
void refine_and_check(const MeanFace& mean, const PreparedScan& prepared, const Similarity& start,
                      const AlignmentOptions& options, ScanAlignment& out) {
  const geometry::PointCloudIndex& index = *prepared.index;
  out.pose = registration::icp_similarity(mean.surface, mean.normals, index, prepared.points,
                                          prepared.normals, start, options.icp, &out.icp);
  IcpSummary& s = out.icp_summary;
  s = IcpSummary{out.icp.iterations, out.icp.converged, out.icp.rms, out.icp.inlier_fraction};
  s.median_distance_pct_of_eye_distance =
      100.0 * out.icp.median_distance / (out.pose.scale * mean.eye_distance);
  // A sparse scan's points lie far apart, so even a well aligned face is far from the nearest
  // one: half the scan's point spacing there is allowed on top.
  s.scan_spacing_pct_of_eye_distance = 100.0 * point_spacing(out.pose.apply(mean.surface), index) /
                                       (out.pose.scale * mean.eye_distance);
  // (The allowance is capped: a spacing of a quarter of the eye distance is no face scan.)
  double median_pct = s.median_distance_pct_of_eye_distance;
  // A face-only crop leaves much of the model (the ears, the neck, the sides of the head) past
  // the scan's edge, where its nearest scan points lie on the mesh's boundary: those say
  // nothing of whether the scan is a face. So the check also reads the median over the samples
  // whose nearest point is inside the scan, when they are enough of the model to be a face.
  if (prepared.boundary.size() == prepared.points.rows()) {
    Eigen::VectorXi nearest;
    Eigen::VectorXd squared;
    index.nearest_into(out.pose.apply(mean.surface), nearest, squared);
    std::vector<double> inside;
    for (Eigen::Index i = 0; i < nearest.size(); ++i)
      if (!prepared.boundary(nearest(i))) inside.push_back(std::sqrt(squared(i)));
    if (inside.size() >= kInsideShare * static_cast<double>(nearest.size())) {
      s.median_inside_pct_of_eye_distance =
          100.0 * median(inside) / (out.pose.scale * mean.eye_distance);
      median_pct = std::min(median_pct, *s.median_inside_pct_of_eye_distance);
    }
  }
  const double allowed_pct =
      options.max_residual_pct +
      0.5 * std::min(s.scan_spacing_pct_of_eye_distance, 4 * options.max_residual_pct);
  if (!(out.icp.inlier_fraction >= 0.3) || !(median_pct <= allowed_pct))
    throw Error("the scan does not look like a face: after alignment " +
                std::to_string(static_cast<int>(100 * out.icp.inlier_fraction)) +
                " % of the model found the scan's surface, at a median distance of " +
                (median_pct > 100 ? std::string("more than 100")
                                  : std::to_string(static_cast<int>(median_pct))) +
                " % of the eye-corner distance " + not_a_face_hint(out.with_landmarks));
}

// The automatic start for one pair of scan axes (registration/align.h).
Similarity automatic_start(const MeanFace& mean, const PreparedScan& prepared,
                           const Eigen::Vector3d& up, const Eigen::Vector3d& forward,
                           const AlignmentOptions& options, AutoAlignmentSummary& summary) {
  const Similarity from_scan = prepared.to_scan.inverse();
  // The unit candidates (mm, cm, inches, m) are about the scan's own units: restate them for
  // the normalised frame, where one unit is `to_scan.scale` scan units.
  registration::AutoAlignOptions auto_align = options.automatic;
  for (double& u : auto_align.scan_units_per_meter) u *= from_scan.scale;
  registration::AutoAlignReport ar;
  Similarity pose;
  try {
    pose = registration::auto_initial_alignment(mean.surface, *prepared.index, up, forward,
                                                auto_align, &ar);
  } catch (const Cancelled&) {
    throw;
  } catch (const Error& e) {
    // Its message speaks of the normalised frame; say it in the scan's own units.
    if (std::string(e.what()).find("no candidate unit") == std::string::npos) throw;
    const double width =
        prepared.to_scan.scale *
        (prepared.points.colwise().maxCoeff() - prepared.points.colwise().minCoeff()).norm();
    throw Error("the scan (" + std::to_string(width) +
                " units across) is not the size of a face in mm, cm, inches or m: give "
                "landmarks, or check the file's units");
  }
  summary = AutoAlignmentSummary{};
  summary.converged = ar.converged;
  summary.inlier_fraction = ar.inlier_fraction;
  summary.starts = ar.starts;
  summary.scan_units_per_meter = ar.scan_units_per_meter / from_scan.scale;
  summary.up = up;
  summary.forward = forward;
  return pose;
}

}  // namespace

std::vector<ScanAxes> candidate_axes(const AlignmentOptions& options) {
  std::vector<ScanAxes> axes = {{options.up, options.forward}};
  if (options.try_common_axes)
    for (const ScanAxes& a : {ScanAxes{options.up.normalized(), -options.forward.normalized()},
                              ScanAxes{{0, -1, 0}, {0, 0, -1}}, ScanAxes{{0, 0, 1}, {0, -1, 0}},
                              ScanAxes{{0, 0, 1}, {0, 1, 0}}})
      if (!(a.up.isApprox(options.up.normalized()) &&
            a.forward.isApprox(options.forward.normalized())))
        axes.push_back(a);
  return axes;
}

namespace {

// Without landmarks the axes matter. When none were given, other common conventions are tried
// if the default does not find a face (candidate_axes). A point cloud's normals, oriented toward
// `forward` when the scan was prepared, turn toward each candidate's forward axis.
void landmark_free_alignment(const MeanFace& mean, PreparedScan& prepared,
                             const AlignmentOptions& options, ScanAlignment& out) {
  const std::vector<ScanAxes> axes = candidate_axes(options);
  // The given (or default) axes win when they find a face; otherwise the candidate that finds
  // one closest (lowest median distance after ICP: a wrong frame can pass the check) ...
  struct Found {
    size_t axes;
    ScanAlignment alignment;
  };
  std::optional<Found> best;
  std::string first_error;
  // ... unless the model met the scan with its normals opposed: it may have found the back of a
  // scan that faces the other way (or an inside-out mesh), so the reversed forward axis
  // (candidate 1) is tried too and the closer wins.
  bool default_opposed = false;  // the default axes found a face with opposed normals
  auto settled = [&](size_t k) {
    if (best && best->axes == 0 && !default_opposed) return true;
    return default_opposed && k > 1;
  };
  for (size_t k = 0; k < axes.size() && !settled(k); ++k) {
    try {
      if (prepared.faces.rows() == 0) geometry::orient_normals(prepared.normals, axes[k].forward);
      ScanAlignment candidate = out;
      AutoAlignmentSummary summary;
      const Similarity start =
          automatic_start(mean, prepared, axes[k].up, axes[k].forward, options, summary);
      candidate.auto_alignment = summary;
      refine_and_check(mean, prepared, start, options, candidate);
      if (k == 0) default_opposed = candidate.icp.target_normals_flipped;
      if (!best || candidate.icp_summary.median_distance_pct_of_eye_distance <
                       best->alignment.icp_summary.median_distance_pct_of_eye_distance)
        best = Found{k, std::move(candidate)};
    } catch (const Cancelled&) {
      throw;
    } catch (const Error& e) {
      // The default axes' error speaks for the scan (it names the axes to give).
      if (k == 0) first_error = e.what();
    }
  }
  if (!best) throw Error(first_error);
  if (prepared.faces.rows() == 0)
    geometry::orient_normals(prepared.normals, axes[best->axes].forward);
  out = std::move(best->alignment);
}

}  // namespace

std::string not_a_face_hint(bool with_landmarks) {
  return with_landmarks ? std::string("(check the landmarks)")
                        : std::string(
                              "(give landmarks, or the scan's axes with --up/--forward: "
                              "a depth camera's own frame is --up 0 -1 0 --forward 0 0 -1)");
}

ScanAlignment align_scan(const FitProblem& problem, PreparedScan& prepared,
                         const io::Landmarks* landmarks, const AlignmentOptions& options) {
  const model::Model& model = *problem.model;
  MeanFace mean;
  mean.surface = problem.basis * model.mean;
  mean.normals = geometry::vertex_normals(mean.surface, problem.sample_faces);
  mean.eye_distance = (mean.surface.row(problem.landmark_samples(ibug::kRightEyeOuter)) -
                       mean.surface.row(problem.landmark_samples(ibug::kLeftEyeOuter)))
                          .norm();
  ScanAlignment out;
  out.with_landmarks = landmarks && landmarks->indices.size() > 0;
  if (out.with_landmarks) {
    const Similarity start = landmark_start(problem, mean, prepared, *landmarks, out);
    refine_and_check(mean, prepared, start, options, out);
  } else {
    landmark_free_alignment(mean, prepared, options, out);
  }
  return out;
}

}  // namespace tsplinemm::fit
