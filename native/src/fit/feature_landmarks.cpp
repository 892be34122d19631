#include "tsplinemm/fit/feature_landmarks.h"

#include <algorithm>
#include <cmath>
#include <optional>

#include "tsplinemm/core/ibug.h"
#include "tsplinemm/fit/scan_features.h"

namespace tsplinemm::fit {

Eigen::Vector3d mean_tip_bias(const FitProblem& problem) {
  const Eigen::MatrixX3d mean = problem.basis * problem.model->mean;
  const auto at = [&](int landmark) -> std::optional<Eigen::Vector3d> {
    const int sample = problem.landmark_samples(landmark);
    if (sample < 0 || sample >= mean.rows()) return std::nullopt;
    return Eigen::Vector3d(mean.row(sample).transpose());
  };
  const auto e36 = at(ibug::kRightEyeOuter), e45 = at(ibug::kLeftEyeOuter),
             m48 = at(ibug::kMouthRight), m54 = at(ibug::kMouthLeft), tip = at(ibug::kNoseTip);
  if (!e36 || !e45 || !m48 || !m54 || !tip) return Eigen::Vector3d::Zero();
  const FaceFrame frame = face_frame(*e36, *e45, *m48, *m54, *tip);
  const ScanFeatures own = detect_scan_features(mean, frame, *tip);
  if (!own.nose_tip || !(frame.eye > 0)) return Eigen::Vector3d::Zero();
  return frame.axes * (*own.nose_tip - *tip) / frame.eye;
}

FeatureLandmarks find_feature_landmarks(const FitProblem& problem, const PreparedScan& prepared,
                                        const Eigen::MatrixX3d& surface,
                                        const std::vector<int>& given,
                                        const FeatureLandmarkOptions& options) {
  FeatureLandmarks out;
  if (!options.nose_tip && !options.subnasale && !options.upper_lip && !options.lip_line)
    return out;
  const auto at = [&](int landmark) -> std::optional<Eigen::Vector3d> {
    const int sample =
        landmark < problem.landmark_samples.size() ? problem.landmark_samples(landmark) : -1;
    if (sample < 0 || sample >= surface.rows()) return std::nullopt;
    return Eigen::Vector3d(surface.row(sample).transpose());
  };
  const auto e36 = at(ibug::kRightEyeOuter), e45 = at(ibug::kLeftEyeOuter),
             m48 = at(ibug::kMouthRight), m54 = at(ibug::kMouthLeft), tip = at(ibug::kNoseTip),
             upper = at(ibug::kInnerUpperLip), lower = at(ibug::kInnerLowerLip);
  if (!e36 || !e45 || !m48 || !m54 || !tip) return out;
  const FaceFrame frame = face_frame(*e36, *e45, *m48, *m54, *tip);
  const ScanFeatures found = detect_scan_features(prepared.points, frame, *tip);
  struct Placed {
    int landmark;
    Eigen::Vector3d target;
    bool height_only;
  };
  std::vector<Placed> placed;
  const auto place = [&](int landmark, const Eigen::Vector3d& target, bool height_only) {
    const std::optional<Eigen::Vector3d> start = at(landmark);
    if (std::find(given.begin(), given.end(), landmark) == given.end() && start &&
        (target - *start).norm() <= options.max_shift * frame.eye)
      placed.push_back({landmark, target, height_only});
  };
  out.up = frame.axes.row(1).transpose();
  if (options.nose_tip && found.nose_tip)  // 30 where the mean face has it from the point found
    place(ibug::kNoseTip,
          *found.nose_tip - frame.eye * (frame.axes.transpose() * mean_tip_bias(problem)), false);
  if (options.subnasale && found.subnasale) place(ibug::kNoseBottom, *found.subnasale, false);
  if (options.upper_lip && found.upper_lip) place(ibug::kUpperLipTop, *found.upper_lip, true);
  // The lip line stands for both inner lips only where they meet: an open mouth's line is one
  // lip's edge, and both inner lips on it would close the mouth.
  if (options.lip_line && found.lip_line && upper && lower &&
      (*upper - *lower).norm() <= options.closed_lips_gap * frame.eye &&
      std::abs(out.up.dot(*found.lip_line - (*upper + *lower) / 2)) <=
          options.max_lip_line_shift * frame.eye) {
    place(ibug::kInnerUpperLip, *found.lip_line, true);
    place(ibug::kInnerLowerLip, *found.lip_line, true);
  }
  out.samples.resize(static_cast<Eigen::Index>(placed.size()));
  out.targets.resize(static_cast<Eigen::Index>(placed.size()), 3);
  for (size_t k = 0; k < placed.size(); ++k) {
    out.ibug.push_back(placed[k].landmark);
    out.samples(static_cast<Eigen::Index>(k)) = problem.landmark_samples(placed[k].landmark);
    out.targets.row(static_cast<Eigen::Index>(k)) = placed[k].target.transpose();
    out.height_only.push_back(placed[k].height_only);
  }
  return out;
}

Eigen::MatrixX3d feature_targets(const FeatureLandmarks& features,
                                 const Eigen::MatrixX3d& surface) {
  Eigen::MatrixX3d targets = features.targets;
  for (Eigen::Index k = 0; k < targets.rows(); ++k) {
    if (!features.height_only[static_cast<size_t>(k)]) continue;
    const Eigen::Vector3d at = surface.row(features.samples(k)).transpose();
    const Eigen::Vector3d target = targets.row(k).transpose();
    targets.row(k) = (at + (target - at).dot(features.up) * features.up).transpose();
  }
  return targets;
}

}  // namespace tsplinemm::fit
