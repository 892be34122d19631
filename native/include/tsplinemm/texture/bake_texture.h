#pragma once
// Texture transfer: the scan's colour baked onto a mesh's UV layout (the fitted head's ICT
// layout). For each texel the UV raster gives the mesh point (barycentric interpolation of its
// vertices and vertex normals); the scan is hit along that normal within a distance; the scan's
// colour there (its texture, bilinear, or its vertex colours, barycentric) is the texel's.
// Texels no scan triangle is hit for take the colour at their mirror point where the scan saw
// it, the rest are filled smoothly (push-pull), and the islands padded.
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/io/png_image.h"
#include "tsplinemm/texture/fill_texels.h"

namespace tsplinemm::texture {

/// How bake_texture samples and completes the texture.
struct BakeOptions {
  /// Width and height of the texture in texels, 16..16384.
  int size = 2048;
  /// Farthest scan hit along the normal, either side, in scan units; 0: 0.5 % of the baked
  /// surface's bounding-box diagonal.
  double max_distance = 0;
  /// Scan triangles whose normal differs from the mesh's by more (degrees; either orientation,
  /// scans' windings vary) are not hit: keeps an upper lip from taking the lower lip's colour.
  double max_normal_angle = 60;
  /// Give the texels the scan misses the scan's colour at their mirror point on the other side
  /// of the face where it was seen (mirror_texels.h; needs bake_texture's `mirror`), before the
  /// fill.
  bool mirror = true;
  /// Fill the texels the scan misses by push-pull from the sampled ones (else they stay empty
  /// and only the padding reaches into them).
  bool fill = true;
  /// Dilation around each UV island, in texels (mip-maps read this far outside the island).
  int padding = 8;
};

/// What a bake found.
struct BakeReport {
  int64_t region_texels = 0;    ///< texels inside the mesh's UV triangles
  int64_t sampled_texels = 0;   ///< of those, the ones that took the scan's colour
  int64_t mirrored_texels = 0;  ///< the ones that took the colour at their mirror point
  int64_t filled_texels = 0;    ///< the ones push-pull filled
  int64_t padded_texels = 0;    ///< texels outside the islands the padding reached
  double max_distance = 0;      ///< the distance used (scan units)
  /// UV seams (mesh edges whose two sides have different texture coordinates): the largest and
  /// mean colour difference (0-1, largest channel) between the two sides, 8 points per edge;
  /// over every seam, and over the seam points where both sides were sampled.
  double seam_max = 0, seam_mean = 0, seam_max_sampled = 0;
  int seam_edges = 0;
  double ms = 0;  ///< wall time, and its stages: UV raster, scan sampling, fill and padding
  double raster_ms = 0, sample_ms = 0, fill_ms = 0;
};

/// The baked texture (float RGB 0-1 with a state per texel) and its report.
struct BakeResult {
  TexelImage image;
  BakeReport report;
};

/// Bakes the scan's colour onto a mesh's UV layout.
/// @param vertices V x 3 mesh vertices, in the scan's frame (e.g. the fitted head).
/// @param faces    F x 4 faces (-1 in column 3 for a triangle); the faces to bake.
/// @param face_uvs F x 4 indices into `uvs` per corner.
/// @param uvs      T x 2 texture coordinates (OBJ convention, v up).
/// @param scan     the scan: triangles with vertex colours (`colours`), or with texture
///                 coordinates (`texcoords`, `face_texcoords`) and per-material images.
/// @param images   per scan material (scan.material_names; one image when the scan names none),
///                 the texture; an empty (0 x 0) image for a material without one.
/// @param options  bake settings.
/// @param mirror   per vertex, its mirror vertex across the face's symmetry plane
///                 (mirror_vertices of the symmetric template), -1 for none; empty: no mirroring.
/// @throws tsplinemm::Error for a scan without triangles or colours, bad sizes or options.
BakeResult bake_texture(const Eigen::MatrixX3d& vertices, const Eigen::MatrixX4i& faces,
                        const Eigen::MatrixX4i& face_uvs, const Eigen::MatrixX2d& uvs,
                        const io::Mesh& scan, const std::vector<io::RgbImage>& images,
                        const BakeOptions& options = {}, const Eigen::VectorXi& mirror = {});

/// Checks that the scan has a colour to bake: vertex colours, or texture coordinates on every
/// triangle and an image.
/// @throws tsplinemm::Error saying what a scan needs.
void check_scan_colours(const io::Mesh& scan, const std::vector<io::RgbImage>& images);

/// The bake as an 8-bit RGB image (rounded), for io::write_png.
io::RgbImage to_rgb8(const TexelImage& image);

}  // namespace tsplinemm::texture
