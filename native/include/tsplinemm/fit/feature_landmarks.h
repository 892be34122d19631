#pragma once
// Landmarks the scan's own geometry places (Sec. 3.3.3's correspondences, guided): the surface
// alone lets the template slide along the scan where its proportions differ from the scan's (a
// short columella over a tall upper lip: the template's nose base slides down the lip while the
// surface still lies on the scan). The scan's midline profile (scan_features.h), read near where
// the aligned start puts the face, fixes the subnasale, the upper lip's apex and the lip line;
// nonrigid ICP then matches them as landmarks.
#include <Eigen/Core>
#include <vector>

#include "tsplinemm/fit/fit_options.h"
#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/prepare_scan.h"

namespace tsplinemm::fit {

struct FeatureLandmarks {
  std::vector<int> ibug;     ///< the iBUG-68 index of each
  Eigen::VectorXi samples;   ///< their model samples
  Eigen::MatrixX3d targets;  ///< where the scan puts them (the prepared scan's frame)
  /// Per landmark: only the target's height along `up` counts (the lip line: the template's
  /// inner lips lie behind the crease the scan shows, at its height).
  std::vector<bool> height_only;
  Eigen::Vector3d up = Eigen::Vector3d::UnitY();  ///< the start face's up axis
};

/// The targets of `features` for `surface` (the posed samples): a height-only landmark's target
/// is its sample moved along `up` to the target's height.
Eigen::MatrixX3d feature_targets(const FeatureLandmarks& features, const Eigen::MatrixX3d& surface);

/// Where the scan-feature search (detect_scan_features) finds the nose tip on the model's mean
/// face, from its landmark 30, in that face's frame (eye-corner distances): the search runs along
/// the normal of the eyes-and-mouth plane, tilted from the head's forward, so it lands up the
/// tip's dome from the pronasale the model takes for 30. A tip found on a scan is that far from
/// where the scan's 30 is.
Eigen::Vector3d mean_tip_bias(const FitProblem& problem);

/// The subnasale (iBUG 33), the upper lip's apex (51, height only) and, where `surface`'s inner
/// lips meet (a closed mouth), the lip line (62 and 66, height only) found on the prepared scan
/// near `surface` (the posed samples, the prepared scan's frame). Landmarks in `given` (iBUG
/// indices the user placed) are left to the user's; a feature farther than options.max_shift from
/// `surface`'s is not the face's and is left out.
FeatureLandmarks find_feature_landmarks(const FitProblem& problem, const PreparedScan& prepared,
                                        const Eigen::MatrixX3d& surface,
                                        const std::vector<int>& given,
                                        const FeatureLandmarkOptions& options);

}  // namespace tsplinemm::fit
