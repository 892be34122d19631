#include "tsplinemm/texture/bake_texture.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <map>
#include <string>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/geometry/normals.h"
#include "tsplinemm/texture/mirror_texels.h"
#include "tsplinemm/texture/sample_image.h"
#include "tsplinemm/texture/uv_raster.h"

namespace tsplinemm::texture {
namespace {

// The scan as the sampler reads it: triangles, unit face normals, a uniform grid of the
// triangles (each listed in every cell its bounding box meets; cells twice the median edge
// long), and where each triangle's colour comes from.
struct ScanSampler {
  const io::Mesh& scan;
  const std::vector<io::RgbImage>& images;
  bool textured = false;
  Eigen::MatrixX3d face_normals;
  Eigen::Vector3d origin;
  double cell = 1;
  Eigen::Vector3i cells;
  std::vector<int> first, listed;  // triangles of cell c: listed[first[c] .. first[c+1])

  ScanSampler(const io::Mesh& s, const std::vector<io::RgbImage>& im) : scan(s), images(im) {
    const Eigen::Index f = scan.faces.rows();
    face_normals.resize(f, 3);
    std::vector<double> edges(f);
    for (Eigen::Index t = 0; t < f; ++t) {
      const Eigen::Vector3d a = corner(t, 0), b = corner(t, 1), c = corner(t, 2);
      const Eigen::Vector3d cross = (b - a).cross(c - a);
      face_normals.row(t) = cross.norm() > 0 ? Eigen::Vector3d(cross.normalized()) : cross;
      edges[t] = (b - a).norm();
    }
    std::nth_element(edges.begin(), edges.begin() + f / 2, edges.end());
    const Eigen::Vector3d lo = scan.vertices.colwise().minCoeff(),
                          hi = scan.vertices.colwise().maxCoeff();
    origin = lo;
    // At most ~4M cells.
    cell = std::max({2 * edges[f / 2], (hi - lo).maxCoeff() / 160, 1e-12});
    cells = (((hi - lo) / cell).array().floor().cast<int>() + 1).matrix();
    first.assign(size_t(cells.prod()) + 1, 0);
    for (int pass = 0; pass < 2; ++pass) {
      std::vector<int> fill;
      if (pass == 1) {
        for (size_t c = 1; c < first.size(); ++c) first[c] += first[c - 1];
        listed.resize(first.back());
        fill.assign(first.begin(), first.end() - 1);
      }
      for (Eigen::Index t = 0; t < f; ++t) {
        const Eigen::Vector3d a = corner(t, 0), b = corner(t, 1), c = corner(t, 2);
        for_cells(a.cwiseMin(b).cwiseMin(c), a.cwiseMax(b).cwiseMax(c), [&](int k) {
          if (pass == 0)
            ++first[k + 1];
          else
            listed[fill[k]++] = static_cast<int>(t);
        });
      }
    }
  }

  Eigen::Vector3d corner(Eigen::Index t, int k) const {
    return scan.vertices.row(scan.faces(t, k));
  }

  // Calls visit(cell index) for every cell the box [lo, hi] meets.
  template <typename Visit>
  void for_cells(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, Visit&& visit) const {
    Eigen::Vector3i a, b;
    for (int k = 0; k < 3; ++k) {
      a[k] = std::clamp(static_cast<int>(std::floor((lo[k] - origin[k]) / cell)), 0, cells[k] - 1);
      b[k] = std::clamp(static_cast<int>(std::floor((hi[k] - origin[k]) / cell)), 0, cells[k] - 1);
      if (hi[k] < origin[k] || lo[k] > origin[k] + cells[k] * cell) return;
    }
    for (int z = a[2]; z <= b[2]; ++z)
      for (int y = a[1]; y <= b[1]; ++y)
        for (int x = a[0]; x <= b[0]; ++x) visit((z * cells[1] + y) * cells[0] + x);
  }

  // The scan's colour at barycentric (u, v) of triangle t; false where it has none.
  bool colour(int t, double u, double v, float out[3]) const {
    const double w[3] = {1 - u - v, u, v};
    if (!textured) {
      for (int k = 0; k < 3; ++k) {
        double c = 0;
        for (int j = 0; j < 3; ++j) c += w[j] * scan.colours(scan.faces(t, j), k);
        out[k] = static_cast<float>(c);
      }
      return true;
    }
    const int material = scan.face_materials.size() ? scan.face_materials[t] : 0;
    if (material < 0 || material >= static_cast<int>(images.size())) return false;
    const io::RgbImage& image = images[material];
    if (image.width == 0) return false;
    double tu = 0, tv = 0;
    for (int j = 0; j < 3; ++j) {
      const int i = scan.face_texcoords(t, j);
      if (i < 0) return false;
      tu += w[j] * scan.texcoords(i, 0);
      tv += w[j] * scan.texcoords(i, 1);
    }
    sample_bilinear(image.pixels.data(), image.width, image.height, tu, tv, 1.0 / 255, out);
    return true;
  }
};

// A candidate scan triangle for one mesh triangle, ready for the ray test.
struct Candidate {
  Eigen::Vector3d origin, e1, e2;
  int triangle;
};

bool has_texture(const io::Mesh& scan, const std::vector<io::RgbImage>& images) {
  return scan.face_texcoords.rows() == scan.faces.rows() && scan.faces.rows() > 0 &&
         std::any_of(images.begin(), images.end(),
                     [](const io::RgbImage& i) { return i.width > 0; });
}

void check_inputs(const Eigen::MatrixX3d& vertices, const Eigen::MatrixX4i& faces,
                  const Eigen::MatrixX4i& face_uvs, const Eigen::MatrixX2d& uvs,
                  const io::Mesh& scan, const std::vector<io::RgbImage>& images,
                  const BakeOptions& options) {
  if (options.size < 16 || options.size > 16384)
    throw Error("the texture size must be 16 to 16384 texels (got " + std::to_string(options.size) +
                ")");
  if (!(options.max_distance >= 0) || !std::isfinite(options.max_distance))
    throw Error("the bake's max_distance must be 0 (automatic) or positive");
  if (!(options.max_normal_angle >= 0 && options.max_normal_angle <= 180))
    throw Error("the bake's max_normal_angle must be 0 to 180 degrees");
  if (options.padding < 0) throw Error("the bake's padding must be at least 0 texels");
  if (faces.rows() != face_uvs.rows() || vertices.rows() == 0 || !vertices.allFinite())
    throw Error("bake_texture: needs finite vertices and one UV row per face");
  if (faces.rows() > 0 &&
      (faces.leftCols<3>().minCoeff() < 0 || faces.maxCoeff() >= vertices.rows() ||
       face_uvs.maxCoeff() >= uvs.rows() || face_uvs.leftCols<3>().minCoeff() < 0))
    throw Error("bake_texture: face or UV indices out of range");
  if (scan.faces.rows() == 0)
    throw Error(
        "the scan has no triangles: a texture is baked from a mesh (a point cloud has no "
        "surface to hit)");
  check_scan_colours(scan, images);
}

}  // namespace

void check_scan_colours(const io::Mesh& scan, const std::vector<io::RgbImage>& images) {
  if (scan.colours.rows() != scan.vertices.rows() && !has_texture(scan, images))
    throw Error(
        "the scan has no colours: bake from a PLY with vertex colours or an OBJ whose "
        "MTL names a map_Kd image");
}

namespace {

// Seam figures: mesh edges whose two faces give different texture coordinates.
void measure_seams(const TexelImage& image, const Eigen::MatrixXi& triangles,
                   const Eigen::MatrixXi& triangle_uvs, const Eigen::MatrixX2d& uvs,
                   BakeReport& report) {
  std::map<std::pair<int, int>, std::vector<std::pair<int, int>>> sides;  // edge -> (tri, corner)
  for (Eigen::Index t = 0; t < triangles.rows(); ++t)
    for (int k = 0; k < 3; ++k) {
      const int a = triangles(t, k), b = triangles(t, (k + 1) % 3);
      sides[{std::min(a, b), std::max(a, b)}].emplace_back(static_cast<int>(t), k);
    }
  const auto uv_at = [&](int t, int k, int vertex) {
    const int corner = triangles(t, k) == vertex ? k : (k + 1) % 3;
    return Eigen::Vector2d(uvs.row(triangle_uvs(t, corner)));
  };
  const auto sampled = [&](const Eigen::Vector2d& uv) {
    const int x = std::clamp(static_cast<int>(uv[0] * image.width), 0, image.width - 1);
    const int y = std::clamp(static_cast<int>((1 - uv[1]) * image.height), 0, image.height - 1);
    return image.state[static_cast<size_t>(y) * image.width + x] == TexelImage::kSampled;
  };
  double total = 0;
  int64_t points = 0;
  for (const auto& [edge, list] : sides) {
    if (list.size() != 2) continue;
    const auto [t0, k0] = list[0];
    const auto [t1, k1] = list[1];
    const Eigen::Vector2d a0 = uv_at(t0, k0, edge.first), b0 = uv_at(t0, k0, edge.second);
    const Eigen::Vector2d a1 = uv_at(t1, k1, edge.first), b1 = uv_at(t1, k1, edge.second);
    if ((a0 - a1).norm() < 1e-9 && (b0 - b1).norm() < 1e-9) continue;
    ++report.seam_edges;
    for (int s = 0; s < 8; ++s) {
      const double f = (s + 0.5) / 8;
      const Eigen::Vector2d p0 = a0 + f * (b0 - a0), p1 = a1 + f * (b1 - a1);
      float c0[3], c1[3];
      sample_bilinear(image.rgb.data(), image.width, image.height, p0[0], p0[1], 1.0, c0, false);
      sample_bilinear(image.rgb.data(), image.width, image.height, p1[0], p1[1], 1.0, c1, false);
      double d = 0;
      for (int k = 0; k < 3; ++k) d = std::max(d, double(std::abs(c0[k] - c1[k])));
      report.seam_max = std::max(report.seam_max, d);
      if (sampled(p0) && sampled(p1))
        report.seam_max_sampled = std::max(report.seam_max_sampled, d);
      total += d;
      ++points;
    }
  }
  report.seam_mean = points ? total / points : 0;
}

}  // namespace

BakeResult bake_texture(const Eigen::MatrixX3d& vertices, const Eigen::MatrixX4i& faces,
                        const Eigen::MatrixX4i& face_uvs, const Eigen::MatrixX2d& uvs,
                        const io::Mesh& scan, const std::vector<io::RgbImage>& images,
                        const BakeOptions& options, const Eigen::VectorXi& mirror) {
  const auto start = Clock::now();
  check_inputs(vertices, faces, face_uvs, uvs, scan, images, options);
  if (mirror.size() && (mirror.size() != vertices.rows() || mirror.maxCoeff() >= vertices.rows()))
    throw Error("bake_texture: the mirror map needs one entry per vertex, each a vertex or -1");
  // The faces as triangles (quads split as io::triangulate_polygons does), with their UV corners.
  const Eigen::MatrixXi triangles = io::triangulate_polygons(faces);
  const Eigen::MatrixXi triangle_uvs = io::triangulate_polygons(face_uvs);
  const UvRaster raster = rasterize_uvs(uvs, triangle_uvs, options.size, options.size);
  const Eigen::MatrixX3d normals = geometry::vertex_normals(vertices, triangles);

  const double raster_ms = ms_since(start);
  ScanSampler sampler(scan, images);
  // A texture, when the scan has one, over vertex colours (it holds the finer detail).
  sampler.textured = has_texture(scan, images);
  BakeResult result{TexelImage(options.size, options.size), {}};
  BakeReport& report = result.report;
  report.raster_ms = raster_ms;
  TexelImage& image = result.image;
  // The faces' bounding box sets the automatic distance.
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(INFINITY), hi = -lo;
  for (Eigen::Index t = 0; t < triangles.rows(); ++t)
    for (int k = 0; k < 3; ++k) {
      lo = lo.cwiseMin(vertices.row(triangles(t, k)).transpose());
      hi = hi.cwiseMax(vertices.row(triangles(t, k)).transpose());
    }
  const double distance =
      options.max_distance > 0 ? options.max_distance : 0.005 * (hi - lo).norm();
  report.max_distance = distance;
  const double min_cos = std::cos(options.max_normal_angle * M_PI / 180);

  // Each triangle's texels: the texels of its UV box that the raster gave it.
  const Eigen::Index triangle_count = triangles.rows();
  const int size = options.size;
  const auto texel_box = [&](Eigen::Index t, int box[4]) {
    double lo[2] = {INFINITY, INFINITY}, hi[2] = {-INFINITY, -INFINITY};
    for (int k = 0; k < 3; ++k) {
      const int j = triangle_uvs(t, k);
      if (j < 0) return false;
      const double x = uvs(j, 0) * size, y = (1 - uvs(j, 1)) * size;
      lo[0] = std::min(lo[0], x), hi[0] = std::max(hi[0], x);
      lo[1] = std::min(lo[1], y), hi[1] = std::max(hi[1], y);
    }
    for (int k = 0; k < 2; ++k) {
      box[k] = std::max(0, static_cast<int>(std::floor(std::clamp(lo[k], -1.0, size + 1.0) - 0.5)));
      box[2 + k] =
          std::min(size - 1, static_cast<int>(std::ceil(std::clamp(hi[k], -1.0, size + 1.0))));
    }
    return box[0] <= box[2] && box[1] <= box[3];
  };
  int64_t region_texels = 0, sampled_texels = 0;

#pragma omp parallel reduction(+ : region_texels, sampled_texels)
  {
    // Per mesh triangle: its corners, unit normal, and the scan triangles a texel's line can hit.
    std::vector<Candidate> candidates;
    Eigen::Vector3d a, b, c, face_normal;
    // The mesh triangle that last listed each scan triangle (a grid lists one in several cells).
    std::vector<int> listed_for(scan.faces.rows(), -1);
    const auto gather = [&](Eigen::Index t) {
      a = vertices.row(triangles(t, 0)), b = vertices.row(triangles(t, 1)),
      c = vertices.row(triangles(t, 2));
      face_normal = (b - a).cross(c - a);
      face_normal = face_normal.norm() > 0 ? Eigen::Vector3d(face_normal.normalized())
                                           : Eigen::Vector3d(normals.row(triangles(t, 0)));
      const Eigen::Vector3d box_lo = a.cwiseMin(b).cwiseMin(c).array() - distance,
                            box_hi = a.cwiseMax(b).cwiseMax(c).array() + distance;
      // The texels' lines p + s n (|s| <= distance) stay within `slack` of the triangle's
      // prism: n lies in the cone of the corner normals around the face normal.
      double sin_max = 0;
      for (int k = 0; k < 3; ++k) {
        const double cos_k = normals.row(triangles(t, k)).dot(face_normal);
        sin_max = cos_k > 0 ? std::max(sin_max, std::sqrt(std::max(0.0, 1 - cos_k * cos_k))) : 1;
      }
      const double slack = distance * sin_max * 1.0001 + 1e-6 * (box_hi - box_lo).norm();
      const Eigen::Vector3d corners[3] = {a, b, c};
      Eigen::Vector3d outward[3];  // in-plane outward normals of the edges k -> k+1
      for (int k = 0; k < 3; ++k)
        outward[k] = (corners[(k + 1) % 3] - corners[k]).cross(face_normal).normalized();
      candidates.clear();
      const auto consider = [&](int s) {
        if (listed_for[s] == t) return;
        listed_for[s] = static_cast<int>(t);
        if (std::abs(sampler.face_normals.row(s).dot(face_normal)) < min_cos) return;
        const Eigen::Vector3d p[3] = {scan.vertices.row(scan.faces(s, 0)),
                                      scan.vertices.row(scan.faces(s, 1)),
                                      scan.vertices.row(scan.faces(s, 2))};
        // Separating axes: the face normal (beyond the distance on one side) and the edges'
        // outward normals (beyond the slack): no texel's line can reach the scan triangle.
        const auto beyond = [&](const Eigen::Vector3d& axis, const Eigen::Vector3d& from, double lo,
                                double hi) {
          const double d0 = axis.dot(p[0] - from), d1 = axis.dot(p[1] - from),
                       d2 = axis.dot(p[2] - from);
          return std::min({d0, d1, d2}) > hi || std::max({d0, d1, d2}) < lo;
        };
        if (beyond(face_normal, a, -distance, distance)) return;
        if (beyond(outward[0], a, -INFINITY, slack) || beyond(outward[1], b, -INFINITY, slack) ||
            beyond(outward[2], c, -INFINITY, slack))
          return;
        candidates.push_back({p[0], p[1] - p[0], p[2] - p[0], s});
      };
      // Scan triangles in the grid cells of the triangle's box grown by the distance.
      sampler.for_cells(box_lo, box_hi, [&](int cell) {
        for (int j = sampler.first[cell]; j < sampler.first[cell + 1]; ++j)
          consider(sampler.listed[j]);
      });
    };
    // Texel i of triangle t: the scan's colour where the line along its normal hits nearest.
    const auto sample_texel = [&](Eigen::Index t, size_t i) {
      const double w1 = raster.b1[i], w2 = raster.b2[i], w0 = 1 - w1 - w2;
      const Eigen::Vector3d p = w0 * a + w1 * b + w2 * c;
      Eigen::Vector3d n = w0 * normals.row(triangles(t, 0)) + w1 * normals.row(triangles(t, 1)) +
                          w2 * normals.row(triangles(t, 2));
      n = n.norm() > 0 ? Eigen::Vector3d(n.normalized()) : face_normal;
      // Möller-Trumbore against the line p + s n, nearest |s| <= distance.
      double best = distance;
      int hit = -1;
      double hit_u = 0, hit_v = 0;
      for (const Candidate& k : candidates) {
        const Eigen::Vector3d h = n.cross(k.e2);
        const double det = k.e1.dot(h);
        if (std::abs(det) < 1e-300) continue;
        const double inv = 1 / det;
        const Eigen::Vector3d sv = p - k.origin;
        const double u = inv * sv.dot(h);
        if (u < 0 || u > 1) continue;
        const Eigen::Vector3d q = sv.cross(k.e1);
        const double v = inv * n.dot(q);
        if (v < 0 || u + v > 1) continue;
        const double s = std::abs(inv * k.e2.dot(q));
        if (s <= best) {
          best = s;
          hit = k.triangle;
          hit_u = u;
          hit_v = v;
        }
      }
      float colour[3];
      if (hit < 0 || !sampler.colour(hit, hit_u, hit_v, colour)) return 0;
      for (int k = 0; k < 3; ++k) image.rgb[3 * i + k] = std::clamp(colour[k], 0.f, 1.f);
      image.state[i] = TexelImage::kSampled;
      return 1;
    };
#pragma omp for schedule(dynamic, 64)
    for (Eigen::Index t = 0; t < triangle_count; ++t) {
      int box[4];
      if (!texel_box(t, box)) continue;
      bool gathered = false;
      for (int y = box[1]; y <= box[3]; ++y)
        for (int x = box[0]; x <= box[2]; ++x) {
          const size_t i = size_t(y) * size + x;
          if (raster.triangle[i] != t) continue;
          ++region_texels;
          if (!gathered) {
            gather(t);
            gathered = true;
          }
          if (!candidates.empty()) sampled_texels += sample_texel(t, i);
        }
    }
  }
  report.region_texels = region_texels;
  report.sampled_texels = sampled_texels;
  report.sample_ms = ms_since(start) - report.raster_ms;
  if (options.mirror && mirror.size())
    report.mirrored_texels = mirror_fill(image, raster, triangles, triangle_uvs, uvs, mirror);
  const int64_t texels = int64_t(size) * size;
  if (options.fill) {
    std::vector<uint8_t> region(texels);
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < texels; ++i) region[i] = raster.triangle[i] >= 0;
    push_pull_fill(image, region);
  }
  dilate(image, options.padding);
  // The background beyond the padding: the mean colour, so the coarsest mip-maps stay near it.
  double r = 0, g = 0, bl = 0;
  int64_t used = 0, filled = 0, padded = 0;
#pragma omp parallel for schedule(static) reduction(+ : r, g, bl, used, filled, padded)
  for (int64_t i = 0; i < texels; ++i) {
    const uint8_t state = image.state[i];
    if (state == TexelImage::kEmpty) continue;
    r += image.rgb[3 * i], g += image.rgb[3 * i + 1], bl += image.rgb[3 * i + 2];
    ++used;
    filled += state == TexelImage::kFilled;
    padded += state == TexelImage::kPadded;
  }
  report.filled_texels = filled;
  report.padded_texels = padded;
  const float mean[3] = {float(r / std::max<int64_t>(used, 1)),
                         float(g / std::max<int64_t>(used, 1)),
                         float(bl / std::max<int64_t>(used, 1))};
#pragma omp parallel for schedule(static) if (used)
  for (int64_t i = 0; i < texels; ++i)
    if (used && image.state[i] == TexelImage::kEmpty)
      for (int k = 0; k < 3; ++k) image.rgb[3 * i + k] = mean[k];
  report.fill_ms = ms_since(start) - report.raster_ms - report.sample_ms;
  measure_seams(image, triangles, triangle_uvs, uvs, report);
  report.ms = ms_since(start);
  return result;
}

io::RgbImage to_rgb8(const TexelImage& image) {
  io::RgbImage out(image.width, image.height, 0);
  for (size_t i = 0; i < image.rgb.size(); ++i)
    out.pixels[i] = static_cast<uint8_t>(std::lround(std::clamp(image.rgb[i], 0.f, 1.f) * 255));
  return out;
}

}  // namespace tsplinemm::texture
