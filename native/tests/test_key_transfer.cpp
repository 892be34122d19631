// The key transfer's binding geometry: normal agreement between facing sheets, the falloff, the
// offset carried along the keyed normal, the target's reversed winding.
#include <gtest/gtest.h>

#include <cmath>

#include "tsplinemm/core/error.h"
#include "tsplinemm/transfer/bind_surface.h"
#include "tsplinemm/transfer/transfer_keys.h"

namespace tsplinemm::transfer {
namespace {

// An n x n grid over [x0, x0 + size]² at height z, its triangles wound to face +z (or -z).
struct Grid {
  Eigen::MatrixX3d vertices;
  Eigen::MatrixXi faces;
};

Grid grid(int n, double size, double z, bool up = true, double x0 = 0, double shear = 0) {
  Grid g;
  g.vertices.resize(n * n, 3);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const double x = x0 + size * i / (n - 1), y = x0 + size * j / (n - 1);
      g.vertices.row(j * n + i) << x + shear * y, y, z;
    }
  g.faces.resize(2 * (n - 1) * (n - 1), 3);
  int f = 0;
  for (int j = 0; j + 1 < n; ++j)
    for (int i = 0; i + 1 < n; ++i) {
      const int a = j * n + i, b = a + 1, c = a + n + 1, d = a + n;
      if (up) {
        g.faces.row(f++) << a, b, c;
        g.faces.row(f++) << a, c, d;
      } else {
        g.faces.row(f++) << a, c, b;
        g.faces.row(f++) << a, d, c;
      }
    }
  return g;
}

// Two grids as one mesh.
Grid join(const Grid& a, const Grid& b) {
  Grid g;
  g.vertices.resize(a.vertices.rows() + b.vertices.rows(), 3);
  g.vertices << a.vertices, b.vertices;
  g.faces.resize(a.faces.rows() + b.faces.rows(), 3);
  g.faces << a.faces, (b.faces.array() + static_cast<int>(a.vertices.rows())).matrix();
  return g;
}

TEST(BindSurface, FacingSheetsBindByNormalNotByDistance) {
  // Patch A at z = 0 faces up, sheet B at z = 0.1 faces down (two lips pressed together). A
  // target sheet at z = 0.04 facing down is nearer to A where A is, but belongs to B.
  const Grid surface = join(grid(6, 0.5, 0, true), grid(11, 1, 0.1, false));
  const Grid target = grid(9, 0.9, 0.04, false, 0.05, 0.05);
  std::vector<Eigen::MatrixX3d> keys(1, Eigen::MatrixX3d::Zero(surface.vertices.rows(), 3));
  keys[0].topRows(36).col(0).setConstant(1);       // A moves +x
  keys[0].bottomRows(121).col(0).setConstant(-1);  // B moves -x
  BindOptions options;
  options.full_distance = 0.5;
  options.zero_distance = 1;
  const BindResult bound =
      bind_to_surface(surface.vertices, surface.faces, {}, target.vertices, target.faces, options);
  EXPECT_FALSE(bound.report.reversed_normals);
  EXPECT_EQ(bound.report.normal_fallbacks, 0);
  for (int i = 0; i < target.vertices.rows(); ++i) {
    EXPECT_GE(bound.binding.triangle[i], 50) << "vertex " << i;
    EXPECT_NEAR(bound.binding.distance[i], 0.06, 1e-9);
  }
  const auto deltas = transfer_deltas(surface.vertices, surface.faces, bound.binding, keys);
  for (int i = 0; i < target.vertices.rows(); ++i)
    EXPECT_NEAR(deltas[0](i, 0), -1, 1e-9) << "vertex " << i;
}

TEST(BindSurface, ReversedTargetWindingIsTakenReversed) {
  const Grid surface = join(grid(6, 0.5, 0, true), grid(11, 1, 0.1, false));
  const Grid target = grid(9, 0.9, 0.04, true, 0.05, 0.05);  // faces +z: wound the other way
  BindOptions options;
  options.full_distance = 0.5;
  options.zero_distance = 1;
  const BindResult bound =
      bind_to_surface(surface.vertices, surface.faces, {}, target.vertices, target.faces, options);
  EXPECT_TRUE(bound.report.reversed_normals);
  for (int i = 0; i < target.vertices.rows(); ++i) EXPECT_GE(bound.binding.triangle[i], 50);
}

TEST(BindSurface, FalloffIsFullNearNoneFarAndSmoothBetween) {
  const Grid surface = grid(11, 1, 0);
  Eigen::MatrixX3d target(40, 3);
  for (int i = 0; i < 40; ++i) target.row(i) << 0.5, 0.5, 0.05 * i;  // 0 .. 1.95 above
  std::vector<Eigen::MatrixX3d> keys(1, Eigen::MatrixX3d::Zero(surface.vertices.rows(), 3));
  keys[0].col(1).setConstant(1);  // the sheet slides along +y
  BindOptions options;
  options.full_distance = 0.3;
  options.zero_distance = 1.2;
  const BindResult bound =
      bind_to_surface(surface.vertices, surface.faces, {}, target, {}, options);
  const auto deltas = transfer_deltas(surface.vertices, surface.faces, bound.binding, keys);
  for (int i = 0; i < 40; ++i) {
    const double d = 0.05 * i, w = bound.binding.weight[i];
    EXPECT_NEAR(bound.binding.distance[i], d, 1e-12);
    if (d <= 0.3) EXPECT_EQ(w, 1);
    if (d >= 1.2) EXPECT_EQ(w, 0);
    if (i > 0) EXPECT_LE(w, bound.binding.weight[i - 1]);
    EXPECT_NEAR(deltas[0](i, 1), w, 1e-12);
    EXPECT_EQ(deltas[0](i, 0), 0);
  }
  EXPECT_EQ(bound.report.bound, 24);  // d < 1.2: i = 0..23
  EXPECT_NEAR(bound.report.max_distance, 1.15, 1e-12);
}

TEST(TransferDeltas, OffsetFollowsTheKeyedNormalOfARigidTurn) {
  // A key that turns the sheet rigidly about the y axis moves a point held above it rigidly too:
  // the surface delta at its foot plus its offset turned with the normal.
  const Grid surface = grid(21, 1, 0);
  const double angle = 0.4;
  Eigen::Matrix3d turn;
  turn << std::cos(angle), 0, std::sin(angle), 0, 1, 0, -std::sin(angle), 0, std::cos(angle);
  std::vector<Eigen::MatrixX3d> keys{(surface.vertices * turn.transpose()) - surface.vertices};
  Eigen::MatrixX3d target(3, 3);
  target << 0.3, 0.4, 0.1, 0.55, 0.5, 0.2, 0.7, 0.25, -0.15;
  BindOptions options;
  options.full_distance = 1;
  options.zero_distance = 2;
  const BindResult bound =
      bind_to_surface(surface.vertices, surface.faces, {}, target, {}, options);
  const auto deltas = transfer_deltas(surface.vertices, surface.faces, bound.binding, keys);
  for (int i = 0; i < 3; ++i) {
    const Eigen::RowVector3d expected = target.row(i) * turn.transpose() - target.row(i);
    EXPECT_LT((deltas[0].row(i) - expected).norm(), 1e-9) << "point " << i;
  }
}

TEST(TransferDeltas, RefusesKeysOfAnotherSize) {
  const Grid surface = grid(5, 1, 0);
  const BindResult bound =
      bind_to_surface(surface.vertices, surface.faces, {}, surface.vertices, surface.faces);
  EXPECT_THROW(transfer_deltas(surface.vertices, surface.faces, bound.binding,
                               {Eigen::MatrixX3d::Zero(3, 3)}),
               Error);
}

}  // namespace
}  // namespace tsplinemm::transfer
