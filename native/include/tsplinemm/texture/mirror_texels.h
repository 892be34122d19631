#pragma once
// Mirroring a bake across the face's left/right symmetry: texels the scan missed on one side
// (turned away from the scanner, cut off, under hair) take the colour the scan has at their
// mirror point on the other side, where it was seen. The mirror point comes from the template's
// symmetric vertex correspondence, so the texture's own UV layout need not be symmetric.
#include <Eigen/Core>
#include <cstdint>

#include "tsplinemm/texture/fill_texels.h"
#include "tsplinemm/texture/uv_raster.h"

namespace tsplinemm::texture {

/// Each vertex's mirror vertex: the vertex nearest its reflection in the plane x = x̄ (the
/// vertices' mean x) of a left/right symmetric template (e.g. ICT's neutral face, x across).
/// @param symmetric V x 3 template positions.
/// @param tolerance farthest a reflected vertex may be from its mirror vertex (0: 1 % of the
///                  bounding-box diagonal); vertices without one get -1.
/// @return V indices (a vertex on the plane is its own mirror), -1 where none.
Eigen::VectorXi mirror_vertices(const Eigen::MatrixX3d& symmetric, double tolerance = 0);

/// Fills the texels of the raster's triangles that were not sampled (kEmpty) from their mirror
/// point, where the texels there were sampled: the mirror point of a texel with barycentric
/// weights w in triangle (a, b, c) has the texture coordinates Σ w_k uv(mirror(v_k)); its colour
/// is the bilinear blend of the kSampled texels there (at least half the bilinear weight). The
/// two sides' difference d = c - c_mirror, known at the sampled texels whose mirror is sampled
/// too (on a grid of every (size / 256)-th texel: it varies slowly), is push-pull filled and
/// added to the mirrored texels, so that the mirrored colour meets the seen side's without a
/// step (lighting, tone). Those texels become kMirrored.
/// @param image        the bake after sampling (its kSampled texels are the scan's colours).
/// @param raster       the UV raster of `triangle_uvs` at the image's size.
/// @param triangles    F x 3 vertex indices of the raster's triangles.
/// @param triangle_uvs F x 3 indices into `uvs` of the same triangles.
/// @param uvs          T x 2 texture coordinates (OBJ convention, v up).
/// @param mirror       per vertex, its mirror vertex (mirror_vertices), -1 for none.
/// @return how many texels were mirrored.
int64_t mirror_fill(TexelImage& image, const UvRaster& raster, const Eigen::MatrixXi& triangles,
                    const Eigen::MatrixXi& triangle_uvs, const Eigen::MatrixX2d& uvs,
                    const Eigen::VectorXi& mirror);

}  // namespace tsplinemm::texture
