#include "tsplinemm/registration/landmark_align.h"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <cmath>
#include <string>

#include "tsplinemm/core/error.h"

namespace tsplinemm::registration {
namespace {

// RMS of the best similarity with a reflection (det R = -1): Umeyama's construction with the
// sign matrix chosen to make det(U S V^T) = -1.
double reflected_fit_rms(const Eigen::MatrixX3d& source, const Eigen::MatrixX3d& target,
                         const Eigen::VectorXd& weights, bool with_scale) {
  const double total = weights.sum();
  const Eigen::Vector3d ms = (source.transpose() * weights) / total;
  const Eigen::Vector3d mt = (target.transpose() * weights) / total;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  double variance = 0;
  for (Eigen::Index i = 0; i < source.rows(); ++i) {
    const Eigen::Vector3d ds = source.row(i).transpose() - ms;
    const Eigen::Vector3d dt = target.row(i).transpose() - mt;
    covariance += weights[i] * dt * ds.transpose();
    variance += weights[i] * ds.squaredNorm();
  }
  covariance /= total;
  variance /= total;
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(covariance,
                                              Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Vector3d signs(1, 1, 1);
  if (svd.matrixU().determinant() * svd.matrixV().determinant() > 0) signs[2] = -1;
  const Eigen::Matrix3d r = svd.matrixU() * signs.asDiagonal() * svd.matrixV().transpose();
  double scale = with_scale ? svd.singularValues().dot(signs) / variance : 1.0;
  if (!(scale > 0)) scale = 1.0;  // a degenerate reflection fit: report its rigid residual
  double sum = 0;
  for (Eigen::Index i = 0; i < source.rows(); ++i) {
    const Eigen::Vector3d mapped = scale * r * (source.row(i).transpose() - ms) + mt;
    sum += weights[i] * (mapped - target.row(i).transpose()).squaredNorm();
  }
  return std::sqrt(sum / total);
}

double fit_rms(const Similarity& transform, const Eigen::MatrixX3d& source,
               const Eigen::MatrixX3d& target, const Eigen::VectorXd& weights) {
  double sum = 0;
  for (Eigen::Index i = 0; i < source.rows(); ++i) {
    sum += weights[i] *
           (transform.apply(Eigen::Vector3d(source.row(i).transpose())) - target.row(i).transpose())
               .squaredNorm();
  }
  return std::sqrt(sum / weights.sum());
}

}  // namespace

Similarity landmark_similarity(const Eigen::MatrixX3d& model_landmarks,
                               const Eigen::MatrixX3d& scan_landmarks,
                               const LandmarkAlignOptions& options, LandmarkAlignReport* report) {
  const Eigen::Index n = model_landmarks.rows();
  if (scan_landmarks.rows() != n)
    throw Error("landmark_similarity: " + std::to_string(n) + " model landmarks but " +
                std::to_string(scan_landmarks.rows()) + " scan landmarks; pass the same set");
  if (n < 3)
    throw Error(
        "landmark_similarity: need at least 3 landmarks (e.g. both eye corners and the "
        "nose tip), got " +
        std::to_string(n));
  Eigen::VectorXd weights = options.weights;
  if (weights.size() == 0) weights = Eigen::VectorXd::Ones(n);
  if (weights.size() != n)
    throw Error("landmark_similarity: " + std::to_string(weights.size()) + " weights for " +
                std::to_string(n) + " landmarks");
  if (!(options.mirror_ratio > 0) || !(options.mirror_ratio <= 1))
    throw Error("landmark_similarity: mirror_ratio must be in (0, 1]");
  const Eigen::VectorXi& mirror = options.mirror_rows;
  if (mirror.size() != 0 && mirror.size() != n)
    throw Error("landmark_similarity: mirror_rows has " + std::to_string(mirror.size()) +
                " entries for " + std::to_string(n) + " landmarks");
  for (Eigen::Index i = 0; i < mirror.size(); ++i) {
    const int j = mirror[i];
    if (j < -1 || j >= n)
      throw Error("landmark_similarity: mirror_rows[" + std::to_string(i) +
                  "] = " + std::to_string(j) + " is not a row (use -1 for a missing counterpart)");
    if (j >= 0 && mirror[j] != i)
      throw Error("landmark_similarity: mirror_rows is not symmetric: row " + std::to_string(i) +
                  " -> " + std::to_string(j) + " but row " + std::to_string(j) + " -> " +
                  std::to_string(mirror[j]));
  }

  // The direct fit (umeyama validates finiteness, weights, count and collinearity).
  UmeyamaReport direct_report;
  Similarity direct;
  try {
    direct = umeyama(model_landmarks, scan_landmarks, options.with_scale, &weights, &direct_report);
  } catch (const Error& e) {
    throw Error(std::string("landmark_similarity: ") + e.what());
  }
  LandmarkAlignReport out;
  out.count = direct_report.used;
  out.direct_rms = direct_report.rms;

  // Reflection test, meaningful only when the model landmarks are not (nearly) planar.
  {
    const double total = weights.sum();
    const Eigen::Vector3d mean = (model_landmarks.transpose() * weights) / total;
    Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
    for (Eigen::Index i = 0; i < n; ++i) {
      const Eigen::Vector3d d = model_landmarks.row(i).transpose() - mean;
      scatter += weights[i] * d * d.transpose();
    }
    const Eigen::Vector3d extents = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(scatter)
                                        .eigenvalues()
                                        .cwiseMax(0)
                                        .cwiseSqrt();
    if (extents[0] > options.planarity_tolerance * extents[2]) {
      out.reflected_rms =
          reflected_fit_rms(model_landmarks, scan_landmarks, weights, options.with_scale);
      out.reflection_test = out.reflected_rms < options.mirror_ratio * out.direct_rms;
    }
  }

  // Swap test on the rows that have a counterpart.
  Similarity swapped;
  bool have_swapped = false;
  bool any_pair = false;
  for (Eigen::Index i = 0; i < mirror.size(); ++i) any_pair |= mirror[i] >= 0 && mirror[i] != i;
  if (any_pair) {
    Eigen::MatrixX3d swapped_scan = scan_landmarks;
    Eigen::VectorXd paired_weights = weights;
    for (Eigen::Index i = 0; i < n; ++i) {
      if (mirror[i] >= 0) {
        swapped_scan.row(i) = scan_landmarks.row(mirror[i]);
      } else {
        paired_weights[i] = 0;
      }
    }
    try {
      UmeyamaReport swap_report, paired_report;
      swapped =
          umeyama(model_landmarks, swapped_scan, options.with_scale, &paired_weights, &swap_report);
      const Similarity paired = umeyama(model_landmarks, scan_landmarks, options.with_scale,
                                        &paired_weights, &paired_report);
      have_swapped = true;
      out.swapped_rms = swap_report.rms;
      out.swap_test = swap_report.rms < options.mirror_ratio * paired_report.rms;
      (void)paired;
    } catch (const Error&) {
      // Too few paired rows for a fit of their own: the swap test is inconclusive.
    }
  }
  out.mirrored = out.reflection_test || out.swap_test;

  if (out.mirrored && options.on_mirrored == MirrorPolicy::fail) {
    throw Error(
        "landmark_similarity: the landmarks look mirrored (left and right swapped): " +
        std::string(out.swap_test
                        ? "the swapped assignment fits with RMS " + std::to_string(out.swapped_rms)
                        : "a reflection fits with RMS " + std::to_string(out.reflected_rms)) +
        " against " + std::to_string(out.direct_rms) +
        " as given; check the landmark order (subject's right first?)");
  }
  Similarity result = direct;
  Eigen::MatrixX3d matched = scan_landmarks;
  if (out.swap_test && have_swapped && options.on_mirrored == MirrorPolicy::swap) {
    result = swapped;
    out.swapped = true;
    for (Eigen::Index i = 0; i < n; ++i) {
      if (mirror[i] >= 0) matched.row(i) = scan_landmarks.row(mirror[i]);
    }
  }
  out.residuals.resize(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    out.residuals[i] = (result.apply(Eigen::Vector3d(model_landmarks.row(i).transpose())) -
                        matched.row(i).transpose())
                           .norm();
  }
  out.rms = fit_rms(result, model_landmarks, matched, weights);
  if (report) *report = std::move(out);
  return result;
}

int ibug68_mirror(int index) {
  if (index < 0 || index > 67)
    throw Error("ibug68_mirror: iBUG-68 indices are 0..67, got " + std::to_string(index));
  if (index <= 16) return 16 - index;  // jaw line, 8 = chin
  if (index <= 26) return 43 - index;  // brows 17..21 <-> 26..22
  if (index <= 30) return index;       // nose bridge
  if (index <= 35) return 66 - index;  // nostrils 31..35, 33 midline
  static const int kEyes[12] = {45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40};
  if (index <= 47) return kEyes[index - 36];  // eyes 36..41 <-> 45..42, 47, 46
  if (index <= 54) return 102 - index;        // outer upper lip 48..54
  if (index <= 59) return 114 - index;        // outer lower lip 55..59, 57 midline
  if (index <= 64) return 124 - index;        // inner upper lip 60..64
  return 132 - index;                         // inner lower lip 65..67, 66 midline
}

Eigen::VectorXi ibug68_mirror_rows(const Eigen::VectorXi& indices) {
  Eigen::VectorXi row_of = Eigen::VectorXi::Constant(68, -1);
  for (Eigen::Index i = 0; i < indices.size(); ++i) {
    const int index = indices[i];
    if (index < 0 || index > 67)
      throw Error("ibug68_mirror_rows: iBUG-68 indices are 0..67, got " + std::to_string(index));
    if (row_of[index] >= 0)
      throw Error("ibug68_mirror_rows: landmark " + std::to_string(index) + " appears twice");
    row_of[index] = static_cast<int>(i);
  }
  Eigen::VectorXi rows(indices.size());
  for (Eigen::Index i = 0; i < indices.size(); ++i) rows[i] = row_of[ibug68_mirror(indices[i])];
  return rows;
}

}  // namespace tsplinemm::registration
