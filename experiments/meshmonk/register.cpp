// MeshMonk's registration of its own demo template onto its demo scan, timed: the side-by-side
// reference of docs/benchmarks.md#against-meshmonk. Builds against a MeshMonk source tree
// (TheWebMonks/meshmonk, its library/; experiments/meshmonk/build.sh) and runs as MeshMonk's
// demos run it: rigid_registration (with scaling), then pyramid_registration on its output, the
// Python wrapper's conventions for the pyramid (flag threshold 0.999, viscous and elastic
// iterations starting at the pyramid's iteration count), normals from MeshMonk's own
// compute_normals, every flag 1 unless --flag-boundary.
//   --preset demo    rigid 40, pyramid 10 iterations (demo/pyramid_demo.py, demo/e2e_demo.py)
//   --preset matlab  rigid 80, pyramid 90 (params.hpp's defaults, the MATLAB demo's values)
//   --flag-boundary both|target  flag 0 on the meshes' boundary vertices (MATLAB ShapeMapper)
// Writes the registered template to --out and prints one JSON object: the stages' times in ms,
// the setting, and the template vertices of its five landmarks (nearest TemplateLandmarks.csv),
// which experiments/meshmonk/compare.py scores.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>
#include <streambuf>
#include <string>
#include <vector>

#include "meshmonk/meshmonk.hpp"

using namespace meshmonk;
using Clock = std::chrono::steady_clock;

static double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

static bool load_obj(const std::string& path, Vec3Mat& V, FacesMat& F) {
  std::ifstream in(path);
  if (!in) return false;
  std::vector<float> v;
  std::vector<int> f;
  std::string line;
  while (std::getline(in, line)) {
    if (line.size() < 2) continue;
    if (line[0] == 'v' && line[1] == ' ') {
      float x, y, z;
      if (std::sscanf(line.c_str() + 2, "%f %f %f", &x, &y, &z) == 3) {
        v.push_back(x);
        v.push_back(y);
        v.push_back(z);
      }
    } else if (line[0] == 'f' && line[1] == ' ') {
      std::istringstream ss(line.substr(2));
      std::string tok;
      std::vector<int> idx;
      while (ss >> tok) idx.push_back(std::atoi(tok.c_str()) - 1);  // "a", "a/b", "a//c"
      for (size_t k = 1; k + 1 < idx.size(); ++k) {
        f.push_back(idx[0]);
        f.push_back(idx[k]);
        f.push_back(idx[k + 1]);
      }
    }
  }
  V.resize(v.size() / 3, 3);
  for (Eigen::Index i = 0; i < V.rows(); ++i) V.row(i) << v[3 * i], v[3 * i + 1], v[3 * i + 2];
  F.resize(f.size() / 3, 3);
  for (Eigen::Index i = 0; i < F.rows(); ++i) F.row(i) << f[3 * i], f[3 * i + 1], f[3 * i + 2];
  return true;
}

static std::vector<Eigen::Vector3f> load_csv_points(const std::string& path) {
  std::vector<Eigen::Vector3f> pts;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    float x, y, z;
    if (std::sscanf(line.c_str(), "%f,%f,%f", &x, &y, &z) == 3) pts.emplace_back(x, y, z);
  }
  return pts;
}

static bool write_obj(const std::string& path, const FeatureMat& X, const FacesMat& F) {
  FILE* fp = std::fopen(path.c_str(), "w");
  if (!fp) return false;
  for (Eigen::Index i = 0; i < X.rows(); ++i)
    std::fprintf(fp, "v %.6f %.6f %.6f\n", X(i, 0), X(i, 1), X(i, 2));
  for (Eigen::Index i = 0; i < F.rows(); ++i)
    std::fprintf(fp, "f %d %d %d\n", F(i, 0) + 1, F(i, 1) + 1, F(i, 2) + 1);
  std::fclose(fp);
  return true;
}

// Vertices on mesh boundary edges (edges used by exactly one face) -> flag 0,
// like MATLAB ShapeMapper's FlagFloatingBoundary/FlagTargetBoundary (getBoundary).
static int flag_boundary(const FacesMat& F, VecDynFloat& flags) {
  std::map<std::pair<int, int>, int> cnt;
  for (Eigen::Index t = 0; t < F.rows(); ++t)
    for (int e = 0; e < 3; ++e) {
      int a = F(t, e), b = F(t, (e + 1) % 3);
      cnt[{std::min(a, b), std::max(a, b)}]++;
    }
  int n = 0;
  for (auto& kv : cnt)
    if (kv.second == 1) {
      if (flags[kv.first.first] != 0) n++;
      flags[kv.first.first] = 0;
      if (flags[kv.first.second] != 0) n++;
      flags[kv.first.second] = 0;
    }
  return n;
}

static const char* err_name(RegistrationError e) {
  switch (e) {
    case RegistrationError::DegenerateInput:
      return "DegenerateInput";
    case RegistrationError::DecompositionFailed:
      return "DecompositionFailed";
    case RegistrationError::NonConvergence:
      return "NonConvergence";
    case RegistrationError::InsufficientInliers:
      return "InsufficientInliers";
  }
  return "?";
}

int main(int argc, char** argv) {
  // The scan folder as the project's scripts find it: $TSPLINEMM_SCAN_DIR, else ../shared/...
  const char* scan_dir = std::getenv("TSPLINEMM_SCAN_DIR");
  std::string dir = scan_dir ? scan_dir : "../shared/scans/meshmonk";
  std::string out_path;
  int rigid_iters = 40, pyr_iters = 10, pyr_layers = 3;
  bool landmark_init = false, verbose = false;
  std::string flag_mode = "none";  // none | target | both
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "missing value for %s\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--out")
      out_path = next();
    else if (a == "--data")
      dir = next();
    else if (a == "--rigid-iters")
      rigid_iters = std::atoi(next().c_str());
    else if (a == "--pyramid-iters")
      pyr_iters = std::atoi(next().c_str());
    else if (a == "--pyramid-layers")
      pyr_layers = std::atoi(next().c_str());
    else if (a == "--preset") {
      std::string p = next();
      if (p == "demo") {
        rigid_iters = 40;
        pyr_iters = 10;
      }  // demo/pyramid_demo.py, demo/e2e_demo.py
      else if (p == "matlab") {
        rigid_iters = 80;
        pyr_iters = 90;
      }  // params.hpp defaults = MATLAB demo values
      else {
        std::fprintf(stderr, "unknown preset %s\n", p.c_str());
        return 2;
      }
    } else if (a == "--landmark-init")
      landmark_init = true;  // not done by MeshMonk's demos; off by default
    else if (a == "--verbose")
      verbose = true;
    else if (a == "--flag-boundary")
      flag_mode = next();  // not done by the Python demos; off by default
    else {
      std::fprintf(stderr, "unknown argument %s\n", a.c_str());
      return 2;
    }
  }
  if (flag_mode != "none" && flag_mode != "target" && flag_mode != "both") {
    std::fprintf(stderr, "--flag-boundary takes none, target or both, not %s\n", flag_mode.c_str());
    return 2;
  }

  // Silence the library's std::cout progress prints (keep stdout for the JSON).
  std::ostringstream sink;
  std::streambuf* cout_buf = std::cout.rdbuf();
  if (!verbose) std::cout.rdbuf(sink.rdbuf());
  set_log_level(LogLevel::Warning);

  auto t_total = Clock::now();
  // ---------------- loading (+ features, as features_from_vertices does) ----------------
  auto t0 = Clock::now();
  Vec3Mat FV, TV;
  FacesMat FF, TF;
  if (!load_obj(dir + "/Template_10K.obj", FV, FF) ||
      !load_obj(dir + "/DemoFace_10K.obj", TV, TF)) {
    std::cout.rdbuf(cout_buf);
    std::fprintf(stderr, "cannot read meshes in %s\n", dir.c_str());
    return 1;
  }
  auto lmF = load_csv_points(dir + "/TemplateLandmarks.csv");
  auto lmT = load_csv_points(dir + "/DemoFaceLandmarks.csv");
  FeatureMat feat_f(FV.rows(), 6), feat_t(TV.rows(), 6);
  feat_f.leftCols(3) = FV;
  feat_f.rightCols(3) = compute_normals(FV, FF);
  feat_t.leftCols(3) = TV;
  feat_t.rightCols(3) = compute_normals(TV, TF);
  VecDynFloat flags_f = VecDynFloat::Ones(FV.rows()), flags_t = VecDynFloat::Ones(TV.rows());
  int n_flag_f = 0, n_flag_t = 0;
  if (flag_mode == "target" || flag_mode == "both") n_flag_t = flag_boundary(TF, flags_t);
  if (flag_mode == "both") n_flag_f = flag_boundary(FF, flags_f);
  double load_ms = ms_since(t0);

  // Template landmark vertices: nearest template vertex to each TemplateLandmarks.csv point.
  std::vector<int> lm_idx;
  for (auto& p : lmF) {
    Eigen::Index best;
    (FV.rowwise() - p.transpose()).rowwise().squaredNorm().minCoeff(&best);
    lm_idx.push_back((int)best);
  }

  // ---------------- optional landmark-based initial alignment ----------------
  double lm_init_ms = 0.0;
  if (landmark_init && lmF.size() == lmT.size() && lmF.size() >= 3) {
    auto tl0 = Clock::now();
    // RigidTransformer refuses inputs with <= 6 rows (it checks rows > NUM_FEATURES),
    // so every landmark pair is listed twice: same weighted solution, >6 rows.
    const int n = 2 * (int)lmF.size();
    FeatureMat lf = FeatureMat::Zero(n, 6), lt = FeatureMat::Zero(n, 6);
    for (int k = 0; k < n; ++k) {
      int m = k % (int)lmF.size();
      lf.row(k).head(3) = feat_f.row(lm_idx[m]).head(3);
      lt.row(k).head(3) = lmT[m].transpose();
    }
    RigidTransform T = compute_rigid_transform(lf, lt, VecDynFloat::Ones(n), true);
    feat_f = T.apply(feat_f);
    lm_init_ms = ms_since(tl0);
  }

  // ---------------- rigid ----------------
  auto t1 = Clock::now();
  RigidParams rp;  // defaults: symmetric, k=3, flag 0.9, kappa 12, orientation
  rp.num_iterations = rigid_iters;
  rp.use_scaling = true;
  auto rr = rigid_registration(feat_f, feat_t, FF, TF, flags_f, flags_t, rp);
  double rigid_ms = ms_since(t1);
  if (!rr) {
    std::cout.rdbuf(cout_buf);
    std::printf("{\"error\":\"rigid: %s\"}\n", err_name(rr.error()));
    return 1;
  }
  FeatureMat after_rigid = rr->aligned_features;

  // ---------------- pyramid nonrigid ----------------
  auto t2 = Clock::now();
  PyramidParams pp;  // defaults: k=3, kappa 12, sigma 3, downsample 50/70 -> 0/0
  pp.num_iterations = pyr_iters;
  pp.num_pyramid_layers = pyr_layers;
  pp.correspondences.flag_threshold = 0.999f;  // Python wrapper default for pyramid_register
  pp.transform.num_viscous_iterations_start = pyr_iters;  // Python wrapper: start = num_iterations
  pp.transform.num_elastic_iterations_start = pyr_iters;
  auto pr = pyramid_registration(after_rigid, feat_t, FF, TF, flags_f, flags_t, pp);
  double pyr_ms = ms_since(t2);
  double total_ms = ms_since(t_total);
  if (!pr) {
    std::cout.rdbuf(cout_buf);
    std::printf("{\"error\":\"pyramid: %s\"}\n", err_name(pr.error()));
    return 1;
  }
  const FeatureMat& result = pr->aligned_features;
  std::cout.rdbuf(cout_buf);

  bool wrote = true;
  if (!out_path.empty()) wrote = write_obj(out_path, result, FF);

  if (!wrote) {
    std::fprintf(stderr, "cannot write %s\n", out_path.c_str());
    return 1;
  }
  std::printf(
      "{\"impl\":\"meshmonk (TheWebMonks/meshmonk library/)\",\"load_ms\":%.1f,"
      "\"landmark_init_ms\":%.1f,\"rigid_ms\":%.1f,\"pyramid_ms\":%.1f,\"total_ms\":%.1f,"
      "\"params\":{\"rigid_iterations\":%d,\"use_scaling\":true,\"pyramid_iterations\":%d,"
      "\"pyramid_layers\":%d,\"pyramid_flag_threshold\":0.999,\"landmark_init\":%s,"
      "\"flag_boundary\":\"%s\",\"n_flagged_float\":%d,\"n_flagged_target\":%d},"
      "\"n_float\":%ld,\"n_target\":%ld,\"landmark_vertex_idx\":[",
      load_ms, lm_init_ms, rigid_ms, pyr_ms, total_ms, rigid_iters, pyr_iters, pyr_layers,
      landmark_init ? "true" : "false", flag_mode.c_str(), n_flag_f, n_flag_t, (long)FV.rows(),
      (long)TV.rows());
  for (size_t k = 0; k < lm_idx.size(); ++k) std::printf("%s%d", k ? "," : "", lm_idx[k]);
  std::printf("],\"out\":\"%s\"}\n", out_path.c_str());
  return 0;
}
