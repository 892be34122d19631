#include "tsplinemm/batch/batch_list.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "tsplinemm/core/error.h"
#include "tsplinemm/io/text.h"

namespace tsplinemm::batch {

std::vector<std::string> batch_outputs(const std::string& stem, bool landmarks) {
  std::vector<std::string> files = {stem + ".obj", stem + "_neutral.obj", stem + ".json"};
  if (landmarks) files.push_back(stem + "_landmarks.txt");
  return files;
}

namespace {

// A scan list; with `cuts`, a line `cut` marks the next scan's cut_before.
std::vector<BatchEntry> read_list(const std::string& path, bool cuts) {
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
  bool cut = false;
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
    if (cuts && fields.size() == 1 && fields[0] == "cut") {
      cut = !entries.empty();  // (a cut before the first frame changes nothing)
      continue;
    }
    if (fields.size() > 2)
      throw Error(path + ":" + std::to_string(number) +
                  ": expected 'SCAN [LANDMARKS]' (separate paths with spaces by a tab)");
    BatchEntry e{resolve(fields[0]), fields.size() > 1 ? resolve(fields[1]) : "",
                 std::filesystem::path(fields[0]).stem().string(), cut};
    cut = false;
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

}  // namespace

std::vector<BatchEntry> read_batch_list(const std::string& path) {
  return read_list(path, false);
}

std::vector<BatchEntry> read_sequence_list(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(path, ec)) return read_list(path, true);
  std::vector<fs::path> scans;
  for (const fs::directory_entry& e : fs::directory_iterator(path, ec)) {
    std::string ext = e.path().extension().string();
    for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    if (e.is_regular_file() && (ext == ".obj" || ext == ".ply" || ext == ".stl"))
      scans.push_back(e.path());
  }
  if (ec) throw Error("cannot read the folder '" + path + "': " + ec.message());
  std::sort(scans.begin(), scans.end());
  std::vector<BatchEntry> entries;
  for (const fs::path& scan : scans) {
    const fs::path marks = scan.parent_path() / (scan.stem().string() + "_landmarks.txt");
    entries.push_back({scan.string(), fs::exists(marks, ec) ? marks.string() : std::string(),
                       scan.stem().string()});
    if (entries.size() > 1 && entries.back().stem == entries[entries.size() - 2].stem)
      throw Error("the folder '" + path + "' holds two scans named '" + scan.stem().string() +
                  "' (outputs are named after the scan)");
  }
  if (entries.empty()) throw Error("the folder '" + path + "' holds no .obj, .ply or .stl scan");
  return entries;
}

}  // namespace tsplinemm::batch
