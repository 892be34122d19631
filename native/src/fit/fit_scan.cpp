#include "tsplinemm/fit/fit_scan.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <future>
#include <nlohmann/json.hpp>
#include <optional>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/fit/prepare_scan.h"
#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/geometry/mesh_distance.h"
#include "tsplinemm/geometry/mesh_edges.h"
#include "tsplinemm/geometry/normals.h"
#include "tsplinemm/model/shape_units.h"
#include "tsplinemm/registration/landmark_align.h"
#include "tsplinemm/registration/mirror_targets.h"

namespace tsplinemm::fit {
namespace {

// Landmarks every fit with landmarks needs: nose tip and mouth corners, plus the outer (36, 45)
// or the inner (39, 42) eye corners.
constexpr int kRequiredLandmarks[] = {30, 48, 54};

void report_progress(const FitOptions& o, const std::string& stage, double fraction) {
  if (o.progress && !o.progress(stage, fraction)) throw Cancelled();
}

// The current surface at the samples: everything a round of a fit produces.
struct SurfaceState {
  Eigen::MatrixX3d full, identity;                           // samples x 3, model frame
  Eigen::MatrixX3d control_points, identity_control_points;  // T-spline methods only
  Eigen::MatrixXd alpha, beta;
};

// Blanz & Vetter's segments (1999, Sec. 3: eyes, nose, mouth and the surrounding region) from
// the shape units: the eye-and-brow bands, the nose, the lips with the chin below them, the rest.
// Per shape unit A, B1, B2, C, D1, D2, E, F, G.
constexpr int kBlanzVetterSegmentCount = 4;
constexpr std::array<int, model::kShapeUnitCount> kBlanzVetterSegment = {3, 0, 0, 1, 3, 3, 2, 2, 3};

// Vertex-space baselines (Sec. 4): the model's mean and modes evaluated at the samples, fitted
// per segment (one segment = 3DMM_Glb) and blended with smoothed segment indicators.
class VertexBaseline {
 public:
  enum class Segments { none, blanz_vetter, shape_units };
  VertexBaseline(const FitProblem& problem, Segments segments, bool expressions)
      : problem_(problem) {
    const model::Model& m = *problem.model;
    const int samples = static_cast<int>(problem.basis.rows());
    mean_ = problem.basis * m.mean;
    n_id_ = m.identity_modes();
    n_ex_ = expressions ? m.expression_modes() : 0;
    modes_.resize(3 * samples, n_id_ + n_ex_);
    for (int k = 0; k < n_id_ + n_ex_; ++k) {
      const Eigen::MatrixX3d mode =
          problem.basis * (k < n_id_ ? model::basis_mode(m.identity_basis, k)
                                     : model::basis_mode(m.expression_basis, k - n_id_));
      for (int v = 0; v < samples; ++v) modes_.block<3, 1>(3 * v, k) = mode.row(v).transpose();
    }
    const int segs = segments == Segments::none          ? 1
                     : segments == Segments::shape_units ? model::kShapeUnitCount
                                                         : kBlanzVetterSegmentCount;
    blend_ = Eigen::MatrixXd::Zero(samples, segs);
    for (int v = 0; v < samples; ++v) {
      int segment = 0;  // the global model's one segment needs no unit lookup
      if (segments != Segments::none) {
        const int unit =
            model::shape_unit_at(m.template_params.row(v).transpose(), m.landmark_params);
        segment = segments == Segments::shape_units ? unit : kBlanzVetterSegment[unit];
      }
      blend_(v, segment) = 1;
    }
    if (segments != Segments::none) smooth_blend(6);
  }

  SurfaceState solve(const Eigen::MatrixX3d& targets, const Eigen::VectorXd& weights,
                     double prior) const {
    const int samples = static_cast<int>(mean_.rows());
    const int modes = n_id_ + n_ex_;
    SurfaceState s;
    s.full = Eigen::MatrixX3d::Zero(samples, 3);
    s.identity = Eigen::MatrixX3d::Zero(samples, 3);
    s.alpha = Eigen::MatrixXd::Zero(n_id_, blend_.cols());
    s.beta = Eigen::MatrixXd::Zero(n_ex_, blend_.cols());
    for (int g = 0; g < blend_.cols(); ++g) {
      std::vector<int> rows;
      for (int v = 0; v < samples; ++v)
        if (blend_(v, g) > 0) rows.push_back(v);
      Eigen::MatrixXd a(3 * rows.size(), modes);
      Eigen::VectorXd r(3 * rows.size()), w(3 * rows.size());
      for (size_t k = 0; k < rows.size(); ++k) {
        a.middleRows<3>(3 * k) = modes_.middleRows<3>(3 * rows[k]);
        r.segment<3>(3 * k) = (targets.row(rows[k]) - mean_.row(rows[k])).transpose();
        w.segment<3>(3 * k).setConstant(weights(rows[k]) * blend_(rows[k], g));
      }
      Eigen::MatrixXd normal = a.transpose() * w.asDiagonal() * a;
      normal.diagonal().array() += prior * std::max(1e-300, normal.diagonal().mean());
      const Eigen::VectorXd x = normal.ldlt().solve(a.transpose() * w.asDiagonal() * r);
      s.alpha.col(g) = x.head(n_id_);
      if (n_ex_) s.beta.col(g) = x.tail(n_ex_);
      const Eigen::VectorXd full = modes_ * x, ident = modes_.leftCols(n_id_) * x.head(n_id_);
      for (int v = 0; v < samples; ++v) {
        s.full.row(v) += blend_(v, g) * full.segment<3>(3 * v).transpose();
        s.identity.row(v) += blend_(v, g) * ident.segment<3>(3 * v).transpose();
      }
    }
    s.full += mean_;
    s.identity += mean_;
    return s;
  }

 private:
  // Diffuses the segment indicators over the sample mesh so neighbouring segments overlap and
  // blend at their borders (Blanz & Vetter 1999, Sec. 3 "segmented morphable model").
  void smooth_blend(int iterations) {
    const Eigen::MatrixX2i edges = geometry::mesh_edges(problem_.sample_faces, blend_.rows());
    for (int it = 0; it < iterations; ++it) {
      Eigen::MatrixXd sum = blend_;
      Eigen::VectorXd count = Eigen::VectorXd::Ones(blend_.rows());
      for (int e = 0; e < edges.rows(); ++e) {
        sum.row(edges(e, 0)) += blend_.row(edges(e, 1));
        sum.row(edges(e, 1)) += blend_.row(edges(e, 0));
        count(edges(e, 0)) += 1;
        count(edges(e, 1)) += 1;
      }
      blend_ = sum.array().colwise() / count.array();
    }
  }

  const FitProblem& problem_;
  Eigen::MatrixX3d mean_;
  Eigen::MatrixXd modes_, blend_;
  int n_id_ = 0, n_ex_ = 0;
};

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
  std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
  return d[d.size() / 2];
}

// Landmarks must lie on (or near) the scan: a landmark far from every scan point is a wrong file,
// wrong units or a typo, and would drag the alignment away.
void check_landmarks_on_scan(const io::Landmarks& landmarks,
                             const registration::Similarity& from_scan,
                             const geometry::PointCloudIndex& index) {
  auto position = [&](int ibug) -> std::optional<Eigen::Vector3d> {
    for (int k = 0; k < landmarks.indices.size(); ++k)
      if (landmarks.indices(k) == ibug)
        return Eigen::Vector3d(landmarks.positions.row(k).transpose());
    return std::nullopt;
  };
  const bool outer = position(36) && position(45);
  const double eye = (*position(outer ? 36 : 39) - *position(outer ? 45 : 42)).norm();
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

double rms_change(const Eigen::MatrixX3d& a, const Eigen::MatrixX3d& b) {
  return std::sqrt((a - b).rowwise().squaredNorm().mean());
}

nlohmann::json similarity_json(const registration::Similarity& s) {
  nlohmann::json r = nlohmann::json::array();
  for (int i = 0; i < 3; ++i) r.push_back({s.rotation(i, 0), s.rotation(i, 1), s.rotation(i, 2)});
  return {{"scale", s.scale},
          {"rotation", r},
          {"translation", {s.translation.x(), s.translation.y(), s.translation.z()}}};
}

}  // namespace

FitMethod fit_method_from_name(const std::string& name) {
  if (name == "tsmm-ref") return FitMethod::tsmm_ref;
  if (name == "tsmm-su") return FitMethod::tsmm_su;
  if (name == "3dmm-global") return FitMethod::global_3dmm;
  if (name == "3dmm-segments") return FitMethod::segments_3dmm;
  throw Error("unknown method '" + name +
              "' (use tsmm-ref, tsmm-su, 3dmm-global or 3dmm-segments)");
}

std::string fit_method_name(FitMethod m) {
  switch (m) {
    case FitMethod::tsmm_ref:
      return "tsmm-ref";
    case FitMethod::tsmm_su:
      return "tsmm-su";
    case FitMethod::global_3dmm:
      return "3dmm-global";
    case FitMethod::segments_3dmm:
      return "3dmm-segments";
  }
  return "?";
}

FitResult fit_scan(const FitProblem& problem, const io::Mesh& scan, const io::Landmarks* landmarks,
                   const FitOptions& options) {
  const auto t_start = Clock::now();
  const model::Model& model = *problem.model;
  nlohmann::json report;
  nlohmann::json stages;
  io::validate_mesh(scan, "the scan");
  if (options.subspace_rounds < 1 || options.detail_rounds < 0)
    throw Error("fit_scan: subspace_rounds must be >= 1 and detail_rounds >= 0");
  if (scan.vertices.rows() < 100)
    throw Error("the scan has only " + std::to_string(scan.vertices.rows()) +
                " points: too few to fit a face");
  report_progress(options, "preparing the scan", 0.0);

  // Welded, normalised, subsampled scan with normals, boundary flags (w = 0 at scan boundaries,
  // Sec. 3.3.3) and its KD-tree. Everything below works in its normalised frame.
  auto t0 = Clock::now();
  PrepareScanOptions prepare = options.prepare;
  prepare.forward = options.forward;
  PreparedScan prepared = prepare_scan(scan, prepare);  // (a cloud's normals may turn below)
  const geometry::PointCloudIndex& index = *prepared.index;
  const Eigen::MatrixX3d& scan_points = prepared.points;
  const Eigen::MatrixX3d& scan_normals = prepared.normals;
  const Eigen::Matrix<bool, Eigen::Dynamic, 1>& scan_boundary = prepared.boundary;
  const registration::Similarity from_scan = prepared.to_scan.inverse();
  stages["prepare_ms"] = ms_since(t0);
  stages["kdtree_ms"] = prepared.index_ms;
  report["scan"] = {{"points", prepared.input_points},
                    {"welded_duplicates", prepared.welded_points},
                    {"dropped_faces", prepared.dropped_faces},
                    {"fitted_points", scan_points.rows()},
                    {"subsampled", prepared.subsampled}};
  if (scan_points.rows() < 100)
    throw Error("the scan has only " + std::to_string(scan_points.rows()) +
                " distinct points: too few to fit a face");
  const bool tspline =
      options.method == FitMethod::tsmm_ref || options.method == FitMethod::tsmm_su;
  const bool separate =
      tspline && options.expressions && options.separation.enabled && model.expression_modes() > 0;
  // (Its destructor waits for it, also when the fit throws or is cancelled.)
  const std::future<void> separator_ready =
      separate ? factorise_separator_in_background(problem, options.subspace, options.separation)
               : std::future<void>();

  // π: landmarks (Umeyama) or the automatic initialisation, then robust ICP.
  report_progress(options, "aligning", 0.05);
  t0 = Clock::now();
  const Eigen::MatrixX3d mean_surface = problem.basis * model.mean;
  const Eigen::MatrixX3d mean_normals =
      geometry::vertex_normals(mean_surface, problem.sample_faces);
  registration::Similarity pose;
  Eigen::VectorXi landmark_samples;
  Eigen::MatrixX3d landmark_targets;
  if (landmarks && landmarks->indices.size() > 0) {
    io::validate_landmarks(*landmarks, "the landmarks");
    std::vector<int> missing;
    auto has = [&](int i) { return (landmarks->indices.array() == i).any(); };
    for (int required : kRequiredLandmarks)
      if (!has(required)) missing.push_back(required);
    if (!(has(36) && has(45)) && !(has(39) && has(42))) {
      if (!has(36)) missing.push_back(36);
      if (!has(45)) missing.push_back(45);
    }
    if (!missing.empty()) {
      std::string list;
      for (int m : missing) list += (list.empty() ? "" : ", ") + std::to_string(m);
      throw Error(
          "the landmarks must include iBUG 30, 48, 54 and the eye corners 36, 45 (or 39, 42)"
          " (missing: " +
          list + ")");
    }
    std::vector<int> rows;
    for (int k = 0; k < landmarks->indices.size(); ++k)
      if (problem.landmark_samples(landmarks->indices(k)) >= 0) rows.push_back(k);
    landmark_samples.resize(rows.size());
    landmark_targets.resize(rows.size(), 3);
    Eigen::MatrixX3d model_landmarks(rows.size(), 3);
    Eigen::VectorXi ibug(rows.size());
    for (size_t k = 0; k < rows.size(); ++k) {
      ibug(k) = landmarks->indices(rows[k]);
      landmark_samples(k) = problem.landmark_samples(ibug(k));
      landmark_targets.row(k) =
          from_scan.apply(Eigen::Vector3d(landmarks->positions.row(rows[k]).transpose()))
              .transpose();
      model_landmarks.row(k) = mean_surface.row(landmark_samples(k));
    }
    check_landmarks_on_scan(*landmarks, from_scan, index);
    registration::LandmarkAlignOptions lo;
    lo.mirror_rows = registration::ibug68_mirror_rows(ibug);
    registration::LandmarkAlignReport lr;
    pose = registration::landmark_similarity(model_landmarks, landmark_targets, lo, &lr);
    if (lr.mirrored)
      throw Error(
          "the landmarks look mirrored (left and right swapped?): iBUG 36 is the "
          "subject's right outer eye corner, 45 the left");
    report["landmark_rms"] = lr.rms;
  }
  // Robust ICP from the start, then the "is it a face" check.
  registration::IcpReport icp_report;
  const bool with_landmarks = landmarks && landmarks->indices.size() > 0;
  auto not_a_face_hint = [&] {
    return with_landmarks ? std::string("(check the landmarks)")
                          : std::string(
                                "(give landmarks, or the scan's axes with --up/--forward: "
                                "a depth camera's own frame is --up 0 -1 0 --forward 0 "
                                "0 -1)");
  };
  auto refine_and_check = [&] {
    pose = registration::icp_similarity(mean_surface, mean_normals, index, scan_points,
                                        scan_normals, pose, options.icp, &icp_report);
    stages["align_ms"] = ms_since(t0);
    report["icp"] = {{"iterations", icp_report.iterations},
                     {"converged", icp_report.converged},
                     {"rms", icp_report.rms},
                     {"inlier_fraction", icp_report.inlier_fraction}};
    // A face scan meets the aligned mean face within a few % of the eye-corner distance
    // (identity differences); anything else is not a face, or the alignment failed.
    const double eye_model = (mean_surface.row(problem.landmark_samples(36)) -
                              mean_surface.row(problem.landmark_samples(45)))
                                 .norm();
    const double median_pct = 100.0 * icp_report.median_distance / (pose.scale * eye_model);
    report["icp"]["median_distance_pct_of_eye_distance"] = median_pct;
    // A sparse scan's points lie far apart, so even a well aligned face is far from the nearest
    // one (a 2,000-point cloud of the MeshMonk scan: 6 %): half the scan's point spacing there
    // is allowed on top.
    const double spacing_pct =
        100.0 * point_spacing(pose.apply(mean_surface), index) / (pose.scale * eye_model);
    report["icp"]["scan_spacing_pct_of_eye_distance"] = spacing_pct;
    // (The allowance is capped: a spacing of a quarter of the eye distance is no face scan.)
    const double allowed_pct = options.max_alignment_residual_pct +
                               0.5 * std::min(spacing_pct, 4 * options.max_alignment_residual_pct);
    if (!(icp_report.inlier_fraction >= 0.3) || !(median_pct <= allowed_pct))
      throw Error("the scan does not look like a face: after alignment " +
                  std::to_string(static_cast<int>(100 * icp_report.inlier_fraction)) +
                  " % of the model found the scan's surface, at a median distance of " +
                  (median_pct > 100 ? std::string("more than 100")
                                    : std::to_string(static_cast<int>(median_pct))) +
                  " % of the eye-corner distance " + not_a_face_hint());
  };
  if (with_landmarks) {
    refine_and_check();
  } else {
    auto start_from = [&](const Eigen::Vector3d& up, const Eigen::Vector3d& forward) {
      // The unit candidates (mm, cm, inches, m) are about the scan's own units: restate them for
      // the normalised frame, where one unit is `to_scan.scale` scan units.
      registration::AutoAlignOptions auto_align = options.auto_align;
      for (double& u : auto_align.scan_units_per_meter) u *= from_scan.scale;
      registration::AutoAlignReport ar;
      try {
        pose =
            registration::auto_initial_alignment(mean_surface, index, up, forward, auto_align, &ar);
      } catch (const Cancelled&) {
        throw;
      } catch (const Error& e) {
        // Its message speaks of the normalised frame; say it in the scan's own units.
        if (std::string(e.what()).find("no candidate unit") == std::string::npos) throw;
        const double width =
            prepared.to_scan.scale *
            (scan_points.colwise().maxCoeff() - scan_points.colwise().minCoeff()).norm();
        throw Error(
            "the scan (" + std::to_string(width) +
            " units across) is not the size of a face in mm, cm, inches or m: give landmarks, or "
            "check the file's units");
      }
      report["auto_alignment"] = {
          {"converged", ar.converged},
          {"inlier_fraction", ar.inlier_fraction},
          {"starts", ar.starts},
          {"scan_units_per_meter", ar.scan_units_per_meter / from_scan.scale},
          {"up", {up.x(), up.y(), up.z()}},
          {"forward", {forward.x(), forward.y(), forward.z()}}};
    };
    // Without landmarks the axes matter. When none were given, other common conventions are
    // tried if the default does not find a face: the face toward -z, a depth camera's own frame
    // (y down, face toward -z) and Z-up exports facing -y or +y. A point cloud's normals, oriented
    // toward `forward` when the scan was prepared, turn toward each candidate's forward axis.
    std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> axes = {{options.up, options.forward}};
    if (options.try_common_axes)
      for (const auto& [u, f] : {std::pair{Eigen::Vector3d(options.up.normalized()),
                                           Eigen::Vector3d(-options.forward.normalized())},
                                 std::pair{Eigen::Vector3d(0, -1, 0), Eigen::Vector3d(0, 0, -1)},
                                 std::pair{Eigen::Vector3d(0, 0, 1), Eigen::Vector3d(0, -1, 0)},
                                 std::pair{Eigen::Vector3d(0, 0, 1), Eigen::Vector3d(0, 1, 0)}})
        if (!(u.isApprox(options.up.normalized()) && f.isApprox(options.forward.normalized())))
          axes.emplace_back(u, f);
    // The given (or default) axes win when they find a face; otherwise the candidate that
    // finds one closest (lowest median distance after ICP: a wrong frame can pass the check).
    struct Found {
      size_t axes;
      registration::Similarity pose;
      registration::IcpReport icp;
      nlohmann::json icp_json, auto_json;
      double median_pct;
    };
    std::optional<Found> best;
    std::string first_error;
    // ... unless the model met the scan with its normals opposed: it may have found the back
    // of a scan that faces the other way (or an inside-out mesh), so the reversed forward axis
    // (candidate 1) is tried too and the closer wins.
    bool default_opposed = false;  // the default axes found a face with opposed normals
    auto settled = [&](size_t k) {
      if (best && best->axes == 0 && !default_opposed) return true;
      return default_opposed && k > 1;
    };
    for (size_t k = 0; k < axes.size() && !settled(k); ++k) {
      try {
        if (prepared.faces.rows() == 0) geometry::orient_normals(prepared.normals, axes[k].second);
        start_from(axes[k].first, axes[k].second);
        refine_and_check();
        const double median_pct = report["icp"]["median_distance_pct_of_eye_distance"];
        if (k == 0) default_opposed = icp_report.target_normals_flipped;
        if (!best || median_pct < best->median_pct)
          best = Found{k, pose, icp_report, report["icp"], report["auto_alignment"], median_pct};
      } catch (const Cancelled&) {
        throw;
      } catch (const Error& e) {
        // The default axes' error speaks for the scan (it names the axes to give).
        if (k == 0) first_error = e.what();
      }
    }
    if (!best) throw Error(first_error);
    if (prepared.faces.rows() == 0)
      geometry::orient_normals(prepared.normals, axes[best->axes].second);
    pose = best->pose;
    icp_report = best->icp;
    report["icp"] = best->icp_json;
    report["auto_alignment"] = best->auto_json;
  }
  Eigen::MatrixX3d start = model.mean;
  const auto jaw =
      std::find(model.expression_names.begin(), model.expression_names.end(), "jawOpen");
  if (!with_landmarks && options.jaw_start && options.expressions &&
      jaw != model.expression_names.end()) {
    const auto tj = Clock::now();
    const int jaw_mode = static_cast<int>(jaw - model.expression_names.begin());
    std::vector<int> smile_modes;
    for (const char* name : {"mouthSmile_L", "mouthSmile_R"}) {
      const auto it = std::find(model.expression_names.begin(), model.expression_names.end(), name);
      if (it != model.expression_names.end())
        smile_modes.push_back(static_cast<int>(it - model.expression_names.begin()));
    }
    const JawStart js =
        choose_jaw_start(problem, jaw_mode, smile_modes, index, scan_points, scan_normals,
                         scan_boundary, pose, options.icp, options.correspond.nicp, options.jaw);
    if (js.weight != 0 || js.smile != 0) {
      pose = js.pose;
      start += js.weight * model::basis_mode(model.expression_basis, jaw_mode);
      for (int k : smile_modes) start += js.smile * model::basis_mode(model.expression_basis, k);
    }
    report["auto_alignment"]["jaw_open"] = js.weight;
    report["auto_alignment"]["smile"] = js.smile;
    report["auto_alignment"]["jaw_scores"] = js.scores;
    stages["jaw_start_ms"] = ms_since(tj);
  }

  std::unique_ptr<geometry::MeshDistance> surface_projector;
  if (options.project_to_scan_surface && prepared.faces.rows() > 0)
    surface_projector = std::make_unique<geometry::MeshDistance>(scan_points, prepared.faces);

  // Correspondences T(u_j), w(u_j) for the current surface (Sec. 3.3.3), in the model frame.
  nlohmann::json rounds = nlohmann::json::array();
  double correspond_ms = 0, laplacian_ms = 0, nicp_ms = 0, projection_ms = 0;
  Eigen::VectorXd weights;
  std::shared_ptr<const registration::NicpGraph> nicp_graph;
  enum class Round { first, subspace, detail };
  auto correspond = [&](const Eigen::MatrixX3d& surface, Round round) {
    const bool first = round == Round::first;
    const auto tc = Clock::now();
    registration::CorrespondOptions co = options.correspond;
    if (!co.nicp.graph) co.nicp.graph = nicp_graph;  // the first round's, for the later ones
    if (!co.editor) co.editor = problem.laplacian_editor;
    if (!first) {
      co.laplacian_edit = false;  // the surface already carries the scan's expression
      co.nicp.stiffness =
          round == Round::detail ? options.detail_stiffness : options.subspace_stiffness;
    }
    registration::CorrespondReport cr;
    registration::Correspondences c = registration::find_correspondences(
        pose.apply(surface), problem.sample_faces, index, scan_points, scan_normals, scan_boundary,
        landmark_samples, landmark_targets, Eigen::VectorXd(), co, &cr);
    weights = c.weights;
    nicp_graph = cr.nicp.graph;
    if (cr.laplacian_used) laplacian_ms += cr.laplacian.elapsed_ms;
    nicp_ms += cr.nicp.total_ms;
    const auto tp = Clock::now();
    // On a triangle mesh the targets go onto the scan's surface itself (the correspondence
    // search projects onto tangent planes at scan vertices, which a coarse scan's facets miss).
    if (surface_projector) {
      std::vector<int> valid;
      for (int j = 0; j < weights.size(); ++j)
        if (weights(j) > 0) valid.push_back(j);
      Eigen::MatrixX3d queries(valid.size(), 3);
      for (size_t k = 0; k < valid.size(); ++k) queries.row(k) = c.points.row(valid[k]);
      const Eigen::MatrixX3d on_surface = surface_projector->closest_points_near(queries);
      for (size_t k = 0; k < valid.size(); ++k) c.points.row(valid[k]) = on_surface.row(k);
    }
    projection_ms += ms_since(tp);
    correspond_ms += ms_since(tc);
    if (!first) {
      // Once the surface is close, pairs much farther than the typical one are wrong matches
      // (unseen parts of the face meeting the scan's edge, hair, noise): w = 0 (Sec. 3.3.3).
      std::vector<double> d;
      for (int j = 0; j < weights.size(); ++j)
        if (weights(j) > 0) d.push_back(c.distances(j));
      if (!d.empty()) {
        std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
        const double limit = options.trim_factor * d[d.size() / 2];
        for (int j = 0; j < weights.size(); ++j)
          if (c.distances(j) > limit) weights(j) = 0;
      }
    }
    return c;
  };

  // Algorithm 1 (or the baselines' equivalent loop): correspondences, solve, update S̄1 and π.
  std::unique_ptr<VertexBaseline> baseline;
  if (!tspline)
    baseline = std::make_unique<VertexBaseline>(
        problem,
        options.method != FitMethod::segments_3dmm ? VertexBaseline::Segments::none
        : options.segments_as_shape_units          ? VertexBaseline::Segments::shape_units
                                                   : VertexBaseline::Segments::blanz_vetter,
        options.expressions);
  SubspaceOptions so = options.subspace;
  so.expressions = options.expressions;
  std::unique_ptr<SubspaceFitter> subspace_fitter;
  if (tspline) subspace_fitter = std::make_unique<SubspaceFitter>(problem, so);
  SurfaceState state;
  state.full = problem.basis * start;
  state.identity = mean_surface;
  state.control_points = start;
  state.identity_control_points = model.mean;
  t0 = Clock::now();
  double solve_ms = 0;
  int mirrored = 0;  // samples given a mirrored target in the last round
  int subspace_rounds = 0;
  for (int r = 0; r < options.subspace_rounds; ++r) {
    report_progress(options, "fitting the shape units", 0.1 + 0.5 * r / options.subspace_rounds);
    const registration::Correspondences c =
        correspond(state.full, r == 0 ? Round::first : Round::subspace);
    Eigen::MatrixX3d targets = pose.inverse().apply(c.points);
    Eigen::VectorXd solve_weights = weights;
    mirrored = registration::add_mirrored_targets(problem.sample_mirror, options.mirror_weight,
                                                  state.full, targets, solve_weights);
    // The alignment passed the check but the surface meets almost nothing it could match (the
    // back of a scan facing the other way, say).
    if (r == 0 && solve_weights.sum() < 0.05 * solve_weights.size())
      throw Error("the scan does not look like a face: after alignment only " +
                  std::to_string(static_cast<int>(100 * solve_weights.mean())) +
                  " % of the model found matching scan surface " + not_a_face_hint());
    const auto ts = Clock::now();
    SurfaceState next;
    double data_energy = 0;
    int subspace_iterations = 0;
    if (tspline) {
      const SubspaceSolution sol =
          subspace_fitter->solve(targets, solve_weights, state.control_points);
      subspace_iterations = sol.iterations;
      next.control_points = sol.control_points;
      next.identity_control_points = sol.identity_control_points;
      next.full = problem.basis * sol.control_points;
      next.identity = problem.basis * sol.identity_control_points;
      next.alpha = sol.identity;
      next.beta = sol.expression;
      data_energy = sol.data_energy;
    } else {
      next = baseline->solve(targets, solve_weights, so.prior);
      data_energy =
          (solve_weights.asDiagonal() * (next.full - targets).rowwise().squaredNorm()).sum();
    }
    solve_ms += ms_since(ts);
    const double change = rms_change(next.full, state.full);
    state = next;
    ++subspace_rounds;
    // π re-estimated from the new surface and its correspondences (Algorithm 1, step 2).
    pose = registration::umeyama(state.full, c.points, true, &weights);
    rounds.push_back({{"stage", "subspace"},
                      {"data_energy", data_energy},
                      {"inliers", weights.mean()},
                      {"change", change},
                      {"iterations", subspace_iterations}});
    if (change < options.tolerance) break;
  }
  stages["subspace_ms"] = ms_since(t0);

  // Algorithm 2: detail refinement with the contour term.
  Eigen::MatrixX3d xi_id = Eigen::MatrixX3d::Zero(model.control_points(), 3);
  Eigen::MatrixX3d xi_ex = xi_id;
  t0 = Clock::now();
  int detail_iterations = 0;
  if (options.method == FitMethod::tsmm_ref) {
    Eigen::MatrixX3d reference_full = state.control_points;
    Eigen::MatrixX3d reference_identity = state.identity_control_points;
    DetailOptions detail_options = options.details;
    detail_options.expressions = options.expressions;
    DetailRefiner refiner(problem, detail_options);
    DetailSolution d;
    for (int r = 0; r < options.detail_rounds; ++r) {
      report_progress(options, "refining details", 0.6 + 0.35 * r / options.detail_rounds);
      const Eigen::MatrixX3d surface = problem.basis * (state.control_points + xi_id + xi_ex);
      const registration::Correspondences c = correspond(surface, Round::detail);
      Eigen::MatrixX3d targets = pose.inverse().apply(c.points);
      Eigen::VectorXd solve_weights = weights;
      mirrored = registration::add_mirrored_targets(problem.sample_mirror, options.mirror_weight,
                                                    surface, targets, solve_weights);
      const auto ts = Clock::now();
      d = refiner.solve(targets, solve_weights, state.control_points, state.identity_control_points,
                        reference_full, reference_identity, r > 0 ? &d : nullptr);
      solve_ms += ms_since(ts);
      detail_iterations += d.iterations;
      xi_id = d.identity_detail;
      xi_ex = d.expression_detail;
      reference_full = state.control_points + xi_id + xi_ex;
      reference_identity = state.identity_control_points + xi_id;
      const Eigen::MatrixX3d fitted = problem.basis * reference_full;
      rounds.push_back({{"stage", "details"},
                        {"data_energy",
                         (weights.asDiagonal() * (fitted - targets).rowwise().squaredNorm()).sum()},
                        {"inliers", weights.mean()},
                        {"iterations", d.iterations}});
    }
  }
  stages["details_ms"] = ms_since(t0);

  report_progress(options, "finishing", 0.97);
  FitResult out;
  out.identity = state.alpha;
  out.expression = state.beta;
  if (tspline) {
    out.control_points = state.control_points + xi_id + xi_ex;
    out.identity_control_points = state.identity_control_points + xi_id;
  }
  // The expression to take away for the neutral face, from the finished fit (the fit itself
  // stays as it is): the neutral face is the fit minus Σ β P_ex and minus ξ_ex.
  t0 = Clock::now();
  if (separate) {
    const IdentitySeparation sep = identity_separator(problem, options.subspace, options.separation)
                                       ->separate(out.control_points, &xi_ex);
    out.identity = sep.identity;
    out.expression = sep.expression;
    out.identity_control_points = out.control_points - sep.expression_offset - xi_ex;
    xi_id = out.identity_control_points - sep.identity_control_points;
  }
  stages["separation_ms"] = ms_since(t0);
  out.identity_detail = xi_id;
  out.expression_detail = xi_ex;
  // π in the normalised frame, then back to the scan's own frame and units.
  const registration::Similarity model_to_scan = prepared.to_scan.compose(pose);
  if (tspline) {
    out.fitted = model_to_scan.apply(Eigen::MatrixX3d(problem.basis * out.control_points));
    out.neutral =
        model_to_scan.apply(Eigen::MatrixX3d(problem.basis * out.identity_control_points));
  } else {
    out.fitted = model_to_scan.apply(state.full);
    out.neutral = model_to_scan.apply(state.identity);
  }
  out.model_to_scan = model_to_scan;
  // To the scan's surface when it has triangles (the nearest vertex of a 10k-vertex scan is
  // ~2 mm away even from a perfect fit), else to its nearest point.
  const Eigen::MatrixX3d fitted_normalised = from_scan.apply(out.fitted);
  if (surface_projector) {
    out.vertex_distance =
        prepared.to_scan.scale *
        (surface_projector->closest_points_near(fitted_normalised) - fitted_normalised)
            .rowwise()
            .norm();
  } else {
    out.vertex_distance =
        prepared.to_scan.scale * index.nearest(fitted_normalised).squared_distances.cwiseSqrt();
  }
  report["distance_to"] = surface_projector ? "surface" : "points";
  out.vertex_weight = weights;
  double sum = 0, count = 0;
  for (int v = 0; v < weights.size(); ++v)
    if (weights(v) > 0) sum += out.vertex_distance(v), count += 1;
  const double mean_distance = count > 0 ? sum / count : 0;
  out.converged = icp_report.inlier_fraction >= 0.5 && weights.mean() >= 0.3;
  stages["correspond_ms"] = correspond_ms;  // of which:
  stages["laplacian_edit_ms"] = laplacian_ms;
  stages["nicp_ms"] = nicp_ms;
  stages["surface_projection_ms"] = projection_ms;
  stages["solve_ms"] = solve_ms;
  stages["total_ms"] = ms_since(t_start);
  report["method"] = fit_method_name(options.method);
  report["stages"] = stages;
  report["rounds"] = rounds;
  report["subspace_rounds"] = subspace_rounds;
  report["model_to_scan"] = similarity_json(model_to_scan);
  report["mean_distance"] = mean_distance;
  report["inlier_fraction"] = weights.mean();
  report["mirrored_samples"] = mirrored;
  report["converged"] = out.converged;
  out.report_json = report.dump();
  report_progress(options, "done", 1.0);
  return out;
}

}  // namespace tsplinemm::fit
