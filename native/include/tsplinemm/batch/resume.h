#pragma once
// Resuming a batch: a scan whose files an earlier run of the same batch (the same model file,
// fit options and names) left complete in the output folder is not fitted again. Each batch
// report carries its run's key; a scan's report is written after its other files, so a report
// that is there with this run's key, no older than the scan and its landmarks, stands for a
// complete, current fit.
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "tsplinemm/batch/batch_list.h"
#include "tsplinemm/fit/fit_options.h"
#include "tsplinemm/model/blendshape_names.h"

namespace tsplinemm::batch {

/// What makes a batch's fits the same: the model file's checksum (its last 8 bytes), the fit
/// options (their JSON) and the report's name style, as 16 hex digits of XXH64.
/// @throws tsplinemm::Error when the model file cannot be read
std::string batch_run_key(const std::string& model_path, const fit::FitOptions& options,
                          model::NameStyle names);

/// The line fit-batch printed for `entry` when a run with `run_key` left its files in `dir`:
/// every file of batch_outputs(entry.stem, write_landmarks) there, its report readable with this
/// "run_key" and no older than the scan and its landmark file. The line is rebuilt from the
/// report (write_fit_files' line) with "resumed": true; nothing when the scan must be fitted.
std::optional<nlohmann::json> resumed_line(const BatchEntry& entry,
                                           const std::filesystem::path& dir, bool write_landmarks,
                                           const std::string& run_key);

}  // namespace tsplinemm::batch
