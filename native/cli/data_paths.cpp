#include <cstdlib>
#include <filesystem>

#include "commands.h"

namespace tsplinemm::cli {

std::string default_ict_dir() {
  namespace fs = std::filesystem;
  if (const char* env = std::getenv("TSPLINEMM_ICT_DIR"); env && *env) return env;
  const fs::path relative = fs::path("shared") / "ict-facekit" / "FaceXModel";
  // The repository sits next to shared/: try the working directory and its parents.
  std::error_code ec;
  for (fs::path dir = fs::current_path(ec); !dir.empty(); dir = dir.parent_path()) {
    if (fs::exists(dir / relative / "generic_neutral_mesh.obj", ec))
      return (dir / relative).string();
    if (dir == dir.parent_path()) break;
  }
  return (fs::path("..") / relative).string();
}

}  // namespace tsplinemm::cli
