#include "tsplinemm/param/lscm.h"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <string>
#include <vector>

#include "flatten_mesh.h"
#include "tsplinemm/core/error.h"

namespace tsplinemm::param {

using detail::flatten_triangle;
using detail::FlatteningInput;
using detail::LocalTriangle;
using detail::prepare_flattening;
using detail::split_into_triangles;
using detail::validate_mesh;
using detail::validate_pin_positions;
using detail::validate_pins;

Eigen::MatrixXi lscm_triangles(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces) {
  validate_mesh(vertices, faces, "lscm_triangles");
  return split_into_triangles(vertices, faces);
}

// Levy et al. 2002, Sec. 3: in each triangle's own orthonormal frame, with
// W_j = (x_{j+2} - x_{j+1}) + i (y_{j+2} - y_{j+1}) and d_T = 2 A_T, a linear map U is conformal
// iff sum_j W_j U_j = 0 (Cauchy-Riemann); LSCM minimises C(U) = sum_T |sum_j W_j U_j|^2 / d_T.
// The minimiser with U fixed at the two pins solves the normal equations H_ff U_f = -H_fp U_p.
Eigen::MatrixX2d lscm(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces, int pin_a,
                      int pin_b, const Eigen::Vector2d& uv_a, const Eigen::Vector2d& uv_b) {
  validate_mesh(vertices, faces, "lscm");
  const Eigen::Index vertex_count = vertices.rows();
  validate_pins(vertex_count, pin_a, pin_b, "lscm");
  validate_pin_positions(uv_a, uv_b, "lscm");
  const FlatteningInput input = prepare_flattening(vertices, faces, "lscm", "LSCM");
  const Eigen::MatrixXi& triangles = input.triangles;
  const std::vector<LocalTriangle>& local = input.local;
  const Eigen::Index area_triangles = input.area_triangles;

  // Unknowns: U = u + i v of every vertex but the pins.
  std::vector<int> free_index(vertex_count, -1);
  int free_count = 0;
  for (Eigen::Index v = 0; v < vertex_count; ++v)
    if (v != pin_a && v != pin_b) free_index[v] = free_count++;

  // Normal equations in complex form: the conformal energy is U^H H U with the Hermitian
  // H_jk = sum_T conj(W_j) W_k / d_T, half the size of the real (u, v) system and about three
  // times faster to factor. Only the lower triangle is stored; pinned columns move to the right
  // side.
  using Complex = std::complex<double>;
  std::vector<Eigen::Triplet<Complex>> entries;
  entries.reserve(6 * area_triangles);
  Eigen::VectorXcd rhs = Eigen::VectorXcd::Zero(free_count);
  const Complex pinned_a(uv_a.x(), uv_a.y()), pinned_b(uv_b.x(), uv_b.y());
  for (Eigen::Index t = 0; t < triangles.rows(); ++t) {
    const LocalTriangle& tri = local[t];
    if (tri.degenerate) continue;
    const Complex w[3] = {{tri.x3 - tri.x2, tri.y3}, {-tri.x3, -tri.y3}, {tri.x2, 0}};
    for (int j = 0; j < 3; ++j) {
      const int row = free_index[triangles(t, j)];
      if (row < 0) continue;
      for (int k = 0; k < 3; ++k) {
        const Complex h = std::conj(w[j]) * w[k] / tri.double_area;
        const int vertex = triangles(t, k), col = free_index[vertex];
        if (col < 0)
          rhs(row) -= h * (vertex == pin_a ? pinned_a : pinned_b);
        else if (col <= row)
          entries.emplace_back(row, col, h);
      }
    }
  }
  Eigen::SparseMatrix<Complex> hessian(free_count, free_count);
  hessian.setFromTriplets(entries.begin(), entries.end());

  // H is positive definite once two vertices of an edge-connected mesh are pinned, so a sparse
  // LDLT solves it exactly; a vanishing pivot means the mesh is not what the checks assumed.
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<Complex>> solver(hessian);
  const Eigen::VectorXd pivots = solver.info() == Eigen::Success
                                     ? Eigen::VectorXd(solver.vectorD().real())
                                     : Eigen::VectorXd();
  if (pivots.size() == 0 || !(pivots.minCoeff() > 1e-14 * pivots.maxCoeff()))
    throw Error(
        "lscm: the least-squares system is singular (is the mesh a folded or non-manifold "
        "surface?); check the mesh for duplicated or inconsistently oriented faces");
  Eigen::VectorXcd solution = solver.solve(rhs);
  // One step of iterative refinement recovers the digits lost in the factorisation.
  solution += solver.solve(rhs - hessian.selfadjointView<Eigen::Lower>() * solution);
  if (!solution.allFinite())
    throw Error(
        "lscm: the solve produced non-finite uv coordinates; check the mesh for "
        "near-degenerate faces");

  Eigen::MatrixX2d uv(vertex_count, 2);
  for (Eigen::Index v = 0; v < vertex_count; ++v) {
    if (free_index[v] >= 0)
      uv.row(v) << solution(free_index[v]).real(), solution(free_index[v]).imag();
  }
  uv.row(pin_a) = uv_a.transpose();
  uv.row(pin_b) = uv_b.transpose();
  return uv;
}

// Angle error and the quasi-conformal ratio sigma_max / sigma_min of the per-triangle Jacobian
// from its conformal / anti-conformal split, and the area ratio 3D area / uv area.
LscmDistortion lscm_distortion(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
                               const Eigen::MatrixX2d& uv) {
  validate_mesh(vertices, faces, "lscm_distortion");
  if (uv.rows() != vertices.rows())
    throw Error("lscm_distortion: uv has " + std::to_string(uv.rows()) + " rows but there are " +
                std::to_string(vertices.rows()) + " vertices; pass one uv per vertex");
  for (Eigen::Index v = 0; v < uv.rows(); ++v) {
    if (!uv.row(v).allFinite())
      throw Error("lscm_distortion: uv of vertex " + std::to_string(v) +
                  " is not finite (NaN or infinity)");
  }

  LscmDistortion result;
  result.triangles = split_into_triangles(vertices, faces);
  const Eigen::Index count = result.triangles.rows();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  result.angle_error = Eigen::VectorXd::Constant(count, nan);
  result.conformal_error = Eigen::VectorXd::Constant(count, nan);
  result.area_ratio = Eigen::VectorXd::Constant(count, nan);
  result.flipped = Eigen::Matrix<bool, Eigen::Dynamic, 1>::Constant(count, false);

  std::vector<double> area_3d(count, 0.0);
  double total_3d = 0, total_uv = 0, weighted_angle = 0, weighted_conformal = 0;
  for (Eigen::Index t = 0; t < count; ++t) {
    const int i0 = result.triangles(t, 0), i1 = result.triangles(t, 1), i2 = result.triangles(t, 2);
    const LocalTriangle tri =
        flatten_triangle(vertices.row(i0), vertices.row(i1), vertices.row(i2));
    if (tri.degenerate) {
      ++result.degenerate_count;
      continue;
    }
    const Eigen::Vector2d p[3] = {{0, 0}, {tri.x2, 0}, {tri.x3, tri.y3}};
    const Eigen::Vector2d q[3] = {uv.row(i0), uv.row(i1), uv.row(i2)};

    double angle_error = 0;
    for (int c = 0; c < 3; ++c) {
      auto corner_angle = [c](const Eigen::Vector2d* corner) {
        const Eigen::Vector2d a = corner[(c + 1) % 3] - corner[c],
                              b = corner[(c + 2) % 3] - corner[c];
        return std::atan2(std::abs(a.x() * b.y() - a.y() * b.x()), a.dot(b));
      };
      angle_error += std::abs(corner_angle(q) - corner_angle(p));
    }
    angle_error /= 3;

    // Jacobian of the linear map local 3D frame -> uv: J = [q1-q0, q2-q0] [p1-p0, p2-p0]^-1.
    Eigen::Matrix2d from, to;
    from << p[1] - p[0], p[2] - p[0];
    to << q[1] - q[0], q[2] - q[0];
    const Eigen::Matrix2d jacobian = to * from.inverse();
    const double ja = jacobian(0, 0), jb = jacobian(0, 1), jc = jacobian(1, 0), jd = jacobian(1, 1);
    // Split J into its conformal and anti-conformal parts: sigma = |E| +- |F|.
    const double conformal = 0.5 * std::hypot(ja + jd, jc - jb);
    const double anticonformal = 0.5 * std::hypot(ja - jd, jc + jb);
    const double sigma_min = std::abs(conformal - anticonformal);
    const double conformal_error = sigma_min > 0 ? (conformal + anticonformal) / sigma_min : inf;

    const double triangle_area = 0.5 * tri.double_area;
    const double uv_area = 0.5 * to.determinant();
    result.angle_error(t) = angle_error;
    result.conformal_error(t) = conformal_error;
    result.area_ratio(t) = uv_area != 0 ? triangle_area / uv_area : inf;
    result.flipped(t) = uv_area < 0;
    result.flipped_count += uv_area < 0;
    result.max_angle_error = std::max(result.max_angle_error, angle_error);
    result.max_conformal_error = std::max(result.max_conformal_error, conformal_error);
    area_3d[t] = triangle_area;
    total_3d += triangle_area;
    total_uv += std::abs(uv_area);
    weighted_angle += triangle_area * angle_error;
    weighted_conformal += triangle_area * conformal_error;
  }
  if (total_3d == 0)
    throw Error("lscm_distortion: all " + std::to_string(count) +
                " triangles have zero area; there is nothing to measure");
  result.mean_angle_error = weighted_angle / total_3d;
  result.mean_conformal_error = weighted_conformal / total_3d;
  result.area_ratio_total = total_uv > 0 ? total_3d / total_uv : inf;

  double ratio_min = inf, ratio_max = -inf, weighted_ratio = 0;
  for (Eigen::Index t = 0; t < count; ++t) {
    if (area_3d[t] == 0) continue;
    const double ratio = result.area_ratio(t) / result.area_ratio_total;
    ratio_min = std::min(ratio_min, ratio);
    ratio_max = std::max(ratio_max, ratio);
    weighted_ratio += area_3d[t] * ratio;
  }
  result.area_ratio_min = ratio_min;
  result.area_ratio_max = ratio_max;
  result.area_ratio_mean = weighted_ratio / total_3d;
  double weighted_square = 0;
  for (Eigen::Index t = 0; t < count; ++t) {
    if (area_3d[t] == 0) continue;
    const double deviation =
        result.area_ratio(t) / result.area_ratio_total - result.area_ratio_mean;
    weighted_square += area_3d[t] * deviation * deviation;
  }
  result.area_ratio_stddev = std::sqrt(weighted_square / total_3d);
  return result;
}

}  // namespace tsplinemm::param
