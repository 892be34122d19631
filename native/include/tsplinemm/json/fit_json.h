#pragma once
// JSON forms of a fit's typed results and options, for the CLI's files and the bindings' dicts.
#include <nlohmann/json.hpp>

#include "tsplinemm/fit/fit_options.h"
#include "tsplinemm/fit/fit_report.h"
#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/model/blendshape_names.h"
#include "tsplinemm/registration/similarity.h"

namespace tsplinemm::json {

/// [{"index": iBUG number, "position": [x, y, z]}, ...].
nlohmann::json to_json(const io::Landmarks& landmarks);

/// {"scale", "rotation" (3 rows), "translation"}.
nlohmann::json to_json(const registration::Similarity& similarity);

/// The report as an object: {"method", "scan", "icp", "stages", "rounds", ...}; optional parts
/// (landmark_rms, auto_alignment, jaw_start_ms) only when the fit has them.
nlohmann::json to_json(const fit::FitReport& report);

/// The report's expression weights by shape-key name in a naming style ({"jawOpen": 0.41,
/// ...}; model/blendshape_names.h): a key of one expression takes its weight, browInnerUp and
/// cheekPuff the mean of their halves; tongueOut, which no expression makes, is left out. An
/// empty object for an identity-only fit.
nlohmann::json expression_weights_json(const fit::FitReport& report,
                                       const std::vector<std::string>& expression_names,
                                       model::NameStyle style);

/// The same of one weight per model expression (a sequence's frame, say).
nlohmann::json expression_weights_json(const std::vector<double>& weights,
                                       const std::vector<std::string>& expression_names,
                                       model::NameStyle style);

/// Every option of the tree by name ({"details": {"contour": 1.0, ...}, ...}).
nlohmann::json to_json(const fit::FitOptions& options);

/// Sets the options named in `object` (any subset of to_json's tree); throws Error naming the
/// field for unknown names and values of the wrong type. Does not validate ranges (validate()).
void read_options(const nlohmann::json& object, fit::FitOptions& options);

/// Reads an options file: JSON (a UTF-8 BOM allowed) of options by name.
/// @throws tsplinemm::Error naming the file when it cannot be read or is not JSON.
nlohmann::json read_options_file(const std::string& path);

/// The options of a command line: the options file's (`file`, as read_options_file gives it, or
/// an empty object), then `flags` (the options the command line names, by the same names) over
/// them. When neither names alignment.up, alignment.forward or alignment.try_common_axes, other
/// common axis conventions are tried when the default finds no face. Validated.
/// @throws tsplinemm::Error for unknown names, wrong types and values out of range.
fit::FitOptions command_line_options(const nlohmann::json& file, const nlohmann::json& flags);

}  // namespace tsplinemm::json
