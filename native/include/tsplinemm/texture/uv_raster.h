#pragma once
// Rasterising a mesh's UV layout: which triangle covers each texel centre, and where in it
// (barycentric coordinates), the first step of baking anything onto a texture.
#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace tsplinemm::texture {

/// Texel (x, y) of a W x H image has its centre at u = (x + 0.5) / W, v = 1 - (y + 0.5) / H
/// (OBJ's v runs up, image rows down; glTF's v = 1 - v runs down like the rows).
struct UvRaster {
  int width = 0, height = 0;
  /// Per texel (row-major, row 0 at the top): the covering triangle, -1 for none.
  std::vector<int32_t> triangle;
  /// Per texel: barycentric weights of the triangle's corners 1 and 2 (corner 0 has 1 - b1 - b2).
  std::vector<float> b1, b2;
  int64_t covered() const;
};

/// Rasterises triangles given by their corners' texture coordinates. A texel centre on a shared
/// edge goes to one triangle (top-left rule); where triangles overlap, the first one keeps it.
/// @param uvs       T x 2 texture coordinates (OBJ convention, 0-1 over the image).
/// @param triangles F x 3 indices into `uvs` (rows with a -1 are skipped).
/// @param width     image width in texels, >= 1.
/// @param height    image height in texels, >= 1.
UvRaster rasterize_uvs(const Eigen::MatrixX2d& uvs, const Eigen::MatrixXi& triangles, int width,
                       int height);

}  // namespace tsplinemm::texture
