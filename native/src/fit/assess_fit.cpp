#include "tsplinemm/fit/assess_fit.h"

#include <algorithm>
#include <array>
#include <cstdio>
#include <optional>
#include <string>
#include <vector>

#include "tsplinemm/core/ibug.h"
#include "tsplinemm/core/median.h"
#include "tsplinemm/fit/feature_landmarks.h"
#include "tsplinemm/fit/scan_features.h"
#include "tsplinemm/model/shape_units.h"

namespace tsplinemm::fit {
namespace {

std::string percent(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.0f %%", value);
  return text;
}

std::string one_decimal(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.1f", value);
  return text;
}

// The scan's own nose tip and lip line against the fitted face's (scan_features.h), in the
// scan's normalised frame (the offsets are ratios to the eye distance): r.nose_tip_offset_pct
// and r.lip_line_offset_pct, each left empty where the scan does not show the feature. The nose
// tip's offset counts from where the mean face has the point found (mean_tip_bias).
void compare_features(const FitProblem& problem, const PreparedScan& prepared,
                      const Eigen::MatrixX3d& fitted, FitReliability& r) {
  const auto at = [&](int landmark) -> std::optional<Eigen::Vector3d> {
    const int sample = problem.landmark_samples(landmark);
    if (sample < 0) return std::nullopt;
    return prepared.to_scan.inverse().apply(Eigen::Vector3d(fitted.row(sample).transpose()));
  };
  const auto e36 = at(ibug::kRightEyeOuter), e45 = at(ibug::kLeftEyeOuter),
             m48 = at(ibug::kMouthRight), m54 = at(ibug::kMouthLeft), tip = at(ibug::kNoseTip),
             upper = at(ibug::kInnerUpperLip), lower = at(ibug::kInnerLowerLip);
  if (!e36 || !e45 || !m48 || !m54 || !tip) return;
  const FaceFrame frame = face_frame(*e36, *e45, *m48, *m54, *tip);
  const ScanFeatures found = detect_scan_features(prepared.points, frame, *tip);
  if (!found.nose_tip) return;
  const Eigen::Vector3d offset =
      frame.axes * (*tip - *found.nose_tip) / frame.eye + mean_tip_bias(problem);
  r.nose_tip_offset_pct = 100 * offset.head<2>().norm();
  if (!found.lip_line_below_nose || !upper || !lower) return;
  // The lip line (a closed mouth's crease, or a crease at an open mouth's edge) belongs anywhere
  // between the fitted inner lips: the offset is its distance outside that span.
  const auto below = [&](const Eigen::Vector3d& p) {
    return frame.axes.row(1).dot(*found.nose_tip - p) / frame.eye;
  };
  const double top = std::min(below(*upper), below(*lower)),
               bottom = std::max(below(*upper), below(*lower));
  const double line = *found.lip_line_below_nose;
  r.lip_line_offset_pct = 100 * std::max({0.0, top - line, line - bottom});
}

}  // namespace

io::Landmarks fitted_landmarks(const FitProblem& problem, const Eigen::MatrixX3d& fitted) {
  std::vector<int> have;
  for (int i = 0; i < problem.landmark_samples.size(); ++i)
    if (problem.landmark_samples(i) >= 0) have.push_back(i);
  io::Landmarks out;
  out.indices.resize(have.size());
  out.positions.resize(have.size(), 3);
  for (size_t k = 0; k < have.size(); ++k) {
    out.indices(k) = have[k];
    out.positions.row(k) = fitted.row(problem.landmark_samples(have[k]));
  }
  return out;
}

FitReliability assess_fit(const FitProblem& problem, const PreparedScan& prepared,
                          const Eigen::MatrixX3d& fitted, const Eigen::VectorXd& vertex_distance,
                          const Eigen::VectorXd& weights, const io::Landmarks* given,
                          const ReliabilityOptions& options) {
  const model::Model& model = *problem.model;
  const double eye = (fitted.row(problem.landmark_samples(ibug::kRightEyeOuter)) -
                      fitted.row(problem.landmark_samples(ibug::kLeftEyeOuter)))
                         .norm();
  // Per shape unit: samples, and those that met the scan.
  std::array<int, model::kShapeUnitCount> samples{}, matched{};
  std::vector<double> distances;
  for (Eigen::Index v = 0; v < weights.size(); ++v) {
    const int unit =
        model::shape_unit_at(model.template_params.row(v).transpose(), model.landmark_params);
    ++samples[unit];
    if (weights(v) > 0) {
      ++matched[unit];
      if (unit != model::kG) distances.push_back(vertex_distance(v));
    }
  }
  FitReliability r;
  int face_samples = 0, face_matched = 0;
  for (int u = 0; u < model::kShapeUnitCount; ++u)
    if (u != model::kG) face_samples += samples[u], face_matched += matched[u];
  r.face_matched_fraction = face_samples ? double(face_matched) / face_samples : 0;
  r.median_distance_pct = distances.empty() || !(eye > 0) ? 0 : 100 * median(distances) / eye;
  struct Region {
    const char* name;
    std::vector<int> units;
  };
  const Region regions[] = {{"the subject's right eye", {model::kB1}},
                            {"the subject's left eye", {model::kB2}},
                            {"the nose", {model::kC}},
                            {"the mouth", {model::kE}}};
  r.score = 1;
  std::string weakest;
  for (const Region& region : regions) {
    int n = 0, m = 0;
    for (int u : region.units) n += samples[u], m += matched[u];
    const double fraction = n ? double(m) / n : 0;
    if (fraction < r.score) r.score = fraction, weakest = region.name;
  }
  compare_features(problem, prepared, fitted, r);
  const bool nose_off =
      r.nose_tip_offset_pct && *r.nose_tip_offset_pct > options.max_nose_tip_offset_pct;
  const bool lips_off =
      r.lip_line_offset_pct && *r.lip_line_offset_pct > options.max_lip_line_offset_pct;
  // Features the scan shows where the fit put them vouch for features it met only in part.
  const bool confirmed = r.nose_tip_offset_pct && r.lip_line_offset_pct && !nose_off && !lips_off;
  if (r.score < (confirmed ? options.min_feature_matched_confirmed : options.min_feature_matched))
    r.reasons.push_back("only " + percent(100 * r.score) + " of " + weakest + " met the scan");
  if (r.face_matched_fraction < options.min_face_matched)
    r.reasons.push_back("only " + percent(100 * r.face_matched_fraction) +
                        " of the face met the scan");
  if (r.median_distance_pct > options.max_median_distance_pct)
    r.reasons.push_back("the face lies " + one_decimal(r.median_distance_pct) +
                        " % of the eye distance from the scan");
  if (given && given->indices.size() > 0 && eye > 0) {
    double sum = 0;
    int count = 0;
    for (Eigen::Index k = 0; k < given->indices.size(); ++k) {
      const int sample = problem.landmark_samples(given->indices(k));
      if (sample < 0) continue;
      sum += (fitted.row(sample) - given->positions.row(k)).norm();
      ++count;
    }
    if (count) {
      r.landmark_error_pct = 100 * sum / count / eye;
      if (*r.landmark_error_pct > options.max_landmark_error_pct)
        r.reasons.push_back("the fitted landmarks lie " + one_decimal(*r.landmark_error_pct) +
                            " % of the eye distance from the given ones");
    }
  }
  if (nose_off)
    r.reasons.push_back("the nose tip lies " + percent(*r.nose_tip_offset_pct) +
                        " of the eye distance from the scan's most prominent point");
  if (lips_off)
    r.reasons.push_back("the mouth lies " + percent(*r.lip_line_offset_pct) +
                        " of the eye distance from the scan's lip line");
  r.doubtful = !r.reasons.empty();
  return r;
}

}  // namespace tsplinemm::fit
