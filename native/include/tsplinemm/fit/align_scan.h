#pragma once
// π, the similarity that places the model on the scan (Sec. 3.3.1, Eq. 7): from the landmarks
// (Umeyama) or, without them, the automatic start (with a search over common axis conventions),
// then robust ICP and the "is it a face" check.
#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "tsplinemm/fit/fit_options.h"
#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/fit_report.h"
#include "tsplinemm/fit/prepare_scan.h"
#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/registration/align.h"
#include "tsplinemm/registration/similarity.h"

namespace tsplinemm::fit {

struct ScanAlignment {
  registration::Similarity pose;  ///< model frame -> the prepared scan's normalised frame
  bool with_landmarks = false;
  /// The landmarks the model has samples for: those samples and their targets (normalised frame).
  Eigen::VectorXi landmark_samples;
  Eigen::MatrixX3d landmark_targets;
  registration::IcpReport icp;  ///< the robust ICP that ended the alignment
  IcpSummary icp_summary;
  std::optional<double> landmark_rms;
  std::optional<AutoAlignmentSummary> auto_alignment;
};

/// A scan's up and forward axes (the head's, in the scan's frame).
struct ScanAxes {
  Eigen::Vector3d up, forward;
};

/// The axes a landmark-free alignment tries: options.up / options.forward first, then with
/// try_common_axes the reversed forward axis, a depth camera's own frame (-Y up, -Z forward) and
/// Z-up exports facing -Y or +Y (those equal to the first left out).
std::vector<ScanAxes> candidate_axes(const AlignmentOptions& options);

/// Aligns the model's mean face to the prepared scan. Throws Error with a message a user can
/// act on for wrong landmarks (missing, mirrored, off the scan) and for scans that are no face.
/// Without landmarks a point cloud's normals are turned toward the axes that found the face.
ScanAlignment align_scan(const FitProblem& problem, PreparedScan& prepared,
                         const io::Landmarks* landmarks, const AlignmentOptions& options);

/// The rows of (validated) landmarks the model has samples for, in order: ScanAlignment's
/// landmark_samples are problem.landmark_samples at their indices.
std::vector<int> modelled_landmarks(const FitProblem& problem, const io::Landmarks& landmarks);

/// What to tell a user whose scan did not look like a face.
std::string not_a_face_hint(bool with_landmarks);

}  // namespace tsplinemm::fit
