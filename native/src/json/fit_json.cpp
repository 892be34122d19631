#include "tsplinemm/json/fit_json.h"

#include <set>
#include <string>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/io/files.h"
#include "tsplinemm/io/text.h"

namespace tsplinemm::json {
namespace {

using nlohmann::json;

json vector3(const Eigen::Vector3d& v) {
  return {v.x(), v.y(), v.z()};
}

std::string type_name(const json& value) {
  return value.type_name();
}

[[noreturn]] void wrong_type(const std::string& path, const char* wanted, const json& value) {
  throw Error("fit option '" + path + "' must be " + wanted + " (got " + type_name(value) + ")");
}

// JSON <-> one field's value.
json value_json(bool v) {
  return v;
}
json value_json(int v) {
  return v;
}
json value_json(double v) {
  return v;
}
json value_json(const std::vector<double>& v) {
  return v;
}
json value_json(const std::vector<std::string>& v) {
  return v;
}
json value_json(const Eigen::Vector3d& v) {
  return vector3(v);
}
json value_json(fit::FitMethod m) {
  return fit::fit_method_name(m);
}

void read_value(const std::string& path, const json& j, bool& v) {
  if (!j.is_boolean()) wrong_type(path, "true or false", j);
  v = j.get<bool>();
}
void read_value(const std::string& path, const json& j, int& v) {
  if (!j.is_number_integer()) wrong_type(path, "a whole number", j);
  v = j.get<int>();
}
void read_value(const std::string& path, const json& j, double& v) {
  if (!j.is_number()) wrong_type(path, "a number", j);
  v = j.get<double>();
}
void read_value(const std::string& path, const json& j, std::vector<double>& v) {
  if (!j.is_array()) wrong_type(path, "a list of numbers", j);
  std::vector<double> out;
  for (const json& e : j) {
    if (!e.is_number()) wrong_type(path, "a list of numbers", j);
    out.push_back(e.get<double>());
  }
  v = out;
}
void read_value(const std::string& path, const json& j, std::vector<std::string>& v) {
  if (!j.is_array()) wrong_type(path, "a list of names", j);
  std::vector<std::string> out;
  for (const json& e : j) {
    if (!e.is_string()) wrong_type(path, "a list of names", j);
    out.push_back(e.get<std::string>());
  }
  v = out;
}
void read_value(const std::string& path, const json& j, Eigen::Vector3d& v) {
  if (!j.is_array() || j.size() != 3) wrong_type(path, "a list of three numbers", j);
  for (int k = 0; k < 3; ++k) {
    if (!j[k].is_number()) wrong_type(path, "a list of three numbers", j);
    v(k) = j[k].get<double>();
  }
}
void read_value(const std::string& path, const json& j, fit::FitMethod& m) {
  if (!j.is_string()) wrong_type(path, "a method name", j);
  m = fit::fit_method_from_name(j.get<std::string>());
}

template <class S>
struct Writer {
  const S& options;
  json& out;
  template <class M>
  void field(const char* name, M S::*member, const fit::Range&, const char*) {
    out[name] = value_json(options.*member);
  }
  template <class G>
  void group(const char* name, G S::*member, const char*) {
    json inner = json::object();
    Writer<G> w{options.*member, inner};
    fit::describe_options(w, fit::Of<G>{});
    out[name] = inner;
  }
};

template <class S>
void read_group(const json& in, S& options, const std::string& prefix);

template <class S>
struct Reader {
  S& options;
  const json& in;
  std::string prefix;
  std::set<std::string> known;
  template <class M>
  void field(const char* name, M S::*member, const fit::Range&, const char*) {
    known.insert(name);
    if (in.contains(name)) read_value(prefix + name, in[name], options.*member);
  }
  template <class G>
  void group(const char* name, G S::*member, const char*) {
    known.insert(name);
    if (!in.contains(name)) return;
    read_group(in[name], options.*member, prefix + name + ".");
  }
};

template <class S>
void read_group(const json& in, S& options, const std::string& prefix) {
  if (!in.is_object())
    throw Error("fit option '" +
                (prefix.empty() ? std::string("options") : prefix.substr(0, prefix.size() - 1)) +
                "' must be an object of options");
  Reader<S> r{options, in, prefix, {}};
  fit::describe_options(r, fit::Of<S>{});
  for (const auto& item : in.items())
    if (!r.known.count(item.key())) throw Error("unknown fit option '" + prefix + item.key() + "'");
}

}  // namespace

json to_json(const io::Landmarks& landmarks) {
  json out = json::array();
  for (Eigen::Index k = 0; k < landmarks.indices.size(); ++k)
    out.push_back({{"index", landmarks.indices(k)},
                   {"position", vector3(landmarks.positions.row(k).transpose())}});
  return out;
}

json to_json(const registration::Similarity& s) {
  json r = json::array();
  for (int i = 0; i < 3; ++i) r.push_back({s.rotation(i, 0), s.rotation(i, 1), s.rotation(i, 2)});
  return {{"scale", s.scale}, {"rotation", r}, {"translation", vector3(s.translation)}};
}

json to_json(const fit::FitReport& r) {
  json out;
  out["method"] = r.method;
  out["scan"] = {{"points", r.scan.points},
                 {"welded_duplicates", r.scan.welded_duplicates},
                 {"dropped_faces", r.scan.dropped_faces},
                 {"fitted_points", r.scan.fitted_points},
                 {"subsampled", r.scan.subsampled}};
  if (r.landmark_rms) out["landmark_rms"] = *r.landmark_rms;
  out["feature_landmarks"] = r.feature_landmarks;
  out["icp"] = {{"iterations", r.icp.iterations},
                {"converged", r.icp.converged},
                {"rms", r.icp.rms},
                {"inlier_fraction", r.icp.inlier_fraction},
                {"median_distance_pct_of_eye_distance", r.icp.median_distance_pct_of_eye_distance},
                {"scan_spacing_pct_of_eye_distance", r.icp.scan_spacing_pct_of_eye_distance}};
  if (r.icp.median_inside_pct_of_eye_distance)
    out["icp"]["median_inside_pct_of_eye_distance"] = *r.icp.median_inside_pct_of_eye_distance;
  if (r.auto_alignment) {
    const fit::AutoAlignmentSummary& a = *r.auto_alignment;
    json& j = out["auto_alignment"];
    j = {{"converged", a.converged}, {"inlier_fraction", a.inlier_fraction},
         {"starts", a.starts},       {"scan_units_per_meter", a.scan_units_per_meter},
         {"up", vector3(a.up)},      {"forward", vector3(a.forward)}};
    if (a.default_axes_doubtful) j["default_axes_doubtful"] = true;
    if (a.jaw_open) {
      j["jaw_open"] = *a.jaw_open;
      j["smile"] = a.smile.value_or(0.0);
      j["smile_expressions"] = a.smile_expressions;
      j["jaw_scores"] = a.jaw_scores;
    }
  }
  const fit::StageTimes& t = r.stages;
  json& stages = out["stages"];
  stages = {{"prepare_ms", t.prepare_ms},
            {"kdtree_ms", t.kdtree_ms},
            {"align_ms", t.align_ms},
            {"subspace_ms", t.subspace_ms},
            {"details_ms", t.details_ms},
            {"separation_ms", t.separation_ms},
            {"correspond_ms", t.correspond_ms},
            {"laplacian_edit_ms", t.laplacian_edit_ms},
            {"nicp_ms", t.nicp_ms},
            {"surface_projection_ms", t.surface_projection_ms},
            {"solve_ms", t.solve_ms},
            {"total_ms", t.total_ms}};
  if (t.jaw_start_ms) stages["jaw_start_ms"] = *t.jaw_start_ms;
  if (t.other_axes_ms) stages["other_axes_ms"] = *t.other_axes_ms;
  json rounds = json::array();
  for (const fit::RoundReport& round : r.rounds) {
    json j = {{"stage", round.stage},
              {"data_energy", round.data_energy},
              {"inliers", round.inliers},
              {"iterations", round.iterations}};
    if (round.change) j["change"] = *round.change;
    rounds.push_back(j);
  }
  out["rounds"] = rounds;
  out["subspace_rounds"] = r.subspace_rounds;
  out["model_to_scan"] = to_json(r.model_to_scan);
  out["mean_distance"] = r.mean_distance;
  out["distance_to"] = r.distance_to;
  out["inlier_fraction"] = r.inlier_fraction;
  out["mirrored_samples"] = r.mirrored_samples;
  out["converged"] = r.converged;
  out["landmarks"] = to_json(r.landmarks);
  const fit::FitReliability& q = r.reliability;
  out["reliability"] = {{"score", q.score},
                        {"doubtful", q.doubtful},
                        {"reasons", q.reasons},
                        {"face_matched_fraction", q.face_matched_fraction},
                        {"median_distance_pct", q.median_distance_pct}};
  if (q.landmark_error_pct) out["reliability"]["landmark_error_pct"] = *q.landmark_error_pct;
  if (q.nose_tip_offset_pct) out["reliability"]["nose_tip_offset_pct"] = *q.nose_tip_offset_pct;
  if (q.lip_line_offset_pct) out["reliability"]["lip_line_offset_pct"] = *q.lip_line_offset_pct;
  return out;
}

json expression_weights_json(const fit::FitReport& report,
                             const std::vector<std::string>& expression_names,
                             model::NameStyle style) {
  return expression_weights_json(report.expression_weights, expression_names, style);
}

json expression_weights_json(const std::vector<double>& weights,
                             const std::vector<std::string>& expression_names,
                             model::NameStyle style) {
  json out = json::object();
  if (weights.empty()) return out;
  if (weights.size() != expression_names.size())
    throw Error("the report has " + std::to_string(weights.size()) + " expression weights for " +
                std::to_string(expression_names.size()) + " expressions");
  for (const model::BlendShapeKey& key : model::blendshape_keys(expression_names, style)) {
    if (key.expressions.empty()) continue;
    double sum = 0;
    for (const int e : key.expressions) sum += weights[e];
    out[key.name] = sum / static_cast<double>(key.expressions.size());
  }
  return out;
}

json to_json(const fit::FitOptions& options) {
  json out = json::object();
  Writer<fit::FitOptions> w{options, out};
  fit::describe_options(w, fit::Of<fit::FitOptions>{});
  return out;
}

void read_options(const json& object, fit::FitOptions& options) {
  read_group(object, options, "");
}

json read_options_file(const std::string& path) {
  const std::string bytes = io::read_file_bytes(path);
  json file = json::parse(std::string(io::strip_utf8_bom(bytes)), nullptr, false);
  if (file.is_discarded()) throw Error(path + ": not valid JSON");
  return file;
}

fit::FitOptions command_line_options(const json& file, const json& flags) {
  json merged = file;
  merged.merge_patch(flags);
  // Not told the axes: other common conventions are tried when the default finds no face.
  const json& alignment = merged.contains("alignment") ? merged["alignment"] : json::object();
  if (alignment.is_object() && !alignment.contains("try_common_axes"))
    merged["alignment"]["try_common_axes"] =
        !alignment.contains("up") && !alignment.contains("forward");
  fit::FitOptions options;
  read_options(merged, options);
  fit::validate(options);
  return options;
}

}  // namespace tsplinemm::json
