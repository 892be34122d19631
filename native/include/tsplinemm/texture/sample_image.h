#pragma once
// Bilinear lookup of a texture at OBJ texture coordinates (v up), repeating outside 0-1 as
// textures do by default, or clamped to the edge texels.
#include <algorithm>
#include <cmath>

namespace tsplinemm::texture {

/// Bilinear colour of a row-major 3-channel image (row 0 at the top) at (u, v), scaled by
/// `scale` (1/255 for 8-bit images); texel centres at ((x + 0.5) / W, 1 - (y + 0.5) / H);
/// `repeat` wraps around the edges (else they are clamped).
template <typename T>
void sample_bilinear(const T* rgb, int width, int height, double u, double v, double scale,
                     float out[3], bool repeat = true) {
  if (!std::isfinite(u) || !std::isfinite(v)) u = v = 0;
  if (repeat) {
    u -= std::floor(u);
    v -= std::floor(v);
  } else {
    u = std::clamp(u, 0.0, 1.0);
    v = std::clamp(v, 0.0, 1.0);
  }
  const double x = u * width - 0.5, y = (1.0 - v) * height - 0.5;
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  const double ax = x - x0, ay = y - y0;
  // x0 is in [-1, n - 1] (u and v are in [0, 1]): only the edges wrap or clamp.
  const auto wrap = [repeat](int i, int n) {
    if (i < 0) return repeat ? n - 1 : 0;
    if (i >= n) return repeat ? 0 : n - 1;
    return i;
  };
  const int xs[2] = {wrap(x0, width), wrap(x0 + 1, width)};
  const int ys[2] = {wrap(y0, height), wrap(y0 + 1, height)};
  for (int k = 0; k < 3; ++k) {
    const auto at = [&](int i, int j) {
      return static_cast<double>(rgb[3 * (static_cast<size_t>(ys[j]) * width + xs[i]) + k]);
    };
    out[k] = static_cast<float>(scale * ((1 - ay) * ((1 - ax) * at(0, 0) + ax * at(1, 0)) +
                                         ay * ((1 - ax) * at(0, 1) + ax * at(1, 1))));
  }
}

}  // namespace tsplinemm::texture
