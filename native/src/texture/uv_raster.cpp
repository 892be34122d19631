#include "tsplinemm/texture/uv_raster.h"

#include <algorithm>
#include <cmath>

#include "tsplinemm/core/error.h"

namespace tsplinemm::texture {

int64_t UvRaster::covered() const {
  return std::count_if(triangle.begin(), triangle.end(), [](int32_t t) { return t >= 0; });
}

namespace {

// Edge functions in texel space (x right, y down): a texel centre belongs to a triangle when
// every edge function is positive, or zero on a top or left edge (the usual fill rule, so
// triangles sharing an edge never both or neither take a texel on it).
// Draws triangle f into rows [band_y0, band_y1] of the raster.
void draw_triangle(const Eigen::MatrixX2d& uvs, const Eigen::MatrixXi& triangles, Eigen::Index f,
                   int band_y0, int band_y1, UvRaster& raster) {
  const int width = raster.width, height = raster.height;
  if ((triangles.row(f).array() < 0).any()) return;
  double x[3], y[3];
  for (int c = 0; c < 3; ++c) {
    x[c] = uvs(triangles(f, c), 0) * width;
    y[c] = (1.0 - uvs(triangles(f, c), 1)) * height;
  }
  if (std::floor(std::min({y[0], y[1], y[2]}) - 0.5) > band_y1 ||
      std::ceil(std::max({y[0], y[1], y[2]})) < band_y0)
    return;
  double area = (x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0]);
  if (!(std::abs(area) > 0)) return;
  // Orient counter-clockwise in (x, y-down) so each edge function is >= 0 inside.
  int order[3] = {0, 1, 2};
  if (area < 0) {
    std::swap(order[1], order[2]);
    area = -area;
  }
  const double X[3] = {x[order[0]], x[order[1]], x[order[2]]};
  const double Y[3] = {y[order[0]], y[order[1]], y[order[2]]};
  // Edge k runs from corner k+1 to k+2; its function is the weight of corner k (times area).
  bool top_left[3];
  for (int k = 0; k < 3; ++k) {
    const double dx = X[(k + 2) % 3] - X[(k + 1) % 3], dy = Y[(k + 2) % 3] - Y[(k + 1) % 3];
    top_left[k] = (dy == 0 && dx < 0) || dy > 0;
  }
  const int x0 = std::max(0, static_cast<int>(std::floor(std::min({X[0], X[1], X[2]}) - 0.5)));
  const int x1 = std::min(width - 1, static_cast<int>(std::ceil(std::max({X[0], X[1], X[2]}))));
  const int y0 =
      std::max(band_y0, static_cast<int>(std::floor(std::min({Y[0], Y[1], Y[2]}) - 0.5)));
  const int y1 = std::min(band_y1, static_cast<int>(std::ceil(std::max({Y[0], Y[1], Y[2]}))));
  for (int py = y0; py <= y1; ++py) {
    const double cy = py + 0.5;
    for (int px = x0; px <= x1; ++px) {
      const double cx = px + 0.5;
      double w[3];
      bool inside = true;
      for (int k = 0; k < 3 && inside; ++k) {
        const int a = (k + 1) % 3, b = (k + 2) % 3;
        w[k] = (X[b] - X[a]) * (cy - Y[a]) - (Y[b] - Y[a]) * (cx - X[a]);
        inside = w[k] > 0 || (w[k] == 0 && top_left[k]);
      }
      if (!inside) continue;
      const size_t i = static_cast<size_t>(py) * width + px;
      if (raster.triangle[i] >= 0) continue;
      raster.triangle[i] = static_cast<int32_t>(f);
      double weight[3];
      for (int k = 0; k < 3; ++k) weight[order[k]] = w[k] / area;
      raster.b1[i] = static_cast<float>(weight[1]);
      raster.b2[i] = static_cast<float>(weight[2]);
    }
  }
}

}  // namespace

UvRaster rasterize_uvs(const Eigen::MatrixX2d& uvs, const Eigen::MatrixXi& triangles, int width,
                       int height) {
  if (width < 1 || height < 1) throw Error("the texture size must be at least 1 x 1");
  UvRaster raster;
  raster.width = width;
  raster.height = height;
  const size_t texels = static_cast<size_t>(width) * height;
  raster.triangle.assign(texels, -1);
  raster.b1.assign(texels, 0.f);
  raster.b2.assign(texels, 0.f);
  // Bands of rows in parallel, each drawing every triangle that reaches it in order (so the
  // first of overlapping triangles keeps a texel, as drawn one by one).
  const int bands = std::min(height, 64);
#pragma omp parallel for schedule(dynamic, 1)
  for (int band = 0; band < bands; ++band) {
    const int band_y0 = int(int64_t(height) * band / bands);
    const int band_y1 = int(int64_t(height) * (band + 1) / bands) - 1;
    for (Eigen::Index f = 0; f < triangles.rows(); ++f)
      draw_triangle(uvs, triangles, f, band_y0, band_y1, raster);
  }
  return raster;
}

}  // namespace tsplinemm::texture
