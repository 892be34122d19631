#include <cstdlib>
#include <filesystem>

#include "commands.h"

namespace tsplinemm::cli {

std::string default_ict_dir() {
  namespace fs = std::filesystem;
  if (const char* env = std::getenv("TSPLINEMM_ICT_DIR"); env && *env) return env;
  const fs::path relative = fs::path("shared") / "ict-facekit" / "FaceXModel";
  // The repository sits next to shared/: try the working directory and its parents, then the
  // executable's folder and its parents (build/tsplinemm run from elsewhere).
  std::error_code ec;
  for (const fs::path& start : {fs::current_path(ec), fs::read_symlink("/proc/self/exe", ec)}) {
    for (fs::path dir = start; !dir.empty(); dir = dir.parent_path()) {
      if (fs::exists(dir / relative / "generic_neutral_mesh.obj", ec))
        return (dir / relative).string();
      if (dir == dir.parent_path()) break;
    }
  }
  return (fs::path("..") / relative).string();
}

}  // namespace tsplinemm::cli
