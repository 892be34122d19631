#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <map>

#include "commands.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/io/files.h"
#include "tsplinemm/io/gltf.h"
#include "tsplinemm/io/mesh_io.h"

namespace tsplinemm::cli {
namespace {

namespace fs = std::filesystem;

// What identifies a file: its device and inode when it exists (so links and hard links of one
// file agree), else its resolved absolute path (`.` and `..` folded, links in the folders
// followed).
std::string file_key(const std::string& path) {
  struct stat info;
  if (::stat(path.c_str(), &info) == 0)
    return "inode " + std::to_string(info.st_dev) + ":" + std::to_string(info.st_ino);
  std::error_code ec;
  const fs::path resolved = fs::weakly_canonical(fs::absolute(path, ec), ec);
  return "path " + (ec ? path : resolved.string());
}

}  // namespace

void check_outputs(const std::vector<OutputFile>& outputs,
                   const std::vector<std::pair<std::string, std::string>>& inputs) {
  // File key -> what it is, for the inputs and the outputs checked so far.
  std::map<std::string, std::string> seen;
  for (const auto& [flag, path] : inputs)
    if (!path.empty()) seen.emplace(file_key(path), "the " + flag + " file");
  for (size_t i = 0; i < outputs.size(); ++i) {
    const OutputFile& o = outputs[i];
    if (o.path.empty()) continue;
    const std::string named = o.flag + " '" + o.path + "'";
    std::error_code ec;
    const fs::file_status status = fs::status(o.path, ec);
    if (fs::is_directory(status)) throw Error(named + " is a folder, not a file");
    if (o.mesh && !io::mesh_format_of(o.path) && !(o.glb && io::is_glb_path(o.path)))
      throw Error(named + ": unknown mesh extension '" + fs::path(o.path).extension().string() +
                  (o.glb ? "' (use .obj, .ply, .stl or .glb)" : "' (use .obj, .ply or .stl)"));
    if (fs::exists(status) && !fs::is_regular_file(status)) {
      // A terminal or pipe (/dev/stdout) is written in place.
      if (::access(o.path.c_str(), W_OK) != 0) throw Error(named + " is not writable");
    } else {
      const fs::path folder = fs::path(o.path).parent_path();
      const fs::path dir = folder.empty() ? fs::path(".") : folder;
      if (!fs::is_directory(dir, ec))
        throw Error(named + ": the folder '" + dir.string() + "' does not exist");
      // A regular file goes to a temporary file beside it (beside what a link points to), then
      // is renamed into place.
      fs::path write_dir = fs::path(io::write_destination(o.path)).parent_path();
      if (write_dir.empty()) write_dir = ".";
      if (!fs::is_directory(write_dir, ec))
        throw Error(named + ": the folder '" + write_dir.string() + "' does not exist");
      if (::access(write_dir.c_str(), W_OK) != 0)
        throw Error(named + ": the folder '" + write_dir.string() + "' is not writable");
    }
    const std::string key = file_key(o.path);
    if (const auto it = seen.find(key); it != seen.end())
      throw Error(named + " is " + it->second +
                  (it->second.rfind("also", 0) == 0 ? ": give each output its own file"
                                                    : ": it would be overwritten"));
    seen.emplace(key, "also " + o.flag);
  }
}

}  // namespace tsplinemm::cli
