#include "tsplinemm/texture/mirror_texels.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/texture/sample_image.h"

namespace tsplinemm::texture {

Eigen::VectorXi mirror_vertices(const Eigen::MatrixX3d& symmetric, double tolerance) {
  if (symmetric.rows() == 0 || !symmetric.allFinite())
    throw Error("mirror_vertices: needs finite template vertices");
  const double diagonal = (symmetric.colwise().maxCoeff() - symmetric.colwise().minCoeff()).norm();
  const double tol = tolerance > 0 ? tolerance : 0.01 * diagonal;
  // Reflection in x = x̄: x -> 2 x̄ - x.
  Eigen::MatrixX3d reflected = symmetric;
  reflected.col(0) = (2 * symmetric.col(0).mean() - symmetric.col(0).array()).matrix();
  const geometry::NearestNeighbors nearest =
      geometry::PointCloudIndex(symmetric).nearest(reflected);
  Eigen::VectorXi mirror = nearest.indices;
  for (Eigen::Index i = 0; i < mirror.size(); ++i)
    if (nearest.squared_distances[i] > tol * tol) mirror[i] = -1;
  return mirror;
}

int64_t mirror_fill(TexelImage& image, const UvRaster& raster, const Eigen::MatrixXi& triangles,
                    const Eigen::MatrixXi& triangle_uvs, const Eigen::MatrixX2d& uvs,
                    const Eigen::VectorXi& mirror) {
  const int w = image.width, h = image.height;
  if (raster.width != w || raster.height != h)
    throw Error("mirror_fill: the raster and the image differ in size");
  // One texture coordinate per vertex (its first corner's), for the mirror vertices' lookup.
  const Eigen::Index vertex_count = mirror.size();
  Eigen::MatrixX2d vertex_uv(vertex_count, 2);
  std::vector<uint8_t> has_uv(vertex_count, 0);
  for (Eigen::Index t = 0; t < triangles.rows(); ++t)
    for (int k = 0; k < 3; ++k) {
      const int v = triangles(t, k), i = triangle_uvs(t, k);
      if (v < 0 || v >= vertex_count || i < 0 || has_uv[v]) continue;
      vertex_uv.row(v) = uvs.row(i);
      has_uv[v] = 1;
    }
  // The colour of texel i's mirror point from the sampled texels there; false where it has none.
  const auto mirror_colour = [&](size_t i, float out[3]) {
    const int t = raster.triangle[i];
    const double b[3] = {1.0 - raster.b1[i] - raster.b2[i], raster.b1[i], raster.b2[i]};
    double u = 0, v = 0;
    for (int k = 0; k < 3; ++k) {
      const int vertex = triangles(t, k);
      const int m = vertex >= 0 && vertex < vertex_count ? mirror[vertex] : -1;
      if (m < 0 || m >= vertex_count || !has_uv[m]) return false;
      u += b[k] * vertex_uv(m, 0);
      v += b[k] * vertex_uv(m, 1);
    }
    const double x = u * w - 0.5, y = (1 - v) * h - 0.5;
    const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
    const double ax = x - x0, ay = y - y0;
    double c[3] = {0, 0, 0}, total = 0;
    for (int dy = 0; dy < 2; ++dy)
      for (int dx = 0; dx < 2; ++dx) {
        const int px = x0 + dx, py = y0 + dy;
        if (px < 0 || py < 0 || px >= w || py >= h) continue;
        const size_t j = size_t(py) * w + px;
        if (image.state[j] != TexelImage::kSampled) continue;
        const double weight = (dx ? ax : 1 - ax) * (dy ? ay : 1 - ay);
        for (int k = 0; k < 3; ++k) c[k] += weight * image.rgb[3 * j + k];
        total += weight;
      }
    if (total < 0.5) return false;
    for (int k = 0; k < 3; ++k) out[k] = static_cast<float>(c[k] / total);
    return true;
  };
  const int64_t n = int64_t(w) * h;
  // Pass 1: the empty texels whose mirror point was seen take its colour (kSampled texels are
  // only read, the empty ones only written, so the texels do not depend on each other).
  std::vector<uint8_t> mirrored(n, 0);
  int64_t count = 0;
#pragma omp parallel for schedule(static) reduction(+ : count)
  for (int64_t i = 0; i < n; ++i) {
    if (raster.triangle[i] < 0 || image.state[i] != TexelImage::kEmpty) continue;
    float c[3];
    if (!mirror_colour(i, c)) continue;
    for (int k = 0; k < 3; ++k) image.rgb[3 * i + k] = c[k];
    mirrored[i] = 1;
    ++count;
  }
  if (count == 0) return 0;
  // Pass 2: the sides' difference where both were seen, on a grid of every `step`-th texel (it
  // varies slowly), spread over the grid by push-pull and read bilinearly at the mirrored texels.
  const int step = std::max(1, std::min(w, h) / 256);
  TexelImage difference((w + step - 1) / step, (h + step - 1) / step);
#pragma omp parallel for schedule(static)
  for (int gy = 0; gy < difference.height; ++gy)
    for (int gx = 0; gx < difference.width; ++gx) {
      const int x = std::min(w - 1, gx * step + step / 2),
                y = std::min(h - 1, gy * step + step / 2);
      const size_t i = size_t(y) * w + x, g = size_t(gy) * difference.width + gx;
      float c[3];
      if (raster.triangle[i] < 0 || image.state[i] != TexelImage::kSampled || !mirror_colour(i, c))
        continue;
      for (int k = 0; k < 3; ++k) difference.rgb[3 * g + k] = image.rgb[3 * i + k] - c[k];
      difference.state[g] = TexelImage::kSampled;
    }
  push_pull_fill(difference, std::vector<uint8_t>(difference.state.size(), 1));
  const bool offset = std::any_of(difference.state.begin(), difference.state.end(),
                                  [](uint8_t s) { return s != TexelImage::kEmpty; });
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n; ++i) {
    if (!mirrored[i]) continue;
    if (offset) {
      float d[3];
      const double u = (i % w + 0.5) / w, v = 1 - (i / w + 0.5) / h;
      sample_bilinear(difference.rgb.data(), difference.width, difference.height, u, v, 1.0, d,
                      false);
      for (int k = 0; k < 3; ++k)
        image.rgb[3 * i + k] = std::clamp(image.rgb[3 * i + k] + d[k], 0.f, 1.f);
    }
    image.state[i] = TexelImage::kMirrored;
  }
  return count;
}

}  // namespace tsplinemm::texture
