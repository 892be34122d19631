#pragma once
// Each subcommand registers itself on the CLI11 app and returns its exit code through run().
#include <CLI/CLI.hpp>
#include <functional>
#include <string>
#include <utility>
#include <vector>

namespace tsplinemm::cli {

/// The action to run when a subcommand was chosen; returns the process exit code.
using Action = std::function<int()>;

/// Adds `bench` (basis build and evaluation timings as JSON).
void register_bench(CLI::App& app, Action& action);
/// Adds `bench-fit` (fit timings per stage and peak memory over scan sizes, as JSON).
void register_bench_fit(CLI::App& app, Action& action);

/// Adds `build-model` (ICT-FaceKit -> .tsmm) and `info` (a model's figures as JSON).
void register_model_commands(CLI::App& app, Action& action);

/// Adds `fit` (scan -> fitted face), `fit-batch` (a list of scans, one model set-up),
/// `bake-texture`, `transfer-keys` (the keys on any mesh, .glb) and
/// `fit-options` (every fit option and its default).
void register_fit(CLI::App& app, Action& action);

/// A file a command will write: the flag that names it and its path.
struct OutputFile {
  std::string flag, path;
  bool mesh = false;  ///< written by io::write_mesh: its extension must name a mesh format
  bool glb = false;   ///< a mesh output that may also be a .glb (the whole head)
};

/// Checks a command's output files before it does any work, so a mistake costs no fit and no
/// file: every output's folder exists, a mesh output names .obj, .ply or .stl, and no output is
/// one of the inputs (the scan, landmarks, model or list; also through links) or another output.
/// @param outputs what the command will write (empty paths are skipped).
/// @param inputs  (flag, path) of what it reads (empty paths are skipped).
/// @throws tsplinemm::Error naming the first problem.
void check_outputs(const std::vector<OutputFile>& outputs,
                   const std::vector<std::pair<std::string, std::string>>& inputs);

/// The ICT-FaceKit folder when --ict is not given: $TSPLINEMM_ICT_DIR, else
/// ../shared/ict-facekit/FaceXModel next to the working directory or the repository.
std::string default_ict_dir();

}  // namespace tsplinemm::cli
