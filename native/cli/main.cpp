// tsplinemm command line: parses flags, calls the library, prints JSON. Errors are one line on
// stderr with exit code 2.
#include <malloc.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>

#include "commands.h"
#include "tsplinemm/core/error.h"

namespace {

// A fit's per-model set-up fills ~100 MB of fresh matrices once, and on a VM whose page faults
// are slow first touches cost a good part of a one-shot call. glibc backs its heap with
// transparent huge pages (the kernel's "madvise" mode, Debian's default) when GLIBC_TUNABLES asks
// at start-up, so the command restarts itself once with that tunable; TSPLINEMM_HUGEPAGES=0 (or a
// hugetlb tunable of the caller's own) keeps the tunables as they are. Results are the same
// either way; only page sizes differ (docs/benchmarks.md: which is faster depends on the machine).
// Only the main arena's heap is advised: the threads' own arenas (the scan reader, the identity
// separation, OpenMP workers) would fault in ~70 MB of 4 KB pages, so the restart also keeps
// every thread on the main arena (glibc.malloc.arena_max=1).
// It also sets OMP_WAIT_POLICY=PASSIVE unless the caller set a policy: OpenMP's threads then
// sleep between parallel regions instead of spinning, which on a machine busy with other work
// (a batch, Blender, another fit) took the MeshMonk one-shot fit from 2.2-2.9 s to 0.8-1.1 s of
// wall time; libgomp reads the policy only at start-up, hence the restart (also with
// TSPLINEMM_HUGEPAGES=0). After the restart both are set, so it happens once.
void restart_with_settings(char** argv) {
  const char* setting = std::getenv("TSPLINEMM_HUGEPAGES");
  const char* current = std::getenv("GLIBC_TUNABLES");
  const std::string before = current ? current : "";
  const bool huge_pages = !(setting && std::string(setting) == "0") &&
                          before.find("glibc.malloc.hugetlb") == std::string::npos;
  const bool policy_given = std::getenv("OMP_WAIT_POLICY") != nullptr;
  if (!huge_pages && policy_given) return;
  // Started through the dynamic loader (`ld-linux-x86-64.so.2 tsplinemm ...`), /proc/self/exe
  // is the loader, which would take the subcommand for the program: no restart then.
  char self[4096];
  const ssize_t length = readlink("/proc/self/exe", self, sizeof(self) - 1);
  if (length <= 0) return;
  const std::string exe(self, static_cast<size_t>(length));
  const std::string name = exe.substr(exe.find_last_of('/') + 1);
  if (name.rfind("ld-", 0) == 0 || name.rfind("ld.so", 0) == 0) return;
  if (huge_pages) {
    const std::string tunables =
        before + (before.empty() ? "" : ":") + "glibc.malloc.hugetlb=1:glibc.malloc.arena_max=1";
    if (setenv("GLIBC_TUNABLES", tunables.c_str(), 1) != 0) return;
  }
  if (!policy_given) setenv("OMP_WAIT_POLICY", "PASSIVE", 1);
  execv(exe.c_str(), argv);
  // Not restarted: run on as started.
  if (!policy_given) unsetenv("OMP_WAIT_POLICY");
  if (current)
    setenv("GLIBC_TUNABLES", before.c_str(), 1);
  else
    unsetenv("GLIBC_TUNABLES");
}

}  // namespace

int main(int argc, char** argv) {
  restart_with_settings(argv);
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
  tsplinemm::cli::register_model_commands(app, action);
  tsplinemm::cli::register_fit(app, action);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help, --version
    // One line like every other error (CLI11's own are two, with exit codes above 100).
    std::string message = e.what();
    if (argc > 1 && argv[1][0] != '-') {
      // A mistyped command: CLI11 would only say that one is required.
      std::string names;
      bool known = false;
      for (const CLI::App* sub : app.get_subcommands([](CLI::App*) { return true; })) {
        known = known || sub->get_name() == argv[1];
        names += (names.empty() ? "" : ", ") + sub->get_name();
      }
      if (!known)
        message = "unknown command '" + std::string(argv[1]) + "' (commands: " + names + ")";
    }
    std::fprintf(stderr, "tsplinemm: error: %s (see --help)\n", message.c_str());
    return 2;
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
