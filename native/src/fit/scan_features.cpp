#include "tsplinemm/fit/scan_features.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace tsplinemm::fit {
namespace {

// Lengths in eye-corner distances.
constexpr double kNoseSearch = 0.6;            // radius, across the forward axis, of the tip search
constexpr double kBand = 0.04;                 // half-width of the midline profile's band
constexpr double kStep = 0.01;                 // height step of the profile
constexpr double kDepth = 0.9;                 // how far below the nose tip the profile reaches
constexpr double kScale = 0.04;                // h of the concavity c(y)
constexpr double kSubnasale[2] = {0.05, 0.3};  // where below the tip the subnasale is sought
constexpr double kLipGap = 0.1;                // the lip line at least this far below the subnasale
constexpr double kMinLipConcavity = 0.02;      // the lip line's least concavity
constexpr double kMinPeak = 0.004;             // a concavity peak counts from here
// A shallower peak between the lips' convexities (c below -kLipConvexity) above the one found
// is the lip line, when it reaches kMinLipBetween (closed lips meeting in a shallow crease).
constexpr double kLipConvexity = 0.01, kMinLipBetween = 0.01;
// The lip line is sought only where at least this fraction of the profile's steps down to
// kResolved hold scan points (a coarser scan does not resolve the crease).
constexpr double kMinFilled = 0.5, kResolved = 0.6;
// A step whose front-most point lies this far behind both neighbours' holds no point of the front
// surface (a hole, a gap in the band): what shows there is a wall behind it, and the one-step dip
// would make a concavity peak deeper than any crease.
constexpr double kMaxDip = 0.03;

}  // namespace

FaceFrame face_frame(const Eigen::Vector3d& eye36, const Eigen::Vector3d& eye45,
                     const Eigen::Vector3d& mouth48, const Eigen::Vector3d& mouth54,
                     const Eigen::Vector3d& nose_tip) {
  FaceFrame f;
  const Eigen::Vector3d across = eye45 - eye36;
  const Eigen::Vector3d eyes = (eye36 + eye45) / 2, mouth = (mouth48 + mouth54) / 2;
  const double eye = across.norm();
  if (!(eye > 0)) return f;
  const Eigen::Vector3d x = across / eye;
  Eigen::Vector3d y = eyes - mouth;
  y -= y.dot(x) * x;
  if (!(y.norm() > 1e-6 * eye)) return f;
  y.normalize();
  Eigen::Vector3d z = x.cross(y);
  if (z.dot(nose_tip - eyes) < 0) z = -z;
  f.axes.row(0) = x.transpose();
  f.axes.row(1) = y.transpose();
  f.axes.row(2) = z.transpose();
  f.eye = eye;
  return f;
}

ScanFeatures detect_scan_features(const Eigen::MatrixX3d& points, const FaceFrame& frame,
                                  const Eigen::Vector3d& nose_tip) {
  ScanFeatures out;
  if (!(frame.eye > 0) || points.rows() == 0) return out;
  // The points in the face frame, relative to the fitted nose tip, in eye distances.
  const Eigen::MatrixX3d q =
      ((points.rowwise() - nose_tip.transpose()) * frame.axes.transpose()) / frame.eye;
  Eigen::Index tip = -1;
  for (Eigen::Index i = 0; i < q.rows(); ++i)
    if (q.row(i).head<2>().norm() < kNoseSearch && (tip < 0 || q(i, 2) > q(tip, 2))) tip = i;
  if (tip < 0) return out;
  out.nose_tip = points.row(tip).transpose();

  // The midline profile below the found tip: the front-most z per height step.
  const int steps = static_cast<int>(kDepth / kStep) + 1;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::vector<double> z(steps, nan);
  for (Eigen::Index i = 0; i < q.rows(); ++i) {
    const double below = q(tip, 1) - q(i, 1);
    if (std::abs(q(i, 0) - q(tip, 0)) >= kBand || below < 0 || below >= kDepth) continue;
    double& at = z[static_cast<int>(below / kStep)];
    if (std::isnan(at) || q(i, 2) > at) at = q(i, 2);
  }
  const int resolved = static_cast<int>(kResolved / kStep);
  if (std::count_if(z.begin(), z.begin() + resolved, [](double v) { return !std::isnan(v); }) <
      kMinFilled * resolved)
    return out;
  for (int k = 1; k + 1 < steps; ++k)
    if (z[k] < std::min(z[k - 1], z[k + 1]) - kMaxDip) z[k] = nan;  // NaN neighbours: false
  // Empty steps between found ones interpolated; beyond the last found one, none.
  int last = -1;
  for (int k = 0; k < steps; ++k) {
    if (std::isnan(z[k])) continue;
    for (int j = last + 1; last >= 0 && j < k; ++j)
      z[j] = z[last] + (z[k] - z[last]) * (j - last) / double(k - last);
    last = k;
  }
  const int h = static_cast<int>(std::lround(kScale / kStep));
  std::vector<double> c(steps, nan);
  for (int k = h; k + h < steps; ++k) c[k] = (z[k - h] + z[k + h]) / 2 - z[k];
  const auto peak = [&](int k) {
    return k > 0 && k + 1 < steps && !std::isnan(c[k - 1]) && !std::isnan(c[k]) &&
           !std::isnan(c[k + 1]) && c[k] >= c[k - 1] && c[k] > c[k + 1] && c[k] > kMinPeak;
  };
  int subnasale = -1;
  for (int k = 0; k < steps; ++k)
    if (k * kStep >= kSubnasale[0] && k * kStep <= kSubnasale[1] && peak(k) &&
        (subnasale < 0 || c[k] > c[subnasale]))
      subnasale = k;
  if (subnasale < 0) return out;
  // A profile step back in the points' frame: at the tip's x, the step's middle height.
  const auto profile_point = [&](int k) -> Eigen::Vector3d {
    const Eigen::Vector3d local(q(tip, 0), q(tip, 1) - (k + 0.5) * kStep, z[k]);
    return nose_tip + frame.eye * (frame.axes.transpose() * local);
  };
  out.subnasale = profile_point(subnasale);
  const auto below_gap = [&](int k) { return (k - subnasale) * kStep >= kLipGap; };
  int lip = -1;
  for (int k = subnasale + 1; k < steps && lip < 0; ++k)
    if (below_gap(k) && peak(k) && c[k] >= kMinLipConcavity) lip = k;
  if (lip < 0) return out;
  // The upper lip: the first run of convexity below the subnasale; the lower lip: the next one.
  const auto convex = [&](int k) { return !std::isnan(c[k]) && c[k] < -kLipConvexity; };
  int k = subnasale + 1;
  while (k < lip && !convex(k)) ++k;
  while (k < lip && !std::isnan(c[k]) && c[k] < 0) ++k;
  const int upper_lip_end = k;
  // The upper lip's apex: its convexity's strongest point (the lip slopes back in the face frame,
  // so its most anterior point there can be the subnasale's edge).
  int apex = -1;
  for (int j = subnasale + 1; j < upper_lip_end; ++j)
    if (convex(j) && (apex < 0 || c[j] < c[apex])) apex = j;
  if (apex >= 0) out.upper_lip = profile_point(apex);
  while (k < lip && !convex(k)) ++k;
  int between = -1;
  for (int j = upper_lip_end; k < lip && j < k; ++j)
    if (below_gap(j) && peak(j) && c[j] >= kMinLipBetween && (between < 0 || c[j] > c[between]))
      between = j;
  const int line = between >= 0 ? between : lip;
  out.lip_line_below_nose = (line + 0.5) * kStep;  // the step's middle
  out.lip_line = profile_point(line);
  return out;
}

}  // namespace tsplinemm::fit
