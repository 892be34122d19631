// LSCM (spline/lscm.h): pins, exactness on planar meshes, quad splitting and input errors.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <complex>
#include <string>

#include "tsplinemm/core/error.h"
#include "tsplinemm/param/lscm.h"

namespace tsplinemm::spline {
namespace {

// n x n vertices on a jittered grid in the plane z = 0, as quads (q0 q1 q2 q3 counter-clockwise).
struct Grid {
  Eigen::MatrixX3d vertices;
  Eigen::MatrixXi quads;
};

Grid planar_grid(int n) {
  Grid grid;
  grid.vertices.resize(n * n, 3);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i)
      grid.vertices.row(j * n + i) << i + 0.3 * std::sin(1.7 * i + 2.3 * j),
          j + 0.3 * std::cos(2.9 * i - 1.1 * j), 0.0;
  grid.quads.resize((n - 1) * (n - 1), 4);
  for (int j = 0; j + 1 < n; ++j)
    for (int i = 0; i + 1 < n; ++i)
      grid.quads.row(j * (n - 1) + i) << j * n + i, j * n + i + 1, (j + 1) * n + i + 1,
          (j + 1) * n + i;
  return grid;
}

// Residual of the best similarity uv ~ s R p + t (complex least squares uv = c p + d).
double similarity_residual(const Eigen::MatrixX2d& planar, const Eigen::MatrixX2d& uv) {
  const Eigen::Index n = planar.rows();
  Eigen::VectorXcd p(n), q(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    p(i) = {planar(i, 0), planar(i, 1)};
    q(i) = {uv(i, 0), uv(i, 1)};
  }
  const std::complex<double> p_mean = p.mean(), q_mean = q.mean();
  p.array() -= p_mean;
  q.array() -= q_mean;
  const std::complex<double> c = p.dot(q) / p.squaredNorm();  // dot conjugates p
  return (q - c * p).norm() / q.norm();
}

TEST(Lscm, PlanarQuadGridIsASimilarityAndPinsAreExact) {
  const Grid grid = planar_grid(12);
  const Eigen::Matrix3d rotation =
      Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Eigen::MatrixX3d moved =
      (2.5 * grid.vertices * rotation.transpose()).rowwise() + Eigen::RowVector3d(4, -1, 7);
  const Eigen::Vector2d uv_a(-3.25, 1.5), uv_b(0.125, 9.0);
  const Eigen::MatrixX2d uv = param::lscm(moved, grid.quads, 13, 130, uv_a, uv_b);
  EXPECT_EQ(uv.row(13), uv_a.transpose());
  EXPECT_EQ(uv.row(130), uv_b.transpose());
  EXPECT_LT(similarity_residual(grid.vertices.leftCols<2>(), uv), 1e-10);

  const param::LscmDistortion distortion = param::lscm_distortion(moved, grid.quads, uv);
  EXPECT_EQ(distortion.triangles.rows(), 2 * grid.quads.rows());
  EXPECT_EQ(distortion.flipped_count, 0);
  EXPECT_LT(distortion.max_angle_error, 1e-8);
  EXPECT_LT(distortion.max_conformal_error - 1, 1e-8);
  EXPECT_LT(distortion.area_ratio_stddev, 1e-8);
}

TEST(Lscm, QuadsSplitAlongTheShorterDiagonal) {
  Eigen::MatrixX3d vertices(4, 3);
  vertices << 0, 0, 0, 3, 0, 0, 4, 1, 0, 1, 1, 0;  // diagonal 1-3 (length 2.2) is the short one
  Eigen::MatrixXi quad(1, 4);
  quad << 0, 1, 2, 3;
  Eigen::MatrixXi expected(2, 3);
  expected << 0, 1, 3, 1, 2, 3;
  EXPECT_EQ(param::lscm_triangles(vertices, quad), expected);
}

void expect_error(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces, int pin_a,
                  int pin_b, const std::string& fragment) {
  try {
    param::lscm(vertices, faces, pin_a, pin_b);
    ADD_FAILURE() << "no error, expected one mentioning '" << fragment << "'";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(Lscm, RejectsBadInput) {
  const Grid grid = planar_grid(4);
  expect_error(Eigen::MatrixX3d(0, 3), grid.quads, 0, 1, "vertices is empty");
  expect_error(grid.vertices, Eigen::MatrixXi(0, 4), 0, 1, "faces is empty");
  expect_error(grid.vertices, grid.quads, 0, 0, "pin two different vertices");
  expect_error(grid.vertices, grid.quads, 0, 16, "out of range");

  Eigen::MatrixX3d nan_vertices = grid.vertices;
  nan_vertices(5, 1) = std::nan("");
  expect_error(nan_vertices, grid.quads, 0, 1, "vertex 5 has a non-finite coordinate");

  Eigen::MatrixX3d extra(grid.vertices.rows() + 1, 3);
  extra << grid.vertices, 9, 9, 9;
  expect_error(extra, grid.quads, 0, 1, "vertex 16 is not used");

  Eigen::MatrixX3d two(6, 3);
  two << 0, 0, 0, 1, 0, 0, 0, 1, 0, 5, 0, 0, 6, 0, 0, 5, 1, 0;
  Eigen::MatrixXi two_faces(2, 3);
  two_faces << 0, 1, 2, 3, 4, 5;
  expect_error(two, two_faces, 0, 3, "disconnected");

  Eigen::MatrixX3d line(3, 3);
  line << 0, 0, 0, 1, 0, 0, 2, 0, 0;
  Eigen::MatrixXi line_face(1, 3);
  line_face << 0, 1, 2;
  expect_error(line, line_face, 0, 1, "zero area");

  EXPECT_THROW(param::lscm(grid.vertices, grid.quads, 0, 1, {2, 2}, {2, 2}), Error);
}

}  // namespace
}  // namespace tsplinemm::spline
