#include "tsplinemm/fit/prepare_scan.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstring>
#include <unordered_map>
#include <unordered_set>
#include <utility>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/median.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/geometry/mesh_edges.h"
#include "tsplinemm/geometry/normals.h"

namespace tsplinemm::fit {
namespace {

// Exact-coordinate key of a vertex (bit pattern, so -0.0 and 0.0 differ; that is harmless).
struct Key {
  double x, y, z;
  bool operator==(const Key& o) const { return std::memcmp(this, &o, sizeof(Key)) == 0; }
};
// FNV-1a over a key's bytes (vertex positions, sorted face indices).
struct BytesHash {
  template <class T>
  size_t operator()(const T& key) const {
    unsigned char bytes[sizeof(T)];
    std::memcpy(bytes, &key, sizeof(T));
    uint64_t h = 1469598103934665603ull;
    for (unsigned char b : bytes) h = (h ^ b) * 1099511628211ull;
    return static_cast<size_t>(h);
  }
};
using FaceKey = std::array<int, 3>;  // a face's vertex indices, sorted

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

// Mean and RMS radius of the points, over the points within 10 times the median distance to
// their coordinate-wise median when some lie beyond: a few stray points 10^9 scan sizes away
// otherwise set the frame (the face shrank to 1e-8 of it and the fit moved by ~0.7 % of the eye
// distance). Scans without such points keep the plain mean and RMS bit for bit.
std::pair<Eigen::RowVector3d, double> robust_centre_and_radius(const Eigen::MatrixX3d& points) {
  const int n = static_cast<int>(points.rows());
  const std::vector<int> sample = even_selection(n, 20000);
  Eigen::RowVector3d mid;
  std::vector<double> values(sample.size());
  for (int c = 0; c < 3; ++c) {
    for (size_t i = 0; i < sample.size(); ++i) values[i] = points(sample[i], c);
    mid(c) = median(values);
  }
  for (size_t i = 0; i < sample.size(); ++i) values[i] = (points.row(sample[i]) - mid).norm();
  const double reach = 10 * median(values);
  const Eigen::ArrayXd distance = (points.rowwise() - mid).rowwise().norm().array();
  if (!(reach > 0) || !(distance > reach).any()) {
    const Eigen::RowVector3d centre = points.colwise().mean();
    return {centre, std::sqrt((points.rowwise() - centre).rowwise().squaredNorm().mean())};
  }
  Eigen::RowVector3d centre = Eigen::RowVector3d::Zero();
  int inliers = 0;
  for (int v = 0; v < n; ++v)
    if (distance(v) <= reach) centre += points.row(v), ++inliers;
  centre /= inliers;
  double squares = 0;
  for (int v = 0; v < n; ++v)
    if (distance(v) <= reach) squares += (points.row(v) - centre).squaredNorm();
  return {centre, std::sqrt(squares / inliers)};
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
  std::unordered_map<Key, int, BytesHash> first;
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
  // A face repeated (in either winding) would make its edges look shared and hide the scan's
  // boundary there, so later copies are dropped.
  std::unordered_set<FaceKey, BytesHash> seen_faces;
  seen_faces.reserve(scan.faces.rows());
  for (int f = 0; f < scan.faces.rows(); ++f) {
    const Eigen::Vector3i t(remap(scan.faces(f, 0)), remap(scan.faces(f, 1)),
                            remap(scan.faces(f, 2)));
    if (t(0) == t(1) || t(1) == t(2) || t(0) == t(2)) {
      ++out.dropped_faces;  // collapsed by welding or degenerate in the file
      continue;
    }
    FaceKey sorted{t(0), t(1), t(2)};
    std::sort(sorted.begin(), sorted.end());
    if (!seen_faces.insert(sorted).second) {
      ++out.dropped_faces;
      continue;
    }
    faces.push_back(t);
  }

  // Normalise: centre at the mean, scale to RMS radius 1, both over the points near the scan
  // (relative precision is kept, so any magnitude the file can hold works the same).
  const auto [centre, radius] = robust_centre_and_radius(points);
  if (!(radius > 0) || !std::isfinite(radius))
    throw Error("the scan has no extent (all its points are at the same position)");
  points.rowwise() -= centre;
  points /= radius;
  out.to_scan.scale = radius;
  out.to_scan.translation = centre.transpose();

  if (!faces.empty()) {
    Eigen::MatrixXi f(faces.size(), 3);
    for (size_t k = 0; k < faces.size(); ++k) f.row(k) = faces[k].transpose();
    out.normals = geometry::vertex_normals(points, f);
    out.boundary = geometry::boundary_vertex_mask(f, points.rows());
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
  out.index = std::make_unique<geometry::PointCloudIndex>(points);
  out.index_ms = ms_since(t0);
  if (out.normals.rows() == 0)
    out.normals =
        geometry::point_cloud_normals(*out.index, options.normal_neighbors, options.forward);
  out.points = std::move(points);
  return out;
}

}  // namespace tsplinemm::fit
