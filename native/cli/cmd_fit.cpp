// `tsplinemm fit`: fits a model to a scan and writes the fitted face (and its neutral part);
// `tsplinemm fit-batch`: the same for a list of scans with one model set-up.
#include <omp.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <future>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <thread>

#include "commands.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/fit/fit_scan.h"
#include "tsplinemm/fit/whole_head.h"
#include "tsplinemm/io/gltf.h"
#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/io/png_image.h"
#include "tsplinemm/io/text.h"
#include "tsplinemm/io/texture_files.h"
#include "tsplinemm/json/fit_json.h"
#include "tsplinemm/model/blendshape_names.h"
#include "tsplinemm/model/model_file.h"
#include "tsplinemm/texture/bake_texture.h"

namespace tsplinemm::cli {
namespace {

struct FitArgs {
  std::string model, scan, landmarks, method = "tsmm-ref", out, neutral_out, report, options,
                                      landmarks_out;
  std::string names = "arkit";  // the report's expression names (model/blendshape_names.h)
  std::vector<double> up{0, 1, 0}, forward{0, 0, 1};
  bool identity_only = false, whole_head = false;
  // The scan's colour baked onto the head's UV layout (--texture-out; bake-texture's --out).
  std::string texture_out;
  texture::BakeOptions bake;
  int detail_rounds = fit::FitOptions().detail_rounds;
  double mirror_weight = fit::FitOptions().targets.mirror_weight;
  // Given on the command line? (A flag overrides the --options file only then.)
  // How the outputs' flags are named in messages (bake-texture calls them differently).
  std::string out_flag = "--out", texture_flag = "--texture-out";
  CLI::Option *method_option = nullptr, *up_option = nullptr, *forward_option = nullptr,
              *identity_option = nullptr, *detail_rounds_option = nullptr,
              *mirror_weight_option = nullptr;
};

struct BatchArgs {
  FitArgs fit;  // model, method, axes, identity_only, detail_rounds, mirror_weight
  std::string list, out_dir;
  int jobs = 1;
  bool write_landmarks = false;  // <name>_landmarks.txt per scan
};

io::Mesh face_mesh(const model::Model& m, const Eigen::MatrixX3d& vertices) {
  io::Mesh mesh;
  mesh.vertices = vertices;
  mesh.polygons = m.template_faces;
  mesh.faces = io::triangulate_polygons(m.template_faces);
  return mesh;
}

// The whole head as OBJ/PLY/STL: the face as face_mesh writes it, the other parts after it.
io::Mesh head_mesh(const model::Model& m, const model::HeadParts& parts,
                   const Eigen::MatrixX3d& vertices) {
  io::Mesh mesh;
  mesh.vertices = vertices;
  const Eigen::Index face_faces = m.template_faces.rows(),
                     part_faces = parts.faces.rows() - parts.face_begin[1];
  mesh.polygons.resize(face_faces + part_faces, 4);
  mesh.polygons << m.template_faces, parts.faces.bottomRows(part_faces);
  mesh.faces = io::triangulate_polygons(mesh.polygons);
  return mesh;
}

// The whole head as glTF: ICT's parts and UVs, the keys as morph targets.
// The parts the texture is baked for and worn by: ICT's face, UV tile 1001 (u in 0-1; the head
// and neck has its own tile, 1002, and keeps its default material).
const std::vector<std::string> kSkinParts = {"face"};

io::PartMesh head_part_mesh(const model::Model& m, const model::HeadParts& parts,
                            const fit::HeadMesh& head, model::NameStyle names,
                            const std::string& texture_png) {
  io::PartMesh mesh;
  if (!texture_png.empty()) {
    mesh.base_colour_png = texture_png;
    mesh.textured_parts = kSkinParts;
  }
  mesh.vertices = head.vertices;
  mesh.faces = parts.faces;
  mesh.face_uvs = parts.face_uvs;
  mesh.uvs = parts.uvs;
  mesh.part_names = parts.names;
  mesh.part_face_begin = parts.face_begin;
  // The keys as the add-on names them (model/blendshape_names.h): an ARKit key of two ICT
  // halves moves both, tongueOut (no expression) is an empty target.
  for (const model::BlendShapeKey& key : model::blendshape_keys(m.expression_names, names)) {
    Eigen::MatrixX3d delta = Eigen::MatrixX3d::Zero(head.vertices.rows(), 3);
    for (int e : key.expressions) delta += head.expression_deltas[e];
    mesh.target_names.push_back(key.name);
    mesh.target_deltas.push_back(std::move(delta));
  }
  return mesh;
}

// Writes one fit output: a .glb holds the neutral whole head with its keys; OBJ/PLY/STL the face
// (and, with --whole-head, the other parts after it) of `face`'s pose.
void write_fit_mesh(const std::string& path, const model::Model& m, const fit::HeadRig* rig,
                    const fit::HeadMesh* head, const Eigen::MatrixX3d& face,
                    const Eigen::MatrixX3d* head_vertices, model::NameStyle names,
                    const std::string& texture_png) {
  if (io::is_glb_path(path))
    io::write_glb(path, head_part_mesh(m, rig->parts, *head, names, texture_png));
  else if (head_vertices)
    io::write_mesh(path, head_mesh(m, rig->parts, *head_vertices));
  else
    io::write_mesh(path, face_mesh(m, face));
}

bool is_png_path(const std::string& path) {
  std::string extension = std::filesystem::path(path).extension().string();
  for (char& c : extension) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return extension == ".png";
}

bool given(const CLI::Option* option) {
  return option && option->count() > 0;
}

// The fit's options: the --options file's (FitOptions field names, json/fit_json.h), then the
// flags given on the command line (the flags' defaults are FitOptions' own).
fit::FitOptions fit_options(const FitArgs& a) {
  fit::FitOptions options;
  nlohmann::json file = nlohmann::json::object();
  if (!a.options.empty()) {
    const std::string bytes = io::read_file_bytes(a.options);
    file = nlohmann::json::parse(std::string(io::strip_utf8_bom(bytes)), nullptr, false);
    if (file.is_discarded()) throw Error(a.options + ": not valid JSON");
    json::read_options(file, options);
  }
  if (given(a.method_option) || !file.contains("method"))
    options.method = fit::fit_method_from_name(a.method);
  if (given(a.up_option)) options.alignment.up = Eigen::Vector3d(a.up[0], a.up[1], a.up[2]);
  if (given(a.forward_option))
    options.alignment.forward = Eigen::Vector3d(a.forward[0], a.forward[1], a.forward[2]);
  if (given(a.identity_option)) options.expressions = false;
  if (given(a.detail_rounds_option)) options.detail_rounds = a.detail_rounds;
  if (given(a.mirror_weight_option)) options.targets.mirror_weight = a.mirror_weight;
  // Not told the axes: other common conventions are tried when the default finds no face.
  const nlohmann::json alignment = file.value("alignment", nlohmann::json::object());
  if (!alignment.is_object() || !alignment.contains("try_common_axes"))
    options.alignment.try_common_axes =
        !given(a.up_option) && !given(a.forward_option) &&
        !(alignment.is_object() && (alignment.contains("up") || alignment.contains("forward")));
  fit::validate(options);
  return options;
}

// A scan and its landmarks as read from their files, and the scan's texture images when a
// texture is to be baked (checked before the fit: a scan without colour costs no fit).
struct ScanInput {
  io::Mesh scan;
  std::optional<io::Landmarks> landmarks;  // none: no landmark file given
  std::vector<io::RgbImage> textures;      // per scan material (io/texture_files.h)
};

ScanInput read_scan_input(const std::string& scan_path, const std::string& landmarks_path,
                          bool bake = false) {
  ScanInput input{io::read_mesh(scan_path), std::nullopt, {}};
  if (!landmarks_path.empty()) input.landmarks = io::read_landmarks(landmarks_path);
  if (bake) {
    input.textures = io::read_textures(input.scan, scan_path);
    texture::check_scan_colours(input.scan, input.textures);
  }
  return input;
}

// The skin's faces of the head (kSkinParts) and their UV corners.
std::pair<Eigen::MatrixX4i, Eigen::MatrixX4i> skin_faces(const model::HeadParts& parts) {
  std::vector<Eigen::Index> rows;
  for (int k = 0; k < parts.parts(); ++k)
    if (std::find(kSkinParts.begin(), kSkinParts.end(), parts.names[k]) != kSkinParts.end())
      for (int f = parts.face_begin[k]; f < parts.face_begin[k + 1]; ++f) rows.push_back(f);
  Eigen::MatrixX4i faces(rows.size(), 4), uvs(rows.size(), 4);
  for (size_t r = 0; r < rows.size(); ++r) {
    faces.row(r) = parts.faces.row(rows[r]);
    uvs.row(r) = parts.face_uvs.row(rows[r]);
  }
  return {faces, uvs};
}

// Fits one scan and writes its files (out, and neutral_out / report when not empty). Everything
// is computed before anything is written, and each file is written atomically. Returns the line
// printed for it.
nlohmann::json fit_and_write(const model::Model& m, const fit::FitProblem& problem,
                             const fit::FitOptions& options, const ScanInput& input,
                             const std::string& out, const std::string& neutral_out,
                             const std::string& report_path, const std::string& landmarks_out,
                             model::NameStyle names,
                             const std::shared_future<fit::HeadRig>* head_rig = nullptr,
                             bool whole_head = false, const std::string& texture_out = "",
                             const texture::BakeOptions& bake = {}) {
  const fit::FitResult result =
      fit::fit_scan(problem, input.scan, input.landmarks ? &*input.landmarks : nullptr, options);
  const fit::HeadRig* rig = head_rig ? &head_rig->get() : nullptr;
  // The whole head (rig given): the neutral head with its keys, and the fitted pose's head.
  std::optional<fit::HeadMesh> head;
  std::optional<Eigen::MatrixX3d> fitted_head;
  if (rig) {
    head = fit::whole_head(*rig, result.neutral, result.model_to_scan);
    if (whole_head || !texture_out.empty()) {
      // The fitted expression's weights per key: β averaged over the shape units.
      const Eigen::VectorXd weights = result.expression.rows() == m.expression_modes()
                                          ? Eigen::VectorXd(result.expression.rowwise().mean())
                                          : Eigen::VectorXd::Zero(m.expression_modes());
      fitted_head = fit::pose_head(*rig, *head, result.fitted, weights);
    }
  }
  nlohmann::json report = json::to_json(result.report);
  report["expressions"] = json::expression_weights_json(result.report, m.expression_names, names);
  report["output"] = out;
  report["huge_pages"] = on_huge_pages();  // the run's memory setting (main.cpp), with its times
  // The texture, baked on the fitted pose's head (it lies on the scan), worn by the neutral's.
  std::string texture_png;
  nlohmann::json texture_line;
  if (!texture_out.empty()) {
    const auto [faces, face_uvs] = skin_faces(rig->parts);
    const texture::BakeResult baked = texture::bake_texture(
        *fitted_head, faces, face_uvs, rig->parts.uvs, input.scan, input.textures, bake);
    texture_png = io::png_bytes(texture::to_rgb8(baked.image));
    const texture::BakeReport& r = baked.report;
    texture_line = {{"output", texture_out},
                    {"size", bake.size},
                    {"sampled", double(r.sampled_texels) / std::max<int64_t>(r.region_texels, 1)},
                    {"seam_max", r.seam_max},
                    {"seam_max_sampled", r.seam_max_sampled},
                    {"max_distance", r.max_distance},
                    {"bake_ms", r.ms}};
    report["texture"] = texture_line;
    report["texture"]["region_texels"] = r.region_texels;
    report["texture"]["sampled_texels"] = r.sampled_texels;
    report["texture"]["filled_texels"] = r.filled_texels;
    report["texture"]["padded_texels"] = r.padded_texels;
    report["texture"]["seam_mean"] = r.seam_mean;
    report["texture"]["seam_edges"] = r.seam_edges;
    report["texture"]["stages_ms"] = {
        {"raster", r.raster_ms}, {"sample", r.sample_ms}, {"fill", r.fill_ms}};
  }
  // Each file is atomic; should a later one fail (disk full), the earlier ones of this scan go
  // too, so a scan leaves all of its files or none.
  std::vector<std::string> written;
  try {
    if (!texture_out.empty()) {
      io::write_file_atomically(texture_out, texture_png);
      written.push_back(texture_out);
    }
    if (!out.empty()) {
      write_fit_mesh(out, m, rig, head ? &*head : nullptr, result.fitted,
                     whole_head ? &*fitted_head : nullptr, names, texture_png);
      written.push_back(out);
    }
    if (!neutral_out.empty()) {
      write_fit_mesh(neutral_out, m, rig, head ? &*head : nullptr, result.neutral,
                     whole_head ? &head->vertices : nullptr, names, texture_png);
      written.push_back(neutral_out);
    }
    if (!landmarks_out.empty()) {
      io::write_landmarks(landmarks_out, result.report.landmarks);
      written.push_back(landmarks_out);
    }
    if (!report_path.empty()) io::write_file_atomically(report_path, report.dump(2) + "\n");
  } catch (...) {
    for (const std::string& path : written) io::remove_written(path);
    throw;
  }
  nlohmann::json line = {{"output", out},
                         {"mean_distance", report["mean_distance"]},
                         {"converged", report["converged"]},
                         {"doubtful", result.report.reliability.doubtful},
                         {"total_ms", report["stages"]["total_ms"]}};
  if (!texture_line.is_null()) line["texture"] = texture_line;
  if (result.report.reliability.doubtful) line["warnings"] = result.report.reliability.reasons;
  return line;
}

// One line on stderr for a fit that may be wrong (its outputs are written all the same).
void warn_if_doubtful(const nlohmann::json& line, const std::string& scan) {
  if (!line.value("doubtful", false)) return;
  std::string reasons;
  for (const auto& reason : line["warnings"])
    reasons += (reasons.empty() ? "" : "; ") + reason.get<std::string>();
  std::fprintf(stderr,
               "tsplinemm: warning: %s: the fit may be wrong (%s): give landmarks "
               "(--landmarks), or check the scan\n",
               scan.c_str(), reasons.c_str());
}

int run_fit(const FitArgs& a) {
  check_outputs({{a.out_flag, a.out, true, true},
                 {"--neutral-out", a.neutral_out, true, true},
                 {"--report", a.report, false},
                 {"--landmarks-out", a.landmarks_out, false},
                 {a.texture_flag, a.texture_out, false}},
                {{"--scan", a.scan}, {"--landmarks", a.landmarks}, {"--model", a.model}});
  if (!a.texture_out.empty() && !is_png_path(a.texture_out))
    throw Error(a.texture_flag + " '" + a.texture_out +
                "': the texture is written as PNG (use .png)");
  const model::Model m = model::load_model(a.model);
  const bool needs_head = a.whole_head || io::is_glb_path(a.out) ||
                          io::is_glb_path(a.neutral_out) || !a.texture_out.empty();
  // A model without head parts is refused before the fit; the head's rig is prepared while the
  // scan is fitted.
  if (needs_head && !m.head) fit::make_head_rig(m);
  std::shared_future<fit::HeadRig> rig;
  if (needs_head) rig = std::async(std::launch::async, [&m] { return fit::make_head_rig(m); });
  const fit::FitOptions options = fit_options(a);
  // The scan is read while the model's operators are built (~1 s; reading a million-point OBJ
  // takes seconds too). A reading error surfaces once they are built, as before.
  std::future<ScanInput> reading =
      std::async(std::launch::async, read_scan_input, a.scan, a.landmarks, !a.texture_out.empty());
  const fit::FitProblem problem = fit::make_fit_problem(m);
  const nlohmann::json line =
      fit_and_write(m, problem, options, reading.get(), a.out, a.neutral_out, a.report,
                    a.landmarks_out, model::name_style_from_name(a.names),
                    needs_head ? &rig : nullptr, a.whole_head, a.texture_out, a.bake);
  std::printf("%s\n", line.dump().c_str());
  warn_if_doubtful(line, a.scan);
  return 0;
}

struct BatchEntry {
  std::string scan, landmarks, stem;
};

// The files fit-batch writes for a scan named `stem`, and the summary's name.
std::vector<std::string> batch_outputs(const std::string& stem, bool landmarks) {
  std::vector<std::string> files = {stem + ".obj", stem + "_neutral.obj", stem + ".json"};
  if (landmarks) files.push_back(stem + "_landmarks.txt");
  return files;
}
constexpr const char* kBatchSummary = "batch.json";

// The list file: one scan per line, optionally followed by its landmark file (separated by a tab,
// or by spaces when the paths have none); blank lines and '#' comments are skipped; relative
// paths are relative to the list file's folder.
std::vector<BatchEntry> read_batch_list(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error("cannot read the scan list '" + path + "'");
  const std::filesystem::path base = std::filesystem::path(path).parent_path();
  auto resolve = [&](const std::string& p) {
    const std::filesystem::path q(p);
    return (q.is_absolute() || base.empty() ? q : base / q).string();
  };
  std::vector<BatchEntry> entries;
  std::map<std::string, int> outputs = {{kBatchSummary, 0}};  // file name -> line naming it
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    if (number == 1) line = std::string(io::strip_utf8_bom(line));
    if (const size_t hash = line.find('#'); hash != std::string::npos) line.erase(hash);
    std::vector<std::string> fields;
    if (line.find('\t') != std::string::npos) {
      std::stringstream ss(line);
      for (std::string f; std::getline(ss, f, '\t');) {
        f.erase(0, f.find_first_not_of(" \r"));
        f.erase(f.find_last_not_of(" \r") + 1);
        if (!f.empty()) fields.push_back(f);
      }
    } else {
      std::stringstream ss(line);
      for (std::string f; ss >> f;) fields.push_back(f);
    }
    if (fields.empty()) continue;
    if (fields.size() > 2)
      throw Error(path + ":" + std::to_string(number) +
                  ": expected 'SCAN [LANDMARKS]' (separate paths with spaces by a tab)");
    BatchEntry e{resolve(fields[0]), fields.size() > 1 ? resolve(fields[1]) : "",
                 std::filesystem::path(fields[0]).stem().string()};
    // Outputs are named after the scan: two scans of the same name (or one named like another's
    // neutral face, or like the summary) would overwrite each other.
    for (const std::string& name : batch_outputs(e.stem, true)) {
      const auto [it, inserted] = outputs.emplace(name, number);
      if (!inserted)
        throw Error(path + ":" + std::to_string(number) + ": the output '" + name + "' of scan '" +
                    fields[0] + "' is also " +
                    (it->second ? "an output of line " + std::to_string(it->second)
                                : std::string("the batch summary")) +
                    " (outputs are named after the scan)");
    }
    entries.push_back(std::move(e));
  }
  if (entries.empty()) throw Error("the scan list '" + path + "' names no scan");
  return entries;
}

// Fits every scan of the list with one model set-up, `jobs` scans at a time (each fit uses its
// share of the cores). A scan that cannot be fitted is reported and skipped (no file of it is
// written); the exit code is 2 when any failed.
int run_fit_batch(const BatchArgs& a) {
  const auto start = Clock::now();
  const std::vector<BatchEntry> entries = read_batch_list(a.list);
  const std::filesystem::path dir(a.out_dir);
  // No output may be a scan or landmark file of the list (a list in the output folder naming
  // scans there), the list or the model. Checked before the folder is made, so a refusal leaves
  // nothing; a folder that is not there yet holds no input to overwrite.
  std::vector<std::pair<std::string, std::string>> inputs = {{"--list", a.list},
                                                             {"--model", a.fit.model}};
  for (const BatchEntry& e : entries) {
    inputs.emplace_back("scan", e.scan);
    inputs.emplace_back("landmark", e.landmarks);
  }
  std::vector<OutputFile> outputs = {{"the batch summary", (dir / kBatchSummary).string()}};
  for (const BatchEntry& e : entries)
    for (const std::string& name : batch_outputs(e.stem, a.write_landmarks))
      outputs.push_back({"an output of scan '" + e.scan + "'", (dir / name).string()});
  std::error_code ec;
  if (std::filesystem::is_directory(dir, ec)) check_outputs(outputs, inputs);
  std::error_code failed_to_create;
  std::filesystem::create_directories(a.out_dir, failed_to_create);
  if (failed_to_create)
    throw Error("cannot create the output folder '" + a.out_dir +
                "': " + failed_to_create.message());
  const model::Model m = model::load_model(a.fit.model);
  const fit::FitOptions options = fit_options(a.fit);
  const fit::FitProblem problem = fit::make_fit_problem(m);
  std::vector<nlohmann::json> results(entries.size());
  std::atomic<size_t> next{0};
  std::mutex print;
  const int jobs = std::clamp(a.jobs, 1, static_cast<int>(entries.size()));
  const int threads_per_fit = std::max(1, omp_get_num_procs() / jobs);
  auto worker = [&] {
    omp_set_num_threads(threads_per_fit);
    for (size_t k; (k = next++) < entries.size();) {
      const BatchEntry& e = entries[k];
      nlohmann::json line;
      try {
        const std::vector<std::string> files = batch_outputs(e.stem, a.write_landmarks);
        line = fit_and_write(m, problem, options, read_scan_input(e.scan, e.landmarks),
                             (dir / files[0]).string(), (dir / files[1]).string(),
                             (dir / files[2]).string(),
                             a.write_landmarks ? (dir / files[3]).string() : std::string(),
                             model::name_style_from_name(a.fit.names));
        line["ok"] = true;
      } catch (const std::bad_alloc&) {
        line = {{"ok", false}, {"error", "out of memory"}};
      } catch (const std::exception& ex) {
        line = {{"ok", false}, {"error", ex.what()}};
      }
      line["scan"] = e.scan;
      const std::lock_guard<std::mutex> lock(print);
      std::printf("%s\n", line.dump().c_str());
      std::fflush(stdout);
      if (!line["ok"].get<bool>())
        std::fprintf(stderr, "tsplinemm: error: %s: %s\n", e.scan.c_str(),
                     line["error"].get<std::string>().c_str());
      warn_if_doubtful(line, e.scan);
      results[k] = std::move(line);
    }
  };
  std::vector<std::thread> pool;
  for (int j = 1; j < jobs; ++j) pool.emplace_back(worker);
  worker();
  for (std::thread& t : pool) t.join();
  const auto failed = std::count_if(results.begin(), results.end(),
                                    [](const nlohmann::json& r) { return !r["ok"].get<bool>(); });
  const auto doubtful = std::count_if(results.begin(), results.end(), [](const nlohmann::json& r) {
    return r.value("doubtful", false);
  });
  const nlohmann::json summary = {
      {"model", a.fit.model},      {"method", a.fit.method},
      {"scans", results},          {"fitted", static_cast<long>(results.size()) - failed},
      {"failed", failed},          {"doubtful", doubtful},
      {"wall_ms", ms_since(start)}};
  io::write_file_atomically((dir / kBatchSummary).string(), summary.dump(2) + "\n");
  return failed ? 2 : 0;
}

// The options `fit` and `fit-batch` share.
void add_fit_options(CLI::App* cmd, FitArgs& a) {
  cmd->add_option("--model", a.model, "Model file (.tsmm)")->required();
  a.method_option =
      cmd->add_option("--method", a.method, "tsmm-ref | tsmm-su | 3dmm-global | 3dmm-segments")
          ->capture_default_str();
  a.up_option = cmd->add_option("--up", a.up,
                                "Scan up axis (x y z) for the landmark-free start (not given: "
                                "+Y, then other common conventions if no face is found)")
                    ->expected(3);
  a.forward_option =
      cmd->add_option("--forward", a.forward, "Scan forward axis (x y z)")->expected(3);
  a.identity_option =
      cmd->add_flag("--identity-only", a.identity_only, "Fit identity only (neutral scans)");
  a.detail_rounds_option =
      cmd->add_option("--detail-rounds", a.detail_rounds,
                      "Rounds of Algorithm 2 (correspondences + detail solve); 2 lowers the "
                      "surface error by ~2-3 % and takes ~30 % longer")
          ->capture_default_str()
          ->check(CLI::Range(0, 10));
  a.mirror_weight_option =
      cmd->add_option("--mirror-weight", a.mirror_weight,
                      "Weight of the targets mirrored from the other side where the scan misses "
                      "part of the face (0: off, for strongly asymmetric faces)")
          ->capture_default_str()
          ->check(CLI::Range(0.0, 1.0));
  cmd->add_option("--names", a.names,
                  "Names of the report's expression weights: arkit (eyeBlinkLeft), ict "
                  "(eyeBlink_L) or capitalised (EyeBlinkLeft)")
      ->capture_default_str()
      ->check(CLI::IsMember({"arkit", "ict", "capitalised"}));
  cmd->add_option("--options", a.options,
                  "JSON file of fit options by name (tsplinemm fit-options prints them all with "
                  "their defaults); the flags above override it");
}

// The bake's settings (texture/bake_texture.h), on `fit` and `bake-texture`.
void add_bake_options(CLI::App* cmd, texture::BakeOptions& bake, const std::string& size_flag) {
  cmd->add_option(size_flag, bake.size, "Texture width and height in texels (16-16384)")
      ->capture_default_str()
      ->check(CLI::Range(16, 16384));
  cmd->add_option("--texture-distance", bake.max_distance,
                  "Farthest scan hit along the surface normal, in scan units (0: 0.5 % of the "
                  "head's size)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--texture-padding", bake.padding,
                  "Texels of padding around each UV island (for mip-maps)")
      ->capture_default_str()
      ->check(CLI::Range(0, 256));
}

}  // namespace

void register_fit(CLI::App& app, Action& action) {
  static FitArgs a;
  auto* cmd = app.add_subcommand("fit", "Fit the T-spline face model to a scan");
  add_fit_options(cmd, a);
  cmd->add_option("--scan", a.scan, "Scan: OBJ, PLY (ascii/binary) or STL")->required();
  cmd->add_option("--landmarks", a.landmarks, "Landmark file: lines 'INDEX X Y Z' (iBUG-68)");
  cmd->add_option("--out", a.out,
                  "Fitted face (.obj, .ply or .stl by extension; template vertex order, scan "
                  "frame), or .glb: the whole head (neutral) with UVs and the keys as morph "
                  "targets")
      ->required();
  cmd->add_option("--neutral-out", a.neutral_out,
                  "Identity part, expression removed (.obj, .ply, .stl or .glb)");
  cmd->add_flag("--whole-head", a.whole_head,
                "OBJ/PLY/STL outputs: ICT-FaceKit's other parts after the face");
  cmd->add_option("--report", a.report,
                  "JSON report: timings, energies, pose, residuals, expression weights by name, "
                  "the fitted landmarks, the reliability figures");
  cmd->add_option("--landmarks-out", a.landmarks_out,
                  "The fitted face's iBUG-68 landmarks as a landmark file (to check, correct and "
                  "fit again with --landmarks)");
  cmd->add_option("--texture-out", a.texture_out,
                  "The scan's colour (OBJ MTL texture or PLY vertex colours) baked onto the "
                  "head's skin UV layout, as PNG; a .glb output then wears it");
  add_bake_options(cmd, a.bake, "--texture-size");
  cmd->callback([&action] { action = [] { return run_fit(a); }; });

  static FitArgs t;
  t.out_flag = "--head-out";
  t.texture_flag = "--out";
  auto* bake = app.add_subcommand(
      "bake-texture",
      "Fit a scan and bake its colour (OBJ MTL texture, PNG or JPEG; PLY vertex colours) onto "
      "the head's ICT skin UV layout, as PNG");
  add_fit_options(bake, t);
  bake->add_option("--scan", t.scan,
                   "Scan with colour: an OBJ with an MTL map_Kd image, or a "
                   "PLY with vertex colours")
      ->required();
  bake->add_option("--landmarks", t.landmarks, "Landmark file: lines 'INDEX X Y Z' (iBUG-68)");
  bake->add_option("--out", t.texture_out, "The texture (.png)")->required();
  add_bake_options(bake, t.bake, "--size");
  bake->add_option("--head-out", t.out,
                   "Also the fitted head: .glb (the neutral whole head wearing the texture, with "
                   "the keys as morph targets), or .obj, .ply, .stl");
  bake->add_option("--report", t.report, "JSON report of the fit, with the bake's figures");
  bake->callback([&action] { action = [] { return run_fit(t); }; });

  static BatchArgs b;
  auto* batch = app.add_subcommand(
      "fit-batch",
      "Fit many scans with one model set-up: per scan OUT_DIR/<name>.obj, <name>_neutral.obj, "
      "<name>.json, and OUT_DIR/batch.json; a scan that fails is reported and skipped");
  add_fit_options(batch, b.fit);
  batch
      ->add_option("--list", b.list,
                   "Text file, one scan per line: 'SCAN [LANDMARKS]' (tab-separated if the "
                   "paths have spaces; '#' comments; paths relative to the list)")
      ->required();
  batch->add_option("--out-dir", b.out_dir, "Folder for the outputs (created if missing)")
      ->required();
  batch->add_option("--jobs", b.jobs, "Scans fitted at once (they share the cores)")
      ->capture_default_str()
      ->check(CLI::Range(1, 64));
  batch->add_flag("--write-landmarks", b.write_landmarks,
                  "Also write each scan's fitted landmarks, OUT_DIR/<name>_landmarks.txt");
  batch->callback([&action] { action = [] { return run_fit_batch(b); }; });

  auto* options = app.add_subcommand(
      "fit-options", "Print every fit option with its default, as the JSON --options reads");
  options->callback([&action] {
    action = [] {
      std::printf("%s\n", json::to_json(fit::FitOptions()).dump(2).c_str());
      return 0;
    };
  });
}

}  // namespace tsplinemm::cli
