#pragma once
// Completing a baked texture: filling the texels the scan did not reach smoothly from those it
// did (push-pull, Gortler et al., "The Lumigraph", SIGGRAPH 1996, Sec. 3.3), and padding each
// UV island outward (dilation) so that bilinear filtering and mip-maps never read the
// background across an island's edge.
#include <cstddef>
#include <cstdint>
#include <vector>

namespace tsplinemm::texture {

/// A W x H float RGB image (row-major, row 0 at the top) with a state per texel.
struct TexelImage {
  /// What a texel holds.
  enum State : uint8_t { kEmpty = 0, kSampled = 1, kFilled = 2, kPadded = 3, kMirrored = 4 };
  int width = 0, height = 0;
  std::vector<float> rgb;      ///< 3 per texel, 0-1
  std::vector<uint8_t> state;  ///< one State per texel

  /// Whether a state holds a colour taken from the scan (sampled here or at the mirror point).
  static bool known(uint8_t s) { return s == kSampled || s == kMirrored; }

  TexelImage(int w, int h)
      : width(w), height(h), rgb(3 * std::size_t(w) * h, 0.f), state(std::size_t(w) * h, kEmpty) {}
};

/// Push-pull fill: each texel of `region` (one flag per texel) that is not known (kSampled,
/// kMirrored) takes a smooth blend of the known texels around it. Pull: a pyramid of 2 x 2 averages
/// of the known texels, weighted by how many there are (weights capped at 1); push: from the
/// coarsest level down, each texel of a level completes its own average with the bilinear
/// upsampling of the level above, in proportion to its missing weight. Filled texels become
/// kFilled; texels outside `region` are not changed. Nothing happens without a known texel.
/// @param image  the bake, its known texels the colours to spread.
/// @param region per texel, non-zero where the texture is used (the rasterised UV islands).
void push_pull_fill(TexelImage& image, const std::vector<uint8_t>& region);

/// Dilation: `texels` rounds, each giving every kEmpty texel with a non-empty 8-neighbour the
/// mean of those neighbours (marked kPadded).
/// @param image  the bake.
/// @param texels padding width in texels, >= 0.
void dilate(TexelImage& image, int texels);

}  // namespace tsplinemm::texture
