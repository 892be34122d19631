// `tsplinemm fit`: fits a model to a scan and writes the fitted face (and its neutral part).
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "tsplinemm/error.h"
#include "tsplinemm/fit/fit_scan.h"
#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/model/model_file.h"

namespace tsplinemm::cli {
namespace {

struct FitArgs {
  std::string model, scan, landmarks, method = "tsmm-ref", out, neutral_out, report;
  std::vector<double> up{0, 1, 0}, forward{0, 0, 1};
  bool identity_only = false;
  int detail_rounds = fit::FitOptions().detail_rounds;
};

io::Mesh face_mesh(const model::Model& m, const Eigen::MatrixX3d& vertices) {
  io::Mesh mesh;
  mesh.vertices = vertices;
  mesh.polygons = m.template_faces;
  mesh.faces = io::triangulate_polygons(m.template_faces);
  return mesh;
}

int run_fit(const FitArgs& a) {
  const model::Model m = model::load_model(a.model);
  const io::Mesh scan = io::read_mesh(a.scan);
  io::Landmarks landmarks;
  if (!a.landmarks.empty()) landmarks = io::read_landmarks(a.landmarks);
  fit::FitOptions options;
  options.method = fit::fit_method_from_name(a.method);
  options.up = Eigen::Vector3d(a.up[0], a.up[1], a.up[2]);
  options.forward = Eigen::Vector3d(a.forward[0], a.forward[1], a.forward[2]);
  options.expressions = !a.identity_only;
  options.detail_rounds = a.detail_rounds;
  const fit::FitProblem problem = fit::make_fit_problem(m);
  const fit::FitResult result =
      fit::fit_scan(problem, scan, a.landmarks.empty() ? nullptr : &landmarks, options);
  // Everything is computed before anything is written, and each file is written atomically.
  io::write_obj(a.out, face_mesh(m, result.fitted));
  if (!a.neutral_out.empty()) io::write_obj(a.neutral_out, face_mesh(m, result.neutral));
  nlohmann::json report = nlohmann::json::parse(result.report_json);
  report["output"] = a.out;
  if (!a.report.empty()) io::write_file_atomically(a.report, report.dump(2) + "\n");
  std::printf("%s\n", nlohmann::json{{"output", a.out},
                                     {"mean_distance", report["mean_distance"]},
                                     {"converged", report["converged"]},
                                     {"total_ms", report["stages"]["total_ms"]}}
                          .dump()
                          .c_str());
  return 0;
}

}  // namespace

void register_fit(CLI::App& app, Action& action) {
  static FitArgs a;
  auto* cmd = app.add_subcommand("fit", "Fit the T-spline face model to a scan");
  cmd->add_option("--model", a.model, "Model file (.tsmm)")->required();
  cmd->add_option("--scan", a.scan, "Scan: OBJ, PLY (ascii/binary) or STL")->required();
  cmd->add_option("--landmarks", a.landmarks, "Landmark file: lines 'INDEX X Y Z' (iBUG-68)");
  cmd->add_option("--method", a.method, "tsmm-ref | tsmm-su | 3dmm-global | 3dmm-segments")
      ->capture_default_str();
  cmd->add_option("--out", a.out, "Fitted face (OBJ, template vertex order, scan frame)")->required();
  cmd->add_option("--neutral-out", a.neutral_out, "Identity part, expression removed (OBJ)");
  cmd->add_option("--report", a.report, "JSON report: timings, energies, pose, residuals");
  cmd->add_option("--up", a.up, "Scan up axis (x y z) for the landmark-free start")->expected(3);
  cmd->add_option("--forward", a.forward, "Scan forward axis (x y z)")->expected(3);
  cmd->add_flag("--identity-only", a.identity_only, "Fit identity only (neutral scans)");
  cmd->add_option("--detail-rounds", a.detail_rounds,
                  "Rounds of Algorithm 2 (correspondences + detail solve); 2 lowers the "
                  "surface error by ~2-3 % and takes ~30 % longer")
      ->capture_default_str()
      ->check(CLI::Range(0, 10));
  cmd->callback([&action] { action = [] { return run_fit(a); }; });
}

}  // namespace tsplinemm::cli
