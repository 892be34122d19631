#include "tsplinemm/batch/resume.h"

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>

#define XXH_INLINE_ALL
#include <xxhash.h>

#include "tsplinemm/batch/fit_files.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/json/fit_json.h"

namespace tsplinemm::batch {
namespace {

// The last 8 bytes of a model file: its checksum of everything before them (model_file.h), so
// a rebuilt model at the same path is another model. (A file too short to be a model keys as
// it is; loading it says what is wrong.)
std::string model_checksum_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) throw Error("cannot read '" + path + "': " + std::strerror(errno));
  const std::streamoff size = in.tellg();
  const std::streamoff tail = std::min<std::streamoff>(size, 8);
  std::string bytes(static_cast<size_t>(std::max<std::streamoff>(tail, 0)), '\0');
  in.seekg(size - tail);
  in.read(bytes.data(), tail);
  return bytes;
}

// A file older than the report's: the fit is of it as it is now.
bool not_newer_than(const std::filesystem::path& input, std::filesystem::file_time_type report) {
  std::error_code ec;
  const auto written = std::filesystem::last_write_time(input, ec);
  return !ec && written <= report;
}

}  // namespace

std::string batch_run_key(const std::string& model_path, const fit::FitOptions& options,
                          model::NameStyle names) {
  const std::string bytes = model_checksum_bytes(model_path) + json::to_json(options).dump() +
                            model::name_style_name(names);
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx",
                static_cast<unsigned long long>(XXH64(bytes.data(), bytes.size(), 0)));
  return hex;
}

std::optional<nlohmann::json> resumed_line(const BatchEntry& entry,
                                           const std::filesystem::path& dir, bool write_landmarks,
                                           const std::string& run_key) {
  const std::vector<std::string> files = batch_outputs(entry.stem, write_landmarks);
  std::error_code ec;
  for (const std::string& name : files)
    if (!std::filesystem::is_regular_file(dir / name, ec)) return std::nullopt;
  const std::filesystem::path report_path = dir / files[2];
  const auto written = std::filesystem::last_write_time(report_path, ec);
  if (ec || !not_newer_than(entry.scan, written) ||
      (!entry.landmarks.empty() && !not_newer_than(entry.landmarks, written)))
    return std::nullopt;
  std::ifstream in(report_path);
  const nlohmann::json report = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
  if (!report.is_object()) return std::nullopt;
  try {
    if (report.value("run_key", std::string()) != run_key) return std::nullopt;
    nlohmann::json line = report_line(report);
    line["ok"] = true;
    line["resumed"] = true;
    return line;
  } catch (const nlohmann::json::exception&) {  // a report of another shape (edited): fit again
    return std::nullopt;
  }
}

}  // namespace tsplinemm::batch
