#include "tsplinemm/registration/laplacian_edit.h"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <Eigen/SparseCore>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <string>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/geometry/mesh_edges.h"
#include "tsplinemm/geometry/normals.h"
#include "tsplinemm/geometry/supernodal_cholesky.h"

namespace tsplinemm::registration {
namespace {

// Tiny pull of every displacement toward zero: keeps the normal equations positive definite for
// vertices no handle reaches (a component without handles stays where it is), far below any
// term that matters.
constexpr double kRestRegularisation = 1e-13;

double cotangent(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const double cross = a.cross(b).norm();
  const double dot = a.dot(b);
  if (!(cross > 1e-12 * (a.squaredNorm() + b.squaredNorm()))) return 0;  // degenerate corner
  return dot / cross;
}

// Closest rotation to a 3 x 3 matrix c (Kabsch: U diag(1, 1, +-1) V^T of its SVD). For the
// well-conditioned, positive-determinant matrices of the rotation fit (the normal term makes
// them full rank) the Newton polar iteration R <- (R + R^-T) / 2 converges to it in a handful of
// steps, several times faster than a Jacobi SVD, and exactly to the identity for an undeformed
// ring; otherwise the SVD.
Eigen::Matrix3d closest_rotation(const Eigen::Matrix3d& c) {
  const double det = c.determinant();
  const double scale = c.norm();
  if (scale > 0 && det > 1e-6 * scale * scale * scale) {
    Eigen::Matrix3d r = c / scale;
    for (int iteration = 0; iteration < 30; ++iteration) {
      const Eigen::Matrix3d next = 0.5 * (r + r.inverse().transpose());
      const double change = (next - r).cwiseAbs().maxCoeff();
      r = next;
      if (change < 1e-13) break;
    }
    return r;
  }
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(c, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Vector3d signs(1, 1, 1);
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) signs[2] = -1;
  return svd.matrixU() * signs.asDiagonal() * svd.matrixV().transpose();
}

}  // namespace

struct LaplacianEditor::State {
  Eigen::MatrixXi faces;
  int vertex_count = 0;
  LaplacianEditOptions options;
  Eigen::MatrixX2i edges;
  std::vector<std::vector<int>> rings;  // sorted 1-ring neighbours per vertex
  Eigen::Matrix<bool, Eigen::Dynamic, 1> boundary;
  geometry::SupernodalCholesky solver;
  Eigen::VectorXi analysed_outer, analysed_inner;  // the pattern the solver analysed
  Eigen::VectorXd factored_values;                 // the matrix the solver factorised
  std::mutex mutex;                                // one edit at a time
};

LaplacianEditor::~LaplacianEditor() = default;
LaplacianEditor::LaplacianEditor(LaplacianEditor&& other) noexcept = default;
LaplacianEditor& LaplacianEditor::operator=(LaplacianEditor&& other) noexcept = default;
int LaplacianEditor::vertex_count() const {
  return state_->vertex_count;
}
const Eigen::MatrixXi& LaplacianEditor::faces() const {
  return state_->faces;
}
const LaplacianEditOptions& LaplacianEditor::options() const {
  return state_->options;
}

LaplacianEditor::LaplacianEditor(const Eigen::MatrixXi& faces, int vertex_count,
                                 const LaplacianEditOptions& options)
    : state_(std::make_unique<State>()) {
  State& st = *state_;
  st.faces = faces;
  st.vertex_count = vertex_count;
  st.options = options;
  if (vertex_count < 1) throw Error("laplacian_edit: vertex_count must be >= 1");
  if (faces.rows() == 0) throw Error("laplacian_edit: faces is empty; pass F x 3 triangles");
  geometry::check_triangles(faces, vertex_count, "laplacian_edit: faces");
  if (!(options.handle_weight > 0) || !std::isfinite(options.handle_weight))
    throw Error("laplacian_edit: handle_weight must be finite and > 0");
  if (!(options.boundary_weight >= 0) || !std::isfinite(options.boundary_weight))
    throw Error("laplacian_edit: boundary_weight must be finite and >= 0");
  if (options.rotation_iterations < 0 || options.rotation_iterations > 100)
    throw Error("laplacian_edit: rotation_iterations must be in 0..100");
  st.edges = geometry::mesh_edges(faces, vertex_count);
  st.rings.assign(vertex_count, {});
  for (Eigen::Index e = 0; e < st.edges.rows(); ++e) {
    st.rings[st.edges(e, 0)].push_back(st.edges(e, 1));
    st.rings[st.edges(e, 1)].push_back(st.edges(e, 0));
  }
  for (auto& ring : st.rings) std::sort(ring.begin(), ring.end());
  st.boundary = geometry::boundary_vertex_mask(faces, vertex_count);
}

namespace {

void check_handles(const Eigen::VectorXi& handles, int n) {
  if (handles.size() == 0)
    throw Error("laplacian_edit: no handles; pass at least one vertex index with its target");
  std::vector<char> seen(n, 0);
  for (Eigen::Index k = 0; k < handles.size(); ++k) {
    const int h = handles[k];
    if (h < 0 || h >= n)
      throw Error("laplacian_edit: handle " + std::to_string(k) + " is vertex " +
                  std::to_string(h) + ", outside 0.." + std::to_string(n - 1));
    if (seen[h]) throw Error("laplacian_edit: vertex " + std::to_string(h) + " is a handle twice");
    seen[h] = 1;
  }
}

}  // namespace

// L = I - D^-1 W of the rest shape (its normalised edge weights per ring entry in `weights`).
Eigen::SparseMatrix<double> LaplacianEditor::laplacian(
    const Eigen::MatrixX3d& vertices, std::vector<std::vector<double>>& weights) const {
  const State& st = *state_;
  const int n = st.vertex_count;
  const auto& rings_ = st.rings;
  const auto& faces_ = st.faces;
  const auto& options_ = st.options;
  // Edge weights (cotangent accumulated per face corner, or uniform), per ring entry.
  weights.assign(n, {});
  for (int i = 0; i < n; ++i) weights[i].assign(rings_[i].size(), 0.0);
  auto slot = [&](int i, int j) -> double& {
    const auto& ring = rings_[i];
    const auto it = std::lower_bound(ring.begin(), ring.end(), j);
    return weights[i][static_cast<size_t>(it - ring.begin())];
  };
  if (options_.weighting == LaplacianWeighting::cotangent) {
    for (Eigen::Index f = 0; f < faces_.rows(); ++f) {
      for (int c = 0; c < 3; ++c) {
        const int i = faces_(f, c), j = faces_(f, (c + 1) % 3), k = faces_(f, (c + 2) % 3);
        if (i == j || j == k || i == k) continue;
        const Eigen::Vector3d a = vertices.row(i) - vertices.row(k);
        const Eigen::Vector3d b = vertices.row(j) - vertices.row(k);
        const double w = 0.5 * cotangent(a, b);
        slot(i, j) += w;
        slot(j, i) += w;
      }
    }
  }
  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(static_cast<size_t>(n) + 2 * static_cast<size_t>(st.edges.rows()));
  for (int i = 0; i < n; ++i) {
    auto& w = weights[i];
    double sum = 0;
    for (double& x : w) {
      x = std::max(0.0, x);
      sum += x;
    }
    if (options_.weighting == LaplacianWeighting::uniform || !(sum > 0)) {
      std::fill(w.begin(), w.end(), 1.0);
      sum = static_cast<double>(w.size());
    }
    triplets.emplace_back(i, i, w.empty() ? 0.0 : 1.0);
    for (size_t k = 0; k < w.size(); ++k) {
      w[k] /= sum;
      triplets.emplace_back(i, rings_[i][k], -w[k]);
    }
  }
  Eigen::SparseMatrix<double> out(n, n);
  out.setFromTriplets(triplets.begin(), triplets.end());
  return out;
}

// Unknowns: the displacements d = V' - V (so round-off scales with the motion, not with the
// coordinates): min |L d - (delta' - delta)|^2 + h^2 sum_k |d_k - (c_k - v_k)|^2
//                   + b^2 sum_(boundary) |d_i|^2.
// Its normal matrix is factorised unless it is the one factorised last (up to round-off): true
// when reused, else the time taken in `factorize_ms`. (The caller holds the mutex.)
bool LaplacianEditor::factorise(const Eigen::SparseMatrix<double>& laplacian,
                                const Eigen::VectorXi& handles, double& factorize_ms) {
  State& st = *state_;
  const int n = st.vertex_count;
  auto& solver_ = st.solver;
  const double h2 = st.options.handle_weight * st.options.handle_weight;
  const double b2 = st.options.boundary_weight * st.options.boundary_weight;
  std::vector<char> is_handle(n, 0);
  for (Eigen::Index k = 0; k < handles.size(); ++k) is_handle[handles[k]] = 1;
  Eigen::SparseMatrix<double> normal = laplacian.transpose() * laplacian;
  for (int i = 0; i < n; ++i) normal.coeffRef(i, i) += kRestRegularisation;
  for (Eigen::Index k = 0; k < handles.size(); ++k) normal.coeffRef(handles[k], handles[k]) += h2;
  if (b2 > 0) {
    for (int i = 0; i < n; ++i)
      if (st.boundary[i] && !is_handle[i]) normal.coeffRef(i, i) += b2;
  }
  normal.makeCompressed();
  const Eigen::Map<const Eigen::VectorXi> outer(normal.outerIndexPtr(), normal.outerSize() + 1);
  const Eigen::Map<const Eigen::VectorXi> inner(normal.innerIndexPtr(), normal.nonZeros());
  bool same_pattern = outer.size() == st.analysed_outer.size() &&
                      inner.size() == st.analysed_inner.size() && outer == st.analysed_outer &&
                      inner == st.analysed_inner;
  if (!same_pattern) {
    st.factored_values.resize(0);
    solver_.analyse(normal);
    st.analysed_outer = outer;
    st.analysed_inner = inner;
  }
  // The same handles on the same rest shape (up to a similarity: the cotangent weights do not
  // change) give the same matrix up to round-off: its factor is reused.
  const Eigen::Map<const Eigen::VectorXd> values(normal.valuePtr(), normal.nonZeros());
  const bool reuse = st.factored_values.size() == values.size() &&
                     (st.factored_values - values).cwiseAbs().maxCoeff() <=
                         1e-12 * st.factored_values.cwiseAbs().maxCoeff();
  factorize_ms = 0;
  if (reuse) return true;
  const auto factor_start = Clock::now();
  st.factored_values.resize(0);
  if (!solver_.factorise(normal))
    throw Error("laplacian_edit: the normal equations could not be factorised");
  st.factored_values = values;
  factorize_ms = ms_since(factor_start);
  return false;
}

namespace {

// prepared_factor(): a format number and what the normal matrix depends on besides the rest
// shape and the handles, then the analysed pattern, the factorised values and the solver, each
// as its length and its entries.
constexpr double kPreparedFormat = 1;

Eigen::VectorXd normal_matrix_stamp(int vertex_count, const LaplacianEditOptions& o) {
  Eigen::VectorXd stamp(6);
  stamp << kPreparedFormat, vertex_count, static_cast<double>(o.weighting), o.handle_weight,
      o.boundary_weight, kRestRegularisation;
  return stamp;
}

}  // namespace

Eigen::VectorXd LaplacianEditor::prepared_factor() const {
  const State& st = *state_;
  const std::lock_guard<std::mutex> lock(state_->mutex);
  if (st.factored_values.size() == 0 || !st.solver.factorised()) return {};
  const Eigen::VectorXd stamp = normal_matrix_stamp(st.vertex_count, st.options);
  // (The pattern is the editor's own copy: the solver analyses again if it ever refactorises.)
  const Eigen::VectorXd solver = st.solver.packed(false);
  std::vector<double> out(stamp.data(), stamp.data() + stamp.size());
  auto put = [&out](const auto& values) {
    out.push_back(static_cast<double>(values.size()));
    out.insert(out.end(), values.data(), values.data() + values.size());
  };
  put(st.analysed_outer);
  put(st.analysed_inner);
  put(st.factored_values);
  put(solver);
  return Eigen::Map<const Eigen::VectorXd>(out.data(), static_cast<Eigen::Index>(out.size()));
}

bool LaplacianEditor::adopt_prepared_factor(const Eigen::Ref<const Eigen::VectorXd>& stored) {
  State& st = *state_;
  const Eigen::VectorXd stamp = normal_matrix_stamp(st.vertex_count, st.options);
  if (stored.size() < stamp.size() || stored(0) != kPreparedFormat) return false;
  if (stored.head(stamp.size()) != stamp) return false;
  Eigen::Index at = stamp.size();
  auto take = [&](Eigen::Index& begin) {
    if (at >= stored.size() || !(stored(at) >= 0) ||
        stored(at) > static_cast<double>(stored.size() - at - 1))
      throw Error("laplacian_edit: the stored factorisation is damaged");
    const Eigen::Index count = static_cast<Eigen::Index>(stored(at));
    begin = at + 1;
    at = begin + count;
    return count;
  };
  Eigen::Index outer_at = 0, inner_at = 0, values_at = 0, solver_at = 0;
  const Eigen::Index outer = take(outer_at), inner = take(inner_at), values = take(values_at),
                     solver = take(solver_at);
  const auto indices = [&](Eigen::Index begin, Eigen::Index count) {
    const auto a = stored.segment(begin, count).array();
    return (a >= 0).all() && (a <= static_cast<double>(inner)).all() && (a == a.floor()).all();
  };
  if (at != stored.size() || outer != st.vertex_count + 1 || values != inner ||
      !indices(outer_at, outer) || !indices(inner_at, inner))
    throw Error("laplacian_edit: the stored factorisation is damaged");
  {
    // Already this factorisation (a later fit of the same model): nothing to unpack.
    const std::lock_guard<std::mutex> lock(st.mutex);
    if (st.factored_values.size() == values &&
        st.factored_values == stored.segment(values_at, values) &&
        st.analysed_inner.size() == inner &&
        st.analysed_inner == stored.segment(inner_at, inner).cast<int>())
      return true;
  }
  geometry::SupernodalCholesky adopted =
      geometry::SupernodalCholesky::unpacked(stored.segment(solver_at, solver));
  if (adopted.rows() != st.vertex_count || !adopted.factorised())
    throw Error("laplacian_edit: the stored factorisation is damaged");
  const std::lock_guard<std::mutex> lock(st.mutex);
  st.analysed_outer = stored.segment(outer_at, outer).cast<int>();
  st.analysed_inner = stored.segment(inner_at, inner).cast<int>();
  st.factored_values = stored.segment(values_at, values);
  st.solver = std::move(adopted);
  return true;
}

void LaplacianEditor::prepare(const Eigen::MatrixX3d& vertices, const Eigen::VectorXi& handles) {
  State& st = *state_;
  const std::lock_guard<std::mutex> lock(st.mutex);
  if (vertices.rows() != st.vertex_count || !vertices.allFinite()) return;
  check_handles(handles, st.vertex_count);
  std::vector<std::vector<double>> weights;
  double factorize_ms = 0;
  factorise(laplacian(vertices, weights), handles, factorize_ms);
}

Eigen::MatrixX3d LaplacianEditor::edit(const Eigen::MatrixX3d& vertices,
                                       const Eigen::VectorXi& handles,
                                       const Eigen::MatrixX3d& targets,
                                       LaplacianEditReport* report) {
  const auto start = Clock::now();
  State& st = *state_;
  const std::lock_guard<std::mutex> lock(st.mutex);
  const int n = st.vertex_count;
  const auto& rings_ = st.rings;
  const auto& faces_ = st.faces;
  const auto& options_ = st.options;
  auto& solver_ = st.solver;
  if (vertices.rows() != n)
    throw Error("laplacian_edit: " + std::to_string(vertices.rows()) +
                " vertices given for a triangulation of " + std::to_string(n));
  if (!vertices.allFinite()) throw Error("laplacian_edit: vertices must be finite");
  if (targets.rows() != handles.size())
    throw Error("laplacian_edit: " + std::to_string(handles.size()) + " handles but " +
                std::to_string(targets.rows()) + " targets");
  if (!targets.allFinite()) throw Error("laplacian_edit: targets must be finite");
  check_handles(handles, n);

  std::vector<std::vector<double>> weights;
  const Eigen::SparseMatrix<double> laplacian = this->laplacian(vertices, weights);
  const Eigen::MatrixX3d delta = laplacian * vertices;
  const double h2 = options_.handle_weight * options_.handle_weight;
  double factorize_ms = 0;
  const bool reuse = factorise(laplacian, handles, factorize_ms);

  Eigen::MatrixX3d fixed_rhs = Eigen::MatrixX3d::Zero(n, 3);
  for (Eigen::Index k = 0; k < handles.size(); ++k)
    fixed_rhs.row(handles[k]) += h2 * (targets.row(k) - vertices.row(handles[k]));
  auto solve = [&](const Eigen::MatrixX3d& rhs) -> Eigen::MatrixX3d { return solver_.solve(rhs); };
  Eigen::MatrixX3d result = vertices + solve(fixed_rhs);
  int solves = 1;
  Eigen::MatrixX3d rotated_change(n, 3);
  const Eigen::MatrixX3d rest_normals = options_.rotation_iterations > 0
                                            ? geometry::vertex_normals(vertices, faces_)
                                            : Eigen::MatrixX3d();
  for (int iteration = 0; iteration < options_.rotation_iterations; ++iteration) {
    // Per-vertex rotation taking the rest 1-ring edges (and the vertex normal, weighted like an
    // average ring edge, so flat or degenerate rings still fix a rotation) onto the deformed ones
    // (Kabsch); the differential coordinates are turned with it.
    const Eigen::MatrixX3d moved_normals = geometry::vertex_normals(result, faces_);
#pragma omp parallel for schedule(static)
    for (int i = 0; i < n; ++i) {
      rotated_change.row(i).setZero();
      if (rings_[i].empty()) continue;
      Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
      double normal_weight = 0;
      for (size_t k = 0; k < rings_[i].size(); ++k) {
        const int j = rings_[i][k];
        const Eigen::Vector3d rest = (vertices.row(j) - vertices.row(i)).transpose();
        const Eigen::Vector3d moved = (result.row(j) - result.row(i)).transpose();
        covariance += weights[i][k] * moved * rest.transpose();
        normal_weight += weights[i][k] * rest.squaredNorm();
      }
      covariance += normal_weight * moved_normals.row(i).transpose() * rest_normals.row(i);
      const Eigen::Matrix3d r = closest_rotation(covariance);
      const Eigen::Vector3d d = delta.row(i).transpose();
      rotated_change.row(i) = (r * d - d).transpose();
    }
    result = vertices + solve(laplacian.transpose() * rotated_change + fixed_rhs);
    ++solves;
  }
  if (!result.allFinite()) throw Error("laplacian_edit: the solve produced non-finite positions");

  if (report) {
    double sum = 0, worst = 0;
    for (Eigen::Index k = 0; k < handles.size(); ++k) {
      const double d = (result.row(handles[k]) - targets.row(k)).norm();
      sum += d * d;
      worst = std::max(worst, d);
    }
    report->handle_rms = std::sqrt(sum / static_cast<double>(handles.size()));
    report->handle_max = worst;
    report->factorize_ms = factorize_ms;
    report->reused_factorisation = reuse;
    report->solves = solves;
    report->elapsed_ms = ms_since(start);
  }
  return result;
}

Eigen::MatrixX3d laplacian_edit(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
                                const Eigen::VectorXi& handles, const Eigen::MatrixX3d& targets,
                                const LaplacianEditOptions& options, LaplacianEditReport* report) {
  if (faces.rows() > 0 && faces.cols() != 3)
    throw Error("laplacian_edit: faces must have 3 columns (triangles)");
  LaplacianEditor editor(faces, static_cast<int>(vertices.rows()), options);
  return editor.edit(vertices, handles, targets, report);
}

}  // namespace tsplinemm::registration
