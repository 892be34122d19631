// tsplinemm command line: parses flags, calls the library, prints JSON. Errors are one line on
// stderr with exit code 2.
#include <malloc.h>

#include <cstdio>
#include <exception>

#include "commands.h"
#include "tsplinemm/error.h"

int main(int argc, char** argv) {
  // Keep freed blocks up to 32 MB in the heap instead of returning them to the kernel, so the
  // fitting's per-round matrices reuse pages rather than fault in fresh ones each round.
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, 256 << 20);
  CLI::App app{"tsplinemm: T-spline face morphable model (Peng et al., CVPR 2017)"};
  app.set_version_flag("--version", std::string(TSPLINEMM_VERSION));
  app.require_subcommand(1);
  tsplinemm::cli::Action action;
  tsplinemm::cli::register_bench(app, action);
  tsplinemm::cli::register_bench_fit(app, action);
  tsplinemm::cli::register_demo(app, action);
  tsplinemm::cli::register_model_commands(app, action);
  tsplinemm::cli::register_fit(app, action);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    return action ? action() : 0;
  } catch (const tsplinemm::Error& e) {
    std::fprintf(stderr, "tsplinemm: error: %s\n", e.what());
    return 2;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "tsplinemm: error: out of memory\n");
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "tsplinemm: internal error: %s\n", e.what());
    return 3;
  }
}
