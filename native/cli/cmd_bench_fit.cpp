// `tsplinemm bench-fit`: wall time, per-stage times and peak memory of `fit` over scans of
// growing size (synthesised from the model: a random face with expressions, in random pose and
// millimetres), or of one given scan. Prints one JSON object.
#include <omp.h>
#include <sys/resource.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>

#include "commands.h"
#include "tsplinemm/batch/fit_files.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/core/ibug.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/fit/fit_scan.h"
#include "tsplinemm/fit/whole_head.h"
#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/json/fit_json.h"
#include "tsplinemm/model/model_file.h"
#include "tsplinemm/spline/basis.h"

namespace tsplinemm::cli {
namespace {

// Peak resident memory of this process so far (Linux reports kilobytes).
double peak_rss_mb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss / 1024.0;
}

// The template's triangles split k x k in the parameter domain: (k+1)(k+2)/2 barycentric grid
// points per triangle, shared along edges, so the mesh stays watertight where the template is.
void subdivide_params(const Eigen::MatrixX2d& params, const Eigen::MatrixXi& tris, int k,
                      Eigen::MatrixX2d& out_params, Eigen::MatrixXi& out_tris) {
  std::vector<Eigen::Vector2d> points;
  for (int v = 0; v < params.rows(); ++v) points.push_back(params.row(v).transpose());
  std::map<std::pair<int, int>, int> edge_start;  // first inner point of edge (a < b)
  auto edge_point = [&](int a, int b, int i) {    // point i (1..k-1) from a towards b
    const bool flip = a > b;
    const std::pair<int, int> key(std::min(a, b), std::max(a, b));
    auto it = edge_start.find(key);
    if (it == edge_start.end()) {
      it = edge_start.emplace(key, static_cast<int>(points.size())).first;
      for (int j = 1; j < k; ++j)
        points.push_back(params.row(key.first).transpose() +
                         (params.row(key.second) - params.row(key.first)).transpose() * j / k);
    }
    return it->second + (flip ? k - i : i) - 1;
  };
  std::vector<Eigen::Vector3i> faces;
  for (int f = 0; f < tris.rows(); ++f) {
    const int a = tris(f, 0), b = tris(f, 1), c = tris(f, 2);
    // Grid index (i, j): point a + i/k (b - a) + j/k (c - a), i + j <= k.
    std::vector<std::vector<int>> id(k + 1, std::vector<int>(k + 1, -1));
    for (int i = 0; i <= k; ++i)
      for (int j = 0; i + j <= k; ++j) {
        if (i == 0 && j == 0)
          id[i][j] = a;
        else if (i == k)
          id[i][j] = b;
        else if (j == k)
          id[i][j] = c;
        else if (j == 0)
          id[i][j] = edge_point(a, b, i);
        else if (i == 0)
          id[i][j] = edge_point(a, c, j);
        else if (i + j == k)
          id[i][j] = edge_point(b, c, j);
        else {
          id[i][j] = static_cast<int>(points.size());
          points.push_back(params.row(a).transpose() + ((params.row(b) - params.row(a)) * i +
                                                        (params.row(c) - params.row(a)) * j)
                                                               .transpose() /
                                                           k);
        }
      }
    for (int i = 0; i < k; ++i)
      for (int j = 0; i + j < k; ++j) {
        faces.emplace_back(id[i][j], id[i + 1][j], id[i][j + 1]);
        if (i + j + 1 < k) faces.emplace_back(id[i + 1][j], id[i + 1][j + 1], id[i][j + 1]);
      }
  }
  out_params.resize(points.size(), 2);
  for (size_t v = 0; v < points.size(); ++v) out_params.row(v) = points[v].transpose();
  out_tris.resize(faces.size(), 3);
  for (size_t f = 0; f < faces.size(); ++f) out_tris.row(f) = faces[f].transpose();
}

struct SyntheticScan {
  io::Mesh mesh;
  io::Landmarks landmarks;
  Eigen::MatrixX3d truth;  ///< the true face at the template vertices (scan frame)
  double eye_distance = 0;
};

// A random face of the model (identity from all modes, two expressions at half strength),
// evaluated on the template split k x k, in millimetres and a random pose.
SyntheticScan synthesise(const model::Model& m, const spline::Basis& basis, int k, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::VectorXd alpha(m.identity_modes()), beta = Eigen::VectorXd::Zero(m.expression_modes());
  for (int i = 0; i < alpha.size(); ++i) alpha(i) = 0.8 * normal(rng);
  for (int e = 0; e < std::min<int>(2, beta.size()); ++e)
    beta(std::uniform_int_distribution<int>(0, beta.size() - 1)(rng)) = 0.5;
  const Eigen::MatrixX3d control = m.control_points_for(alpha, beta);
  const Eigen::AngleAxis<double> turn(
      0.25 * normal(rng), Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized());
  const Eigen::Matrix3d rotation = turn.toRotationMatrix();
  const Eigen::RowVector3d shift(100 * normal(rng), 100 * normal(rng), 100 * normal(rng));
  auto pose = [&](const Eigen::MatrixX3d& p) -> Eigen::MatrixX3d {
    return ((10.0 * p) * rotation.transpose()).rowwise() + shift;  // cm -> mm, rotate, shift
  };
  SyntheticScan s;
  Eigen::MatrixX2d params;
  subdivide_params(m.template_params, io::triangulate_polygons(m.template_faces), k, params,
                   s.mesh.faces);
  s.mesh.vertices = pose(basis.matrix(params) * control);
  s.truth = pose(basis.matrix(m.template_params) * control);
  std::vector<int> ids;
  for (int i = 0; i < m.landmark_params.rows(); ++i)
    if (m.landmark_vertices(i) >= 0) ids.push_back(i);
  Eigen::MatrixX2d lp(ids.size(), 2);
  s.landmarks.indices.resize(ids.size());
  for (size_t j = 0; j < ids.size(); ++j) {
    lp.row(j) = m.landmark_params.row(ids[j]);
    s.landmarks.indices(j) = ids[j];
  }
  s.landmarks.positions = pose(basis.matrix(lp) * control);
  s.eye_distance = (s.truth.row(m.landmark_vertices(ibug::kRightEyeOuter)) -
                    s.truth.row(m.landmark_vertices(ibug::kLeftEyeOuter)))
                       .norm();
  return s;
}

struct BenchFitArgs {
  std::string model, scan, landmarks, method = "tsmm-ref";
  std::vector<int> splits{1, 2, 4, 7, 10};
  int repeats = 1;
  int detail_rounds = fit::FitOptions().detail_rounds;
  bool head_glb = false;  // also time what `fit --out head.glb` adds to `--out fit.obj`
};

// What `fit --out head.glb` adds to `fit --out fit.obj` for one fit, the fastest of `repeats`
// each: the head's rig (made beside the fit in `fit`, on one thread), and writing the fit's
// outputs as .glb (the whole head, its keys as morph targets) beside writing them as .obj.
nlohmann::json time_head_glb(const fit::FitProblem& problem, const fit::FitResult& result,
                             int repeats) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("tsplinemm-bench-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string obj = (dir / "fit.obj").string(), glb = (dir / "head.glb").string();
  double rig_ms = 1e300, obj_ms = 1e300, glb_ms = 1e300;
  std::optional<fit::HeadRig> rig;
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);  // as `fit` makes it
  for (int r = 0; r < std::max(1, repeats); ++r) {
    const auto t = Clock::now();
    rig = fit::make_head_rig(problem);
    rig_ms = std::min(rig_ms, ms_since(t));
  }
  omp_set_num_threads(threads);
  const model::Model& m = *problem.model;
  const model::NameStyle names = model::NameStyle::arkit;
  for (int r = 0; r < std::max(1, repeats); ++r) {
    auto t = Clock::now();
    batch::write_fit_files(m, result, {obj}, names);
    obj_ms = std::min(obj_ms, ms_since(t));
    t = Clock::now();
    batch::write_fit_files(m, result, {glb}, names, {&*rig});
    glb_ms = std::min(glb_ms, ms_since(t));
  }
  const auto bytes = std::filesystem::file_size(glb);
  std::filesystem::remove_all(dir);
  return {{"rig_ms", rig_ms},       {"write_obj_ms", obj_ms},
          {"write_glb_ms", glb_ms}, {"head_glb_ms", rig_ms + glb_ms - obj_ms},
          {"glb_bytes", bytes},     {"glb_mb", bytes / 1e6}};
}

int run_bench_fit(const BenchFitArgs& a) {
  nlohmann::json out;
  auto t0 = Clock::now();
  // As `fit` loads it: the head block only for the head's outputs.
  model::Model m = model::load_model(a.model, {a.head_glb, true});
  out["model_load_ms"] = ms_since(t0);
  t0 = Clock::now();
  const fit::FitProblem problem = fit::make_fit_problem(m);
  m.operators.reset();  // as `fit` does: the problem holds them
  out["fit_problem_ms"] = ms_since(t0);
  out["control_points"] = m.control_points();
  out["method"] = a.method;
  fit::FitOptions options;
  options.method = fit::fit_method_from_name(a.method);
  options.detail_rounds = a.detail_rounds;

  // The fastest of the repeats after the first (warm: the first fit of a process also pays the
  // symbolic analyses and first touches of its memory; with one repeat, the first): its report,
  // and the fitted face for scoring. first_fit_ms is the first repeat's time.
  std::optional<fit::FitResult> first_result;  // the first scan's, for --head-glb
  auto one_fit = [&](const io::Mesh& scan, const io::Landmarks* lm, Eigen::MatrixX3d* fitted) {
    nlohmann::json best;
    double first_ms = 0;
    for (int r = 0; r < std::max(1, a.repeats); ++r) {
      const auto tf = Clock::now();
      fit::FitResult result = fit::fit_scan(problem, scan, lm, options);
      const double wall = ms_since(tf);
      if (a.head_glb && !first_result) first_result = std::move(result);
      if (r == 0) first_ms = wall;
      if (best.is_null() || r == 1 || wall < best["fit_ms"].get<double>()) {
        const fit::FitResult& kept = first_result && r == 0 ? *first_result : result;
        const nlohmann::json report = json::to_json(kept.report);
        best = {{"scan_points", scan.vertices.rows()},
                {"scan_faces", scan.faces.rows()},
                {"fit_ms", wall},
                {"stages", report["stages"]},
                {"converged", report["converged"]}};
        if (fitted) *fitted = kept.fitted;
      }
    }
    best["first_fit_ms"] = first_ms;
    // Sizes run in ascending order, so the process's peak so far is this size's peak.
    best["peak_rss_mb"] = peak_rss_mb();
    return best;
  };

  nlohmann::json runs = nlohmann::json::array();
  if (!a.scan.empty()) {
    t0 = Clock::now();
    const io::Mesh scan = io::read_mesh(a.scan);
    const double read_ms = ms_since(t0);
    io::Landmarks lm;
    if (!a.landmarks.empty()) lm = io::read_landmarks(a.landmarks);
    nlohmann::json run = one_fit(scan, a.landmarks.empty() ? nullptr : &lm, nullptr);
    run["read_ms"] = read_ms;
    runs.push_back(run);
  } else {
    const spline::Basis basis(m.tmesh);
    std::vector<int> splits = a.splits;
    std::sort(splits.begin(), splits.end());
    for (size_t i = 0; i < splits.size(); ++i) {
      const SyntheticScan s = synthesise(m, basis, splits[i], 17 + static_cast<unsigned>(i));
      Eigen::MatrixX3d fitted;
      nlohmann::json run = one_fit(s.mesh, &s.landmarks, &fitted);
      run["split"] = splits[i];
      run["vertex_error_pct_of_eye_distance"] =
          100.0 * (fitted - s.truth).rowwise().norm().mean() / s.eye_distance;
      runs.push_back(run);
    }
  }
  out["runs"] = runs;
  // A one-shot `fit` of the first scan (model load, set-up, its first fit) beside a warm fit
  // (a Fitter's, fit-batch's: the fit alone).
  const double one_shot = out["model_load_ms"].get<double>() + out["fit_problem_ms"].get<double>() +
                          runs[0]["first_fit_ms"].get<double>();
  out["one_shot_ms"] = one_shot;
  out["warm_fit_ms"] = runs[0]["fit_ms"];
  out["one_shot_over_warm"] = one_shot / runs[0]["fit_ms"].get<double>();
  if (a.head_glb) out["head_glb"] = time_head_glb(problem, *first_result, a.repeats);
  out["peak_rss_mb"] = peak_rss_mb();
  out["huge_pages"] = batch::on_huge_pages();
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}

}  // namespace

void register_bench_fit(CLI::App& app, Action& action) {
  static BenchFitArgs a;
  auto* cmd = app.add_subcommand(
      "bench-fit",
      "Time `fit` (per stage, peak memory) on synthetic scans of growing size or on "
      "a given scan; prints JSON");
  cmd->add_option("--model", a.model, "Model file (.tsmm)")->required();
  cmd->add_option("--scan", a.scan, "Time this scan instead of synthetic ones");
  cmd->add_option("--landmarks", a.landmarks, "Landmarks of --scan");
  cmd->add_option("--method", a.method, "tsmm-ref | tsmm-su | 3dmm-global | 3dmm-segments")
      ->capture_default_str();
  cmd->add_option("--splits", a.splits,
                  "Synthetic scans: the template's triangles split k x k for each k (1: ~9.4k "
                  "points, 2: ~37k, 4: ~150k, 7: ~460k, 10: ~940k)")
      ->delimiter(',')
      ->check(CLI::Range(1, 20));
  cmd->add_option("--repeats", a.repeats,
                  "Fits per scan (the fastest after the first is reported as warm; one_shot_ms: "
                  "model load + set-up + the first fit)")
      ->check(CLI::Range(1, 20));
  cmd->add_option("--detail-rounds", a.detail_rounds, "Rounds of Algorithm 2")
      ->capture_default_str()
      ->check(CLI::Range(0, 10));
  cmd->add_flag("--head-glb", a.head_glb,
                "Also time what `fit --out head.glb` adds to `--out fit.obj` (head_glb: the "
                "head's rig, writing .glb beside .obj, the .glb's size; the first scan's fit)");
  cmd->callback([&action] { action = [] { return run_bench_fit(a); }; });
}

}  // namespace tsplinemm::cli
