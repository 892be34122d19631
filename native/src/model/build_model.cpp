#include "tsplinemm/model/build_model.h"

#include <Eigen/SparseCholesky>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/ibug.h"
#include "tsplinemm/core/median.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/model/shape_units.h"
#include "tsplinemm/param/arap.h"
#include "tsplinemm/param/lscm.h"
#include "tsplinemm/spline/basis.h"

namespace tsplinemm::model {
namespace {

// The ICT notice that travels with everything derived from ICT-FaceKit (MIT).
constexpr const char* kIctNotice =
    "ICT-FaceKit, Copyright (c) 2020 USC Institute for Creative Technologies. MIT License: "
    "Permission is hereby granted, free of charge, to any person obtaining a copy of this "
    "software and associated documentation files (the \"Software\"), to deal in the Software "
    "without restriction, including without limitation the rights to use, copy, modify, merge, "
    "publish, distribute, sublicense, and/or sell copies of the Software, and to permit persons "
    "to whom the Software is furnished to do so, subject to the following conditions: The above "
    "copyright notice and this permission notice shall be included in all copies or substantial "
    "portions of the Software. THE SOFTWARE IS PROVIDED \"AS IS\", WITHOUT WARRANTY OF ANY KIND.";

// Faces whose corners all lie in the first `count` vertices.
Eigen::MatrixX4i faces_within(const Eigen::MatrixX4i& faces, int count) {
  std::vector<int> keep;
  for (int f = 0; f < faces.rows(); ++f) {
    bool inside = true;
    for (int c = 0; c < 4; ++c) inside = inside && faces(f, c) < count;
    if (inside) keep.push_back(f);
  }
  Eigen::MatrixX4i out(keep.size(), 4);
  for (size_t k = 0; k < keep.size(); ++k) out.row(k) = faces.row(keep[k]);
  return out;
}

// Thin-plate energy ∫ |S_ss|² + 2|S_st|² + |S_tt|² over the domain (3 x 3 Gauss points per cell,
// so even the smallest cell is sampled), as a quadratic form R on the control points. It decides
// the control points that no template vertex constrains (the domain's corners, holes) and barely
// touches the rest.
Eigen::SparseMatrix<double> thin_plate_form(const spline::Basis& basis) {
  const auto& cells = basis.tmesh().cells;
  const double g[3] = {0.5 - 0.5 * std::sqrt(0.6), 0.5, 0.5 + 0.5 * std::sqrt(0.6)};
  const double gw[3] = {5.0 / 18, 8.0 / 18, 5.0 / 18};
  Eigen::MatrixX2d samples(9 * cells.size(), 2);
  Eigen::VectorXd weight(9 * cells.size());
  for (size_t c = 0; c < cells.size(); ++c)
    for (int j = 0; j < 3; ++j)
      for (int i = 0; i < 3; ++i) {
        const size_t row = 9 * c + 3 * j + i;
        samples.row(row) << cells[c].s0 + g[i] * cells[c].width(),
            cells[c].t0 + g[j] * cells[c].height();
        weight(row) = std::sqrt(gw[i] * gw[j] * cells[c].width() * cells[c].height());
      }
  const auto m = basis.matrices(samples, {spline::BasisQuantity::d_ss, spline::BasisQuantity::d_st,
                                          spline::BasisQuantity::d_tt});
  Eigen::SparseMatrix<double> r(basis.tmesh().control_points(), basis.tmesh().control_points());
  const double factor[3] = {1, 2, 1};
  for (int q = 0; q < 3; ++q) {
    const Eigen::SparseMatrix<double> wm = weight.asDiagonal() * m[q];
    r += factor[q] * Eigen::SparseMatrix<double>(wm.transpose()) * wm;
  }
  return r;
}

// Reverse computation (Sec. 3.2): least squares B P = S over the template vertices, with the
// thin-plate regulariser scaled relative to the data term; one factorisation, many shapes.
Eigen::MatrixXd reverse_compute(const spline::Basis& basis, const spline::SparseMatrixR& b,
                                const Eigen::MatrixXd& targets, double smoothness) {
  const Eigen::SparseMatrix<double> bt = b.transpose();
  Eigen::SparseMatrix<double> normal = bt * b;
  const Eigen::SparseMatrix<double> r = thin_plate_form(basis);
  const double mu = smoothness * normal.diagonal().sum() / std::max(1e-300, r.diagonal().sum());
  normal += mu * r;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(normal);
  if (solver.info() != Eigen::Success)
    throw Error("reverse computation: the normal equations could not be factorised");
  return solver.solve(Eigen::MatrixXd(bt * targets));
}

// Landmark groups, to say where the largest reconstruction errors sit.
const char* landmark_group(int landmark) {
  if (landmark <= ibug::kJawLast) return "jaw line";
  if (landmark <= ibug::kLeftBrowLast) return "brows";
  if (landmark <= ibug::kLeftNostril) return "nose";
  if (landmark <= ibug::kLeftEyeLast) return "eyes";
  return "mouth";
}

// The nose interior (Model::interior_vertices): template vertices outside the FaceKit's fitting
// set (the surfaces it does not fit to scans) nearer to a nostril landmark (iBUG 31-35) than to
// any eye or mouth landmark (36-67). None without a fitting set (or with an empty one, which
// would make the nose's skin interior too).
Eigen::VectorXi nose_interior(const FaceKit& facekit, int region_vertices) {
  const auto set = facekit.vertex_sets.find("idx_to_fitting_verts");
  if (set == facekit.vertex_sets.end() || set->second.size() == 0) return {};
  std::vector<bool> fitted(region_vertices, false);
  for (int v : set->second)
    if (v >= 0 && v < region_vertices) fitted[v] = true;
  const Eigen::MatrixX3d& x = facekit.neutral;
  const auto nearest = [&](int v, int first, int last) {
    double best = std::numeric_limits<double>::infinity();
    for (int k = first; k <= last; ++k)
      best = std::min(best, (x.row(v) - x.row(facekit.landmarks68(k))).norm());
    return best;
  };
  std::vector<int> inside;
  for (int v = 0; v < region_vertices; ++v)
    if (!fitted[v] && nearest(v, 31, 35) < nearest(v, 36, 67)) inside.push_back(v);
  return Eigen::Map<const Eigen::VectorXi>(inside.data(), static_cast<Eigen::Index>(inside.size()));
}

// The lip seam (Model::lip_seam_vertices): template vertices in the FaceKit's fitting set whose
// nearest landmark is on the inner lip line (iBUG 60-67). None without a fitting set.
Eigen::VectorXi lip_seam(const FaceKit& facekit, int region_vertices) {
  const auto set = facekit.vertex_sets.find("idx_to_fitting_verts");
  if (set == facekit.vertex_sets.end()) return {};
  const Eigen::MatrixX3d& x = facekit.neutral;
  std::vector<int> seam;
  for (int v : set->second) {
    if (v < 0 || v >= region_vertices) continue;
    int nearest = 0;
    double best = std::numeric_limits<double>::infinity();
    for (int k = 0; k < 68; ++k) {
      const double d = (x.row(v) - x.row(facekit.landmarks68(k))).squaredNorm();
      if (d < best) best = d, nearest = k;
    }
    if (nearest >= ibug::kInnerLipFirst && nearest <= ibug::kInnerLipLast) seam.push_back(v);
  }
  std::sort(seam.begin(), seam.end());
  seam.erase(std::unique(seam.begin(), seam.end()), seam.end());
  return Eigen::Map<const Eigen::VectorXi>(seam.data(), static_cast<Eigen::Index>(seam.size()));
}

}  // namespace

// Paper Sec. 3.2 "Building model": parameterise, build the T-mesh, then reversely compute the
// mean and basis control points by least squares B P = S over the template vertices.
Model build_model(const FaceKit& facekit, const BuildOptions& options, BuildReport* report) {
  const auto t_start = Clock::now();
  const int total_vertices = static_cast<int>(facekit.neutral.rows());
  const int region_vertices =
      std::min(total_vertices,
               options.region == FaceRegion::narrow ? kNarrowFaceVertices : kFullFaceVertices);
  if (facekit.landmarks68.size() != 68) throw Error("the source model has no 68 landmarks");
  for (int k : {ibug::kRightEyeOuter, ibug::kLeftEyeOuter, ibug::kNoseTip})
    if (facekit.landmarks68(k) >= region_vertices)
      throw Error("landmark " + std::to_string(k) + " lies outside the face region");
  if (options.target_control_points < 16 && options.max_points_per_cell <= 0)
    throw Error("target_control_points must be at least 16");

  Model model;
  model.template_faces = faces_within(facekit.faces, region_vertices);
  if (model.template_faces.rows() == 0) throw Error("the face region has no faces");
  const Eigen::MatrixXi triangles = io::triangulate_polygons(model.template_faces);
  model.template_vertex_ids = Eigen::VectorXi::LinSpaced(region_vertices, 0, region_vertices - 1);

  // Sec. 3.1.1: LSCM of the mouth-open face with the outer eye corners pinned at (0,0), (1,0),
  // so parameter lengths are in units of the outer-eye-corner distance.
  Eigen::MatrixX3d shape = facekit.neutral.topRows(region_vertices);
  const auto& names = facekit.expression_names;
  const auto open = std::find(names.begin(), names.end(), options.parameterisation_expression);
  if (!options.parameterisation_expression.empty() && open != names.end())
    shape += facekit.expression_modes[open - names.begin()].topRows(region_vertices);
  const int pin_a = facekit.landmarks68(ibug::kRightEyeOuter),
            pin_b = facekit.landmarks68(ibug::kLeftEyeOuter);
  const auto t_param = Clock::now();
  // All-quad regions go in as quads: the flatteners split each along its shorter diagonal.
  const bool all_quads = (model.template_faces.col(3).array() >= 0).all();
  const Eigen::MatrixXi flat_faces = all_quads ? Eigen::MatrixXi(model.template_faces) : triangles;
  Eigen::MatrixX2d uv = options.parameterisation == Parameterisation::lscm
                            ? param::lscm(shape, flat_faces, pin_a, pin_b)
                            : param::arap_parameterisation(shape, flat_faces, pin_a, pin_b);
  // Forehead toward +t (the nose tip below the eye line), whatever LSCM's orientation.
  if (uv(facekit.landmarks68(ibug::kNoseTip), 1) > 0) uv.col(1) *= -1.0;
  model.template_params = uv;
  model.landmark_vertices = facekit.landmarks68;
  model.interior_vertices = nose_interior(facekit, region_vertices);
  model.lip_seam_vertices = lip_seam(facekit, region_vertices);
  model.landmark_params.resize(68, 2);
  for (int k = 0; k < 68; ++k) {
    const int v = facekit.landmarks68(k);
    if (v >= region_vertices) {
      model.landmark_vertices(k) = -1;
      model.landmark_params.row(k).setConstant(std::nan(""));
    } else {
      model.landmark_params.row(k) = uv.row(v);
    }
  }
  if (!model.landmark_params.allFinite())
    throw Error("the face region must contain all 68 landmarks (use the full or narrow region)");

  // Targets: the neutral, then every identity and expression mode (3 columns each).
  const int n_id = static_cast<int>(facekit.identity_modes.size());
  // Without identity modes there is no identity subspace to fit (Algorithm 1 has no α).
  if (n_id == 0) throw Error("a model needs at least one identity mode (got 0)");
  std::vector<int> kept_expressions;
  for (int e = 0; e < static_cast<int>(facekit.expression_modes.size()); ++e) {
    const std::string& name = facekit.expression_names[e];
    if (!options.model_expressions ||
        std::count(options.model_expressions->begin(), options.model_expressions->end(), name))
      kept_expressions.push_back(e);
  }
  const int n_ex = static_cast<int>(kept_expressions.size());
  Eigen::MatrixXd targets(region_vertices, 3 * (1 + n_id + n_ex));
  targets.leftCols(3) = facekit.neutral.topRows(region_vertices);
  for (int i = 0; i < n_id; ++i)
    targets.middleCols(3 + 3 * i, 3) = facekit.identity_modes[i].topRows(region_vertices);
  for (int e = 0; e < n_ex; ++e)
    targets.middleCols(3 + 3 * (n_id + e), 3) =
        facekit.expression_modes[kept_expressions[e]].topRows(region_vertices);

  // Sec. 3.1.1 T-mesh: quad-tree over the template vertices' parameter points; K is the
  // largest threshold whose T-mesh reaches the control-point budget.
  spline::TMeshOptions tmesh_options;
  int k = options.max_points_per_cell;
  const auto t_refine = Clock::now();
  if (k <= 0) {
    int best_gap = 1 << 30;
    for (int trial = 1; trial <= 4096; trial += std::max(1, trial / 8)) {
      tmesh_options.max_points_per_cell = trial;
      const int n = spline::build_tmesh(uv, tmesh_options).control_points();
      const int gap = std::abs(n - options.target_control_points);
      if (gap < best_gap) best_gap = gap, k = trial;
      if (n < options.target_control_points) break;
    }
  }
  tmesh_options.max_points_per_cell = k;
  model.tmesh = spline::build_tmesh(uv, tmesh_options);
  const double seconds_refine = seconds_since(t_refine);
  const spline::Basis basis(model.tmesh);
  const double seconds_parameterise = seconds_since(t_param);

  // Reverse computation of P̄, P_id(i), P_ex(i).
  const auto t_solve = Clock::now();
  const spline::SparseMatrixR b = basis.matrix(uv);
  const Eigen::MatrixXd controls = reverse_compute(basis, b, targets, options.smoothness);
  const int n = model.control_points();
  auto flatten = [n](const Eigen::MatrixXd& block3) {
    Eigen::VectorXd v(3 * n);
    for (int i = 0; i < n; ++i) v.segment<3>(3 * i) = block3.row(i).transpose();
    return v;
  };
  model.mean = controls.leftCols(3);
  model.identity_basis.resize(3 * n, n_id);
  model.identity_names = facekit.identity_names;
  model.identity_names.resize(n_id);
  for (int i = 0; i < n_id; ++i)
    model.identity_basis.col(i) = flatten(controls.middleCols(3 + 3 * i, 3));
  model.expression_basis.resize(3 * n, n_ex);
  for (int e = 0; e < n_ex; ++e) {
    model.expression_basis.col(e) = flatten(controls.middleCols(3 + 3 * (n_id + e), 3));
    model.expression_names.push_back(facekit.expression_names[kept_expressions[e]]);
  }
  const double seconds_solve = seconds_since(t_solve);

  // Sec. 3.1.2: shape units from the landmarks in the parameter domain.
  model.shape_unit = assign_shape_units(model.tmesh, model.landmark_params);

  // Accuracy of the reverse computation over the narrow face area, in % of the eye distance.
  BuildReport rep;
  rep.max_points_per_cell = k;
  rep.eye_corner_distance = (facekit.neutral.row(pin_a) - facekit.neutral.row(pin_b)).norm();
  const Eigen::MatrixXd reconstructed = b * controls;
  const int narrow = std::min(region_vertices, kNarrowFaceVertices);
  std::vector<double> errors(narrow);
  for (int v = 0; v < narrow; ++v)
    errors[v] = 100.0 * (reconstructed.block<1, 3>(v, 0) - targets.block<1, 3>(v, 0)).norm() /
                rep.eye_corner_distance;
  double sum = 0;
  for (double e : errors) sum += e;
  rep.mean_error_pct = sum / narrow;
  rep.p95_error_pct = quantile(errors, 0.95);
  rep.max_error_pct = *std::max_element(errors.begin(), errors.end());
  auto mode_error = [&](int first, int count) {
    if (count == 0) return 0.0;
    double total = 0;
    for (int m = 0; m < count; ++m)
      for (int v = 0; v < narrow; ++v)
        total += (reconstructed.block<1, 3>(v, 3 * (first + m)) -
                  targets.block<1, 3>(v, 3 * (first + m)))
                     .norm();
    return 100.0 * total / (count * narrow) / rep.eye_corner_distance;
  };
  rep.identity_error_pct = mode_error(1, n_id);
  rep.expression_error_pct = mode_error(1 + n_id, n_ex);
  // Mean error per landmark group (each vertex joins the group of its nearest landmark).
  std::map<std::string, std::pair<double, int>> by_group;
  for (int v = 0; v < narrow; ++v) {
    int nearest = 0;
    double best = 1e300;
    for (int l = 0; l < 68; ++l) {
      const double dd =
          (facekit.neutral.row(v) - facekit.neutral.row(facekit.landmarks68(l))).squaredNorm();
      if (dd < best) best = dd, nearest = l;
    }
    auto& g = by_group[landmark_group(nearest)];
    g.first += errors[v];
    g.second += 1;
  }
  double worst = -1;
  nlohmann::json groups;
  for (auto& [name, acc] : by_group) {
    const double mean = acc.first / acc.second;
    groups[name] = mean;
    if (mean > worst) worst = mean, rep.worst_region = name;
  }
  rep.vertex_error_pct = 100.0 *
                         (reconstructed.leftCols(3) - targets.leftCols(3)).rowwise().norm() /
                         rep.eye_corner_distance;
  rep.seconds_parameterise = seconds_parameterise;
  rep.seconds_solve = seconds_solve;

  const auto distortion = param::lscm_distortion(shape, triangles, uv);
  nlohmann::json meta;
  meta["source"] = "ICT-FaceKit Face Model Light (github.com/ICT-VGL/ICT-FaceKit)";
  meta["source_folder"] = facekit.folder;
  meta["licence"] = kIctNotice;
  meta["units"] = "cm";
  meta["region"] = options.region == FaceRegion::narrow ? "narrow" : "full";
  meta["parameterisation"] = std::string(options.parameterisation == Parameterisation::lscm
                                             ? "LSCM"
                                             : "area-aware (SLIM, capped holes)") +
                             " of neutral + " + options.parameterisation_expression +
                             ", iBUG 36 -> (0,0), 45 -> (1,0), forehead toward +t";
  meta["lscm_mean_angle_error_deg"] = distortion.mean_angle_error * 180.0 / M_PI;
  meta["lscm_flipped_triangles"] = distortion.flipped_count;
  meta["max_points_per_cell"] = k;
  meta["tmesh_seconds"] = seconds_refine;
  meta["smoothness"] = options.smoothness;
  meta["control_points"] = n;
  meta["eye_corner_distance"] = rep.eye_corner_distance;
  meta["mean_reconstruction_error_pct"] = rep.mean_error_pct;
  meta["p95_reconstruction_error_pct"] = rep.p95_error_pct;
  meta["max_reconstruction_error_pct"] = rep.max_error_pct;
  meta["identity_reconstruction_error_pct"] = rep.identity_error_pct;
  meta["expression_reconstruction_error_pct"] = rep.expression_error_pct;
  meta["reconstruction_error_by_region_pct"] = groups;
  meta["worst_region"] = rep.worst_region;
  meta["build_seconds"] = seconds_since(t_start);
  model.metadata_json = meta.dump();
  if (report) *report = rep;
  return model;
}

}  // namespace tsplinemm::model
