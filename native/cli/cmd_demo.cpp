// `tsplinemm demo`: builds a quad-tree T-mesh over scattered parameter points of a smooth
// height field, fits its control points by least squares and writes the evaluated surface.
#include <Eigen/SparseCholesky>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>

#include "commands.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/spline/basis.h"
#include "tsplinemm/spline/tmesh.h"

namespace tsplinemm::cli {
namespace {

double height(double s, double t) {
  return 0.3 * std::exp(-8 * (s * s + t * t)) + 0.05 * std::sin(6 * s) * std::cos(4 * t);
}

int run_demo(const std::string& out_path, int grid) {
  std::mt19937 rng(3);
  std::normal_distribution<double> normal(0.0, 0.35);
  Eigen::MatrixX2d samples(6000, 2);
  for (int i = 0; i < samples.rows(); ++i)
    samples.row(i) << std::tanh(normal(rng)), std::tanh(normal(rng));
  spline::TMeshOptions options;
  options.max_points_per_cell = 12;
  const spline::TMesh tmesh = spline::build_tmesh(samples, options);
  const spline::Basis basis(tmesh);

  // Least squares B P = target with a small ridge so unconstrained control points stay put.
  const spline::SparseMatrixR b = basis.matrix(samples);
  Eigen::MatrixX3d target(samples.rows(), 3);
  for (int i = 0; i < samples.rows(); ++i)
    target.row(i) << samples(i, 0), samples(i, 1), height(samples(i, 0), samples(i, 1));
  Eigen::SparseMatrix<double> normal_matrix = Eigen::SparseMatrix<double>(b.transpose()) * b;
  for (int i = 0; i < normal_matrix.rows(); ++i) normal_matrix.coeffRef(i, i) += 1e-8;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(normal_matrix);
  if (solver.info() != Eigen::Success) throw Error("demo fit: factorisation failed");
  const Eigen::MatrixX3d control = solver.solve(Eigen::MatrixX3d(b.transpose() * target));
  const Eigen::MatrixX3d fitted = spline::evaluate(b, control);
  const double rms = std::sqrt((fitted - target).rowwise().squaredNorm().mean());

  // Evaluate on a regular grid over the domain and write it as an OBJ surface.
  const spline::Rect& d = tmesh.domain;
  Eigen::MatrixX2d uv((grid + 1) * (grid + 1), 2);
  for (int j = 0; j <= grid; ++j)
    for (int i = 0; i <= grid; ++i)
      uv.row(j * (grid + 1) + i) << d.s0 + d.width() * i / grid, d.t0 + d.height() * j / grid;
  const Eigen::MatrixX3d surface = spline::evaluate(basis.matrix(uv), control);
  std::ostringstream obj;
  obj << "# tsplinemm demo: T-spline surface with " << tmesh.control_points()
      << " control points\n";
  for (int i = 0; i < surface.rows(); ++i)
    obj << "v " << surface(i, 0) << ' ' << surface(i, 1) << ' ' << surface(i, 2) << '\n';
  for (int j = 0; j < grid; ++j)
    for (int i = 0; i < grid; ++i) {
      const int a = j * (grid + 1) + i + 1;
      obj << "f " << a << ' ' << a + 1 << ' ' << a + grid + 2 << ' ' << a + grid + 1 << '\n';
    }
  io::write_file_atomically(out_path, obj.str());

  nlohmann::json report{{"output", out_path},
                        {"control_points", tmesh.control_points()},
                        {"cells", tmesh.cells.size()},
                        {"samples", samples.rows()},
                        {"fit_rms", rms}};
  std::printf("%s\n", report.dump(2).c_str());
  return 0;
}

}  // namespace

void register_demo(CLI::App& app, Action& action) {
  auto* cmd = app.add_subcommand("demo", "Build a T-mesh, fit a height field, write the surface");
  static std::string out = "demo_surface.obj";
  static int grid = 64;
  cmd->add_option("--out", out, "OBJ file to write")->capture_default_str();
  cmd->add_option("--grid", grid, "Evaluation grid resolution")->check(CLI::Range(2, 4096));
  cmd->callback([&action] { action = [] { return run_demo(out, grid); }; });
}

}  // namespace tsplinemm::cli
