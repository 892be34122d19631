#include "tsplinemm/fit/whole_head.h"

#include <Eigen/LU>
#include <algorithm>
#include <exception>
#include <numeric>
#include <utility>

#include "tsplinemm/core/error.h"
#include "tsplinemm/geometry/cholesky_solve.h"
#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/spline/basis.h"

namespace tsplinemm::fit {
namespace {

using Triplets = std::vector<Eigen::Triplet<double>>;

// Part vertices closer than this to a face vertex in ICT's neutral (cm) are that vertex.
constexpr double kCoincident = 1e-4;
// Vertices of a part not joined to the face by mesh edges link to this many nearest joined ones.
constexpr int kLinks = 4;
// Alternations of frame and identity when the face's frame is not given.
constexpr int kFrameRounds = 4;

int find_root(std::vector<int>& parent, int v) {
  while (parent[v] != v) v = parent[v] = parent[parent[v]];
  return v;
}

// The head's edges: ICT's polygon sides, plus links from the vertices of every mesh component
// without a known vertex (teeth, gums, eyeballs, eye blend) to their nearest vertices of the
// components with one, so the seam's correction reaches them too.
std::vector<std::pair<int, int>> head_edges(const model::HeadParts& parts,
                                            const std::vector<bool>& known) {
  std::vector<std::pair<int, int>> edges;
  const int v = parts.vertices();
  for (Eigen::Index f = 0; f < parts.faces.rows(); ++f) {
    const int corners = parts.faces(f, 3) < 0 ? 3 : 4;
    for (int c = 0; c < corners; ++c) {
      const int a = parts.faces(f, c), b = parts.faces(f, (c + 1) % corners);
      edges.emplace_back(std::min(a, b), std::max(a, b));
    }
  }
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  std::vector<int> parent(v);
  std::iota(parent.begin(), parent.end(), 0);
  for (const auto& [a, b] : edges) parent[find_root(parent, a)] = find_root(parent, b);
  std::vector<bool> anchored(v, false);
  for (int i = 0; i < v; ++i)
    if (known[i]) anchored[find_root(parent, i)] = true;
  std::vector<int> joined, loose;
  for (int i = 0; i < v; ++i) (anchored[find_root(parent, i)] ? joined : loose).push_back(i);
  if (loose.empty() || joined.empty()) return edges;
  Eigen::MatrixX3d joined_points(joined.size(), 3), loose_points(loose.size(), 3);
  for (size_t i = 0; i < joined.size(); ++i) joined_points.row(i) = parts.neutral.row(joined[i]);
  for (size_t i = 0; i < loose.size(); ++i) loose_points.row(i) = parts.neutral.row(loose[i]);
  const geometry::KNearestNeighbors near =
      geometry::PointCloudIndex(joined_points).k_nearest(loose_points, kLinks);
  for (size_t i = 0; i < loose.size(); ++i)
    for (Eigen::Index k = 0; k < near.indices.cols(); ++k)
      edges.emplace_back(loose[i], joined[near.indices(i, k)]);
  return edges;
}

void check_points(const Eigen::MatrixX3d& points, Eigen::Index rows, const char* what) {
  if (points.rows() != rows)
    throw Error(std::string(what) + " has " + std::to_string(points.rows()) + " rows, expected " +
                std::to_string(rows) + " (the model's template vertices)");
  if (!points.allFinite()) throw Error(std::string(what) + " has non-finite values");
}

Eigen::MatrixX3d as_points(const Eigen::VectorXd& flat) {
  return Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>>(
      flat.data(), flat.size() / 3, 3);
}

// Rows of the part vertices (ICT neutral), P x 3.
Eigen::MatrixX3d part_rows(const model::HeadParts& parts, const Eigen::MatrixX3d& all) {
  return all.bottomRows(parts.part_vertices());
}

// The parts' stored delta of an expression (model frame, P x 3), each rigid range turned and
// scaled like the range itself (rigid_linear).
Eigen::MatrixX3d stored_part_delta(const HeadRig& rig,
                                   const std::vector<Eigen::Matrix3d>& rigid_linear, int e) {
  const model::HeadParts& p = rig.parts;
  const int vf = p.face_vertices();
  Eigen::MatrixX3d delta = as_points(p.expression_deltas.col(e).cast<double>());
  for (Eigen::Index r = 0; r < p.rigid_ranges.rows(); ++r) {
    const int begin = p.rigid_ranges(r, 0) - vf,
              count = p.rigid_ranges(r, 1) - p.rigid_ranges(r, 0);
    delta.middleRows(begin, count) = delta.middleRows(begin, count) * rigid_linear[r].transpose();
  }
  return delta;
}

// The whole head's delta (V x 3, the face's frame): the face's, then the parts' (model frame,
// turned by `linear`), the attached part vertices copying the face.
Eigen::MatrixX3d head_delta(const HeadRig& rig, const Eigen::MatrixX3d& face_delta,
                            const Eigen::MatrixX3d& part_delta, const Eigen::Matrix3d& linear) {
  const model::HeadParts& p = rig.parts;
  const int vf = p.face_vertices(), np = p.part_vertices();
  Eigen::MatrixX3d full(p.vertices(), 3);
  full.topRows(vf) = face_delta;
  full.bottomRows(np) = part_delta * linear.transpose();
  for (int i = 0; i < np; ++i)
    if (rig.attached[i] >= 0) full.row(vf + i) = face_delta.row(rig.attached[i]);
  return full;
}

// S = B P of one mode (column `mode` of a 3n x modes basis, [x0, y0, z0, x1, ...]) at the rows of
// `b`, on the calling thread (the rig is made beside a fit that has the cores).
Eigen::MatrixX3d evaluate_mode(const spline::SparseMatrixR& b, const Eigen::MatrixXd& modes,
                               int mode) {
  const double* p = modes.col(mode).data();
  Eigen::MatrixX3d out(b.rows(), 3);
  for (Eigen::Index r = 0; r < b.rows(); ++r) {
    double x = 0, y = 0, z = 0;
    for (spline::SparseMatrixR::InnerIterator it(b, r); it; ++it) {
      const double* q = p + 3 * it.index();
      x += it.value() * q[0];
      y += it.value() * q[1];
      z += it.value() * q[2];
    }
    out(r, 0) = x;
    out(r, 1) = y;
    out(r, 2) = z;
  }
  return out;
}

}  // namespace

HeadRig make_head_rig(const model::Model& model, const HeadOptions& options) {
  if (!model.head)
    throw Error(
        "the model has no head parts (built before they existed, or over the narrow face "
        "region): rebuild it with `tsplinemm build-model`");
  return make_head_rig(model, *model.head, options);
}

HeadRig make_head_rig(const FitProblem& problem, const HeadOptions& options) {
  const model::Model& model = *problem.model;
  if (!model.head) make_head_rig(model, options);  // its one-line error
  return make_head_rig(model, *model.head, options, &problem.basis);
}

HeadRig make_head_rig(const model::Model& model, model::HeadParts parts, const HeadOptions& options,
                      const spline::SparseMatrixR* basis) {
  if (options.identity_prior <= 0 || options.screening <= 0)
    throw Error("head options: identity_prior and screening must be positive");
  HeadRig rig;
  rig.options = options;
  rig.parts = std::move(parts);
  const model::HeadParts& p = rig.parts;
  const int vf = p.face_vertices(), np = p.part_vertices();
  if (vf != model.template_vertices())
    throw Error("the head's face has " + std::to_string(vf) + " vertices, the model's template " +
                std::to_string(model.template_vertices()));
  const spline::SparseMatrixR own_basis =
      basis ? spline::SparseMatrixR() : spline::Basis(model.tmesh).matrix(model.template_params);
  const spline::SparseMatrixR& b = basis ? *basis : own_basis;
  if (b.rows() != vf || b.cols() != model.control_points())
    throw Error("make_head_rig: the basis is not the model's at its template vertices");
  rig.face_mean = spline::evaluate(b, model.mean);
  const int k = static_cast<int>(p.identity_modes.cols());
  for (int i = 0; i < k; ++i)
    rig.face_identity.push_back(evaluate_mode(b, model.identity_basis, i));
  for (int e = 0; e < model.expression_modes(); ++e)
    rig.face_expression.push_back(evaluate_mode(b, model.expression_basis, e));
  // AᵀA / V_face + λ I, A's columns the flattened face_identity.
  Eigen::MatrixXd gram = options.identity_prior * Eigen::MatrixXd::Identity(k, k);
  for (int i = 0; i < k; ++i)
    for (int j = 0; j <= i; ++j)
      gram(j, i) = gram(i, j) += rig.face_identity[i].cwiseProduct(rig.face_identity[j]).sum() / vf;
  rig.ridge.compute(gram);

  // Part vertices that are a face vertex (lids' lacrimal fluid, occlusion and lash roots).
  const geometry::PointCloudIndex face_index(Eigen::MatrixX3d(p.neutral.topRows(vf)));
  const geometry::NearestNeighbors nearest = face_index.nearest(part_rows(p, p.neutral));
  rig.attached = Eigen::VectorXi::Constant(np, -1);
  std::vector<bool> known(p.vertices(), false);
  std::fill(known.begin(), known.begin() + vf, true);
  for (int i = 0; i < np; ++i)
    if (nearest.squared_distances[i] < kCoincident * kCoincident) {
      rig.attached[i] = nearest.indices[i];
      known[vf + i] = true;
    }

  // Screened harmonic extension: (L_ff + μ I) x_f = -L_fk x_k over the head's edges.
  rig.free_index = Eigen::VectorXi::Constant(np, -1);
  int free_count = 0;
  for (int i = 0; i < np; ++i)
    if (!known[vf + i]) rig.free_index[i] = free_count++;
  Triplets system, coupling;
  for (int i = 0; i < free_count; ++i) system.emplace_back(i, i, options.screening);
  for (const auto& [a_vertex, b_vertex] : head_edges(p, known)) {
    const int ends[2] = {a_vertex, b_vertex};
    for (int side = 0; side < 2; ++side) {
      const int here = ends[side], there = ends[1 - side];
      if (known[here]) continue;
      const int row = rig.free_index[here - vf];
      system.emplace_back(row, row, 1.0);
      if (known[there])
        coupling.emplace_back(row, there, -1.0);
      else
        system.emplace_back(row, rig.free_index[there - vf], -1.0);
    }
  }
  Eigen::SparseMatrix<double> matrix(free_count, free_count);
  matrix.setFromTriplets(system.begin(), system.end());
  rig.coupling.resize(free_count, p.vertices());
  rig.coupling.setFromTriplets(coupling.begin(), coupling.end());
  auto diffusion = std::make_shared<Eigen::SimplicialLLT<Eigen::SparseMatrix<double>>>(matrix);
  rig.diffusion = diffusion;
  if (diffusion->info() != Eigen::Success)
    throw Error("the head's seam diffusion could not be factorised");
  return rig;
}

Eigen::MatrixX3d follow_face(const HeadRig& rig, const Eigen::MatrixX3d& part_delta,
                             const Eigen::MatrixX3d& face_reference,
                             const Eigen::MatrixX3d& face_delta, const Eigen::MatrixX3d& rigid_rest,
                             bool rigid_scale) {
  const model::HeadParts& p = rig.parts;
  const int vf = p.face_vertices(), np = p.part_vertices();
  // The seam residual, known at the face and at the attached part vertices.
  Eigen::MatrixX3d known = Eigen::MatrixX3d::Zero(p.vertices(), 3);
  known.topRows(vf) = face_delta - face_reference;
  for (int i = 0; i < np; ++i)
    if (rig.attached[i] >= 0)
      known.row(vf + i) = face_delta.row(rig.attached[i]) - part_delta.row(i);
  const Eigen::MatrixX3d correction =
      geometry::solve_three(*rig.diffusion, Eigen::MatrixX3d(-(rig.coupling * known)));
  Eigen::MatrixX3d out = part_delta;
  for (int i = 0; i < np; ++i) {
    if (rig.attached[i] >= 0)
      out.row(i) = face_delta.row(rig.attached[i]);
    else
      out.row(i) += correction.row(rig.free_index[i]);
  }
  for (Eigen::Index r = 0; r < p.rigid_ranges.rows(); ++r) {
    const int begin = p.rigid_ranges(r, 0) - vf,
              count = p.rigid_ranges(r, 1) - p.rigid_ranges(r, 0);
    const Eigen::MatrixX3d rest = rigid_rest.middleRows(begin, count);
    const registration::Similarity motion = registration::umeyama(
        rest, Eigen::MatrixX3d(rest + out.middleRows(begin, count)), rigid_scale);
    out.middleRows(begin, count) = motion.apply(rest) - rest;
  }
  return out;
}

HeadMesh whole_head(const HeadRig& rig, const Eigen::MatrixX3d& neutral_face,
                    const std::optional<registration::Similarity>& model_to_face,
                    const std::vector<Eigen::MatrixX3d>& expression_deltas, bool with_expressions) {
  const model::HeadParts& p = rig.parts;
  const int vf = p.face_vertices(), np = p.part_vertices();
  const int expressions = static_cast<int>(rig.face_expression.size());
  check_points(neutral_face, vf, "the neutral face");
  if (!expression_deltas.empty() && static_cast<int>(expression_deltas.size()) != expressions)
    throw Error("got " + std::to_string(expression_deltas.size()) +
                " expression deltas for a model with " + std::to_string(expressions));
  for (const Eigen::MatrixX3d& d : expression_deltas) check_points(d, vf, "an expression delta");

  // γ: ridge least squares of the face's offset from the mean over the identity modes; without
  // a given frame, the frame and γ are found in turns (a similarity of the mean alone would
  // take part of the identity, e.g. a larger head, for scale).
  HeadMesh out;
  const int k = static_cast<int>(rig.face_identity.size());
  const auto fit_identity = [&](const Eigen::MatrixX3d& offset) {
    Eigen::VectorXd rhs(k);
    for (int i = 0; i < k; ++i) rhs[i] = rig.face_identity[i].cwiseProduct(offset).sum() / vf;
    return Eigen::VectorXd(rig.ridge.solve(rhs));
  };
  Eigen::MatrixX3d face_prediction = Eigen::MatrixX3d::Zero(vf, 3);
  const auto predict = [&] {
    face_prediction.setZero();
    for (int i = 0; i < k; ++i) face_prediction += out.identity[i] * rig.face_identity[i];
  };
  if (model_to_face) {
    registration::validate_similarity(*model_to_face, "model_to_face");
    out.model_to_face = *model_to_face;
    out.identity = fit_identity(out.model_to_face.inverse().apply(neutral_face) - rig.face_mean);
    predict();
  } else {
    out.identity = Eigen::VectorXd::Zero(k);
    for (int round = 0; round < kFrameRounds; ++round) {
      out.model_to_face = registration::umeyama(Eigen::MatrixX3d(rig.face_mean + face_prediction),
                                                neutral_face, /*with_scale=*/true);
      out.identity = fit_identity(out.model_to_face.inverse().apply(neutral_face) - rig.face_mean);
      predict();
    }
  }
  const registration::Similarity to_model = out.model_to_face.inverse();
  const Eigen::Matrix3d linear = out.model_to_face.scale * out.model_to_face.rotation;
  const Eigen::MatrixX3d offset = to_model.apply(neutral_face) - rig.face_mean;

  // The parts' prediction from γ, made to meet the face (deltas from ICT's neutral).
  const Eigen::MatrixX3d neutral_parts = part_rows(p, p.neutral);
  const Eigen::MatrixX3d face_ict = p.neutral.topRows(vf);
  const Eigen::MatrixX3d part_prediction =
      as_points((p.identity_modes * out.identity.cast<float>()).cast<double>());
  const Eigen::MatrixX3d face_target = offset + rig.face_mean - face_ict;
  const Eigen::MatrixX3d parts_model =
      neutral_parts + follow_face(rig, part_prediction, face_prediction, face_target, neutral_parts,
                                  /*rigid_scale=*/true);

  out.vertices.resize(p.vertices(), 3);
  out.vertices.topRows(vf) = neutral_face;
  out.vertices.bottomRows(np) = out.model_to_face.apply(parts_model);
  for (int i = 0; i < np; ++i)
    if (rig.attached[i] >= 0) out.vertices.row(vf + i) = neutral_face.row(rig.attached[i]);

  // The rigid ranges' identity similarity: their expression deltas are turned and scaled by it.
  for (Eigen::Index r = 0; r < p.rigid_ranges.rows(); ++r) {
    const int begin = p.rigid_ranges(r, 0) - vf,
              count = p.rigid_ranges(r, 1) - p.rigid_ranges(r, 0);
    out.rigid_linear.push_back(registration::umeyama(neutral_parts.middleRows(begin, count),
                                                     parts_model.middleRows(begin, count), true)
                                   .matrix()
                                   .topLeftCorner<3, 3>());
  }
  if (!with_expressions) return out;
  // Expressions: the stored part deltas, corrected where the given face deltas differ from the
  // model's keys.
  const double tolerance =
      1e-9 * (rig.face_mean.colwise().maxCoeff() - rig.face_mean.colwise().minCoeff()).norm();
  // Each expression apart (the factor's solves only read it): in parallel; the first error is
  // thrown after the loop.
  out.expression_deltas.resize(expressions);
  std::exception_ptr failure;
#pragma omp parallel for schedule(dynamic)
  for (int e = 0; e < expressions; ++e) try {
      if (expression_deltas.empty()) {
        out.expression_deltas[e] = expression_delta(rig, out, e);
        continue;
      }
      const Eigen::MatrixX3d& face_delta = expression_deltas[e];
      Eigen::MatrixX3d delta = stored_part_delta(rig, out.rigid_linear, e);
      const Eigen::MatrixX3d face_model = face_delta * linear.inverse().transpose();
      if ((face_model - rig.face_expression[e]).cwiseAbs().maxCoeff() > tolerance)
        delta = follow_face(rig, delta, rig.face_expression[e], face_model, parts_model);
      out.expression_deltas[e] = head_delta(rig, face_delta, delta, linear);
    } catch (...) {
#pragma omp critical(whole_head_failure)
      if (!failure) failure = std::current_exception();
    }
  if (failure) std::rethrow_exception(failure);
  return out;
}

Eigen::MatrixX3d expression_delta(const HeadRig& rig, const HeadMesh& head, int expression) {
  if (expression < 0 || expression >= static_cast<int>(rig.face_expression.size()))
    throw Error("expression_delta: no expression " + std::to_string(expression));
  const Eigen::Matrix3d linear = head.model_to_face.scale * head.model_to_face.rotation;
  return head_delta(rig, rig.face_expression[expression] * linear.transpose(),
                    stored_part_delta(rig, head.rigid_linear, expression), linear);
}

Eigen::MatrixX3d pose_head(const HeadRig& rig, const HeadMesh& head,
                           const Eigen::MatrixX3d& posed_face, const Eigen::VectorXd& weights) {
  if (!head.expression_deltas.empty())
    return pose_head(rig, head.vertices, head.expression_deltas, posed_face, weights);
  // A head made without its deltas: only those of the expressions that are used.
  if (weights.size() != static_cast<Eigen::Index>(rig.face_expression.size()))
    throw Error("pose_head: one weight per expression");
  std::vector<Eigen::MatrixX3d> deltas(weights.size());
  for (Eigen::Index e = 0; e < weights.size(); ++e)
    deltas[e] =
        weights[e] != 0.0 ? expression_delta(rig, head, static_cast<int>(e)) : Eigen::MatrixX3d();
  return pose_head(rig, head.vertices, deltas, posed_face, weights);
}

Eigen::MatrixX3d pose_head(const HeadRig& rig, const Eigen::MatrixX3d& head_vertices,
                           const std::vector<Eigen::MatrixX3d>& expression_deltas,
                           const Eigen::MatrixX3d& posed_face, const Eigen::VectorXd& weights) {
  const model::HeadParts& p = rig.parts;
  const int vf = p.face_vertices(), np = p.part_vertices();
  check_points(posed_face, vf, "the posed face");
  if (head_vertices.rows() != p.vertices()) throw Error("pose_head: not a head of this rig");
  if (weights.size() != static_cast<Eigen::Index>(expression_deltas.size()))
    throw Error("pose_head: one weight per expression");
  // The seam diffusion and the rigid fits commute with the frame's similarity: solved in it.
  Eigen::MatrixX3d mixed = Eigen::MatrixX3d::Zero(p.vertices(), 3);
  for (Eigen::Index e = 0; e < weights.size(); ++e)
    if (weights[e] != 0.0) mixed += weights[e] * expression_deltas[e];
  const Eigen::MatrixX3d neutral_face = head_vertices.topRows(vf);
  Eigen::MatrixX3d out = head_vertices;
  out.bottomRows(np) += follow_face(rig, mixed.bottomRows(np), mixed.topRows(vf),
                                    posed_face - neutral_face, head_vertices.bottomRows(np));
  out.topRows(vf) = posed_face;
  for (int i = 0; i < np; ++i)
    if (rig.attached[i] >= 0) out.row(vf + i) = posed_face.row(rig.attached[i]);
  return out;
}

}  // namespace tsplinemm::fit
