#pragma once
// Each subcommand registers itself on the CLI11 app and returns its exit code through run().
#include <CLI/CLI.hpp>
#include <functional>
#include <string>

namespace tsplinemm::cli {

/// The action to run when a subcommand was chosen; returns the process exit code.
using Action = std::function<int()>;

/// Adds `bench` (basis build and evaluation timings as JSON).
void register_bench(CLI::App& app, Action& action);
/// Adds `bench-fit` (fit timings per stage and peak memory over scan sizes, as JSON).
void register_bench_fit(CLI::App& app, Action& action);
/// Adds `demo` (builds a T-mesh and writes an evaluated surface).
void register_demo(CLI::App& app, Action& action);

/// Adds `build-model` (ICT-FaceKit -> .tsmm) and `info` (a model's figures as JSON).
void register_model_commands(CLI::App& app, Action& action);

/// Adds `fit` (scan -> fitted face) and `fit-batch` (a list of scans, one model set-up).
void register_fit(CLI::App& app, Action& action);

/// Whether this process asked glibc for transparent huge pages (main.cpp restarts the command
/// with GLIBC_TUNABLES=glibc.malloc.hugetlb=1 unless TSPLINEMM_HUGEPAGES=0).
bool on_huge_pages();

/// The ICT-FaceKit folder when --ict is not given: $TSPLINEMM_ICT_DIR, else
/// ../shared/ict-facekit/FaceXModel next to the working directory or the repository.
std::string default_ict_dir();

}  // namespace tsplinemm::cli
