#include "tsplinemm/registration/align.h"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/median.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/geometry/normals.h"

namespace tsplinemm::registration {
namespace {

constexpr double kPi = 3.14159265358979323846;

// A fixed pseudo-random subset of 0..n-1 of size min(n, count) (all when count <= 0), sorted;
// the same on every call so results are reproducible.
std::vector<int> fixed_subset(int n, int count) {
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  if (count <= 0 || count >= n) return order;
  std::mt19937 random(0x5eed);
  for (int i = 0; i < count; ++i) {
    std::uniform_int_distribution<int> pick(i, n - 1);
    std::swap(order[i], order[pick(random)]);
  }
  order.resize(count);
  std::sort(order.begin(), order.end());
  return order;
}

Eigen::MatrixX3d take_rows(const Eigen::MatrixX3d& m, const std::vector<int>& rows) {
  Eigen::MatrixX3d out(static_cast<Eigen::Index>(rows.size()), 3);
  for (size_t i = 0; i < rows.size(); ++i) out.row(static_cast<Eigen::Index>(i)) = m.row(rows[i]);
  return out;
}

void check_finite(const Eigen::MatrixX3d& m, const std::string& what) {
  if (m.allFinite()) return;
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    if (!m.row(i).allFinite()) throw Error(what + ": row " + std::to_string(i) + " is not finite");
  }
}

void check_icp_options(const IcpOptions& o, const char* caller) {
  const std::string c(caller);
  if (o.max_iterations < 1) throw Error(c + ": max_iterations must be >= 1");
  if (!(o.tolerance >= 0)) throw Error(c + ": tolerance must be >= 0");
  if (!(o.trim_factor > 0) || !std::isfinite(o.trim_factor))
    throw Error(c + ": trim_factor must be finite and > 0");
  if (!(o.max_distance >= 0)) throw Error(c + ": max_distance must be >= 0 (0: no limit)");
  if (!(o.max_normal_angle_degrees > 0)) throw Error(c + ": max_normal_angle_degrees must be > 0");
  if (o.max_source_points < 0) throw Error(c + ": max_source_points must be >= 0 (0: all)");
  if (!(o.max_scale_change == 0 || o.max_scale_change > 1))
    throw Error(c + ": max_scale_change must be 0 (free) or > 1");
}

// The current pairing of the (subset of) source points with their nearest target points.
struct Pairs {
  Eigen::MatrixX3d moved;  // T(source)
  Eigen::VectorXi index;
  Eigen::VectorXd squared;
  Eigen::VectorXd weight;  // 1 inlier, 0 rejected
  int inliers = 0;
  int covered = 0;  // source points the scan surrounds (all without a coverage map)
  double median = 0;
  double rms = 0;
};

// The scan seen from the front (in the model-aligned frame: x right, y up, z forward): square
// cells across the forward axis, each with its most forward point that has surface around it.
struct DepthMap {
  Eigen::Matrix3d axes;  // scan frame -> aligned frame is axesᵀ
  double cell = 1, x0 = 0, y0 = 0;
  int nx = 0, ny = 0;
  std::vector<double> depth;       // -inf where the scan has nothing
  std::vector<Eigen::Index> best;  // the scan point giving the depth, or -1

  bool has(int x, int y) const {
    return x >= 0 && y >= 0 && x < nx && y < ny && best[static_cast<size_t>(y) * nx + x] >= 0;
  }
  // Whether the scan surrounds the front view of `point` (scan frame): its cell and the eight
  // around it hold scan points. A model point beyond a cropped scan's edge pairs with the edge
  // and would drag the model inward (a face-only crop shrinks the model); such pairs are left
  // out.
  bool covers(const Eigen::Vector3d& point) const {
    const Eigen::Vector3d a = axes.transpose() * point;
    const double fx = std::floor((a(0) - x0) / cell), fy = std::floor((a(1) - y0) / cell);
    // Off the map (or a diverged transform): not covered, and no out-of-range int conversion.
    if (!(fx >= -1 && fx <= nx && fy >= -1 && fy <= ny)) return false;
    const int x = static_cast<int>(fx), y = static_cast<int>(fy);
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx)
        if (!has(x + dx, y + dy)) return false;
    return true;
  }
};

struct IcpProblem {
  const Eigen::MatrixX3d& source;   // the subset
  const Eigen::MatrixX3d& normals;  // of the subset, or empty
  const geometry::PointCloudIndex& target;
  const Eigen::MatrixX3d& target_normals;  // or empty
  const DepthMap* coverage = nullptr;      // pairs only where the scan surrounds the source
};

// Pairs at transform `t`. `flip` is -1 while undecided, then 0 or 1 (target normals flipped).
void make_pairs(const IcpProblem& p, const Similarity& t, const IcpOptions& o, int& flip,
                Pairs& out) {
  out.moved = t.apply(p.source);
  // The previous iteration's pairs (the transform moves little) bound the search: the same
  // nearest points, found with fewer visits.
  const bool hinted = out.index.size() == p.source.rows();
  p.target.nearest_into(out.moved, out.index, out.squared, o.parallel, hinted);
  const Eigen::Index n = p.source.rows();
  out.weight = Eigen::VectorXd::Ones(n);
  if (p.coverage)
    for (Eigen::Index i = 0; i < n; ++i)
      if (!p.coverage->covers(out.moved.row(i).transpose())) out.weight[i] = 0;
  std::vector<double> squared;
  for (Eigen::Index i = 0; i < n; ++i)
    if (out.weight[i] > 0) squared.push_back(out.squared[i]);
  out.covered = static_cast<int>(squared.size());
  const double median_sq = squared.empty() ? 0 : quantile(squared, 0.5);
  out.median = std::sqrt(median_sq);
  double limit_sq = o.trim_factor * o.trim_factor * median_sq;
  if (o.max_distance > 0) limit_sq = std::min(limit_sq, o.max_distance * o.max_distance);
  for (Eigen::Index i = 0; i < n; ++i)
    if (out.squared[i] > limit_sq) out.weight[i] = 0;

  const bool normals =
      p.normals.rows() > 0 && p.target_normals.rows() > 0 && o.max_normal_angle_degrees < 180;
  if (normals) {
    const double cos_limit = std::cos(o.max_normal_angle_degrees * kPi / 180);
    Eigen::VectorXd dots = Eigen::VectorXd::Constant(n, std::numeric_limits<double>::quiet_NaN());
    int negative = 0, valid = 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      const Eigen::Vector3d ns = t.rotation * p.normals.row(i).transpose();
      const Eigen::Vector3d nt = p.target_normals.row(out.index[i]).transpose();
      if (ns.squaredNorm() == 0 || nt.squaredNorm() == 0) continue;  // no normal: no test
      dots[i] = ns.dot(nt) / std::sqrt(ns.squaredNorm() * nt.squaredNorm());
      if (out.weight[i] > 0) {
        ++valid;
        negative += dots[i] < 0;
      }
    }
    if (flip < 0) flip = (o.auto_flip_normals && 2 * negative > valid) ? 1 : 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      if (std::isnan(dots[i])) continue;
      const double dot = flip ? -dots[i] : dots[i];
      if (dot < cos_limit) out.weight[i] = 0;
    }
  }
  out.inliers = 0;
  double sum = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    if (out.weight[i] > 0) {
      ++out.inliers;
      sum += out.squared[i];
    }
  }
  out.rms = out.inliers ? std::sqrt(sum / out.inliers) : 0;
}

Eigen::Matrix3d rotation_from_vector(const Eigen::Vector3d& w) {
  const double angle = w.norm();
  if (angle < 1e-300) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
}

// One point-to-plane step about the weighted centroid c of the moved inliers:
// r_i = n . (x - q) + w . ((x - c) x n) + tau . n + sigma (x - c) . n, linearised in (w, tau,
// sigma); returns the increment as a similarity (false when the system is singular).
// The plane is the target's tangent plane at q when the target has normals, else the source's
// (rotated by the current transform) at x: near convergence both describe the same surface.
bool point_to_plane_step(const IcpProblem& p, const Pairs& pairs, const Eigen::Matrix3d& rotation,
                         bool with_scale, Similarity& increment) {
  const Eigen::Index n = pairs.moved.rows();
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  double total = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    if (pairs.weight[i] == 0) continue;
    c += pairs.moved.row(i).transpose();
    total += 1;
  }
  if (total < 7) return false;
  c /= total;
  const int dof = with_scale ? 7 : 6;
  Eigen::Matrix<double, 7, 7> ata = Eigen::Matrix<double, 7, 7>::Zero();
  Eigen::Matrix<double, 7, 1> atb = Eigen::Matrix<double, 7, 1>::Zero();
  for (Eigen::Index i = 0; i < n; ++i) {
    if (pairs.weight[i] == 0) continue;
    const Eigen::Vector3d normal =
        p.target_normals.rows() ? Eigen::Vector3d(p.target_normals.row(pairs.index[i]).transpose())
                                : Eigen::Vector3d(rotation * p.normals.row(i).transpose());
    if (normal.squaredNorm() == 0) continue;
    const Eigen::Vector3d x = pairs.moved.row(i).transpose();
    const Eigen::Vector3d q = p.target.point(pairs.index[i]);
    const Eigen::Vector3d xc = x - c;
    Eigen::Matrix<double, 7, 1> row;
    row << xc.cross(normal), normal, xc.dot(normal);
    const double r = normal.dot(x - q);
    ata += row * row.transpose();
    atb -= row * r;
  }
  const Eigen::MatrixXd a = ata.topLeftCorner(dof, dof);
  const Eigen::VectorXd b = atb.head(dof);
  const double damping = 1e-12 * a.trace() / dof;
  const Eigen::FullPivLU<Eigen::MatrixXd> lu(a + damping * Eigen::MatrixXd::Identity(dof, dof));
  if (lu.rank() < dof) return false;
  const Eigen::VectorXd x = lu.solve(b);
  if (!x.allFinite()) return false;
  increment.rotation = rotation_from_vector(x.head<3>());
  increment.scale = with_scale ? std::max(1e-3, 1.0 + x[6]) : 1.0;
  const Eigen::Vector3d tau = x.segment<3>(3);
  increment.translation = c + tau - increment.scale * (increment.rotation * c);
  return true;
}

// ICP on a prepared subset. Fills every report field except source_points_used / elapsed_ms.
Similarity run_icp(const IcpProblem& p, const Similarity& initial, const IcpOptions& o,
                   IcpReport& report) {
  const Eigen::Index n = p.source.rows();
  const Eigen::Vector3d centroid = p.source.colwise().mean().transpose();
  const double radius =
      std::sqrt((p.source.rowwise() - centroid.transpose()).rowwise().squaredNorm().mean());
  const bool plane =
      o.metric == IcpMetric::point_to_plane ||
      (o.metric == IcpMetric::automatic && (p.normals.rows() > 0 || p.target_normals.rows() > 0));
  Similarity t = initial;
  int flip = -1;
  Pairs pairs;
  report.converged = false;
  report.iterations = 0;
  for (int iteration = 0; iteration < o.max_iterations; ++iteration) {
    make_pairs(p, t, o, flip, pairs);
    if (pairs.inliers < 3) break;
    Similarity increment;
    if (plane) {
      if (!point_to_plane_step(p, pairs, t.rotation, o.with_scale, increment)) break;
    } else {
      Eigen::MatrixX3d x(pairs.inliers, 3), q(pairs.inliers, 3);
      for (Eigen::Index i = 0, k = 0; i < n; ++i) {
        if (pairs.weight[i] == 0) continue;
        x.row(k) = pairs.moved.row(i);
        q.row(k) = p.target.points().row(pairs.index[i]);
        ++k;
      }
      try {
        increment = umeyama(x, q, o.with_scale);
      } catch (const Error&) {
        break;  // the inliers collapsed onto a line: no further step is defined
      }
    }
    if (o.max_scale_change > 0) {
      const double lo = initial.scale / o.max_scale_change, hi = initial.scale * o.max_scale_change;
      const double total = std::clamp(increment.scale * t.scale, lo, hi);
      if (total != increment.scale * t.scale) {
        // Keep the rotation, refit the translation for the clamped scale.
        Eigen::Vector3d mx = Eigen::Vector3d::Zero(), mq = Eigen::Vector3d::Zero();
        for (Eigen::Index i = 0; i < n; ++i) {
          if (pairs.weight[i] == 0) continue;
          mx += pairs.moved.row(i).transpose();
          mq += p.target.point(pairs.index[i]);
        }
        mx /= pairs.inliers;
        mq /= pairs.inliers;
        increment.scale = total / t.scale;
        increment.translation = mq - increment.scale * (increment.rotation * mx);
      }
    }
    // RMS motion of the source points under the increment.
    const Eigen::MatrixX3d moved = increment.apply(pairs.moved);
    const double motion = std::sqrt((moved - pairs.moved).rowwise().squaredNorm().mean());
    t = increment.compose(t);
    report.iterations = iteration + 1;
    if (!(motion > o.tolerance * t.scale * radius)) {
      report.converged = true;
      break;
    }
  }
  make_pairs(p, t, o, flip, pairs);
  report.rms = pairs.rms;
  report.median_distance = pairs.median;
  report.inlier_fraction = pairs.covered ? static_cast<double>(pairs.inliers) / pairs.covered : 0;
  report.target_normals_flipped = flip == 1;
  return t;
}

}  // namespace

Similarity icp_similarity(const Eigen::MatrixX3d& source, const Eigen::MatrixX3d& source_normals,
                          const geometry::PointCloudIndex& target,
                          const Eigen::MatrixX3d& target_points,
                          const Eigen::MatrixX3d& target_normals, const Similarity& initial,
                          const IcpOptions& options, IcpReport* report) {
  const auto start = Clock::now();
  if (source.rows() < 3)
    throw Error("icp_similarity: need at least 3 source points, got " +
                std::to_string(source.rows()));
  if (source_normals.rows() != 0 && source_normals.rows() != source.rows())
    throw Error("icp_similarity: source_normals has " + std::to_string(source_normals.rows()) +
                " rows for " + std::to_string(source.rows()) + " source points (or pass none)");
  if (target_points.rows() != target.size())
    throw Error("icp_similarity: target_points has " + std::to_string(target_points.rows()) +
                " rows but the index holds " + std::to_string(target.size()) +
                " points; pass the points the index was built from");
  if (target_normals.rows() != 0 && target_normals.rows() != target_points.rows())
    throw Error("icp_similarity: target_normals has " + std::to_string(target_normals.rows()) +
                " rows for " + std::to_string(target_points.rows()) +
                " target points (or pass none)");
  if (options.metric == IcpMetric::point_to_plane && target_normals.rows() == 0 &&
      source_normals.rows() == 0)
    throw Error("icp_similarity: point_to_plane needs target normals (or source normals)");
  check_icp_options(options, "icp_similarity");
  check_finite(source, "icp_similarity: source");
  check_finite(source_normals, "icp_similarity: source_normals");
  check_finite(target_normals, "icp_similarity: target_normals");
  validate_similarity(initial, "icp_similarity: initial");

  const std::vector<int> rows =
      fixed_subset(static_cast<int>(source.rows()), options.max_source_points);
  const Eigen::MatrixX3d subset = take_rows(source, rows);
  const Eigen::MatrixX3d subset_normals =
      source_normals.rows() ? take_rows(source_normals, rows) : Eigen::MatrixX3d(0, 3);
  const IcpProblem problem{subset, subset_normals, target, target_normals};
  IcpReport local;
  const Similarity result = run_icp(problem, initial, options, local);
  local.source_points_used = static_cast<int>(rows.size());
  local.elapsed_ms = ms_since(start);
  if (report) *report = local;
  return result;
}

namespace {

// Trimmed RMS (model units) of the model points' distances to the scan at transform t: the
// `fraction` closest points enter; with a coverage map, of the points the scan surrounds only
// (a face-only crop covers a fraction of the model).
double alignment_score(const Eigen::MatrixX3d& points, const geometry::PointCloudIndex& scan,
                       const Similarity& t, double fraction, bool parallel,
                       const DepthMap* coverage = nullptr) {
  Eigen::VectorXi index;
  Eigen::VectorXd squared;
  const Eigen::MatrixX3d moved = t.apply(points);
  scan.nearest_into(moved, index, squared, parallel);
  std::vector<double> values;
  for (Eigen::Index i = 0; i < squared.size(); ++i)
    if (!coverage || coverage->covers(moved.row(i).transpose())) values.push_back(squared[i]);
  if (values.empty()) return std::numeric_limits<double>::infinity();
  std::sort(values.begin(), values.end());
  const size_t keep = std::max<size_t>(1, static_cast<size_t>(fraction * values.size()));
  double sum = 0;
  for (size_t i = 0; i < keep; ++i) sum += values[i];
  return std::sqrt(sum / keep) / t.scale;
}

struct Start {
  Similarity transform;
  double unit_scale = 1;  // the scale hypothesis the start came from
  int map = 0;            // its depth map
  double score = std::numeric_limits<double>::infinity();
};

}  // namespace

namespace {

// Rotation of the model about its up (yaw) then right (pitch) axis, degrees.
Eigen::Matrix3d yaw_pitch(double yaw, double pitch) {
  return Eigen::AngleAxisd(yaw * kPi / 180, Eigen::Vector3d::UnitY()).toRotationMatrix() *
         Eigen::AngleAxisd(pitch * kPi / 180, Eigen::Vector3d::UnitX()).toRotationMatrix();
}

// A place for the model's nose tip found by face_anchors.
struct Anchor {
  Eigen::Vector3d tip;  // in the aligned frame
  double yaw = 0, pitch = 0, cost = 0;
};

// The scan's depth map in the aligned frame (its points in the model's axes: x right, y up,
// z forward; `aligned` = scan points x axes): square cells of an eighth of a face width, each
// keeping its most forward point with surface around it (more than support_count - 1 neighbours
// within support_radius, so isolated outliers in front of the face never count).
DepthMap make_depth_map(const Eigen::MatrixX3d& aligned, const geometry::PointCloudIndex& scan,
                        const Eigen::Matrix3d& axes, double face_width, double support_radius,
                        int support_count) {
  // A few stray points metres away (scanner noise) would make the map so large that its cells
  // outgrow the face: where the extents are more than twice those without the farthest 0.1 % on
  // each side, the map covers only the latter, and points beyond are left out of it.
  // (Quantiles of at most ~20,000 evenly spaced points: the map is made per candidate unit, and
  // a million-point cloud need not be copied and partitioned each time.)
  Eigen::Vector3d lo = aligned.colwise().minCoeff(), hi = aligned.colwise().maxCoeff();
  const Eigen::Index step = std::max<Eigen::Index>(1, aligned.rows() / 20000);
  for (int axis = 0; axis < 2; ++axis) {
    std::vector<double> v;
    v.reserve(aligned.rows() / step + 1);
    for (Eigen::Index i = 0; i < aligned.rows(); i += step) v.push_back(aligned(i, axis));
    const double low = quantile(v, 0.001), high = quantile(std::move(v), 0.999);
    if (hi(axis) - lo(axis) > 2 * (high - low)) {
      lo(axis) = low;
      hi(axis) = high;
    }
  }
  double cell = face_width / 8;
  // A scene much larger than a face (a full body at this scale) gets coarser cells.
  constexpr double kMaxCells = 2.5e5;
  const double area = (hi(0) - lo(0) + cell) * (hi(1) - lo(1) + cell);
  if (area / (cell * cell) > kMaxCells) cell = std::sqrt(area / kMaxCells);
  const int nx = static_cast<int>((hi(0) - lo(0)) / cell) + 1;
  const int ny = static_cast<int>((hi(1) - lo(1)) / cell) + 1;
  auto cell_of = [&](Eigen::Index i) {
    const double x = aligned(i, 0), y = aligned(i, 1);
    if (!(x >= lo(0) && x <= hi(0) && y >= lo(1) && y <= hi(1))) return -1;
    const int cx = std::min(nx - 1, static_cast<int>((x - lo(0)) / cell));
    const int cy = std::min(ny - 1, static_cast<int>((y - lo(1)) / cell));
    return cy * nx + cx;
  };
  // Points bucketed by cell (counting sort); each cell's supported most forward point.
  std::vector<int> offset(static_cast<size_t>(nx) * ny + 1, 0);
  std::vector<int> cells(aligned.rows());
  for (Eigen::Index i = 0; i < aligned.rows(); ++i)
    if ((cells[i] = cell_of(i)) >= 0) ++offset[cells[i] + 1];
  for (size_t c = 1; c < offset.size(); ++c) offset[c] += offset[c - 1];
  std::vector<Eigen::Index> bucket(offset.back());
  std::vector<int> fill(offset.begin(), offset.end() - 1);
  for (Eigen::Index i = 0; i < aligned.rows(); ++i)
    if (cells[i] >= 0) bucket[fill[cells[i]]++] = i;
  constexpr int kMaxChecks = 32;  // candidates per cell checked for support
  DepthMap map;
  map.axes = axes;
  map.cell = cell;
  map.x0 = lo(0);
  map.y0 = lo(1);
  map.nx = nx;
  map.ny = ny;
  map.depth.assign(static_cast<size_t>(nx) * ny, -std::numeric_limits<double>::infinity());
  map.best.assign(map.depth.size(), -1);
  for (size_t c = 0; c + 1 < offset.size(); ++c) {
    const auto first = bucket.begin() + offset[c], last = bucket.begin() + offset[c + 1];
    const auto checked = first + std::min<std::ptrdiff_t>(kMaxChecks, last - first);
    std::partial_sort(first, checked, last, [&](Eigen::Index a, Eigen::Index b) {
      return aligned(a, 2) > aligned(b, 2);
    });
    for (auto it = first; it != checked; ++it) {
      const auto around = scan.nearest_k(scan.point(static_cast<int>(*it)), support_count);
      if (static_cast<int>(around.size()) == support_count &&
          around.back().second <= support_radius * support_radius) {
        map.best[c] = *it;
        map.depth[c] = aligned(*it, 2);
        break;
      }
    }
  }
  return map;
}

// Where the face is, as a 2.5D template match on the scan's depth map. The model, turned by each
// yaw and pitch of the search and scaled by `scale`, becomes a depth map of the same cells
// relative to its tip. Every scan cell is tried as the tip's cell: the depth offset is the median
// difference over the model's cells, the cost the truncated absolute difference (a cell the scan
// lacks costs the truncation). The `count` cheapest places at least a third of a face width apart
// are returned, with their yaw and pitch. Unlike "the most forward point is the nose", this finds
// a face turned so far that a shoulder, the chest or the chin is further forward than its nose.
std::vector<Anchor> face_anchors(const DepthMap& map, const Eigen::MatrixX3d& model_points,
                                 const Eigen::Vector3d& tip, double scale, double face_width,
                                 const std::vector<double>& search_yaw,
                                 const std::vector<double>& search_pitch, int count) {
  const double cell = map.cell;
  const int nx = map.nx, ny = map.ny;
  const std::vector<double>& depth = map.depth;
  constexpr double kNone = -std::numeric_limits<double>::infinity();
  // Model templates: per rotation, the most forward model depth per cell offset from the tip.
  struct Template {
    double yaw, pitch;
    std::vector<int> dx, dy;
    std::vector<double> z;
  };
  std::vector<Template> templates;
  for (double yaw : search_yaw)
    for (double pitch : search_pitch) {
      const Eigen::Matrix3d r = yaw_pitch(yaw, pitch);
      std::map<std::pair<int, int>, double> front;
      for (Eigen::Index i = 0; i < model_points.rows(); ++i) {
        const Eigen::Vector3d q = scale * (r * (model_points.row(i).transpose() - tip));
        const std::pair<int, int> key(static_cast<int>(std::lround(q(0) / cell)),
                                      static_cast<int>(std::lround(q(1) / cell)));
        const auto [it, inserted] = front.emplace(key, q(2));
        if (!inserted) it->second = std::max(it->second, q(2));
      }
      Template t{yaw, pitch, {}, {}, {}};
      for (const auto& [key, z] : front) {
        t.dx.push_back(key.first);
        t.dy.push_back(key.second);
        t.z.push_back(z);
      }
      templates.push_back(std::move(t));
    }

  const double truncation = 0.1 * face_width;
  std::vector<Anchor> ranked;
  std::vector<double> differences;
  for (int y = 0; y < ny; ++y)
    for (int x = 0; x < nx; ++x) {
      if (depth[static_cast<size_t>(y) * nx + x] == kNone) continue;
      Anchor a;
      a.cost = std::numeric_limits<double>::infinity();
      for (const Template& t : templates) {
        differences.clear();
        for (size_t k = 0; k < t.z.size(); ++k) {
          const int cx = x + t.dx[k], cy = y + t.dy[k];
          if (cx < 0 || cy < 0 || cx >= nx || cy >= ny) continue;
          const double d = depth[static_cast<size_t>(cy) * nx + cx];
          if (d != kNone) differences.push_back(d - t.z[k]);
        }
        if (4 * differences.size() < t.z.size()) continue;  // most of the face off the scan
        const double tip_depth = quantile(differences, 0.5);
        double cost = truncation * static_cast<double>(t.z.size() - differences.size());
        for (double d : differences) cost += std::min(truncation, std::abs(d - tip_depth));
        cost /= static_cast<double>(t.z.size());
        if (cost < a.cost) {
          a.cost = cost;
          a.yaw = t.yaw;
          a.pitch = t.pitch;
          a.tip = Eigen::Vector3d(map.x0 + (x + 0.5) * cell, map.y0 + (y + 0.5) * cell, tip_depth);
        }
      }
      if (std::isfinite(a.cost)) ranked.push_back(a);
    }
  std::sort(ranked.begin(), ranked.end(),
            [](const Anchor& a, const Anchor& b) { return a.cost < b.cost; });
  // The cheapest first; a place within a third of a face width of a chosen one is the same face.
  std::vector<Anchor> chosen;
  for (const Anchor& a : ranked) {
    if (static_cast<int>(chosen.size()) == count) break;
    bool near = false;
    for (const Anchor& c : chosen) near |= (a.tip - c.tip).head<2>().norm() < face_width / 3;
    if (!near) chosen.push_back(a);
  }
  return chosen;
}

// auto_initial_alignment on an index of (at most max_scan_points of) the scan.
Similarity align_on_index(const Eigen::MatrixX3d& model_points,
                          const geometry::PointCloudIndex& scan, const Eigen::Vector3d& scan_up,
                          const Eigen::Vector3d& scan_forward, const AutoAlignOptions& options,
                          AutoAlignReport* report, Clock::time_point start_time) {
  const char* caller = "auto_initial_alignment";
  if (model_points.rows() < 10)
    throw Error(std::string(caller) + ": need at least 10 model points, got " +
                std::to_string(model_points.rows()));
  check_finite(model_points, std::string(caller) + ": model_points");
  if (scan.size() < 10)
    throw Error(std::string(caller) + ": the scan has only " + std::to_string(scan.size()) +
                " points");
  if (!scan_up.allFinite() || !scan_forward.allFinite() || scan_up.norm() == 0 ||
      scan_forward.norm() == 0)
    throw Error(std::string(caller) +
                ": scan_up and scan_forward must be finite, non-zero vectors");
  if (!(options.model_units_per_meter > 0))
    throw Error(std::string(caller) + ": model_units_per_meter must be > 0");
  if (options.scan_units_per_meter.empty())
    throw Error(std::string(caller) + ": scan_units_per_meter is empty");
  for (double u : options.scan_units_per_meter)
    if (!(u > 0)) throw Error(std::string(caller) + ": scan_units_per_meter entries must be > 0");
  for (double f : options.scale_factors)
    if (!(f > 0)) throw Error(std::string(caller) + ": scale_factors entries must be > 0");
  if (options.scale_factors.empty() || options.yaw_degrees.empty() ||
      options.pitch_degrees.empty() || options.search_yaw_degrees.empty() ||
      options.search_pitch_degrees.empty())
    throw Error(std::string(caller) +
                ": scale_factors, yaw_degrees, pitch_degrees, search_yaw_degrees and "
                "search_pitch_degrees need >= 1 entry");
  for (const auto* angles : {&options.yaw_degrees, &options.pitch_degrees,
                             &options.search_yaw_degrees, &options.search_pitch_degrees})
    for (double a : *angles)
      if (!std::isfinite(a)) throw Error(std::string(caller) + ": angles must be finite");
  if (options.max_anchors < 1 || options.coarse_points < 10 || options.coarse_iterations < 1 ||
      options.refine_candidates < 1 || options.refine_points < 10 ||
      !(options.refine_score_ratio >= 1))
    throw Error(std::string(caller) +
                ": max_anchors, coarse_iterations, refine_candidates must be >= 1, "
                "coarse_points and refine_points >= 10, refine_score_ratio >= 1");
  if (!(options.anchor_support_radius > 0) || options.anchor_support_points < 0)
    throw Error(std::string(caller) +
                ": anchor_support_radius must be > 0 and anchor_support_points >= 0");
  if (!(options.face_crop_extent_ratio >= 0))
    throw Error(std::string(caller) + ": face_crop_extent_ratio must be >= 0");
  if (!(options.neighbourhood > 0) || !(options.score_fraction > 0) || options.score_fraction > 1)
    throw Error(std::string(caller) + ": neighbourhood must be > 0 and score_fraction in (0, 1]");
  if (!(options.min_extent_ratio > 0) || !(options.max_extent_ratio > options.min_extent_ratio))
    throw Error(std::string(caller) + ": need 0 < min_extent_ratio < max_extent_ratio");
  check_icp_options(options.icp, caller);

  // Model frame -> scan frame: columns are the scan's right, up and forward axes.
  const Eigen::Vector3d up = scan_up.normalized();
  Eigen::Vector3d forward = scan_forward - scan_forward.dot(up) * up;
  if (forward.norm() < 1e-3 * scan_forward.norm())
    throw Error(std::string(caller) + ": scan_up and scan_forward are parallel");
  forward.normalize();
  Eigen::Matrix3d axes;
  axes.col(0) = up.cross(forward);
  axes.col(1) = up;
  axes.col(2) = forward;

  // Model size (robust extents) and tip (most forward point).
  std::vector<double> mx(model_points.rows()), my(model_points.rows());
  for (Eigen::Index i = 0; i < model_points.rows(); ++i) {
    mx[i] = model_points(i, 0);
    my[i] = model_points(i, 1);
  }
  const double model_width = quantile(mx, 0.98) - quantile(mx, 0.02);
  const double model_height = quantile(my, 0.98) - quantile(my, 0.02);
  if (!(model_width > 0) || !(model_height > 0))
    throw Error(std::string(caller) + ": the model points have no extent in x or y");
  Eigen::Index tip_row = 0;
  model_points.col(2).maxCoeff(&tip_row);
  const Eigen::Vector3d tip = model_points.row(tip_row).transpose();

  // Scan in the aligned frame (x right, y up, z forward).
  const geometry::RowPoints& scan_points = scan.points();
  const Eigen::MatrixX3d aligned = scan_points * axes;
  std::vector<double> sx(aligned.rows());
  for (Eigen::Index i = 0; i < aligned.rows(); ++i) sx[i] = aligned(i, 0);
  const double scan_width = quantile(sx, 0.98) - quantile(sx, 0.02);

  // Robust centres (2-98 % extents; the median depth) of the scan and of the model.
  const auto robust_centre = [](const Eigen::MatrixX3d& points) {
    Eigen::Vector3d c;
    for (int axis = 0; axis < 3; ++axis) {
      std::vector<double> v(points.rows());
      for (Eigen::Index i = 0; i < points.rows(); ++i) v[i] = points(i, axis);
      c(axis) = axis < 2 ? 0.5 * (quantile(v, 0.02) + quantile(v, 0.98)) : quantile(v, 0.5);
    }
    return c;
  };
  // Where the model's tip goes when the model is centred on the scan (scaled by the unit);
  // computed once, for the first unit at which the scan is about one face wide.
  std::optional<Eigen::Vector3d> centred_offset, scan_centre;

  // Plausible scales.
  std::vector<double> scales;
  for (double units : options.scan_units_per_meter) {
    const double s = units / options.model_units_per_meter;
    const double ratio = scan_width / (s * model_width);
    if (ratio >= options.min_extent_ratio && ratio <= options.max_extent_ratio) {
      for (double f : options.scale_factors) scales.push_back(s * f);
    }
  }
  if (scales.empty())
    throw Error(std::string(caller) + ": no candidate unit fits the scan: its width is " +
                std::to_string(scan_width) + " scan units against a model width of " +
                std::to_string(model_width) +
                " model units; set scan_units_per_meter (and model_units_per_meter)");

  // Starts: for every scale, the model's tip on each of the places face_anchors finds, turned as
  // it found and by the yaw and pitch offsets around that.
  std::vector<Start> starts;
  std::vector<DepthMap> maps;  // per scale
  const Eigen::MatrixX3d coarse_model = take_rows(
      model_points, fixed_subset(static_cast<int>(model_points.rows()), options.coarse_points));
  for (double s : scales) {
    maps.push_back(make_depth_map(aligned, scan, axes, s * model_width,
                                  options.anchor_support_radius * s * model_width,
                                  options.anchor_support_points + 1));
    std::vector<Anchor> anchors =
        face_anchors(maps.back(), coarse_model, tip, s, s * model_width, options.search_yaw_degrees,
                     options.search_pitch_degrees, options.max_anchors);
    // A scan about one face wide at this unit is the face (a face scanner's crop): the model
    // centred on it, facing forward, is one more start. The depth-map search alone is weak
    // there: nothing around the face tells a turned model on one cheek from the face itself.
    if (scan_width <= options.face_crop_extent_ratio * s * model_width) {
      if (!scan_centre) {
        scan_centre = robust_centre(aligned);
        centred_offset = tip - robust_centre(model_points);
      }
      Anchor centred;
      centred.tip = *scan_centre + s * *centred_offset;
      anchors.push_back(centred);
    }
    for (const Anchor& a : anchors) {
      for (double yaw : options.yaw_degrees) {
        for (double pitch : options.pitch_degrees) {
          Start start;
          start.unit_scale = s;
          start.map = static_cast<int>(maps.size()) - 1;
          start.transform.scale = s;
          start.transform.rotation = axes * yaw_pitch(a.yaw + yaw, a.pitch + pitch);
          start.transform.translation = axes * a.tip - s * (start.transform.rotation * tip);
          starts.push_back(start);
        }
      }
    }
  }

  if (starts.empty())
    throw Error(std::string(caller) +
                ": the scan does not look like a face: no part of it is large enough to hold "
                "the model's face at any plausible unit (give landmarks or --up/--forward?)");

  // Coarse ICP from every start, in parallel over the starts.
  const Eigen::MatrixX3d no_normals(0, 3);
#pragma omp parallel for schedule(dynamic)
  for (int k = 0; k < static_cast<int>(starts.size()); ++k) {
    Start& start = starts[k];
    const IcpProblem coarse_problem{coarse_model, no_normals, scan, no_normals, &maps[start.map]};
    IcpOptions coarse = options.icp;
    coarse.metric = IcpMetric::point_to_point;
    coarse.max_iterations = options.coarse_iterations;
    coarse.tolerance = std::max(coarse.tolerance, 1e-4);
    coarse.max_distance = options.neighbourhood * start.unit_scale * model_width;
    coarse.max_scale_change = 1.6;
    coarse.parallel = false;
    IcpReport ignored;
    try {
      start.transform = run_icp(coarse_problem, start.transform, coarse, ignored);
      start.score = alignment_score(coarse_model, scan, start.transform, options.score_fraction,
                                    false, &maps[start.map]);
    } catch (...) {
      start.score = std::numeric_limits<double>::infinity();
    }
  }
  std::sort(starts.begin(), starts.end(),
            [](const Start& a, const Start& b) { return a.score < b.score; });

  // Refine the best start and up to refine_candidates - 1 other, distinct starts of its unit whose
  // coarse score is within refine_score_ratio of it, and so for every larger unit; a smaller
  // unit's best start only, and only when it too is within refine_score_ratio of the best. Per
  // unit, because the coarse stage's few points and iterations can rank a wrong unit first (a
  // model 10x too small lies flat on a patch of cheek and scores better than the right one still
  // settling on a smiling face with a hole between the lips); the refined scores tell them apart
  // (below). A smaller unit far behind cannot win there, as a larger unit is preferred within
  // that ratio, so refining it would only cost time (on every axis candidate of a scan).
  std::vector<int> chosen;
  std::vector<double> units;
  for (const Start& s : starts)
    if (std::find(units.begin(), units.end(), s.unit_scale) == units.end())
      units.push_back(s.unit_scale);
  for (double unit : units) {
    const int most = unit >= units[0] ? options.refine_candidates : 1;
    std::vector<int> of_unit;
    for (int k = 0; k < static_cast<int>(starts.size()) && static_cast<int>(of_unit.size()) < most;
         ++k) {
      if (starts[k].unit_scale != unit) continue;
      if (!std::isfinite(starts[k].score)) break;
      const double reference = of_unit.empty() ? starts[0].score : starts[of_unit[0]].score;
      if ((unit < units[0] || !of_unit.empty()) &&
          starts[k].score > options.refine_score_ratio * reference)
        break;
      bool distinct = true;
      for (int c : of_unit) {
        const double apart =
            (starts[k].transform.apply(tip) - starts[c].transform.apply(tip)).norm();
        const double angle = Eigen::AngleAxisd(starts[k].transform.rotation.transpose() *
                                               starts[c].transform.rotation)
                                 .angle();
        if (apart < 0.05 * starts[c].transform.scale * model_width && angle < 5 * kPi / 180)
          distinct = false;
      }
      if (distinct) of_unit.push_back(k);
    }
    chosen.insert(chosen.end(), of_unit.begin(), of_unit.end());
  }
  const std::vector<int> refine_rows =
      fixed_subset(static_cast<int>(model_points.rows()), options.refine_points);
  const Eigen::MatrixX3d refine_model = take_rows(model_points, refine_rows);
  Eigen::MatrixX3d refine_normals(0, 3);
  if (options.refine_point_to_plane) {
    const geometry::PointCloudIndex model_index(model_points);
    refine_normals = take_rows(
        geometry::point_cloud_normals(model_index, 12, Eigen::Vector3d::UnitZ()), refine_rows);
  }

  struct Refined {
    double unit = 0, score = std::numeric_limits<double>::infinity();
    Similarity transform;
    IcpReport report;
  };
  std::vector<Refined> refined;
  for (int k : chosen) {
    IcpOptions fine = options.icp;
    fine.metric =
        options.refine_point_to_plane ? IcpMetric::point_to_plane : IcpMetric::point_to_point;
    if (fine.max_distance == 0)
      fine.max_distance = options.neighbourhood * starts[k].unit_scale * model_width;
    if (fine.max_scale_change == 0) fine.max_scale_change = 1.6;
    fine.tolerance = std::max(fine.tolerance, 1e-4);
    Refined f;
    f.unit = starts[k].unit_scale;
    const IcpProblem refine_problem{refine_model, refine_normals, scan, no_normals,
                                    &maps[starts[k].map]};
    f.transform = run_icp(refine_problem, starts[k].transform, fine, f.report);
    f.score = alignment_score(refine_model, scan, f.transform, options.score_fraction,
                              options.icp.parallel, &maps[starts[k].map]);
    refined.push_back(f);
  }
  // The lowest refined score wins, except that a larger unit (the model bigger in the scan) wins
  // when its score is within refine_score_ratio of it. Where two units both fit the scan's size,
  // it is a face (or a head and shoulders) at the larger one and a scene several face widths
  // across at the smaller one; a small model finds some patch of a face to lie on (at a tenth of
  // the size, on a smiling face with a hole between the lips, about as well as the right one on
  // the whole face), while a model too big for the face fits clearly worse.
  double lowest = std::numeric_limits<double>::infinity();
  for (const Refined& f : refined) lowest = std::min(lowest, f.score);
  const Refined* chosen_fit = nullptr;
  for (const Refined& f : refined)
    if (std::isfinite(f.score) && f.score <= options.refine_score_ratio * lowest &&
        (!chosen_fit || f.unit > chosen_fit->unit ||
         (f.unit == chosen_fit->unit && f.score < chosen_fit->score)))
      chosen_fit = &f;
  const double best_score =
      chosen_fit ? chosen_fit->score : std::numeric_limits<double>::infinity();
  const Similarity best = chosen_fit ? chosen_fit->transform : Similarity{};
  IcpReport best_report = chosen_fit ? chosen_fit->report : IcpReport{};
  if (!std::isfinite(best_score))
    throw Error(std::string(caller) +
                ": the scan does not look like a face: no start produced an alignment");
  best_report.source_points_used = static_cast<int>(refine_rows.size());
  if (report) {
    report->converged =
        best_report.converged && best_report.inlier_fraction >= options.min_inlier_fraction;
    report->inlier_fraction = best_report.inlier_fraction;
    report->rms = best_report.rms;
    report->score = best_score;
    report->scan_units_per_meter = best.scale * options.model_units_per_meter;
    report->starts = static_cast<int>(starts.size());
    report->refined = static_cast<int>(chosen.size());
    report->units_tried = static_cast<int>(scales.size() / options.scale_factors.size());
    report->icp = best_report;
    report->elapsed_ms = ms_since(start_time);
  }
  return best;
}

}  // namespace

Similarity auto_initial_alignment(const Eigen::MatrixX3d& model_points,
                                  const geometry::PointCloudIndex& scan,
                                  const Eigen::Vector3d& scan_up,
                                  const Eigen::Vector3d& scan_forward,
                                  const AutoAlignOptions& options, AutoAlignReport* report) {
  const auto start = Clock::now();
  if (options.max_scan_points < 1000)
    throw Error("auto_initial_alignment: max_scan_points must be >= 1000");
  if (scan.size() <= options.max_scan_points)
    return align_on_index(model_points, scan, scan_up, scan_forward, options, report, start);
  // A fixed subset of a large scan: as good for a pose, and queries stay cheap.
  const std::vector<int> rows = fixed_subset(scan.size(), options.max_scan_points);
  Eigen::MatrixX3d subset(static_cast<Eigen::Index>(rows.size()), 3);
  for (size_t i = 0; i < rows.size(); ++i)
    subset.row(static_cast<Eigen::Index>(i)) = scan.points().row(rows[i]);
  const geometry::PointCloudIndex index(subset);
  return align_on_index(model_points, index, scan_up, scan_forward, options, report, start);
}

Similarity auto_initial_alignment(const Eigen::MatrixX3d& model_points,
                                  const Eigen::MatrixX3d& scan_points,
                                  const Eigen::Vector3d& scan_up,
                                  const Eigen::Vector3d& scan_forward,
                                  const AutoAlignOptions& options, AutoAlignReport* report) {
  if (scan_points.rows() > options.max_scan_points && options.max_scan_points >= 1000) {
    // Index only the subset (building the full index first would be wasted work).
    const std::vector<int> rows =
        fixed_subset(static_cast<int>(scan_points.rows()), options.max_scan_points);
    const geometry::PointCloudIndex index(take_rows(scan_points, rows));
    return auto_initial_alignment(model_points, index, scan_up, scan_forward, options, report);
  }
  const geometry::PointCloudIndex index(scan_points);
  return auto_initial_alignment(model_points, index, scan_up, scan_forward, options, report);
}

}  // namespace tsplinemm::registration
