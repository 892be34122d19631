#include "tsplinemm/fit/baselines.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <array>
#include <vector>

#include "tsplinemm/geometry/mesh_edges.h"
#include "tsplinemm/model/shape_units.h"

namespace tsplinemm::fit {
namespace {

// Blanz & Vetter's segments (1999, Sec. 3: eyes, nose, mouth and the surrounding region) from
// the shape units: the eye-and-brow bands, the nose, the lips with the chin below them, the rest.
// Per shape unit A, B1, B2, C, D1, D2, E, F, G.
constexpr int kBlanzVetterSegmentCount = 4;
constexpr std::array<int, model::kShapeUnitCount> kBlanzVetterSegment = {3, 0, 0, 1, 3, 3, 2, 2, 3};

}  // namespace

VertexBaseline::VertexBaseline(const FitProblem& problem, Segments segments, bool expressions)
    : problem_(problem) {
  const model::Model& m = *problem.model;
  const int samples = static_cast<int>(problem.basis.rows());
  mean_ = problem.basis * m.mean;
  n_id_ = m.identity_modes();
  n_ex_ = expressions ? m.expression_modes() : 0;
  modes_.resize(3 * samples, n_id_ + n_ex_);
  for (int k = 0; k < n_id_ + n_ex_; ++k) {
    const Eigen::MatrixX3d mode =
        problem.basis * (k < n_id_ ? model::basis_mode(m.identity_basis, k)
                                   : model::basis_mode(m.expression_basis, k - n_id_));
    for (int v = 0; v < samples; ++v) modes_.block<3, 1>(3 * v, k) = mode.row(v).transpose();
  }
  const int segs = segments == Segments::none          ? 1
                   : segments == Segments::shape_units ? model::kShapeUnitCount
                                                       : kBlanzVetterSegmentCount;
  blend_ = Eigen::MatrixXd::Zero(samples, segs);
  for (int v = 0; v < samples; ++v) {
    int segment = 0;  // the global model's one segment needs no unit lookup
    if (segments != Segments::none) {
      const int unit =
          model::shape_unit_at(m.template_params.row(v).transpose(), m.landmark_params);
      segment = segments == Segments::shape_units ? unit : kBlanzVetterSegment[unit];
    }
    blend_(v, segment) = 1;
  }
  if (segments != Segments::none) smooth_blend(6);
}

SurfaceState VertexBaseline::solve(const Eigen::MatrixX3d& targets, const Eigen::VectorXd& weights,
                                   double prior) const {
  const int samples = static_cast<int>(mean_.rows());
  const int modes = n_id_ + n_ex_;
  SurfaceState s;
  s.full = Eigen::MatrixX3d::Zero(samples, 3);
  s.identity = Eigen::MatrixX3d::Zero(samples, 3);
  s.alpha = Eigen::MatrixXd::Zero(n_id_, blend_.cols());
  s.beta = Eigen::MatrixXd::Zero(n_ex_, blend_.cols());
  for (int g = 0; g < blend_.cols(); ++g) {
    std::vector<int> rows;
    for (int v = 0; v < samples; ++v)
      if (blend_(v, g) > 0) rows.push_back(v);
    Eigen::MatrixXd a(3 * rows.size(), modes);
    Eigen::VectorXd r(3 * rows.size()), w(3 * rows.size());
    for (size_t k = 0; k < rows.size(); ++k) {
      a.middleRows<3>(3 * k) = modes_.middleRows<3>(3 * rows[k]);
      r.segment<3>(3 * k) = (targets.row(rows[k]) - mean_.row(rows[k])).transpose();
      w.segment<3>(3 * k).setConstant(weights(rows[k]) * blend_(rows[k], g));
    }
    Eigen::MatrixXd normal = a.transpose() * w.asDiagonal() * a;
    normal.diagonal().array() += prior * std::max(1e-300, normal.diagonal().mean());
    const Eigen::VectorXd x = normal.ldlt().solve(a.transpose() * w.asDiagonal() * r);
    s.alpha.col(g) = x.head(n_id_);
    if (n_ex_) s.beta.col(g) = x.tail(n_ex_);
    const Eigen::VectorXd full = modes_ * x, ident = modes_.leftCols(n_id_) * x.head(n_id_);
    for (int v = 0; v < samples; ++v) {
      s.full.row(v) += blend_(v, g) * full.segment<3>(3 * v).transpose();
      s.identity.row(v) += blend_(v, g) * ident.segment<3>(3 * v).transpose();
    }
  }
  s.full += mean_;
  s.identity += mean_;
  return s;
}

// Diffuses the segment indicators over the sample mesh so neighbouring segments overlap and
// blend at their borders (Blanz & Vetter 1999, Sec. 3 "segmented morphable model").
void VertexBaseline::smooth_blend(int iterations) {
  const Eigen::MatrixX2i edges = geometry::mesh_edges(problem_.sample_faces, blend_.rows());
  for (int it = 0; it < iterations; ++it) {
    Eigen::MatrixXd sum = blend_;
    Eigen::VectorXd count = Eigen::VectorXd::Ones(blend_.rows());
    for (int e = 0; e < edges.rows(); ++e) {
      sum.row(edges(e, 0)) += blend_.row(edges(e, 1));
      sum.row(edges(e, 1)) += blend_.row(edges(e, 0));
      count(edges(e, 0)) += 1;
      count(edges(e, 1)) += 1;
    }
    blend_ = sum.array().colwise() / count.array();
  }
}

}  // namespace tsplinemm::fit
