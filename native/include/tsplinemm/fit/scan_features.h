#pragma once
// Features whose place the scan's own geometry defines, found near where a fit put them, so the
// reliability check can compare the features themselves (a fit can lie on the scan and still have
// slid over it). Everything is measured in the fitted face's frame (face_frame), in eye-corner
// distances:
//  - the nose tip: the scan's most prominent point along the face's forward axis within
//    kNoseSearch of the fitted nose tip (measured across that axis);
//  - the lip line (stomion): on the scan's midline profile below that nose tip (the front-most
//    point z(y) per height step in a narrow band about the tip's x; a step whose point lies far
//    behind both neighbours' is taken as empty: a hole's far wall, not the profile), the concavity
//    c(y) = (z(y - h) + z(y + h)) / 2 - z(y) peaks at the subnasale (the strongest peak just below
//    the nose), at the lip line and at the mentolabial sulcus: the lip line is the first peak of
//    at least kMinLipConcavity below the subnasale, or a shallower one (kMinLipBetween) above it
//    that lies between the lips' convexities (the first two runs of c < -kLipConvexity below the
//    subnasale; closed lips can meet in a crease shallower than the sulcus). A crease between
//    closed lips and a gap the scanner bridged both make it; a scan too coarse to resolve it
//    (fewer than half the profile's steps hold a point) has none.
//  - the upper lip (labrale superius): the strongest convexity of the upper lip's run above the
//    lip line.
#include <Eigen/Core>
#include <optional>

namespace tsplinemm::fit {

/// A frame on a (fitted) face: rows of `axes` x (eye corner 36 -> 45), y (up, from the mouth to
/// the eyes), z (forward, toward the nose tip); `eye` the outer-eye-corner distance.
struct FaceFrame {
  Eigen::Matrix3d axes = Eigen::Matrix3d::Identity();
  double eye = 0;
};

/// The frame of a face from its landmarks (outer eye corners 36 / 45, mouth corners 48 / 54,
/// nose tip 30); eye = 0 when they are degenerate.
FaceFrame face_frame(const Eigen::Vector3d& eye36, const Eigen::Vector3d& eye45,
                     const Eigen::Vector3d& mouth48, const Eigen::Vector3d& mouth54,
                     const Eigen::Vector3d& nose_tip);

struct ScanFeatures {
  std::optional<Eigen::Vector3d> nose_tip;  ///< the scan point found (the points' frame)
  /// Height of the lip line below the found nose tip (eye-corner distances, along the frame's y).
  std::optional<double> lip_line_below_nose;
  /// The profile's points at the subnasale and at the lip line (the points' frame).
  std::optional<Eigen::Vector3d> subnasale, lip_line;
  /// The upper lip's apex on the profile (labrale superius, where the vermilion border crosses the
  /// midline), found with the lip line.
  std::optional<Eigen::Vector3d> upper_lip;
};

/// The scan's nose tip and lip line near a face with `frame` whose nose tip is at `nose_tip`
/// (`points` and `nose_tip` in the same frame).
ScanFeatures detect_scan_features(const Eigen::MatrixX3d& points, const FaceFrame& frame,
                                  const Eigen::Vector3d& nose_tip);

}  // namespace tsplinemm::fit
