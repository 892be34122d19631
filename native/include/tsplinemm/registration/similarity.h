#pragma once
// Similarity transforms x -> s R x + t (the pose pi of Peng et al. 2017, Eq. 7) and their
// closed-form least-squares estimate from point correspondences (Umeyama, "Least-squares
// estimation of transformation parameters between two point patterns", IEEE PAMI 13(4), 1991).
#include <Eigen/Core>

namespace tsplinemm::registration {

/// x -> scale * rotation * x + translation, with scale > 0 and rotation a proper rotation.
struct Similarity {
  double scale = 1.0;
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  /// The transform of one point.
  Eigen::Vector3d apply(const Eigen::Vector3d& point) const;
  /// The transform of every row of an N x 3 array.
  Eigen::MatrixX3d apply(const Eigen::MatrixX3d& points) const;
  /// Directions (normals) rotated only: rows of `directions` times rotation^T.
  Eigen::MatrixX3d apply_to_directions(const Eigen::MatrixX3d& directions) const;
  /// The inverse transform x -> (1/s) R^T (x - t).
  Similarity inverse() const;
  /// this o inner: x -> this(inner(x)).
  Similarity compose(const Similarity& inner) const;
  /// The 4 x 4 homogeneous matrix [s R, t; 0 0 0 1].
  Eigen::Matrix4d matrix() const;
};

/// Checks that a similarity is usable: finite, scale > 0, rotation orthonormal with det +1
/// (to 1e-6).
/// @param transform the transform to check.
/// @param what      how to name it in the error message.
/// @throws tsplinemm::Error naming the violation.
void validate_similarity(const Similarity& transform, const char* what);

/// What umeyama found besides the transform.
struct UmeyamaReport {
  /// Weighted RMS of |T(source_i) - target_i| after the fit.
  double rms = 0;
  /// True when the best orthogonal map was a reflection (det < 0), so the fit was forced to the
  /// best proper rotation (Umeyama's S = diag(1, 1, -1)); with non-coplanar points this
  /// usually means mirrored correspondences (left and right swapped).
  bool reflection_corrected = false;
  /// Number of correspondences with a positive weight.
  int used = 0;
};

/// Least-squares similarity (or rigid) transform with T(source_i) ~ target_i, minimising
/// sum_i w_i |s R source_i + t - target_i|^2 (Umeyama 1991, Eqs. 40-42, with weighted means and
/// covariance). The result is always a proper rotation (never a reflection).
/// @param source     N x 3 points.
/// @param target     N x 3 points, row i corresponding to source row i.
/// @param with_scale estimate s (true) or keep s = 1 (rigid).
/// @param weights    N non-negative weights, or null for all ones.
/// @param report     receives residual and reflection information when not null.
/// @return the transform mapping source onto target.
/// @throws tsplinemm::Error for mismatched sizes, non-finite values, negative weights, fewer than
///         three points with positive weight, or collinear (or coincident) points.
Similarity umeyama(const Eigen::MatrixX3d& source, const Eigen::MatrixX3d& target,
                   bool with_scale = true, const Eigen::VectorXd* weights = nullptr,
                   UmeyamaReport* report = nullptr);

}  // namespace tsplinemm::registration
