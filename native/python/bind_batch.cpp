// Bindings of what fit-batch reads and decides before it fits: the scan list, the files named
// after each scan, and the options of a command line (for the Dask entry, python/tsplinemm_dask).
#include <pybind11/stl.h>

#include "bindings.h"
#include "convert.h"
#include "tsplinemm/batch/batch_list.h"
#include "tsplinemm/batch/sequence_files.h"
#include "tsplinemm/json/fit_json.h"

namespace tsplinemm::python {

void bind_batch(py::module_& m) {
  m.attr("BATCH_SUMMARY") = batch::kBatchSummary;
  m.def(
      "read_batch_list",
      [](const std::string& path) {
        std::vector<std::tuple<std::string, std::string, std::string>> out;
        for (const batch::BatchEntry& e : batch::read_batch_list(path))
          out.emplace_back(e.scan, e.landmarks, e.stem);
        return out;
      },
      py::arg("path"),
      "The scans of a fit-batch list as (scan, landmarks or '', stem), paths resolved against the "
      "list's folder; raises ValueError for a malformed list or outputs that would collide.");
  m.def(
      "read_sequence_list",
      [](const std::string& path) {
        std::vector<std::tuple<std::string, std::string, std::string, bool>> out;
        for (const batch::BatchEntry& e : batch::read_sequence_list(path))
          out.emplace_back(e.scan, e.landmarks, e.stem, e.cut_before);
        return out;
      },
      py::arg("path"),
      "A sequence's frames in time order as fit-sequence reads them, (scan, landmarks or '', "
      "stem, cut_before): a list file (fit-batch's, a line 'cut' starting a new shot) or a "
      "folder (its .obj, .ply, .stl by name, <name>_landmarks.txt beside each); raises "
      "ValueError for a malformed list or a folder without scans.");
  m.def(
      "sequence_outputs",
      [](const std::string& path, const std::string& neutral, bool frames) {
        batch::SequenceFiles files;
        files.neutral = neutral;
        files.frames = frames;
        return batch::sequence_outputs(batch::read_sequence_list(path), files);
      },
      py::arg("path"), py::arg("neutral") = "neutral.obj", py::arg("frames") = false,
      "The files fit-sequence writes for the sequence at path: [neutral, weights.csv, "
      "weights.json] and <stem>.obj per frame when frames; raises ValueError when two would "
      "collide.");
  m.def("batch_outputs", &batch::batch_outputs, py::arg("stem"), py::arg("landmarks") = false,
        "The files fit-batch writes for a scan named stem: [stem.obj, stem_neutral.obj, "
        "stem.json] and stem_landmarks.txt when landmarks.");
  m.def(
      "command_line_options",
      [](const std::string& options_file, const py::dict& flags) {
        const nlohmann::json file =
            options_file.empty() ? nlohmann::json::object() : json::read_options_file(options_file);
        return json::command_line_options(file, from_python(flags, "flags"));
      },
      py::arg("options_file") = "", py::arg("flags") = py::dict(),
      "The FitOptions of a command line as fit and fit-batch build them: the --options file's\n"
      "('' for none), then the flags given (a dict by option name) over them; when neither names\n"
      "the axes, other common conventions are tried when the default finds no face.");
}

}  // namespace tsplinemm::python
