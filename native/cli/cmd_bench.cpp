// `tsplinemm bench`: timings of the spline core (basis build, evaluation) as one JSON object.
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <random>

#include "commands.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/spline/basis.h"
#include "tsplinemm/spline/tmesh.h"

namespace tsplinemm::cli {
namespace {

// Best of `repeats` runs: the least disturbed measurement on a shared machine.
template <class F>
double best_ms(int repeats, F&& f) {
  double best = 1e300;
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = Clock::now();
    f();
    best = std::min(best, ms_since(t0));
  }
  return best;
}

// Parameter points crowding like a face's LSCM image: dense blobs (eyes, nose, mouth) over a
// sparser background, so the quad-tree is adaptive with many T-junctions.
Eigen::MatrixX2d face_like_points(int count, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  const double centres[4][3] = {{-0.4, 0.3, 0.08}, {0.4, 0.3, 0.08}, {0, 0, 0.1}, {0, -0.45, 0.12}};
  Eigen::MatrixX2d p(count, 2);
  for (int i = 0; i < count; ++i) {
    if (i % 2 == 0) {
      p.row(i) << uniform(rng), uniform(rng);
    } else {
      const auto& c = centres[(i / 2) % 4];
      p.row(i) << c[0] + c[2] * normal(rng), c[1] + c[2] * normal(rng);
    }
    p.row(i) = p.row(i).cwiseMax(-1.0).cwiseMin(1.0);
  }
  return p;
}

int run_bench(bool json_only, int target_controls) {
  const Eigen::MatrixX2d template_points = face_like_points(9409, 7);
  // Smallest K whose T-mesh has at most the target number of control points.
  spline::TMesh tmesh;
  int k = 1;
  for (; k < 4096; k = k + std::max(1, k / 8)) {
    spline::TMeshOptions options;
    options.max_points_per_cell = k;
    tmesh = spline::build_tmesh(template_points, options);
    if (tmesh.control_points() <= target_controls) break;
  }
  spline::TMeshOptions options;
  options.max_points_per_cell = k;
  const double tmesh_ms =
      best_ms(3, [&] { tmesh = spline::build_tmesh(template_points, options); });
  const spline::Basis basis(tmesh);

  std::mt19937 rng(11);
  const spline::Rect& d = tmesh.domain;
  std::uniform_real_distribution<double> us(d.s0, d.s1), ut(d.t0, d.t1);
  Eigen::MatrixX2d params(100000, 2);
  for (int i = 0; i < params.rows(); ++i) params.row(i) << us(rng), ut(rng);
  Eigen::MatrixX3d control = Eigen::MatrixX3d::Random(tmesh.control_points(), 3);

  // Cold: a fresh matrix each time (pays for first-touch page faults of ~20 MB, which dominate
  // on a VM); warm: rebuilt into the same storage, as a fitting loop or live editing does.
  spline::SparseMatrixR b;
  const double cold_ms = best_ms(3, [&] { b = basis.matrix(params); });
  std::vector<spline::SparseMatrixR> reuse;
  const double build_ms =
      best_ms(5, [&] { basis.matrices_into(params, {spline::BasisQuantity::value}, reuse); });
  std::vector<spline::SparseMatrixR> all;
  const double build_derivs_ms = best_ms(3, [&] {
    basis.matrices_into(params, {spline::BasisQuantity::value, spline::BasisQuantity::laplacian},
                        all);
  });
  Eigen::MatrixX3d surface;
  const double eval_ms = best_ms(20, [&] { surface = spline::evaluate(b, control); });

  nlohmann::json out;
  out["control_points"] = tmesh.control_points();
  out["cells"] = tmesh.cells.size();
  out["max_points_per_cell"] = k;
  out["points"] = params.rows();
  out["nonzeros_per_row"] = static_cast<double>(b.nonZeros()) / params.rows();
  out["threads"] = omp_get_max_threads();
  out["tmesh_build_ms"] = tmesh_ms;
  out["basis_build_100k_ms"] = build_ms;
  out["basis_build_100k_cold_ms"] = cold_ms;
  out["basis_value_and_laplacian_100k_ms"] = build_derivs_ms;
  out["eval_100k_ms"] = eval_ms;
  std::printf("%s\n", out.dump(json_only ? -1 : 2).c_str());
  return 0;
}

}  // namespace

void register_bench(CLI::App& app, Action& action) {
  auto* cmd = app.add_subcommand("bench", "Time the native core and print JSON");
  static bool json = false;
  static int controls = 2000;
  cmd->add_flag("--json", json, "Print one compact JSON object (the output is JSON either way)");
  cmd->add_option("--control-points", controls, "Target T-mesh size for the basis benchmark")
      ->check(CLI::Range(16, 1000000));
  cmd->callback([&action] { action = [] { return run_bench(json, controls); }; });
}

}  // namespace tsplinemm::cli
