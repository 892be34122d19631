// The texture bake's texel steps: UV rasterisation, push-pull fill, dilation.
#include <gtest/gtest.h>

#include <cmath>

#include "tsplinemm/texture/fill_texels.h"
#include "tsplinemm/texture/mirror_texels.h"
#include "tsplinemm/texture/uv_raster.h"

namespace tsplinemm::texture {
namespace {

TEST(UvRaster, TwoTrianglesCoverTheSquareOnceWithExactBarycentrics) {
  Eigen::MatrixX2d uvs(4, 2);
  uvs << 0, 0, 1, 0, 1, 1, 0, 1;
  Eigen::MatrixXi triangles(2, 3);
  triangles << 0, 1, 2, 0, 2, 3;
  const int n = 37;  // odd: texel centres fall on the shared diagonal
  const UvRaster raster = rasterize_uvs(uvs, triangles, n, n);
  EXPECT_EQ(raster.covered(), n * n);  // no gap, and the diagonal's texels in one triangle
  for (int y = 0; y < n; ++y)
    for (int x = 0; x < n; ++x) {
      const size_t i = size_t(y) * n + x;
      const int t = raster.triangle[i];
      const double b1 = raster.b1[i], b2 = raster.b2[i], b0 = 1 - b1 - b2;
      EXPECT_GE(std::min({b0, b1, b2}), -1e-6);
      const Eigen::Vector2d uv = b0 * uvs.row(triangles(t, 0)) + b1 * uvs.row(triangles(t, 1)) +
                                 b2 * uvs.row(triangles(t, 2));
      EXPECT_NEAR(uv[0], (x + 0.5) / n, 1e-6);
      EXPECT_NEAR(uv[1], 1 - (y + 0.5) / n, 1e-6);
    }
}

TEST(UvRaster, SkipsTrianglesWithoutUvsAndOutsideTheImage) {
  Eigen::MatrixX2d uvs(3, 2);
  uvs << 1.2, 0, 1.9, 0, 1.5, 0.8;  // tile 1002: nothing in the image
  Eigen::MatrixXi triangles(2, 3);
  triangles << 0, 1, 2, 0, -1, 2;
  EXPECT_EQ(rasterize_uvs(uvs, triangles, 16, 16).covered(), 0);
}

TexelImage ramp_with_hole(int n, int hole_from, int hole_to) {
  TexelImage image(n, n);
  for (int y = 0; y < n; ++y)
    for (int x = 0; x < n; ++x) {
      const size_t i = size_t(y) * n + x;
      image.rgb[3 * i] = float(x) / n;
      image.rgb[3 * i + 1] = 0.25f;
      image.rgb[3 * i + 2] = float(y) / n;
      const bool hole = x >= hole_from && x < hole_to && y >= hole_from && y < hole_to;
      image.state[i] = hole ? TexelImage::kEmpty : TexelImage::kSampled;
    }
  return image;
}

TEST(PushPull, FillsAHoleInASmoothImageCloseToIt) {
  const int n = 64;
  TexelImage image = ramp_with_hole(n, 20, 36);
  push_pull_fill(image, std::vector<uint8_t>(n * n, 1));
  double worst = 0;
  for (int y = 20; y < 36; ++y)
    for (int x = 20; x < 36; ++x) {
      const size_t i = size_t(y) * n + x;
      ASSERT_EQ(image.state[i], TexelImage::kFilled);
      worst = std::max({worst, std::abs(image.rgb[3 * i] - double(x) / n),
                        std::abs(image.rgb[3 * i + 1] - 0.25),
                        std::abs(image.rgb[3 * i + 2] - double(y) / n)});
    }
  EXPECT_LT(worst, 0.06);  // a linear ramp across a 16-texel hole, within a quarter of its span
  EXPECT_LT(std::abs(image.rgb[3 * (28 * n + 28) + 1] - 0.25f), 1e-5);  // constants stay
}

TEST(PushPull, LeavesTexelsOutsideTheRegionAlone) {
  const int n = 32;
  TexelImage image = ramp_with_hole(n, 8, 24);
  std::vector<uint8_t> region(n * n, 1);
  region[16 * n + 16] = 0;
  push_pull_fill(image, region);
  EXPECT_EQ(image.state[16 * n + 16], TexelImage::kEmpty);
  EXPECT_EQ(image.state[16 * n + 17], TexelImage::kFilled);
}

TEST(Dilate, PadsExactlyTheGivenWidthWithTheEdgeColour) {
  const int n = 40;
  TexelImage image(n, n);
  for (int y = 10; y < 20; ++y)
    for (int x = 10; x < 20; ++x) {
      const size_t i = size_t(y) * n + x;
      image.state[i] = TexelImage::kSampled;
      image.rgb[3 * i] = 0.5f;
    }
  dilate(image, 3);
  for (int y = 0; y < n; ++y)
    for (int x = 0; x < n; ++x) {
      const int reach = std::max({10 - x, x - 19, 10 - y, y - 19, 0});  // Chebyshev distance
      const size_t i = size_t(y) * n + x;
      if (reach == 0) continue;
      EXPECT_EQ(image.state[i], reach <= 3 ? TexelImage::kPadded : TexelImage::kEmpty)
          << x << "," << y;
      if (reach <= 3) EXPECT_FLOAT_EQ(image.rgb[3 * i], 0.5f);
    }
}

TEST(MirrorVertices, PairsReflectionsKeepsThePlaneAndRefusesStrays) {
  // Symmetric about x = 3 (the mean x): two pairs and two vertices on the plane; then one of
  // those moved off it, so that its reflection lands 1.5 from any vertex.
  Eigen::MatrixX3d v(6, 3);
  v << 1, 0, 0, 5, 0, 0, 2, 1, 0, 4, 1, 0, 3, 2, 0, 3, 9, 4;
  const Eigen::VectorXi m = mirror_vertices(v, 0.5);
  EXPECT_EQ(m[0], 1);
  EXPECT_EQ(m[1], 0);
  EXPECT_EQ(m[2], 3);
  EXPECT_EQ(m[3], 2);
  EXPECT_EQ(m[4], 4);
  EXPECT_EQ(m[5], 5);  // on the plane too
  v(5, 0) = 3.9;       // the mean x is now 3.15: the reflection is at x = 2.4
  const Eigen::VectorXi n = mirror_vertices(v, 0.5);
  EXPECT_EQ(n[5], -1);
}

}  // namespace
}  // namespace tsplinemm::texture
