#include "tsplinemm/registration/similarity.h"

#include <Eigen/LU>
#include <Eigen/SVD>
#include <cmath>
#include <string>

#include "tsplinemm/core/error.h"

namespace tsplinemm::registration {
namespace {

// Rank test of the cross-covariance: the second singular value must exceed this fraction of the
// first, i.e. the points must span a plane (thickness / length above ~1e-5), else the rotation
// about their line is undetermined.
constexpr double kCollinearRatio = 1e-10;

}  // namespace

Eigen::Vector3d Similarity::apply(const Eigen::Vector3d& point) const {
  return scale * (rotation * point) + translation;
}

Eigen::MatrixX3d Similarity::apply(const Eigen::MatrixX3d& points) const {
  Eigen::MatrixX3d out = (points * (scale * rotation).transpose());
  out.rowwise() += translation.transpose();
  return out;
}

Eigen::MatrixX3d Similarity::apply_to_directions(const Eigen::MatrixX3d& directions) const {
  return directions * rotation.transpose();
}

Similarity Similarity::inverse() const {
  Similarity out;
  out.scale = 1.0 / scale;
  out.rotation = rotation.transpose();
  out.translation = -(out.scale * (out.rotation * translation));
  return out;
}

Similarity Similarity::compose(const Similarity& inner) const {
  Similarity out;
  out.scale = scale * inner.scale;
  out.rotation = rotation * inner.rotation;
  out.translation = scale * (rotation * inner.translation) + translation;
  return out;
}

Eigen::Matrix4d Similarity::matrix() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = scale * rotation;
  m.topRightCorner<3, 1>() = translation;
  return m;
}

void validate_similarity(const Similarity& transform, const char* what) {
  if (!std::isfinite(transform.scale) || !(transform.scale > 0))
    throw Error(std::string(what) + ": scale must be finite and > 0, got " +
                std::to_string(transform.scale));
  if (!transform.rotation.allFinite() || !transform.translation.allFinite())
    throw Error(std::string(what) + ": rotation and translation must be finite");
  const double orthogonality =
      (transform.rotation.transpose() * transform.rotation - Eigen::Matrix3d::Identity())
          .cwiseAbs()
          .maxCoeff();
  if (orthogonality > 1e-6)
    throw Error(std::string(what) + ": rotation is not orthonormal (|R^T R - I| = " +
                std::to_string(orthogonality) + ")");
  if (transform.rotation.determinant() < 0)
    throw Error(std::string(what) + ": rotation is a reflection (det < 0)");
}

Similarity umeyama(const Eigen::MatrixX3d& source, const Eigen::MatrixX3d& target, bool with_scale,
                   const Eigen::VectorXd* weights, UmeyamaReport* report) {
  const Eigen::Index n = source.rows();
  if (target.rows() != n)
    throw Error("umeyama: source has " + std::to_string(n) + " points but target has " +
                std::to_string(target.rows()));
  if (weights && weights->size() != n)
    throw Error("umeyama: " + std::to_string(weights->size()) + " weights for " +
                std::to_string(n) + " points");
  if (!source.allFinite() || !target.allFinite())
    throw Error("umeyama: source and target must be finite");
  double total = 0;
  int used = 0;
  if (weights) {
    for (Eigen::Index i = 0; i < n; ++i) {
      const double w = (*weights)[i];
      if (!std::isfinite(w) || w < 0)
        throw Error("umeyama: weight " + std::to_string(i) + " is negative or not finite");
      total += w;
      used += w > 0;
    }
  } else {
    total = static_cast<double>(n);
    used = static_cast<int>(n);
  }
  if (used < 3)
    throw Error("umeyama: need at least 3 correspondences with positive weight, got " +
                std::to_string(used));

  Eigen::Vector3d mean_source = Eigen::Vector3d::Zero(), mean_target = Eigen::Vector3d::Zero();
  for (Eigen::Index i = 0; i < n; ++i) {
    const double w = weights ? (*weights)[i] : 1.0;
    mean_source += w * source.row(i).transpose();
    mean_target += w * target.row(i).transpose();
  }
  mean_source /= total;
  mean_target /= total;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // sum w (t - mt)(s - ms)^T / W
  double variance_source = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double w = weights ? (*weights)[i] : 1.0;
    if (w == 0) continue;
    const Eigen::Vector3d ds = source.row(i).transpose() - mean_source;
    const Eigen::Vector3d dt = target.row(i).transpose() - mean_target;
    covariance += w * dt * ds.transpose();
    variance_source += w * ds.squaredNorm();
  }
  covariance /= total;
  variance_source /= total;

  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(covariance,
                                              Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Vector3d sigma = svd.singularValues();
  if (!(variance_source > 0) || !(sigma[1] > kCollinearRatio * sigma[0]))
    throw Error(
        "umeyama: the points are collinear or coincident (in source or target), so the rotation "
        "is undetermined; use at least 3 points that span a plane");
  Eigen::Vector3d signs(1, 1, 1);
  const bool reflected = svd.matrixU().determinant() * svd.matrixV().determinant() < 0;
  if (reflected) signs[2] = -1;
  Similarity out;
  out.rotation = svd.matrixU() * signs.asDiagonal() * svd.matrixV().transpose();
  out.scale = with_scale ? sigma.dot(signs) / variance_source : 1.0;
  if (!(out.scale > 0))
    throw Error(
        "umeyama: the best similarity has no positive scale (the target is a mirror image of "
        "a degenerate source); check the correspondences");
  out.translation = mean_target - out.scale * (out.rotation * mean_source);

  if (report) {
    double sum = 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      const double w = weights ? (*weights)[i] : 1.0;
      if (w == 0) continue;
      sum += w * (out.apply(Eigen::Vector3d(source.row(i).transpose())) - target.row(i).transpose())
                     .squaredNorm();
    }
    report->rms = std::sqrt(sum / total);
    // With coplanar points (sigma_3 ~ 0) a reflection is as good as a rotation: not a sign of
    // mirrored input.
    report->reflection_corrected = reflected && sigma[2] > 1e-6 * sigma[0];
    report->used = used;
  }
  return out;
}

}  // namespace tsplinemm::registration
