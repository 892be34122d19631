#include "tsplinemm/fit/round_targets.h"

#include <cmath>
#include <vector>

#include "tsplinemm/core/ibug.h"
#include "tsplinemm/core/median.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/geometry/normals.h"
#include "tsplinemm/model/facekit.h"

namespace tsplinemm::fit {
namespace {
constexpr double kPi = 3.14159265358979323846;
}  // namespace

TargetFinder::TargetFinder(const FitProblem& problem, const PreparedScan& prepared,
                           const ScanAlignment& alignment, const TargetOptions& options)
    : problem_(problem), prepared_(prepared), alignment_(alignment), options_(options) {
  const Eigen::VectorXi& interior = problem.model->interior_vertices;
  if (options.interior_in_details_only && interior.size() > 0) {
    before_details_ = Eigen::VectorXd::Ones(problem.basis.rows());
    for (const int v : interior)
      if (v < before_details_.size()) before_details_(v) = 0;
  }
  if (options.project_to_scan_surface && prepared.faces.rows() > 0)
    surface_ = std::make_unique<geometry::MeshDistance>(prepared.points, prepared.faces);
  const Eigen::VectorXi& lm = problem.landmark_samples;
  if (options.crease_depth > 0 && lm.size() == 68 && lm(ibug::kRightEyeOuter) >= 0 &&
      lm(ibug::kLeftEyeOuter) >= 0) {
    const Eigen::MatrixX3d mean = problem.basis * problem.model->mean;
    const double eye =
        (mean.row(lm(ibug::kRightEyeOuter)) - mean.row(lm(ibug::kLeftEyeOuter))).norm();
    // The face itself: the ears' folds are creases a scan shows, not bridges.
    creases_ =
        find_creases(mean, problem.sample_faces, lm(ibug::kNoseTip), model::kNarrowFaceVertices,
                     options.crease_radius * eye, options.crease_concavity);
  }
  if (options.lip_seam_bridge_edge > 0)
    for (const int v : problem.model->lip_seam_vertices)
      if (v < problem.basis.rows()) lip_seam_.push_back(v);
  if ((!creases_.samples.empty() || !lip_seam_.empty()) && prepared.faces.rows() > 0) {
    // A point cloud has no bridges.
    longest_edges_ = longest_vertex_edges(prepared.points, prepared.faces);
    const double median_edge = median_edge_length(prepared.points, prepared.faces);
    bridge_edge_ = options.crease_bridge_edge * median_edge;
    lip_seam_bridge_ = options.lip_seam_bridge_edge * median_edge;
  }
}

void TargetFinder::add_feature_landmarks(const FeatureLandmarks& features) {
  features_ = features;
}

RoundTargets TargetFinder::find(const Eigen::MatrixX3d& surface,
                                const registration::Similarity& pose, Round round) {
  const bool first = round == Round::first;
  const auto tc = Clock::now();
  registration::CorrespondOptions co = options_.first_round;
  if (!co.nicp.graph) co.nicp.graph = nicp_graph_;  // the first round's, for the later ones
  if (!co.editor) co.editor = problem_.laplacian_editor;
  co.laplacian_handles = static_cast<int>(alignment_.landmark_samples.size());
  if (!first) {
    co.laplacian_edit = false;  // the surface already carries the scan's expression
    co.nicp.stiffness =
        round == Round::detail ? options_.detail_stiffness : options_.subspace_stiffness;
  }
  const Eigen::MatrixX3d posed = pose.apply(surface);
  // The alignment's landmarks, then (up to their last round) the features found on the scan.
  const int round_number = first ? 0 : round == Round::subspace ? 1 : 2;
  const Eigen::Index given = alignment_.landmark_samples.size(),
                     found = round_number <= options_.feature_landmarks.last_round
                                 ? features_.samples.size()
                                 : 0;
  Eigen::VectorXi landmark_samples(given + found);
  Eigen::MatrixX3d landmark_targets(given + found, 3);
  landmark_samples.head(given) = alignment_.landmark_samples;
  landmark_targets.topRows(given) = alignment_.landmark_targets;
  if (found) {
    landmark_samples.tail(found) = features_.samples;
    landmark_targets.bottomRows(found) = feature_targets(features_, posed);
  }
  registration::CorrespondReport cr;
  RoundTargets out;
  registration::Correspondences& c = out.pairs;
  c = registration::find_correspondences(
      posed, problem_.sample_faces, *prepared_.index, prepared_.points, prepared_.normals,
      prepared_.boundary, landmark_samples, landmark_targets,
      round == Round::detail ? Eigen::VectorXd() : before_details_, co, &cr);
  out.weights = c.weights;
  Eigen::VectorXd& weights = out.weights;
  if (round == Round::detail && before_details_.size() && prepared_.normals.rows()) {
    // The nose interior's pairs: only where the scan faces as the wall does (a bridge over the
    // nostrils faces out, the passage's walls sideways).
    const Eigen::MatrixX3d normals = geometry::vertex_normals(c.deformed, problem_.sample_faces);
    const double min_cos = std::cos(options_.interior_normal_angle_degrees * kPi / 180);
    for (int j = 0; j < weights.size(); ++j)
      if (before_details_(j) == 0 && weights(j) > 0 &&
          std::abs(normals.row(j).dot(prepared_.normals.row(c.target_indices(j)))) < min_cos)
        weights(j) = 0;
  }
  if (round == Round::subspace)
    drop_bridged_pairs(lip_seam_, c.target_indices, longest_edges_, lip_seam_bridge_, weights);
  nicp_graph_ = cr.nicp.graph;
  if (cr.laplacian_used) times_.laplacian_edit_ms += cr.laplacian.elapsed_ms;
  times_.nicp_ms += cr.nicp.total_ms;
  const auto tp = Clock::now();
  // On a triangle mesh the targets go onto the scan's surface itself (the correspondence
  // search projects onto tangent planes at scan vertices, which a coarse scan's facets miss).
  if (surface_) {
    std::vector<int> valid;
    for (int j = 0; j < weights.size(); ++j)
      if (weights(j) > 0) valid.push_back(j);
    Eigen::MatrixX3d queries(valid.size(), 3);
    for (size_t k = 0; k < valid.size(); ++k) queries.row(k) = c.points.row(valid[k]);
    const Eigen::MatrixX3d on_surface = surface_->closest_points_near(queries);
    for (size_t k = 0; k < valid.size(); ++k) c.points.row(valid[k]) = on_surface.row(k);
  }
  times_.surface_projection_ms += ms_since(tp);
  if (!first && !creases_.samples.empty()) {
    const Eigen::VectorXi& lm = problem_.landmark_samples;
    const double eye =
        (posed.row(lm(ibug::kRightEyeOuter)) - posed.row(lm(ibug::kLeftEyeOuter))).norm();
    cap_crease_targets(creases_, posed, problem_.sample_faces, c.target_indices, weights,
                       longest_edges_, bridge_edge_, options_.crease_depth * eye, c.points);
  }
  times_.correspond_ms += ms_since(tc);
  if (!first) {
    // Once the surface is close, pairs much farther than the typical one are wrong matches
    // (unseen parts of the face meeting the scan's edge, hair, noise): w = 0 (Sec. 3.3.3).
    std::vector<double> d;
    for (int j = 0; j < weights.size(); ++j)
      if (weights(j) > 0) d.push_back(c.distances(j));
    if (!d.empty()) {
      const double limit = options_.trim_factor * median(d);
      for (int j = 0; j < weights.size(); ++j)
        if (c.distances(j) > limit) weights(j) = 0;
    }
  }
  return out;
}

}  // namespace tsplinemm::fit
