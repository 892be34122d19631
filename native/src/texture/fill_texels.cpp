#include "tsplinemm/texture/fill_texels.h"

#include <algorithm>
#include <array>

namespace tsplinemm::texture {
namespace {

// One pyramid level: premultiplied colour (colour * weight) and weight per texel.
struct Level {
  int width = 0, height = 0;
  std::vector<std::array<float, 3>> colour;
  std::vector<float> weight;
  Level(int w, int h)
      : width(w), height(h), colour(size_t(w) * h, {0.f, 0.f, 0.f}), weight(size_t(w) * h, 0.f) {}
};

// The 2 x 2 sum of the level below, weights capped at 1 (the colour scaled with them).
Level pull(const Level& fine) {
  Level coarse((fine.width + 1) / 2, (fine.height + 1) / 2);
#pragma omp parallel for schedule(static) if (coarse.height > 64)
  for (int y = 0; y < coarse.height; ++y)
    for (int x = 0; x < coarse.width; ++x) {
      std::array<float, 3> c = {0.f, 0.f, 0.f};
      float w = 0.f;
      for (int dy = 0; dy < 2; ++dy)
        for (int dx = 0; dx < 2; ++dx) {
          const int fx = 2 * x + dx, fy = 2 * y + dy;
          if (fx >= fine.width || fy >= fine.height) continue;
          const size_t i = size_t(fy) * fine.width + fx;
          for (int k = 0; k < 3; ++k) c[k] += fine.colour[i][k];
          w += fine.weight[i];
        }
      const size_t j = size_t(y) * coarse.width + x;
      const float scale = w > 1.f ? 1.f / w : 1.f;
      for (int k = 0; k < 3; ++k) coarse.colour[j][k] = c[k] * scale;
      coarse.weight[j] = w * scale;
    }
  return coarse;
}

// The bilinear upsampling of the (complete) `coarse` level at texel (x, y) of the level below
// (colour, not premultiplied); false where no coarse texel around it has weight.
bool upsample(const Level& coarse, int x, int y, float out[3]) {
  // Fine texel centre in coarse texel coordinates.
  const float cx = std::clamp((x + 0.5f) / 2.f - 0.5f, 0.f, float(coarse.width - 1));
  const float cy = std::clamp((y + 0.5f) / 2.f - 0.5f, 0.f, float(coarse.height - 1));
  const int x0 = int(cx), y0 = int(cy);
  const int x1 = std::min(x0 + 1, coarse.width - 1), y1 = std::min(y0 + 1, coarse.height - 1);
  const float ax = cx - x0, ay = cy - y0;
  const float w[4] = {(1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay};
  const size_t j[4] = {size_t(y0) * coarse.width + x0, size_t(y0) * coarse.width + x1,
                       size_t(y1) * coarse.width + x0, size_t(y1) * coarse.width + x1};
  float c[3] = {0.f, 0.f, 0.f}, total = 0.f;
  for (int n = 0; n < 4; ++n) {
    const float cw = coarse.weight[j[n]];
    if (cw <= 0.f) continue;
    for (int k = 0; k < 3; ++k) c[k] += w[n] * coarse.colour[j[n]][k] / cw;
    total += w[n];
  }
  if (total <= 0.f) return false;
  for (int k = 0; k < 3; ++k) out[k] = c[k] / total;
  return true;
}

// Completes `fine` with the bilinear upsampling of the (complete) `coarse` level.
void push(const Level& coarse, Level& fine) {
#pragma omp parallel for schedule(static) if (fine.height > 64)
  for (int y = 0; y < fine.height; ++y)
    for (int x = 0; x < fine.width; ++x) {
      const size_t i = size_t(y) * fine.width + x;
      const float missing = 1.f - fine.weight[i];
      float c[3];
      if (missing <= 0.f || !upsample(coarse, x, y, c)) continue;
      for (int k = 0; k < 3; ++k) fine.colour[i][k] += missing * c[k];
      fine.weight[i] = 1.f;
    }
}

}  // namespace

// Level 0 is the image itself (weights 0 or 1): level 1 is pulled from its known texels, and
// its unknown texels take level 1's upsampling (their missing weight is 1).
void push_pull_fill(TexelImage& image, const std::vector<uint8_t>& region) {
  const int w = image.width, h = image.height;
  Level first((w + 1) / 2, (h + 1) / 2);
  bool any = false;
#pragma omp parallel for schedule(static) reduction(|| : any)
  for (int y = 0; y < first.height; ++y)
    for (int x = 0; x < first.width; ++x) {
      float c[3] = {0.f, 0.f, 0.f}, n = 0.f;
      for (int dy = 0; dy < 2; ++dy)
        for (int dx = 0; dx < 2; ++dx) {
          const int fx = 2 * x + dx, fy = 2 * y + dy;
          if (fx >= w || fy >= h) continue;
          const size_t i = size_t(fy) * w + fx;
          if (!TexelImage::known(image.state[i])) continue;
          for (int k = 0; k < 3; ++k) c[k] += image.rgb[3 * i + k];
          n += 1.f;
        }
      const size_t j = size_t(y) * first.width + x;
      const float scale = n > 1.f ? 1.f / n : 1.f;
      for (int k = 0; k < 3; ++k) first.colour[j][k] = c[k] * scale;
      first.weight[j] = n * scale;
      any = any || n > 0.f;
    }
  if (!any) return;
  std::vector<Level> levels;
  levels.push_back(std::move(first));
  while (levels.back().width > 1 || levels.back().height > 1) levels.push_back(pull(levels.back()));
  for (size_t l = levels.size() - 1; l-- > 0;) push(levels[l + 1], levels[l]);
#pragma omp parallel for schedule(static)
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const size_t i = size_t(y) * w + x;
      float c[3];
      if (!region[i] || TexelImage::known(image.state[i]) || !upsample(levels[0], x, y, c))
        continue;
      for (int k = 0; k < 3; ++k) image.rgb[3 * i + k] = c[k];
      image.state[i] = TexelImage::kFilled;
    }
}

void dilate(TexelImage& image, int texels) {
  const int w = image.width, h = image.height;
  const auto empty = [&](int x, int y) {
    return x >= 0 && y >= 0 && x < w && y < h &&
           image.state[size_t(y) * w + x] == TexelImage::kEmpty;
  };
  // The front: empty texels beside a non-empty one (found once, then grown from what was padded).
  std::vector<uint8_t> queued(image.state.size(), 0);
  std::vector<size_t> front;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      if (image.state[size_t(y) * w + x] == TexelImage::kEmpty) continue;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          if (!empty(x + dx, y + dy)) continue;
          const size_t j = size_t(y + dy) * w + x + dx;
          if (!queued[j]) queued[j] = 1, front.push_back(j);
        }
    }
  std::vector<float> colour;
  std::vector<size_t> next;
  for (int round = 0; round < texels && !front.empty(); ++round) {
    colour.assign(3 * front.size(), 0.f);
    for (size_t f = 0; f < front.size(); ++f) {
      const int x = int(front[f] % w), y = int(front[f] / w);
      int n = 0;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int nx = x + dx, ny = y + dy;
          if ((!dx && !dy) || nx < 0 || ny < 0 || nx >= w || ny >= h) continue;
          const size_t j = size_t(ny) * w + nx;
          if (image.state[j] == TexelImage::kEmpty) continue;
          for (int k = 0; k < 3; ++k) colour[3 * f + k] += image.rgb[3 * j + k];
          ++n;
        }
      for (int k = 0; k < 3; ++k) colour[3 * f + k] /= float(n);
    }
    next.clear();
    for (size_t f = 0; f < front.size(); ++f) {
      for (int k = 0; k < 3; ++k) image.rgb[3 * front[f] + k] = colour[3 * f + k];
      image.state[front[f]] = TexelImage::kPadded;
    }
    for (const size_t i : front) {
      const int x = int(i % w), y = int(i / w);
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          if (!empty(x + dx, y + dy)) continue;
          const size_t j = size_t(y + dy) * w + x + dx;
          if (!queued[j]) queued[j] = 1, next.push_back(j);
        }
    }
    front.swap(next);
  }
}

}  // namespace tsplinemm::texture
