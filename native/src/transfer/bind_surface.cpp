#include "tsplinemm/transfer/bind_surface.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/geometry/mesh_distance.h"
#include "tsplinemm/geometry/mesh_edges.h"
#include "tsplinemm/geometry/normals.h"

namespace tsplinemm::transfer {
namespace {

constexpr double kPi = 3.14159265358979323846;

// One candidate surface point of a target vertex.
struct Candidate {
  int triangle = -1;
  double v = 0, w = 0;  // x = a + v (b - a) + w (c - a)
  double distance = std::numeric_limits<double>::infinity();
};

// The surface prepared for queries: a KD-tree over the vertices its triangles use, the
// triangles around each vertex (CSR), unit face normals and each triangle's side label.
struct Surface {
  const Eigen::MatrixX3d& vertices;
  const Eigen::MatrixXi& faces;
  std::vector<int> used;  // KD-tree point -> surface vertex
  std::unique_ptr<geometry::PointCloudIndex> index;
  std::vector<int> start, around;
  Eigen::MatrixX3d normals;
  Eigen::VectorXi side;

  Surface(const Eigen::MatrixX3d& v, const Eigen::MatrixXi& f, const Eigen::VectorXi& sides)
      : vertices(v), faces(f) {
    start.assign(v.rows() + 1, 0);
    for (Eigen::Index t = 0; t < f.rows(); ++t)
      for (int k = 0; k < 3; ++k) ++start[f(t, k) + 1];
    for (Eigen::Index i = 0; i < v.rows(); ++i) {
      if (start[i + 1] > 0) used.push_back(static_cast<int>(i));
      start[i + 1] += start[i];
    }
    around.resize(start.back());
    std::vector<int> fill(start.begin(), start.end() - 1);
    for (Eigen::Index t = 0; t < f.rows(); ++t)
      for (int k = 0; k < 3; ++k) around[fill[f(t, k)]++] = static_cast<int>(t);
    Eigen::MatrixX3d points(used.size(), 3);
    for (size_t i = 0; i < used.size(); ++i) points.row(i) = v.row(used[i]);
    index = std::make_unique<geometry::PointCloudIndex>(points);
    normals.resize(f.rows(), 3);
    side = Eigen::VectorXi::Zero(f.rows());
    for (Eigen::Index t = 0; t < f.rows(); ++t) {
      const Eigen::Vector3d n = (v.row(f(t, 1)) - v.row(f(t, 0)))
                                    .transpose()
                                    .cross((v.row(f(t, 2)) - v.row(f(t, 0))).transpose());
      const double length = n.norm();
      normals.row(t) = length > 0 ? Eigen::Vector3d(n / length) : Eigen::Vector3d::Zero();
      if (sides.size() == 0) continue;
      // A triangle's side: the label two or three of its corners share.
      const int a = sides[f(t, 0)], b = sides[f(t, 1)], c = sides[f(t, 2)];
      side[t] = (a != 0 && (a == b || a == c)) ? a : (b != 0 && b == c) ? b : 0;
    }
  }

  Candidate closest(const Eigen::Vector3d& p, int t) const {
    const Eigen::Vector3d a = vertices.row(faces(t, 0)), b = vertices.row(faces(t, 1)),
                          c = vertices.row(faces(t, 2));
    const Eigen::Vector2d vw = geometry::closest_point_coordinates(p, a, b, c);
    return {t, vw[0], vw[1], (a + (b - a) * vw[0] + (c - a) * vw[1] - p).norm()};
  }

  // The triangles around the k nearest used vertices of p (each once).
  void candidates(const Eigen::Vector3d& p, int k, std::vector<int>& out) const {
    out.clear();
    for (const auto& [i, unused] : index->nearest_k(p, k)) {
      const int s = used[i];
      for (int j = start[s]; j < start[s + 1]; ++j) out.push_back(around[j]);
    }
    std::sort(out.begin(), out.end());
    out.erase(std::unique(out.begin(), out.end()), out.end());
  }
};

// The other rim's label of an opening side (sides come in pairs 2k + 1, 2k + 2).
int other_side(int side) {
  return side % 2 == 1 ? side + 1 : side - 1;
}

// What one target vertex found: its best candidate, and per rim of its opening the best one.
struct Found {
  Candidate best, rim[2];
  bool fallback = false;
};

Found find(const Surface& s, const Eigen::Vector3d& p, const Eigen::Vector3d& normal,
           double min_cos, int k, std::vector<int>& scratch) {
  s.candidates(p, k, scratch);
  Found found;
  Candidate any;
  const bool test = normal.squaredNorm() > 0;
  for (const int t : scratch) {
    const Candidate c = s.closest(p, t);
    if (c.distance < any.distance) any = c;
    if (test && normal.dot(s.normals.row(t)) < min_cos) continue;
    if (c.distance < found.best.distance) found.best = c;
  }
  if (found.best.triangle < 0) {
    found.best = any;
    found.fallback = test;
  }
  const int side = s.side[found.best.triangle];
  if (side == 0) return found;
  // Each rim's best candidate, of the agreeing triangles (every one after a fallback).
  const int low = side % 2 == 1 ? side : side - 1;
  for (const int t : scratch) {
    const int ts = s.side[t];
    if (ts != low && ts != low + 1) continue;
    if (test && !found.fallback && normal.dot(s.normals.row(t)) < min_cos) continue;
    const Candidate c = s.closest(p, t);
    Candidate& r = found.rim[ts - low];
    if (c.distance < r.distance) r = c;
  }
  return found;
}

}  // namespace

double falloff_weight(double distance, double full, double zero) {
  if (distance <= full) return 1;
  if (distance >= zero) return 0;
  const double t = (distance - full) / (zero - full);
  return 1 - t * t * (3 - 2 * t);
}

BindResult bind_to_surface(const Eigen::MatrixX3d& surface_vertices,
                           const Eigen::MatrixXi& surface_faces,
                           const Eigen::VectorXi& surface_sides,
                           const Eigen::MatrixX3d& target_vertices,
                           const Eigen::MatrixXi& target_faces, const BindOptions& options) {
  const auto start = Clock::now();
  if (surface_vertices.rows() == 0 || !surface_vertices.allFinite())
    throw Error("key transfer: the surface needs finite vertices");
  if (surface_faces.rows() == 0) throw Error("key transfer: the surface has no triangles");
  geometry::check_triangles(surface_faces, surface_vertices.rows(), "surface faces");
  if (surface_sides.size() != 0 && surface_sides.size() != surface_vertices.rows())
    throw Error("key transfer: one side label per surface vertex (got " +
                std::to_string(surface_sides.size()) + " for " +
                std::to_string(surface_vertices.rows()) + " vertices)");
  if (target_vertices.rows() == 0 || !target_vertices.allFinite())
    throw Error("key transfer: the target needs finite vertices");
  if (target_faces.rows() > 0)
    geometry::check_triangles(target_faces, target_vertices.rows(), "target faces");
  if (options.candidates < 8 || options.candidates > 256)
    throw Error("key transfer: candidates must be 8-256 (got " +
                std::to_string(options.candidates) + ")");
  if (!(options.max_normal_angle >= 0 && options.max_normal_angle <= 180))
    throw Error("key transfer: max_normal_angle must be 0-180 degrees");
  if (!(options.full_distance >= 0) || !(options.zero_distance >= 0) ||
      !(options.side_slack >= 0) || options.side_passes < 0)
    throw Error("key transfer: distances, slack and passes must not be negative");

  const Surface s(surface_vertices, surface_faces, surface_sides);
  BindReport report;
  const double diagonal =
      (surface_vertices.colwise().maxCoeff() - surface_vertices.colwise().minCoeff()).norm();
  report.full_distance = options.full_distance > 0 ? options.full_distance : 0.05 * diagonal;
  report.zero_distance = options.zero_distance > 0 ? options.zero_distance : 0.15 * diagonal;
  if (!(report.zero_distance > report.full_distance))
    throw Error("key transfer: zero_distance must exceed full_distance");

  const int n = static_cast<int>(target_vertices.rows());
  Eigen::MatrixX3d normals = target_faces.rows() > 0
                                 ? geometry::vertex_normals(target_vertices, target_faces)
                                 : Eigen::MatrixX3d::Zero(n, 3);
  const double min_cos = std::cos(options.max_normal_angle * kPi / 180);
  const int k = options.candidates;
  // The target's winding: the side most vertices (a subsample) face, by their closest point.
  {
    double agree = 0;
    std::vector<int> scratch;
    for (int i = 0; i < n; i += std::max(1, n / 2000)) {
      const Eigen::Vector3d p = target_vertices.row(i);
      const Found f = find(s, p, Eigen::Vector3d::Zero(), min_cos, k, scratch);
      if (f.best.distance < report.zero_distance)
        agree += normals.row(i).dot(s.normals.row(f.best.triangle));
    }
    report.reversed_normals = agree < 0;
    if (report.reversed_normals) normals = -normals;
  }

  std::vector<Found> found(n);
  int fallbacks = 0;
#pragma omp parallel
  {
    std::vector<int> scratch;
#pragma omp for schedule(dynamic, 512) reduction(+ : fallbacks)
    for (int i = 0; i < n; ++i) {
      found[i] = find(s, target_vertices.row(i).transpose(), normals.row(i).transpose(), min_cos, k,
                      scratch);
      fallbacks += found[i].fallback && found[i].best.distance < report.zero_distance;
    }
  }
  report.normal_fallbacks = fallbacks;

  // The side vote: a vertex at an opening takes the rim most of its target neighbours (at the
  // same opening) bind to, when that rim's candidate is at most side_slack * full_distance
  // farther than the one it holds.
  std::vector<int> side(n);
  for (int i = 0; i < n; ++i) side[i] = s.side[found[i].best.triangle];
  if (target_faces.rows() > 0 && options.side_passes > 0) {
    const Eigen::MatrixX2i edges = geometry::mesh_edges(target_faces, n);
    std::vector<int> first(n + 1, 0), next(2 * edges.rows());
    for (Eigen::Index e = 0; e < edges.rows(); ++e)
      ++first[edges(e, 0) + 1], ++first[edges(e, 1) + 1];
    for (int i = 0; i < n; ++i) first[i + 1] += first[i];
    std::vector<int> fill(first.begin(), first.end() - 1);
    for (Eigen::Index e = 0; e < edges.rows(); ++e) {
      next[fill[edges(e, 0)]++] = edges(e, 1);
      next[fill[edges(e, 1)]++] = edges(e, 0);
    }
    const double slack = options.side_slack * report.full_distance;
    for (int pass = 0; pass < options.side_passes; ++pass) {
      std::vector<int> updated = side;
      int changes = 0;
#pragma omp parallel for schedule(dynamic, 1024) reduction(+ : changes)
      for (int i = 0; i < n; ++i) {
        const int own = side[i];
        if (own == 0) continue;
        const int other = other_side(own);
        int same = 0, opposite = 0;
        for (int j = first[i]; j < first[i + 1]; ++j) {
          same += side[next[j]] == own;
          opposite += side[next[j]] == other;
        }
        const int low = own % 2 == 1 ? own : own - 1;
        const Candidate& there = found[i].rim[other - low];
        if (opposite > same && there.triangle >= 0 &&
            there.distance <= found[i].rim[own - low].distance + slack) {
          updated[i] = other;
          ++changes;
        }
      }
      side.swap(updated);
      report.side_changes += changes;
      if (changes == 0) break;
    }
  }

  BindResult result;
  SurfaceBinding& b = result.binding;
  b.triangle.resize(n);
  b.barycentric.resize(n, 3);
  b.offset.resize(n, 3);
  b.distance.resize(n);
  b.weight.resize(n);
  b.side.resize(n);
  double sum = 0;
  for (int i = 0; i < n; ++i) {
    const Found& f = found[i];
    const int own = s.side[f.best.triangle];
    const Candidate& c =
        (own != 0 && side[i] != own) ? f.rim[side[i] - (own % 2 == 1 ? own : own - 1)] : f.best;
    b.triangle[i] = c.triangle;
    b.barycentric.row(i) << 1 - c.v - c.w, c.v, c.w;
    const Eigen::RowVector3d x =
        b.barycentric(i, 0) * surface_vertices.row(surface_faces(c.triangle, 0)) +
        b.barycentric(i, 1) * surface_vertices.row(surface_faces(c.triangle, 1)) +
        b.barycentric(i, 2) * surface_vertices.row(surface_faces(c.triangle, 2));
    b.offset.row(i) = target_vertices.row(i) - x;
    b.distance[i] = c.distance;
    b.weight[i] = falloff_weight(c.distance, report.full_distance, report.zero_distance);
    b.side[i] = s.side[c.triangle];
    if (b.weight[i] > 0) {
      ++report.bound;
      sum += c.distance;
      report.max_distance = std::max(report.max_distance, c.distance);
    }
    report.full += b.weight[i] == 1;
  }
  report.target_vertices = n;
  report.bound_fraction = double(report.bound) / n;
  report.mean_distance = report.bound > 0 ? sum / report.bound : 0;
  report.ms = ms_since(start);
  result.report = report;
  return result;
}

}  // namespace tsplinemm::transfer
