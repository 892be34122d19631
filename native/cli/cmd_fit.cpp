// `tsplinemm fit`: fits a model to a scan and writes the fitted face (and its neutral part);
// `tsplinemm fit-batch`: the same for a list of scans with one model set-up.
#include <omp.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <future>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <thread>

#include "commands.h"
#include "tsplinemm/batch/batch_list.h"
#include "tsplinemm/batch/fit_files.h"
#include "tsplinemm/batch/key_transfer.h"
#include "tsplinemm/batch/resume.h"
#include "tsplinemm/batch/sequence_files.h"
#include "tsplinemm/core/concurrent_jobs.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/fit/fit_scan.h"
#include "tsplinemm/fit/fit_sequence.h"
#include "tsplinemm/fit/whole_head.h"
#include "tsplinemm/io/files.h"
#include "tsplinemm/io/gltf.h"
#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/io/mesh_io.h"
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

// `transfer-keys`: the fit's arguments (model, scan, landmarks, options) and the target's.
struct TransferArgs {
  FitArgs fit;
  std::string target;
  batch::KeyTransferOptions keys;
};

struct BatchArgs {
  FitArgs fit;  // model, method, axes, identity_only, detail_rounds, mirror_weight
  std::string list, out_dir;
  int jobs = 0;                  // 0: automatic (core/concurrent_jobs.h)
  bool write_landmarks = false;  // <name>_landmarks.txt per scan
  bool resume = false;           // scans an earlier run left complete are not fitted again
};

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
  nlohmann::json flags = nlohmann::json::object();
  if (given(a.method_option)) flags["method"] = a.method;
  if (given(a.up_option)) flags["alignment"]["up"] = a.up;
  if (given(a.forward_option)) flags["alignment"]["forward"] = a.forward;
  if (given(a.identity_option)) flags["expressions"] = false;
  if (given(a.detail_rounds_option)) flags["detail_rounds"] = a.detail_rounds;
  if (given(a.mirror_weight_option)) flags["targets"]["mirror_weight"] = a.mirror_weight;
  return json::command_line_options(
      a.options.empty() ? nlohmann::json::object() : json::read_options_file(a.options), flags);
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
                             const texture::BakeOptions& bake = {},
                             std::optional<fit::PreparedScan> prepared = std::nullopt) {
  const io::Landmarks* landmarks = input.landmarks ? &*input.landmarks : nullptr;
  const fit::FitResult result =
      prepared ? fit::fit_prepared_scan(problem, std::move(*prepared), landmarks, options)
               : fit::fit_scan(problem, input.scan, landmarks, options);
  batch::HeadOutputs head{head_rig ? &head_rig->get() : nullptr, whole_head, &input.scan,
                          &input.textures, bake};
  return batch::write_fit_files(
      m, result, {out, neutral_out, report_path, landmarks_out, "", texture_out}, names, head);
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
  // The landmark file (small) is read first, so its error costs no model load. The scan is read
  // while the model is loaded and its operators are set up (reading a million-point OBJ takes
  // seconds). A scan reading error surfaces once they are, and a model or options error comes
  // first.
  std::optional<io::Landmarks> landmarks;
  if (!a.landmarks.empty()) landmarks = io::read_landmarks(a.landmarks);
  fit::FitOptions options = fit_options(a);
  // The scan is prepared there too (fit_scan's first stage needs no model).
  std::future<std::pair<ScanInput, fit::PreparedScan>> reading =
      std::async(std::launch::async, [&a, options] {
        ScanInput input = read_scan_input(a.scan, "", !a.texture_out.empty());
        fit::PreparedScan prepared = fit::prepare_fit_scan(input.scan, options);
        return std::pair(std::move(input), std::move(prepared));
      });
  const bool needs_head = a.whole_head || io::is_glb_path(a.out) ||
                          io::is_glb_path(a.neutral_out) || !a.texture_out.empty();
  // The head block (a third of the file) is read only for the outputs that wear it; the stored
  // operators are read in place (views into the mapped file).
  model::Model m = model::load_model(a.model, {needs_head, true});
  // A model without head parts is refused before the fit.
  if (needs_head && !m.head) fit::make_head_rig(m);
  // The identity separation (the neutral face, the report's weights) only for the outputs that
  // show it: the fitted face is the same without.
  const bool needs_neutral = !a.neutral_out.empty() || !a.report.empty() || needs_head;
  if (!needs_neutral) options.separation.enabled = false;
  // The operators' set-up runs while the scan is prepared, aligned and matched (fit_scan waits
  // for it before Algorithm 1), without the data rows one fit does not need (nor the stored
  // separation's factor when there is none). The stored operators are the problem's then:
  // released, and the file with them.
  fit::FitProblemOptions one_shot;
  one_shot.keep_data_rows = false;
  one_shot.stored_separator = needs_neutral;
  const std::unique_ptr<fit::FitProblem> set_up =
      fit::start_fit_problem(m, one_shot, [&m] { m.operators.reset(); });
  const fit::FitProblem& problem = *set_up;
  // The head's rig is prepared while the scan is fitted, on one thread (the fit has the cores).
  std::shared_future<fit::HeadRig> rig;
  if (needs_head)
    rig = std::async(std::launch::async, [&problem] {
      omp_set_num_threads(1);
      return fit::make_head_rig(problem);
    });
  auto [input, prepared] = reading.get();
  input.landmarks = std::move(landmarks);
  const nlohmann::json line =
      fit_and_write(m, problem, options, input, a.out, a.neutral_out, a.report, a.landmarks_out,
                    model::name_style_from_name(a.names), needs_head ? &rig : nullptr, a.whole_head,
                    a.texture_out, a.bake, std::move(prepared));
  std::printf("%s\n", line.dump().c_str());
  warn_if_doubtful(line, a.scan);
  return 0;
}

// Fits the scan, binds the target mesh to the fitted head (in the fitted pose, the scan's) and
// writes the target with every key as a morph target (.glb). The target is read and checked
// before the fit; nothing is written unless everything succeeded.
int run_transfer_keys(const TransferArgs& t) {
  const auto start = Clock::now();
  const FitArgs& a = t.fit;
  check_outputs({{"--out", t.fit.out, false}, {"--report", a.report, false}},
                {{"--scan", a.scan},
                 {"--landmarks", a.landmarks},
                 {"--model", a.model},
                 {"--target", t.target}});
  if (!io::is_glb_path(a.out))
    throw Error("--out '" + a.out + "': the keyed mesh is written as glTF binary (use .glb)");
  const io::Mesh target = io::read_mesh(t.target);
  if (target.faces.rows() == 0)
    throw Error("target '" + t.target + "' has no faces (a mesh is needed, not a point cloud)");
  std::future<ScanInput> reading =
      std::async(std::launch::async, read_scan_input, a.scan, a.landmarks, false);
  const model::Model m = model::load_model(a.model);
  if (!m.head) fit::make_head_rig(m);  // a model without head parts: its one-line error
  std::future<fit::HeadRig> rig_future =
      std::async(std::launch::async, [&m] { return fit::make_head_rig(m); });
  const fit::FitOptions options = fit_options(a);
  const fit::FitProblem problem = fit::make_fit_problem(m);
  const ScanInput input = reading.get();
  const fit::FitResult result =
      fit::fit_scan(problem, input.scan, input.landmarks ? &*input.landmarks : nullptr, options);
  const fit::HeadRig rig = rig_future.get();
  const fit::HeadMesh head = fit::whole_head(rig, result.neutral, result.model_to_scan);
  const model::NameStyle names = model::name_style_from_name(a.names);
  const batch::KeySurface surface =
      batch::key_surface(m, rig, head, batch::fitted_head(m, rig, head, result), names, t.keys);
  const batch::TargetKeys keyed =
      batch::transfer_head_keys(surface, target, t.keys, "target '" + t.target + "'");
  const std::string stem = std::filesystem::path(t.target).stem().string();
  const std::string glb =
      io::gltf_binary(batch::target_part_mesh(target, keyed.keys, stem.empty() ? "target" : stem));
  nlohmann::json line = batch::bind_report_json(keyed.bind.report);
  line["output"] = a.out;
  line["keys"] = keyed.keys.names.size();
  line["eye_distance"] = surface.eye_distance;
  line["fit_mean_distance"] = result.report.mean_distance;
  line["doubtful"] = result.report.reliability.doubtful;
  line["total_ms"] = ms_since(start);
  io::write_file_atomically(a.out, glb);
  if (!a.report.empty()) {
    nlohmann::json report = batch::fit_report_json(m, result, a.out, names);
    report["key_transfer"] = line;
    try {
      io::write_file_atomically(a.report, report.dump(2) + "\n");
    } catch (...) {
      io::remove_written(a.out);
      throw;
    }
  }
  std::printf("%s\n", line.dump().c_str());
  if (result.report.reliability.doubtful) {
    nlohmann::json warn = {{"doubtful", true}, {"warnings", result.report.reliability.reasons}};
    warn_if_doubtful(warn, a.scan);
  }
  return 0;
}

// No output may be a scan or landmark file of the list (a list in the output folder naming
// scans there), the list or the model. Checked before the folder is made, so a refusal leaves
// nothing; a folder that is not there yet holds no input to overwrite.
void check_list_outputs(const std::string& list, const std::string& model,
                        const std::vector<batch::BatchEntry>& entries,
                        const std::filesystem::path& dir, const std::vector<OutputFile>& outputs) {
  std::vector<std::pair<std::string, std::string>> inputs = {{"--list", list}, {"--model", model}};
  for (const batch::BatchEntry& e : entries) {
    inputs.emplace_back("scan", e.scan);
    inputs.emplace_back("landmark", e.landmarks);
  }
  std::error_code ec;
  if (std::filesystem::is_directory(dir, ec)) check_outputs(outputs, inputs);
}

// The most points a scan of the list can have, from the largest file (a binary PLY point cloud,
// the densest of the formats read, takes 12 bytes a point): what an automatic --jobs budgets
// each fit's memory by, before any scan is read.
std::uint64_t most_scan_points(const std::vector<batch::BatchEntry>& entries) {
  std::uint64_t bytes = 0;
  for (const batch::BatchEntry& e : entries) {
    std::error_code ec;
    const std::uintmax_t size = std::filesystem::file_size(e.scan, ec);
    if (!ec) bytes = std::max<std::uint64_t>(bytes, size);
  }
  return bytes / 12;
}

// Fits every scan of the list with one model set-up, `jobs` scans at a time (each fit uses its
// share of the cores; 0: automatic); with --resume, not those an earlier run left complete
// (batch/resume.h). A scan that cannot be fitted is reported and skipped (no file of it is
// written); the exit code is 2 when any failed.
int run_fit_batch(const BatchArgs& a) {
  const auto start = Clock::now();
  const std::vector<batch::BatchEntry> entries = batch::read_batch_list(a.list);
  const std::filesystem::path dir(a.out_dir);
  std::vector<OutputFile> outputs = {{"the batch summary", (dir / batch::kBatchSummary).string()}};
  for (const batch::BatchEntry& e : entries)
    for (const std::string& name : batch::batch_outputs(e.stem, a.write_landmarks))
      outputs.push_back({"an output of scan '" + e.scan + "'", (dir / name).string()});
  check_list_outputs(a.list, a.fit.model, entries, dir, outputs);
  io::make_folder(a.out_dir);
  const fit::FitOptions options = fit_options(a.fit);
  const model::NameStyle names = model::name_style_from_name(a.fit.names);
  const std::string run_key = batch::batch_run_key(a.fit.model, options, names);
  std::vector<nlohmann::json> results(entries.size());
  std::mutex print;
  auto report = [&](size_t k, nlohmann::json line) {
    const batch::BatchEntry& e = entries[k];
    line["scan"] = e.scan;
    const std::lock_guard<std::mutex> lock(print);
    std::printf("%s\n", line.dump().c_str());
    std::fflush(stdout);
    if (!line["ok"].get<bool>())
      std::fprintf(stderr, "tsplinemm: error: %s: %s\n", e.scan.c_str(),
                   line["error"].get<std::string>().c_str());
    warn_if_doubtful(line, e.scan);
    results[k] = std::move(line);
  };
  // Resumed scans first (their lines from their reports), then the rest are fitted; the model
  // is loaded and set up only when something is left to fit.
  std::vector<size_t> pending;
  for (size_t k = 0; k < entries.size(); ++k) {
    std::optional<nlohmann::json> resumed;
    if (a.resume) resumed = batch::resumed_line(entries[k], dir, a.write_landmarks, run_key);
    if (resumed)
      report(k, std::move(*resumed));
    else
      pending.push_back(k);
  }
  if (!pending.empty()) {
    const model::Model m = model::load_model(a.fit.model);
    const fit::FitProblem problem = fit::make_fit_problem(m);
    std::vector<batch::BatchEntry> to_fit;
    for (size_t k : pending) to_fit.push_back(entries[k]);
    const int cores = fit_cores();
    const int jobs = concurrent_jobs(a.jobs, static_cast<int>(pending.size()),
                                     fit_memory_bytes(most_scan_points(to_fit)), cores);
    const int threads_per_fit = std::max(1, cores / jobs);
    std::atomic<size_t> next{0};
    auto worker = [&] {
      omp_set_num_threads(threads_per_fit);
      for (size_t p; (p = next++) < pending.size();) {
        const batch::BatchEntry& e = entries[pending[p]];
        nlohmann::json line;
        try {
          const std::vector<std::string> files = batch::batch_outputs(e.stem, a.write_landmarks);
          batch::FitFiles out;
          out.out = (dir / files[0]).string();
          out.neutral_out = (dir / files[1]).string();
          out.report = (dir / files[2]).string();
          if (a.write_landmarks) out.landmarks_out = (dir / files[3]).string();
          out.run_key = run_key;
          line = batch::fit_scan_files(problem, e.scan, e.landmarks, options, out, names);
          line["ok"] = true;
        } catch (const std::bad_alloc&) {
          line = {{"ok", false}, {"error", "out of memory"}};
        } catch (const std::exception& ex) {
          line = {{"ok", false}, {"error", ex.what()}};
        }
        report(pending[p], std::move(line));
      }
    };
    std::vector<std::thread> pool;
    for (int j = 1; j < jobs; ++j) pool.emplace_back(worker);
    worker();
    for (std::thread& t : pool) t.join();
  }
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
  io::write_file_atomically((dir / batch::kBatchSummary).string(), summary.dump(2) + "\n");
  return failed ? 2 : 0;
}

struct SequenceArgs {
  FitArgs fit;  // model, method, axes, detail_rounds, mirror_weight, names, options
  std::string list, out_dir, neutral = "neutral.obj";
  fit::SequenceOptions sequence;
  double fps = 30;
  int jobs = 0;  // 0: automatic (core/concurrent_jobs.h)
  bool frames_out = false;
};

// Fits the frames of one person alone (`jobs` at a time), joins them into one identity with the
// weights smoothed in time, and writes the neutral, the weights (CSV, JSON) and optionally each
// frame's face. A frame that cannot be fitted fails the sequence (exit 2, no file written).
int run_fit_sequence(const SequenceArgs& a) {
  const auto start = Clock::now();
  const std::vector<batch::BatchEntry> entries = batch::read_sequence_list(a.list);
  batch::SequenceFiles files{a.out_dir, a.neutral, a.frames_out, a.fps};
  if (std::filesystem::path(a.neutral).has_parent_path())
    throw Error("--neutral '" + a.neutral + "' is a file name in --out-dir, not a path");
  const std::vector<std::string> names = batch::sequence_outputs(entries, files);
  const std::filesystem::path dir(a.out_dir);
  std::vector<OutputFile> outputs;
  for (size_t k = 0; k < names.size(); ++k)
    outputs.push_back(
        {k == 0 ? "--neutral" : "an output", (dir / names[k]).string(), k == 0 || k > 2, k == 0});
  check_list_outputs(a.list, a.fit.model, entries, dir, outputs);
  const bool glb = io::is_glb_path(a.neutral);
  const model::Model m = model::load_model(a.fit.model);
  if (glb && !m.head) fit::make_head_rig(m);  // (refuses a model without head parts)
  const fit::FitOptions options = fit_options(a.fit);
  std::vector<io::Mesh> scans;
  std::vector<io::Landmarks> marks(entries.size());
  std::vector<const io::Landmarks*> landmarks;
  std::vector<std::string> scan_names;
  for (size_t k = 0; k < entries.size(); ++k) {
    const ScanInput input = read_scan_input(entries[k].scan, entries[k].landmarks);
    scans.push_back(input.scan);
    if (input.landmarks) marks[k] = *input.landmarks;
    landmarks.push_back(input.landmarks ? &marks[k] : nullptr);
    scan_names.push_back(entries[k].scan);
  }
  const fit::FitProblem problem = fit::make_fit_problem(m);
  const auto fit_start = Clock::now();
  const std::vector<fit::FitResult> frames =
      fit::fit_frames(problem, scans, landmarks, options, a.jobs, scan_names);
  const double frames_ms = ms_since(fit_start);
  nlohmann::json line = batch::join_sequence_files(problem, options, entries, frames, a.sequence,
                                                   files, model::name_style_from_name(a.fit.names));
  line["frames_ms"] = frames_ms;
  line["per_frame_ms"] = frames_ms / frames.size();
  line["wall_ms"] = ms_since(start);
  std::printf("%s\n", line.dump().c_str());
  for (size_t k = 0; k < frames.size(); ++k)
    if (frames[k].report.reliability.doubtful)
      std::fprintf(stderr, "tsplinemm: warning: %s: the frame's fit may be wrong\n",
                   entries[k].scan.c_str());
  return 0;
}

// The options `fit` and `fit-batch` share.
void add_fit_options(CLI::App* cmd, FitArgs& a) {
  cmd->add_option("--model", a.model, "Model file (.tsmm)")->required();
  a.method_option =
      cmd->add_option("--method", a.method, "tsmm-ref | tsmm-su | 3dmm-global | 3dmm-segments")
          ->capture_default_str();
  a.up_option =
      cmd->add_option("--up", a.up,
                      "Scan up axis (x y z) for the landmark-free start (not given: "
                      "+Y, then other common conventions if it finds no face or a doubtful fit)")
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
void add_bake_options(CLI::App* cmd, texture::BakeOptions& bake, const std::string& size_flag,
                      const std::string& mirror_flag) {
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
  cmd->add_flag(mirror_flag + ",!--no-" + mirror_flag.substr(2), bake.mirror,
                "Texels the scan misses take its colour at their mirror point on the other side "
                "of the face where it was seen (default on)");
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
  add_bake_options(cmd, a.bake, "--texture-size", "--texture-mirror");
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
  add_bake_options(bake, t.bake, "--size", "--mirror");
  bake->add_option("--head-out", t.out,
                   "Also the fitted head: .glb (the neutral whole head wearing the texture, with "
                   "the keys as morph targets), or .obj, .ply, .stl");
  bake->add_option("--report", t.report, "JSON report of the fit, with the bake's figures");
  bake->callback([&action] { action = [] { return run_fit(t); }; });

  static TransferArgs k;
  auto* keys = app.add_subcommand(
      "transfer-keys",
      "Fit a scan and write its keys (52 ARKit shapes) on any mesh placed over it (the scan "
      "itself, a sculpt, a character head): the mesh as .glb with the keys as morph targets, "
      "its vertices and UVs as they were");
  add_fit_options(keys, k.fit);
  keys->add_option("--scan", k.fit.scan, "Scan: OBJ, PLY (ascii/binary) or STL")->required();
  keys->add_option("--landmarks", k.fit.landmarks, "Landmark file: lines 'INDEX X Y Z' (iBUG-68)");
  keys->add_option("--target", k.target,
                   "The mesh to key (.obj, .ply, .stl), over the scan in its frame and units")
      ->required();
  keys->add_option("--out", k.fit.out, "The keyed mesh (.glb)")->required();
  keys->add_option("--report", k.fit.report, "JSON report of the fit, with the binding's figures");
  keys->add_option("--full-distance", k.keys.full_distance,
                   "Full motion up to this distance from the fitted head, in eye distances")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  keys->add_option("--zero-distance", k.keys.zero_distance,
                   "No motion from this distance from the head on (hair, shoulders), in eye "
                   "distances; a smooth fade between")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  keys->callback([&action] { action = [] { return run_transfer_keys(k); }; });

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
  batch
      ->add_option("--jobs", b.jobs,
                   "Scans fitted at once, sharing the cores (0: one per core, as many as half "
                   "the free memory holds)")
      ->capture_default_str()
      ->check(CLI::Range(0, 64));
  batch->add_flag("--write-landmarks", b.write_landmarks,
                  "Also write each scan's fitted landmarks, OUT_DIR/<name>_landmarks.txt");
  batch->add_flag("--resume", b.resume,
                  "Leave the scans an earlier run with this model and these options left complete "
                  "in OUT_DIR (their report there, newer than the scan), and fit the rest");
  batch->callback([&action] { action = [] { return run_fit_batch(b); }; });

  static SequenceArgs q;
  auto* seq = app.add_subcommand(
      "fit-sequence",
      "Fit the frames of one person with one identity: OUT_DIR/neutral.obj, weights.csv (Live "
      "Link Face), weights.json, and with --frames-out <name>.obj per frame");
  add_fit_options(seq, q.fit);
  seq->add_option("--list", q.list,
                  "Frames in time order: a scan list as fit-batch's ('SCAN [LANDMARKS]' per "
                  "line; a line 'cut' starts a new shot), or a folder of scans (by name, "
                  "<name>_landmarks.txt beside each)")
      ->required();
  seq->add_option("--out-dir", q.out_dir, "Folder for the outputs (created if missing)")
      ->required();
  seq->add_option("--smooth", q.sequence.smoothness,
                  "Weight on the frame-to-frame change of the expression weights (0: none)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  seq->add_option("--neutral", q.neutral,
                  "The neutral face's file name in OUT_DIR (.obj, .ply, .stl; .glb: the whole "
                  "head with the keys)")
      ->capture_default_str();
  seq->add_option("--fps", q.fps, "The frames' rate, for the CSV's timecodes")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  seq->add_option("--jobs", q.jobs,
                  "Frames fitted at once, sharing the cores (0: one per core, as many as half "
                  "the free memory holds)")
      ->capture_default_str()
      ->check(CLI::Range(0, 64));
  seq->add_flag("--frames-out", q.frames_out, "Also write each frame's fitted face, <name>.obj");
  seq->callback([&action] { action = [] { return run_fit_sequence(q); }; });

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
