#pragma once
// A fitted sequence's files (fit-sequence): the shared neutral face, the frames' expression
// weights as a Live Link Face CSV (the add-on's capture import reads it) and as JSON, and
// optionally each frame's fitted face; each written atomically, all or none.
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "tsplinemm/batch/batch_list.h"
#include "tsplinemm/fit/fit_scan.h"
#include "tsplinemm/fit/fit_sequence.h"
#include "tsplinemm/fit/whole_head.h"
#include "tsplinemm/model/blendshape_names.h"

namespace tsplinemm::batch {

/// The weights' file names in the output folder.
inline constexpr const char* kSequenceCsv = "weights.csv";
inline constexpr const char* kSequenceJson = "weights.json";

/// Where a sequence's files go.
struct SequenceFiles {
  std::string dir;                      ///< the output folder (exists)
  std::string neutral = "neutral.obj";  ///< the neutral face's name in it (.glb: the whole head)
  bool frames = false;                  ///< also <stem>.obj per frame: its fitted face
  double fps = 30;                      ///< the frames' rate (the CSV's timecodes)
};

/// The files written into the folder, in order: the neutral, weights.csv, weights.json, then
/// <stem>.obj per frame when `frames`.
std::vector<std::string> sequence_outputs(const std::vector<BatchEntry>& entries,
                                          const SequenceFiles& files);

/// A Live Link Face CSV of one row per frame: Timecode (HH:MM:SS:FF.fff at `fps`),
/// BlendShapeCount, the model's ARKit shapes in the capitalised style (EyeBlinkLeft, ...;
/// TongueOut, which no expression makes, 0) then any expression without an ARKit name (ICT
/// name), and HeadYaw, HeadPitch, HeadRoll: the head's turn from the first frame's pose (model
/// axes: yaw about +Y, pitch about +X, roll about +Z, radians, the add-on's order Y·X·Z).
std::string live_link_csv(const model::Model& model, const std::vector<Eigen::VectorXd>& weights,
                          const std::vector<registration::Similarity>& model_to_scan, double fps);

/// Writes a sequence's files (all computed first; should a later one fail the earlier ones go
/// too) and returns the summary written as weights.json: per frame its scan, cut, time,
/// expressions by name (`names` style), pose and fit figures; the sequence's settings.
/// @throws tsplinemm::Error when a file cannot be written (none is left)
nlohmann::json write_sequence_files(const model::Model& model,
                                    const std::vector<BatchEntry>& entries,
                                    const std::vector<fit::FitResult>& frames,
                                    const fit::SequenceFit& sequence, const SequenceFiles& files,
                                    model::NameStyle names, const fit::HeadRig* rig = nullptr);

/// fit-sequence once its frames are fitted (fit::fit_frames here, or each elsewhere: the Dask
/// entry): joins them (fit::join_sequence, a cut before each entry that has one), makes the
/// output folder and writes the files (write_sequence_files; a .glb neutral with the model's
/// head rig). Returns fit-sequence's line without its times of the whole run: neutral, csv,
/// frames, doubtful, join_ms.
/// @throws tsplinemm::Error when the frames cannot be joined or a file written (none is left)
nlohmann::json join_sequence_files(const fit::FitProblem& problem, const fit::FitOptions& options,
                                   const std::vector<BatchEntry>& entries,
                                   const std::vector<fit::FitResult>& frames,
                                   const fit::SequenceOptions& sequence, const SequenceFiles& files,
                                   model::NameStyle names);

}  // namespace tsplinemm::batch
