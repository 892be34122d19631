#include "tsplinemm/batch/sequence_files.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <sstream>

#include "tsplinemm/batch/fit_files.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/io/files.h"
#include "tsplinemm/io/gltf.h"
#include "tsplinemm/json/fit_json.h"

namespace tsplinemm::batch {
namespace {

std::string timecode(int frame, double fps) {
  int seconds = static_cast<int>(std::floor(frame / fps + 1e-9));
  double sub = std::max(0.0, frame - seconds * fps);  // the frame within the second
  if (sub >= fps - 5e-4) ++seconds, sub = 0;          // (printed as fps otherwise)
  char text[64];
  std::snprintf(text, sizeof text, "%02d:%02d:%02d:%06.3f", seconds / 3600, seconds / 60 % 60,
                seconds % 60, sub);
  return text;
}

// R = Ry(yaw) Rx(pitch) Rz(roll): the angles.
Eigen::Vector3d yaw_pitch_roll(const Eigen::Matrix3d& r) {
  const double pitch = std::asin(std::clamp(-r(1, 2), -1.0, 1.0));
  return {std::atan2(r(0, 2), r(2, 2)), pitch, std::atan2(r(1, 0), r(1, 1))};
}

}  // namespace

std::vector<std::string> sequence_outputs(const std::vector<BatchEntry>& entries,
                                          const SequenceFiles& files) {
  std::vector<std::string> out = {files.neutral, kSequenceCsv, kSequenceJson};
  if (files.frames)
    for (const BatchEntry& e : entries) out.push_back(e.stem + ".obj");
  for (size_t i = 0; i < out.size(); ++i)
    for (size_t j = 0; j < i; ++j)
      if (out[i] == out[j])
        throw Error("the output '" + out[i] + "' would be written twice (a frame's mesh is " +
                    "named after its scan: rename the scan or choose another --neutral)");
  return out;
}

std::string live_link_csv(const model::Model& model, const std::vector<Eigen::VectorXd>& weights,
                          const std::vector<registration::Similarity>& model_to_scan, double fps) {
  if (!(fps > 0)) throw Error("the frame rate must be positive");
  if (model_to_scan.size() != weights.size()) throw Error("live_link_csv: one pose per frame");
  const std::vector<model::BlendShapeKey> keys =
      model::blendshape_keys(model.expression_names, model::NameStyle::capitalised);
  std::ostringstream out;
  out.precision(6);
  out << std::fixed << "Timecode,BlendShapeCount";
  for (const model::BlendShapeKey& key : keys) out << ',' << key.name;
  out << ",HeadYaw,HeadPitch,HeadRoll\n";
  for (size_t f = 0; f < weights.size(); ++f) {
    out << timecode(static_cast<int>(f), fps) << ',' << keys.size() + 3;
    for (const model::BlendShapeKey& key : keys) {
      double w = 0;
      for (int e : key.expressions) w += weights[f](e) / key.expressions.size();
      out << ',' << w;
    }
    const Eigen::Vector3d turn =
        yaw_pitch_roll(model_to_scan[0].rotation.transpose() * model_to_scan[f].rotation);
    out << ',' << turn(0) << ',' << turn(1) << ',' << turn(2) << '\n';
  }
  return out.str();
}

nlohmann::json write_sequence_files(const model::Model& m, const std::vector<BatchEntry>& entries,
                                    const std::vector<fit::FitResult>& frames,
                                    const fit::SequenceFit& sequence, const SequenceFiles& files,
                                    model::NameStyle names, const fit::HeadRig* rig) {
  if (entries.size() != frames.size() || sequence.frames.size() != frames.size())
    throw Error("write_sequence_files: one entry and one joined frame per fitted frame");
  const std::filesystem::path dir(files.dir);
  const std::vector<std::string> outputs = sequence_outputs(entries, files);
  std::vector<Eigen::VectorXd> weights;
  std::vector<registration::Similarity> poses;
  nlohmann::json rows = nlohmann::json::array();
  for (size_t f = 0; f < frames.size(); ++f) {
    const fit::SequenceFrame& frame = sequence.frames[f];
    weights.push_back(frame.weights);
    poses.push_back(frame.model_to_scan);
    const std::vector<double> w(frame.weights.data(), frame.weights.data() + frame.weights.size());
    rows.push_back({{"frame", f},
                    {"scan", entries[f].scan},
                    {"cut_before", entries[f].cut_before},
                    {"time", f / files.fps},
                    {"expressions", json::expression_weights_json(w, m.expression_names, names)},
                    {"model_to_scan", json::to_json(frame.model_to_scan)},
                    {"mean_distance", frames[f].report.mean_distance},
                    {"converged", frames[f].converged},
                    {"doubtful", frames[f].report.reliability.doubtful},
                    {"fit_ms", frames[f].report.stages.total_ms}});
  }
  const std::string csv = live_link_csv(m, weights, poses, files.fps);
  nlohmann::json summary = {{"neutral", (dir / outputs[0]).string()},
                            {"csv", (dir / kSequenceCsv).string()},
                            {"fps", files.fps},
                            {"names", model::name_style_name(names)},
                            {"frames", rows},
                            {"weight_change", sequence.weight_change},
                            {"join_ms", sequence.join_ms}};
  std::vector<std::string> written;
  try {
    // The neutral in the first frame's scan frame.
    write_face_file((dir / outputs[0]).string(), m, sequence.frames[0].neutral,
                    sequence.frames[0].model_to_scan, rig, names);
    written.push_back((dir / outputs[0]).string());
    io::write_file_atomically((dir / outputs[1]).string(), csv);
    written.push_back((dir / outputs[1]).string());
    for (size_t f = 0; files.frames && f < frames.size(); ++f) {
      const std::string path = (dir / outputs[3 + f]).string();
      write_face_file(path, m, frames[f].fitted, frames[f].model_to_scan, nullptr, names);
      written.push_back(path);
    }
    io::write_file_atomically((dir / outputs[2]).string(), summary.dump(2) + "\n");
  } catch (...) {
    for (const std::string& path : written) io::remove_written(path);
    throw;
  }
  return summary;
}

nlohmann::json join_sequence_files(const fit::FitProblem& problem, const fit::FitOptions& options,
                                   const std::vector<BatchEntry>& entries,
                                   const std::vector<fit::FitResult>& frames,
                                   const fit::SequenceOptions& sequence, const SequenceFiles& files,
                                   model::NameStyle names) {
  if (entries.size() != frames.size())
    throw Error("join_sequence_files: one fitted frame per entry of the list");
  std::vector<bool> cuts;
  for (const BatchEntry& e : entries) cuts.push_back(e.cut_before);
  const fit::SequenceFit joined = fit::join_sequence(problem, options, frames, cuts, sequence);
  io::make_folder(files.dir);
  std::optional<fit::HeadRig> rig;
  if (io::is_glb_path(files.neutral)) rig = fit::make_head_rig(*problem.model);
  const nlohmann::json summary = write_sequence_files(*problem.model, entries, frames, joined,
                                                      files, names, rig ? &*rig : nullptr);
  const long doubtful = std::count_if(frames.begin(), frames.end(), [](const fit::FitResult& r) {
    return r.report.reliability.doubtful;
  });
  return {{"neutral", summary["neutral"]},
          {"csv", summary["csv"]},
          {"frames", frames.size()},
          {"doubtful", doubtful},
          {"join_ms", joined.join_ms}};
}

}  // namespace tsplinemm::batch
