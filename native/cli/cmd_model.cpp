// `tsplinemm build-model` and `tsplinemm info`.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>

#include "commands.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/make_head_parts.h"
#include "tsplinemm/model/build_model.h"
#include "tsplinemm/model/facekit.h"
#include "tsplinemm/model/model_file.h"
#include "tsplinemm/model/model_pictures.h"

namespace tsplinemm::cli {
namespace {

struct BuildArgs {
  std::string ict, out, su_map, error_map;
  std::string expressions = "all", region = "full", parameterisation = "area-aware";
  int identity_modes = -1, max_points_per_cell = 0, target_control_points = 3300;
};

std::vector<std::string> split_names(const std::string& list) {
  std::vector<std::string> names;
  std::stringstream ss(list);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) names.push_back(item);
  return names;
}

nlohmann::json model_info(const model::Model& m) {
  nlohmann::json units;
  for (int j = 0; j < model::kShapeUnitCount; ++j)
    units[model::shape_unit_names()[j]] = (m.shape_unit.array() == j).count();
  const nlohmann::json meta =
      nlohmann::json::parse(m.metadata_json.empty() ? "{}" : m.metadata_json);
  nlohmann::json info{
      {"control_points", m.control_points()},
      {"cells", m.tmesh.cells.size()},
      {"shape_units", units},
      {"identity_modes", m.identity_modes()},
      {"expressions", m.expression_names},
      {"template_vertices", m.template_vertices()},
      {"template_faces", m.template_faces.rows()},
      {"head_parts", m.head ? nlohmann::json(m.head->names) : nlohmann::json()},
      // The key of the stored fit operators, and whether this build reads them.
      {"fit_operators", m.operators
                            ? nlohmann::json{{"key", m.operators->key},
                                             {"read", m.operators->key == fit::operators_key(m)}}
                            : nlohmann::json()},
      {"mean_reconstruction_error_pct",
       meta.value("mean_reconstruction_error_pct", nlohmann::json())},
      {"metadata", meta}};
  return info;
}

int run_build(const BuildArgs& a) {
  const auto t0 = Clock::now();
  check_outputs({{"--out", a.out}}, {});
  // A model without identity modes has nothing for Algorithm 1 to fit.
  if (a.identity_modes == 0) throw Error("--identity-modes must be at least 1 (got 0)");
  model::FaceKitOptions read;
  read.identity_mode_count = a.identity_modes;
  model::BuildOptions build;
  if (a.expressions != "all") {
    std::vector<std::string> names = split_names(a.expressions);
    build.model_expressions = names;
    // jawOpen is read for the mouth-open parameterisation even when the model leaves it out.
    if (std::find(names.begin(), names.end(), build.parameterisation_expression) == names.end())
      names.push_back(build.parameterisation_expression);
    read.expressions = names;
  }
  if (a.region != "full" && a.region != "narrow")
    throw Error("--region must be full or narrow (got '" + a.region + "')");
  build.region = a.region == "narrow" ? model::FaceRegion::narrow : model::FaceRegion::full;
  if (a.parameterisation != "area-aware" && a.parameterisation != "lscm")
    throw Error("--parameterisation must be area-aware or lscm (got '" + a.parameterisation + "')");
  build.parameterisation = a.parameterisation == "lscm" ? model::Parameterisation::lscm
                                                        : model::Parameterisation::area_aware;
  build.max_points_per_cell = a.max_points_per_cell;
  build.target_control_points = a.target_control_points;
  const std::string ict = a.ict.empty() ? default_ict_dir() : a.ict;
  const model::FaceKit facekit = model::read_facekit(ict, read);
  const double read_s = seconds_since(t0);
  model::BuildReport report;
  model::Model m = model::build_model(facekit, build, &report);
  // The whole head's other parts ride along with models of the full face region.
  if (build.region == model::FaceRegion::full) m.head = fit::make_head_parts(facekit, m);
  // The fit's costliest per-model operators ride along, so a one-shot fit skips computing them.
  fit::store_operators(m, fit::make_fit_problem(m));
  model::save_model(m, a.out);
  const std::string su_map =
      a.su_map.empty()
          ? (std::filesystem::path(a.out).replace_extension("").string() + "_shape_units.png")
          : a.su_map;
  model::write_shape_unit_map(m, su_map);
  if (!a.error_map.empty())
    model::write_template_heat_map(m, report.vertex_error_pct, 1.0, a.error_map);
  nlohmann::json out = model_info(m);
  // The build's figures (errors, K, where errors sit) are in the metadata: surface them.
  for (const auto& [key, value] : out["metadata"].items())
    if (key.find("reconstruction") != std::string::npos || key == "worst_region" ||
        key == "max_points_per_cell")
      out[key] = value;
  out.erase("metadata");
  out["model"] = a.out;
  out["shape_unit_map"] = su_map;
  out["file_bytes"] = std::filesystem::file_size(a.out);
  out["seconds_read"] = read_s;
  out["seconds_total"] = seconds_since(t0);
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}

}  // namespace

void register_model_commands(CLI::App& app, Action& action) {
  static BuildArgs a;
  auto* build =
      app.add_subcommand("build-model", "Build a T-spline morphable model from ICT-FaceKit");
  build->add_option("--ict", a.ict,
                    "ICT-FaceKit FaceXModel folder (default: $TSPLINEMM_ICT_DIR or "
                    "../shared/ict-facekit/FaceXModel)");
  build->add_option("--out", a.out, "Model file to write (.tsmm)")->required();
  build->add_option("--identity-modes", a.identity_modes, "Number of identity modes (default: all)")
      ->check(CLI::Range(0, 100000));
  build->add_option("--expressions", a.expressions, "all, or a comma-separated list of ARKit names")
      ->capture_default_str();
  build
      ->add_option("--region", a.region, "Face region: full (vertices 0..9408) or narrow (0..6705)")
      ->capture_default_str();
  build
      ->add_option("--max-points-per-cell", a.max_points_per_cell,
                   "Quad-tree threshold K (default: chosen for --control-points)")
      ->check(CLI::Range(1, 100000));
  build
      ->add_option("--control-points", a.target_control_points,
                   "Control-point budget used to choose K")
      ->capture_default_str()
      ->check(CLI::Range(16, 1000000));
  build
      ->add_option("--parameterisation", a.parameterisation,
                   "area-aware (flip-free, holes capped) or lscm (the paper's conformal map)")
      ->capture_default_str();
  build->add_option("--su-map", a.su_map, "PNG of the shape-unit map (default: next to --out)");
  build->add_option(
      "--error-map", a.error_map,
      "PNG heat map of the mean-face reconstruction error (red = 1 % of the eye distance)");
  build->callback([&action] { action = [] { return run_build(a); }; });

  static std::string model_path;
  auto* info = app.add_subcommand("info", "Print a model's figures as JSON");
  info->add_option("model", model_path, "Model file (.tsmm)")->required();
  info->callback([&action] {
    action = [] {
      std::printf("%s\n", model_info(model::load_model(model_path)).dump(2).c_str());
      return 0;
    };
  });
}

}  // namespace tsplinemm::cli
