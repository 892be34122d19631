#include "tsplinemm/fit/prepare_scan.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <unordered_map>
#include <vector>

#include "tsplinemm/error.h"
#include "tsplinemm/fit/kdtree.h"
#include "tsplinemm/fit/mesh_edges.h"
#include "tsplinemm/fit/normals.h"
#include "tsplinemm/timing.h"

namespace tsplinemm::fit {
namespace {

// Exact-coordinate key of a vertex (bit pattern, so -0.0 and 0.0 differ; that is harmless).
struct Key {
  double x, y, z;
  bool operator==(const Key& o) const { return std::memcmp(this, &o, sizeof(Key)) == 0; }
};
struct KeyHash {
  size_t operator()(const Key& k) const {
    uint64_t h = 1469598103934665603ull, w[3];
    std::memcpy(w, &k, sizeof(w));
    for (uint64_t v : w) h = (h ^ v) * 1099511628211ull;
    return static_cast<size_t>(h);
  }
};

// About `budget` of the rows 0..count-1, evenly spread (a fixed low-discrepancy selection, so
// the result is reproducible); all of them when count <= budget.
std::vector<int> even_selection(int count, int budget) {
  std::vector<int> rows;
  rows.reserve(std::min(count, budget) + 1);
  const double keep = static_cast<double>(budget) / count;
  for (int v = 0; v < count; ++v)
    if (keep >= 1 || std::fmod(v * 0.6180339887498949, 1.0) < keep) rows.push_back(v);
  return rows;
}

}  // namespace

PreparedScan prepare_scan(const io::Mesh& scan, const PrepareScanOptions& options) {
  io::validate_mesh(scan, "the scan");
  PreparedScan out;
  const int n = static_cast<int>(scan.vertices.rows());
  out.input_points = n;

  // A point cloud over the budget is thinned first: welding or normals on ten million points
  // would cost more than the fit. (A mesh is welded whole: its faces need every vertex.)
  const bool mesh = scan.faces.rows() > 0;
  const std::vector<int> candidates =
      even_selection(n, mesh || options.max_points <= 0 ? n : options.max_points);
  out.subsampled = !mesh && static_cast<int>(candidates.size()) < n;

  // Weld exact duplicates so triangle soups have a connectivity (boundary flags, normals).
  std::unordered_map<Key, int, KeyHash> first;
  first.reserve(candidates.size());
  Eigen::VectorXi remap = Eigen::VectorXi::Constant(n, -1);
  std::vector<int> kept;
  kept.reserve(candidates.size());
  for (int v : candidates) {
    const Key k{scan.vertices(v, 0), scan.vertices(v, 1), scan.vertices(v, 2)};
    const auto [it, inserted] = first.emplace(k, static_cast<int>(kept.size()));
    if (inserted) kept.push_back(v);
    remap(v) = it->second;
  }
  out.welded_points = static_cast<int>(candidates.size() - kept.size());
  Eigen::MatrixX3d points(kept.size(), 3);
  for (size_t i = 0; i < kept.size(); ++i) points.row(i) = scan.vertices.row(kept[i]);
  std::vector<Eigen::Vector3i> faces;
  faces.reserve(scan.faces.rows());
  for (int f = 0; f < scan.faces.rows(); ++f) {
    const Eigen::Vector3i t(remap(scan.faces(f, 0)), remap(scan.faces(f, 1)),
                            remap(scan.faces(f, 2)));
    if (t(0) == t(1) || t(1) == t(2) || t(0) == t(2)) {
      ++out.dropped_faces;  // collapsed by welding or degenerate in the file
      continue;
    }
    faces.push_back(t);
  }

  // Normalise: centre at the mean, scale to RMS radius 1 (relative precision is kept, so any
  // magnitude the file can hold works the same).
  const Eigen::RowVector3d centre = points.colwise().mean();
  points.rowwise() -= centre;
  const double radius = std::sqrt(points.rowwise().squaredNorm().mean());
  if (!(radius > 0) || !std::isfinite(radius))
    throw Error("the scan has no extent (all its points are at the same position)");
  points /= radius;
  out.to_scan.scale = radius;
  out.to_scan.translation = centre.transpose();

  if (!faces.empty()) {
    Eigen::MatrixXi f(faces.size(), 3);
    for (size_t k = 0; k < faces.size(); ++k) f.row(k) = faces[k].transpose();
    out.normals = vertex_normals(points, f);
    out.boundary = boundary_vertex_mask(f, points.rows());
    out.faces = std::move(f);
  }

  // A mesh over the budget: subsample its (welded) vertices, keeping their normals and flags.
  const int m = static_cast<int>(points.rows());
  if (options.max_points > 0 && m > options.max_points) {
    const std::vector<int> rows = even_selection(m, options.max_points);
    Eigen::MatrixX3d p(rows.size(), 3), nn(rows.size(), 3);
    Eigen::Matrix<bool, Eigen::Dynamic, 1> b(rows.size());
    for (size_t i = 0; i < rows.size(); ++i) {
      p.row(i) = points.row(rows[i]);
      if (out.normals.rows()) nn.row(i) = out.normals.row(rows[i]);
      if (out.boundary.size()) b(i) = out.boundary(rows[i]);
    }
    points = std::move(p);
    if (out.normals.rows()) out.normals = std::move(nn);
    if (out.boundary.size()) out.boundary = std::move(b);
    out.subsampled = true;
    out.faces.resize(0, 3);  // the faces referred to the full point set
  }
  const auto t0 = Clock::now();
  out.index = std::make_unique<PointCloudIndex>(points);
  out.index_ms = ms_since(t0);
  if (out.normals.rows() == 0)
    out.normals = point_cloud_normals(*out.index, options.normal_neighbors, options.forward);
  out.points = std::move(points);
  return out;
}

}  // namespace tsplinemm::fit
