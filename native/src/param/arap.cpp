#include "tsplinemm/param/arap.h"

#include <Eigen/LU>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "flatten_mesh.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/param/lscm.h"

namespace tsplinemm::param {
namespace {

using detail::FlatteningInput;
using detail::LocalTriangle;

// ARAP energy (relative, see ArapResult::energy) below which a map is an isometry up to rounding.
constexpr double kIsometricEnergy = 1e-24;

// Inverse of the local-frame edge matrix [p1 - p0, p2 - p0] = [[x2, x3], [0, y3]]: the Jacobian
// of a triangle's linear map to uv is J = [q1 - q0, q2 - q0] * inverse.
Eigen::Matrix2d frame_inverse(const LocalTriangle& tri) {
  Eigen::Matrix2d inverse;
  inverse << 1 / tri.x2, -tri.x3 / (tri.x2 * tri.y3), 0, 1 / tri.y3;
  return inverse;
}

// [q1 - q0, q2 - q0] of a triangle's uv corners.
Eigen::Matrix2d edge_matrix(const Eigen::MatrixX2d& uv, const std::array<int, 3>& corners) {
  const Eigen::RowVector2d q0 = uv.row(corners[0]);
  Eigen::Matrix2d edges;
  edges.col(0) = (uv.row(corners[1]) - q0).transpose();
  edges.col(1) = (uv.row(corners[2]) - q0).transpose();
  return edges;
}

Eigen::Matrix2d jacobian(const Eigen::MatrixX2d& uv, const std::array<int, 3>& corners,
                         const Eigen::Matrix2d& inverse) {
  return edge_matrix(uv, corners) * inverse;
}

Eigen::Matrix2d jacobian(const Eigen::MatrixX2d& uv, const Eigen::MatrixXi& triangles,
                         Eigen::Index t, const Eigen::Matrix2d& inverse) {
  return jacobian(uv, {triangles(t, 0), triangles(t, 1), triangles(t, 2)}, inverse);
}

// Analytic 2x2 SVD through the conformal / anti-conformal split J z = E z + F conj(z) (z = x + iy):
// J = U diag(|E| + |F|, |E| - |F|) V^T with U = R((arg E + arg F) / 2), V = R((arg F - arg E) / 2),
// so the rotation closest to J in the Frobenius norm (det = +1, also when J reflects; then the
// second singular value is negative) is U V^T = R(arg E). A J without conformal part (E = 0) has
// every rotation equally close; take I.
struct Svd2 {
  Eigen::Vector2d sigma;     // signed: sigma(1) < 0 when det J < 0
  Eigen::Matrix2d u;         // U
  Eigen::Matrix2d rotation;  // U V^T
};

Eigen::Matrix2d rotation_matrix(double c, double s) {
  Eigen::Matrix2d r;
  r << c, -s, s, c;
  return r;
}

Eigen::Matrix2d closest_rotation(const Eigen::Matrix2d& j) {
  const double e_re = 0.5 * (j(0, 0) + j(1, 1)), e_im = 0.5 * (j(1, 0) - j(0, 1));
  const double e = std::hypot(e_re, e_im);
  return e > 0 ? rotation_matrix(e_re / e, e_im / e) : Eigen::Matrix2d::Identity();
}

Svd2 svd2(const Eigen::Matrix2d& j) {
  const double e_re = 0.5 * (j(0, 0) + j(1, 1)), e_im = 0.5 * (j(1, 0) - j(0, 1));
  const double f_re = 0.5 * (j(0, 0) - j(1, 1)), f_im = 0.5 * (j(1, 0) + j(0, 1));
  const double e = std::hypot(e_re, e_im), f = std::hypot(f_re, f_im);
  Svd2 svd;
  svd.sigma << e + f, e - f;
  svd.rotation = closest_rotation(j);
  const double half = 0.5 * (std::atan2(e_im, e_re) + std::atan2(f_im, f_re));
  svd.u = rotation_matrix(std::cos(half), std::sin(half));
  return svd;
}

// |J|_F^2 = sigma_1^2 + sigma_2^2 and max_R tr(R^T J) = sigma_1 + sigma_2 (sigma_2 < 0 when J
// reflects) = 2 |E|: the pieces of the scale-free residual.
struct ScaleTerms {
  double area = 0, area_jj = 0, area_trace = 0;
};

ScaleTerms scale_terms(const Eigen::MatrixX2d& uv, const FlatteningInput& input) {
  ScaleTerms terms;
  const Eigen::Index count = input.triangles.rows();
  double area = 0, area_jj = 0, area_trace = 0;
#pragma omp parallel for reduction(+ : area, area_jj, area_trace) schedule(static)
  for (Eigen::Index t = 0; t < count; ++t) {
    const LocalTriangle& tri = input.local[t];
    if (tri.degenerate) continue;
    const Eigen::Matrix2d j = jacobian(uv, input.triangles, t, frame_inverse(tri));
    const double a = 0.5 * tri.double_area;
    area += a;
    area_jj += a * j.squaredNorm();
    area_trace += a * std::hypot(j(0, 0) + j(1, 1), j(1, 0) - j(0, 1));
  }
  terms.area = area;
  terms.area_jj = area_jj;
  terms.area_trace = area_trace;
  return terms;
}

void validate_uv(const Eigen::MatrixX2d& uv, Eigen::Index vertex_count, const std::string& caller) {
  if (uv.rows() != vertex_count)
    throw Error(caller + ": uv has " + std::to_string(uv.rows()) + " rows but there are " +
                std::to_string(vertex_count) + " vertices; pass one uv per vertex");
  for (Eigen::Index v = 0; v < uv.rows(); ++v) {
    if (!uv.row(v).allFinite())
      throw Error(caller + ": uv of vertex " + std::to_string(v) +
                  " is not finite (NaN or infinity)");
  }
}

// The similarity z -> uv_a + (z - z_a) (uv_b - uv_a) / (z_b - z_a) in complex form, then the
// pins set exactly (the similarity is exact up to rounding).
void place_pins(Eigen::MatrixX2d& uv, int pin_a, int pin_b, const Eigen::Vector2d& uv_a,
                const Eigen::Vector2d& uv_b, const std::string& caller) {
  using Complex = std::complex<double>;
  const Complex za(uv(pin_a, 0), uv(pin_a, 1)), zb(uv(pin_b, 0), uv(pin_b, 1));
  if (!(std::abs(zb - za) > 0))
    throw Error(caller +
                ": pin_a and pin_b ended at the same uv, so no similarity can separate "
                "them; pin two vertices further apart");
  const Complex target_a(uv_a.x(), uv_a.y());
  const Complex factor = Complex(uv_b.x() - uv_a.x(), uv_b.y() - uv_a.y()) / (zb - za);
  for (Eigen::Index v = 0; v < uv.rows(); ++v) {
    const Complex z = target_a + (Complex(uv(v, 0), uv(v, 1)) - za) * factor;
    uv.row(v) << z.real(), z.imag();
  }
  uv.row(pin_a) = uv_a.transpose();
  uv.row(pin_b) = uv_b.transpose();
}

// ---------------------------------------------------------------------------------------------
// energy = arap: Liu et al. 2008 from the LSCM seed, one factorisation of the cotangent Laplacian.

void run_classic(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces, int pin_a,
                 int pin_b, const FlatteningInput& input, const ArapOptions& options,
                 const std::string& caller, ArapResult& result) {
  const Eigen::MatrixXi& triangles = input.triangles;
  const Eigen::Index count = triangles.rows();
  const Eigen::Index vertex_count = vertices.rows();
  try {
    result.uv = lscm(vertices, faces, pin_a, pin_b);
  } catch (const Error& e) {
    throw Error(caller + ": the LSCM seed failed: " + e.what());
  }

  // Per triangle: the frame inverse for Jacobians, and per corner k the right-hand-side weight
  // d_k = sum over the two edges (k, j) of cot(angle opposite) (x_k - x_j), so that the global
  // step's right side at vertex k collects R_T d_k. The cotangent Laplacian is positive
  // semi-definite whatever the angles (each triangle adds 2 A_T |grad u|^2), with the constants
  // as its kernel on an edge-connected mesh; fixing pin_a makes it definite.
  std::vector<Eigen::Matrix2d> inverses(count, Eigen::Matrix2d::Zero());
  std::vector<Eigen::Matrix<double, 2, 3>> corner_weights(count,
                                                          Eigen::Matrix<double, 2, 3>::Zero());
  std::vector<Eigen::Triplet<double>> entries;
  entries.reserve(9 * input.area_triangles);
  std::vector<int> free_index(vertex_count, -1);
  int free_count = 0;
  for (Eigen::Index v = 0; v < vertex_count; ++v)
    if (v != pin_a) free_index[v] = free_count++;
  Eigen::SparseMatrix<double> pinned_column(free_count, 1);  // -L_{f, pin_a}
  std::vector<Eigen::Triplet<double>> pinned_entries;
  for (Eigen::Index t = 0; t < count; ++t) {
    const LocalTriangle& tri = input.local[t];
    if (tri.degenerate) continue;
    inverses[t] = frame_inverse(tri);
    const Eigen::Vector2d x[3] = {{0, 0}, {tri.x2, 0}, {tri.x3, tri.y3}};
    for (int k = 0; k < 3; ++k) {
      // Edge (i, j) opposite corner k.
      const int i = (k + 1) % 3, j = (k + 2) % 3;
      const Eigen::Vector2d a = x[i] - x[k], b = x[j] - x[k];
      const double cot = a.dot(b) / tri.double_area;
      corner_weights[t].col(i) += cot * (x[i] - x[j]);
      corner_weights[t].col(j) += cot * (x[j] - x[i]);
      const int fi = free_index[triangles(t, i)], fj = free_index[triangles(t, j)];
      if (fi >= 0) entries.emplace_back(fi, fi, cot);
      if (fj >= 0) entries.emplace_back(fj, fj, cot);
      if (fi >= 0 && fj >= 0) {
        entries.emplace_back(fi, fj, -cot);
        entries.emplace_back(fj, fi, -cot);
      } else if (fi >= 0) {
        pinned_entries.emplace_back(fi, 0, cot);
      } else if (fj >= 0) {
        pinned_entries.emplace_back(fj, 0, cot);
      }
    }
  }
  Eigen::SparseMatrix<double> laplacian(free_count, free_count);
  laplacian.setFromTriplets(entries.begin(), entries.end());
  pinned_column.setFromTriplets(pinned_entries.begin(), pinned_entries.end());

  // Scale the seed to its best uniform match of the 3D surface: rotations ignore scale, so this
  // changes no iterate, but makes energy[0] comparable with the rest.
  const ScaleTerms terms = scale_terms(result.uv, input);
  if (!(terms.area_jj > 0))
    throw Error(caller + ": the LSCM seed has no uv area; check the mesh for folded faces");
  result.uv *= terms.area_trace / terms.area_jj;

  std::vector<Eigen::Matrix2d> rotations(count, Eigen::Matrix2d::Identity());
  // Local step: closest rotation to every Jacobian (the cotangent-weighted covariance
  // sum cot (u_i - u_j)(x_i - x_j)^T of Liu et al. equals 2 A_T J_T, so its rotation is J's);
  // returns the ARAP energy at (uv, rotations).
  auto local_step = [&]() {
    double energy = 0;
#pragma omp parallel for reduction(+ : energy) schedule(static)
    for (Eigen::Index t = 0; t < count; ++t) {
      const LocalTriangle& tri = input.local[t];
      if (tri.degenerate) continue;
      const Eigen::Matrix2d j = jacobian(result.uv, triangles, t, inverses[t]);
      rotations[t] = closest_rotation(j);
      energy += 0.5 * tri.double_area * (j - rotations[t]).squaredNorm();
    }
    return energy / (2 * terms.area);
  };
  result.energy.push_back(local_step());
  if (options.iterations == 0) return;
  if (result.energy.back() < kIsometricEnergy) {  // the seed is already exact
    result.converged = true;
    return;
  }

  Eigen::SimplicialLLT<Eigen::SparseMatrix<double>> solver(laplacian);
  if (solver.info() != Eigen::Success)
    throw Error(caller +
                ": the cotangent Laplacian could not be factored (is the mesh folded onto "
                "itself?); check the mesh for near-degenerate faces");

  // Vertex -> (triangle, corner) incidences, so the right side is gathered in parallel.
  std::vector<int> corner_start(vertex_count + 1, 0), corners(3 * count);
  for (Eigen::Index t = 0; t < count; ++t)
    for (int k = 0; k < 3; ++k) ++corner_start[triangles(t, k) + 1];
  for (Eigen::Index v = 0; v < vertex_count; ++v) corner_start[v + 1] += corner_start[v];
  {
    std::vector<int> fill(corner_start.begin(), corner_start.end() - 1);
    for (Eigen::Index t = 0; t < count; ++t)
      for (int k = 0; k < 3; ++k) corners[fill[triangles(t, k)]++] = static_cast<int>(3 * t + k);
  }

  Eigen::MatrixX2d rhs(free_count, 2);
  for (int iteration = 1; iteration <= options.iterations; ++iteration) {
    // Global step: L u = sum_T R_T d with the pin fixed where it is.
#pragma omp parallel for schedule(static)
    for (Eigen::Index v = 0; v < vertex_count; ++v) {
      if (free_index[v] < 0) continue;
      Eigen::Vector2d sum = Eigen::Vector2d::Zero();
      for (int c = corner_start[v]; c < corner_start[v + 1]; ++c) {
        const int t = corners[c] / 3, k = corners[c] % 3;
        if (!input.local[t].degenerate) sum += rotations[t] * corner_weights[t].col(k);
      }
      rhs.row(free_index[v]) = sum.transpose();
    }
    rhs += pinned_column * result.uv.row(pin_a);
    const Eigen::MatrixX2d solution = solver.solve(rhs);
    if (!solution.allFinite())
      throw Error(caller +
                  ": the global step produced non-finite uv coordinates; check the mesh for "
                  "near-degenerate faces");
    for (Eigen::Index v = 0; v < vertex_count; ++v)
      if (free_index[v] >= 0) result.uv.row(v) = solution.row(free_index[v]);

    const double previous = result.energy.back();
    result.energy.push_back(local_step());
    result.iterations = iteration;
    // An isometry up to rounding (a developable surface) leaves nothing to improve.
    if (previous - result.energy.back() < options.tolerance * previous ||
        result.energy.back() < kIsometricEnergy) {
      result.converged = true;
      break;
    }
  }
}

// ---------------------------------------------------------------------------------------------
// energy = symmetric_dirichlet: SLIM (Rabinovich et al. 2017) on the mesh with its holes capped,
// from a Tutte embedding, with a flip-free line search.

// The non-degenerate triangles (zero-area ones carry no Jacobian, so they take no part) and the
// cap fans, with what the iteration needs per triangle.
struct CappedMesh {
  std::vector<std::array<int, 3>> triangles;
  std::vector<Eigen::Matrix2d> inverse;  // frame_inverse
  std::vector<double> weight;            // (cap_weight for caps) x 3D area
  std::vector<int> outer_loop;           // the outer boundary, in its half-edge direction
  std::vector<Eigen::Vector3d> centres;  // 3D position of each cap centre
  Eigen::Index vertex_count = 0;         // input vertices, then one centre per cap
  int holes_capped = 0;
};

CappedMesh cap_holes(const Eigen::MatrixX3d& vertices, const FlatteningInput& input,
                     double cap_weight, const std::string& caller) {
  CappedMesh mesh;
  const Eigen::Index vertex_count = vertices.rows();
  auto add = [&](const std::array<int, 3>& corners, const LocalTriangle& tri, double weight) {
    mesh.triangles.push_back(corners);
    mesh.inverse.push_back(frame_inverse(tri));
    mesh.weight.push_back(weight * 0.5 * tri.double_area);
  };
  struct HalfEdge {
    int low, high, from, to;
    bool operator<(const HalfEdge& o) const { return low != o.low ? low < o.low : high < o.high; }
  };
  std::vector<HalfEdge> half_edges;
  for (Eigen::Index t = 0; t < input.triangles.rows(); ++t) {
    if (input.local[t].degenerate) continue;
    const std::array<int, 3> corners = {input.triangles(t, 0), input.triangles(t, 1),
                                        input.triangles(t, 2)};
    add(corners, input.local[t], 1.0);
    for (int k = 0; k < 3; ++k) {
      const int a = corners[k], b = corners[(k + 1) % 3];
      half_edges.push_back({std::min(a, b), std::max(a, b), a, b});
    }
  }
  const Eigen::Index face_count = static_cast<Eigen::Index>(mesh.triangles.size());
  // check_connectivity has made every edge a boundary edge (one half-edge) or an interior one
  // (two, opposite).
  std::sort(half_edges.begin(), half_edges.end());
  std::vector<int> next(vertex_count, -1);
  Eigen::Index edge_count = 0;
  for (size_t begin = 0, end = 0; begin < half_edges.size(); begin = end) {
    while (end < half_edges.size() && half_edges[end].low == half_edges[begin].low &&
           half_edges[end].high == half_edges[begin].high)
      ++end;
    ++edge_count;
    if (end - begin != 1) continue;
    const HalfEdge& edge = half_edges[begin];
    if (next[edge.from] >= 0)
      throw Error(caller + ": the boundary touches itself at vertex " + std::to_string(edge.from) +
                  "; the symmetric Dirichlet map needs boundary loops that are simple closed "
                  "curves (split the vertex, or use energy = arap)");
    next[edge.from] = edge.to;
  }
  std::vector<std::vector<int>> loops;
  std::vector<char> visited(vertex_count, 0);
  for (Eigen::Index v = 0; v < vertex_count; ++v) {
    if (next[v] < 0 || visited[v]) continue;
    std::vector<int> loop;
    for (int w = static_cast<int>(v); !visited[w]; w = next[w]) {
      if (next[w] < 0)
        throw Error(caller + ": the boundary is not closed at vertex " + std::to_string(w) +
                    "; check the mesh for non-manifold vertices");
      visited[w] = 1;
      loop.push_back(w);
    }
    loops.push_back(std::move(loop));
  }
  // A disc with h holes has Euler characteristic V - E + F = 1 - h = 2 - (number of loops).
  const Eigen::Index euler = vertex_count - edge_count + face_count;
  const Eigen::Index expected = 2 - static_cast<Eigen::Index>(loops.size());
  if (euler != expected) {
    const Eigen::Index genus = (expected - euler) / 2;
    throw Error(caller + ": the mesh is not a disc with holes (Euler characteristic " +
                std::to_string(euler) + " with " + std::to_string(loops.size()) +
                " boundary loops, so genus " + std::to_string(genus) +
                "); the symmetric Dirichlet map needs genus 0: cut the handles open, or use "
                "energy = arap");
  }
  auto perimeter = [&](const std::vector<int>& loop) {
    double length = 0;
    for (size_t i = 0; i < loop.size(); ++i)
      length += (vertices.row(loop[i]) - vertices.row(loop[(i + 1) % loop.size()])).norm();
    return length;
  };
  size_t outer = 0;
  for (size_t l = 1; l < loops.size(); ++l)
    if (perimeter(loops[l]) > perimeter(loops[outer])) outer = l;
  mesh.outer_loop = loops[outer];
  mesh.vertex_count = vertex_count;
  if (cap_weight > 0) {
    for (size_t l = 0; l < loops.size(); ++l) {
      if (l == outer) continue;
      const std::vector<int>& loop = loops[l];
      Eigen::Vector3d centre = Eigen::Vector3d::Zero();
      for (int v : loop) centre += vertices.row(v).transpose();
      centre /= static_cast<double>(loop.size());
      const int centre_index = static_cast<int>(mesh.vertex_count++);
      mesh.centres.push_back(centre);
      ++mesh.holes_capped;
      for (size_t i = 0; i < loop.size(); ++i) {
        // The mesh runs a -> b along the boundary, so the cap runs b -> a.
        const int a = loop[i], b = loop[(i + 1) % loop.size()];
        const LocalTriangle tri = detail::flatten_triangle(vertices.row(b).transpose(),
                                                           vertices.row(a).transpose(), centre);
        if (!tri.degenerate) add({b, a, centre_index}, tri, cap_weight);
      }
    }
  }
  return mesh;
}

// Tutte's embedding: the outer loop on a circle by arc length (counter-clockwise, which keeps
// the orientation of lscm), every other vertex at the average of its neighbours. Injective for
// a disc (Tutte 1963, Floater 2003), so the symmetric Dirichlet energy starts finite. Scaled to
// the 3D area.
Eigen::MatrixX2d tutte_embedding(const CappedMesh& mesh, const Eigen::MatrixX3d& positions,
                                 const std::string& caller) {
  const Eigen::Index n = mesh.vertex_count;
  Eigen::MatrixX2d uv = Eigen::MatrixX2d::Zero(n, 2);
  std::vector<int> index(n, 0);
  const std::vector<int>& loop = mesh.outer_loop;
  std::vector<double> arc(loop.size() + 1, 0.0);
  for (size_t i = 0; i < loop.size(); ++i)
    arc[i + 1] =
        arc[i] + (positions.row(loop[i]) - positions.row(loop[(i + 1) % loop.size()])).norm();
  for (size_t i = 0; i < loop.size(); ++i) {
    const double angle = 2 * M_PI * arc[i] / arc.back();
    uv.row(loop[i]) << std::cos(angle), std::sin(angle);
    index[loop[i]] = -1;
  }
  int free_count = 0;
  for (Eigen::Index v = 0; v < n; ++v)
    if (index[v] == 0)
      index[v] = free_count++;
    else
      index[v] = -1;
  // Uniform weights: every vertex not on the outer loop is the mean of its neighbours.
  std::vector<Eigen::Triplet<double>> entries;
  Eigen::MatrixX2d rhs = Eigen::MatrixX2d::Zero(free_count, 2);
  std::vector<std::pair<int, int>> edges;
  edges.reserve(3 * mesh.triangles.size());
  for (const auto& tri : mesh.triangles)
    for (int k = 0; k < 3; ++k)
      edges.emplace_back(std::min(tri[k], tri[(k + 1) % 3]), std::max(tri[k], tri[(k + 1) % 3]));
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  for (const auto& [a, b] : edges) {
    for (const auto& [i, j] : {std::pair{a, b}, std::pair{b, a}}) {
      if (index[i] < 0) continue;
      entries.emplace_back(index[i], index[i], 1.0);
      if (index[j] >= 0)
        entries.emplace_back(index[i], index[j], -1.0);
      else
        rhs.row(index[i]) += uv.row(j);
    }
  }
  if (free_count > 0) {
    Eigen::SparseMatrix<double> laplacian(free_count, free_count);
    laplacian.setFromTriplets(entries.begin(), entries.end());
    Eigen::SimplicialLLT<Eigen::SparseMatrix<double>> solver(laplacian);
    if (solver.info() != Eigen::Success)
      throw Error(caller + ": the Tutte embedding could not be solved; check the mesh");
    const Eigen::MatrixX2d solution = solver.solve(rhs);
    for (Eigen::Index v = 0; v < n; ++v)
      if (index[v] >= 0) uv.row(v) = solution.row(index[v]);
  }
  double uv_area = 0, area = 0;
  for (size_t t = 0; t < mesh.triangles.size(); ++t) {
    const Eigen::Matrix2d j = jacobian(uv, mesh.triangles[t], mesh.inverse[t]);
    if (!(j.determinant() > 0))
      throw Error(caller + ": the Tutte embedding folded triangle (" +
                  std::to_string(mesh.triangles[t][0]) + ", " +
                  std::to_string(mesh.triangles[t][1]) + ", " +
                  std::to_string(mesh.triangles[t][2]) +
                  ") (numerically too thin?); use energy = arap");
    uv_area += mesh.weight[t] * j.determinant();
    area += mesh.weight[t];
  }
  return uv * std::sqrt(area / uv_area);
}

// sum w_T (|J|^2 + |J^-1|^2) / sum w_T, 4 for an isometry; infinity once a triangle flips.
double symmetric_dirichlet(const CappedMesh& mesh, const Eigen::MatrixX2d& uv) {
  const Eigen::Index count = static_cast<Eigen::Index>(mesh.triangles.size());
  double energy = 0, total = 0;
  bool flipped = false;
#pragma omp parallel for reduction(+ : energy, total) reduction(|| : flipped) schedule(static)
  for (Eigen::Index t = 0; t < count; ++t) {
    const Eigen::Matrix2d j = jacobian(uv, mesh.triangles[t], mesh.inverse[t]);
    const double det = j.determinant(), norm = j.squaredNorm();
    if (!(det > 0)) flipped = true;
    energy += mesh.weight[t] * (norm + norm / (det * det));
    total += mesh.weight[t];
  }
  return flipped ? std::numeric_limits<double>::infinity() : energy / total;
}

// Largest alpha such that no triangle of uv + s * step flips for 0 <= s < alpha: the smallest
// positive root of det(E + s D) = det E + s (E00 D11 + E11 D00 - E01 D10 - E10 D01) + s^2 det D.
double flip_free_step(const CappedMesh& mesh, const Eigen::MatrixX2d& uv,
                      const Eigen::MatrixX2d& step) {
  const Eigen::Index count = static_cast<Eigen::Index>(mesh.triangles.size());
  double limit = std::numeric_limits<double>::infinity();
#pragma omp parallel for reduction(min : limit) schedule(static)
  for (Eigen::Index t = 0; t < count; ++t) {
    const Eigen::Matrix2d e = edge_matrix(uv, mesh.triangles[t]);
    const Eigen::Matrix2d d = edge_matrix(step, mesh.triangles[t]);
    const double c0 = e.determinant(), c2 = d.determinant();
    const double c1 = e(0, 0) * d(1, 1) + e(1, 1) * d(0, 0) - e(0, 1) * d(1, 0) - e(1, 0) * d(0, 1);
    double root = std::numeric_limits<double>::infinity();
    if (c2 == 0) {
      if (c1 < 0) root = -c0 / c1;
    } else {
      const double discriminant = c1 * c1 - 4 * c2 * c0;
      if (discriminant >= 0) {
        // The two roots without cancellation: q / c2 and c0 / q.
        const double q = -0.5 * (c1 + std::copysign(std::sqrt(discriminant), c1));
        if (q / c2 > 0) root = std::min(root, q / c2);
        if (q != 0 && c0 / q > 0) root = std::min(root, c0 / q);
      }
    }
    limit = std::min(limit, root);
  }
  return limit;
}

void run_symmetric_dirichlet(const Eigen::MatrixX3d& vertices, int pin_a,
                             const FlatteningInput& input, const ArapOptions& options,
                             const std::string& caller, ArapResult& result) {
  const CappedMesh mesh = cap_holes(vertices, input, options.cap_weight, caller);
  result.holes_capped = mesh.holes_capped;
  Eigen::MatrixX3d positions(mesh.vertex_count, 3);
  positions.topRows(vertices.rows()) = vertices;
  for (size_t c = 0; c < mesh.centres.size(); ++c)
    positions.row(vertices.rows() + c) = mesh.centres[c].transpose();
  Eigen::MatrixX2d uv = tutte_embedding(mesh, positions, caller);
  double energy = symmetric_dirichlet(mesh, uv);
  result.energy.push_back(energy);

  if (options.iterations > 0) {
    // Unknowns (u, v) of every vertex but pin_a, interleaved; the pin fixes the translation.
    const Eigen::Index count = static_cast<Eigen::Index>(mesh.triangles.size());
    std::vector<int> dof(mesh.vertex_count, -1);
    int free_count = 0;
    for (Eigen::Index v = 0; v < mesh.vertex_count; ++v)
      if (v != pin_a) dof[v] = free_count++;
    const int unknowns = 2 * free_count;
    auto unknown = [&](int vertex, int coordinate) {
      return dof[vertex] < 0 ? -1 : 2 * dof[vertex] + coordinate;
    };

    // Per triangle: the gradient rows G (J = [u; v] G^T for the corner uv), G G^T, and where
    // its 6 x 6 block's lower triangle lands in the (constant) pattern of the normal matrix.
    std::vector<Eigen::Matrix<double, 2, 3>> gradient(count);
    std::vector<Eigen::Matrix3d> gradient_gram(count);
    std::vector<std::array<int, 21>> slot(count);
    std::vector<Eigen::Triplet<double>> pattern;
    pattern.reserve(21 * count);
    for (Eigen::Index t = 0; t < count; ++t) {
      const Eigen::Matrix2d& inverse = mesh.inverse[t];
      for (int c = 0; c < 2; ++c)
        gradient[t].row(c) << -inverse(0, c) - inverse(1, c), inverse(0, c), inverse(1, c);
      gradient_gram[t] = gradient[t].transpose() * gradient[t];
      for (int a = 0; a < 6; ++a) {
        const int ra = unknown(mesh.triangles[t][a / 2], a % 2);
        for (int b = 0; b <= a; ++b) {
          const int rb = unknown(mesh.triangles[t][b / 2], b % 2);
          if (ra >= 0 && rb >= 0) pattern.emplace_back(std::max(ra, rb), std::min(ra, rb), 0.0);
        }
      }
    }
    Eigen::SparseMatrix<double> normal(unknowns, unknowns);
    normal.setFromTriplets(pattern.begin(), pattern.end());
    normal.makeCompressed();
    const int* outer = normal.outerIndexPtr();
    const int* inner = normal.innerIndexPtr();
    for (Eigen::Index t = 0; t < count; ++t) {
      int s = 0;
      for (int a = 0; a < 6; ++a) {
        const int ra = unknown(mesh.triangles[t][a / 2], a % 2);
        for (int b = 0; b <= a; ++b, ++s) {
          const int rb = unknown(mesh.triangles[t][b / 2], b % 2);
          slot[t][s] = -1;
          if (ra < 0 || rb < 0) continue;
          const int row = std::max(ra, rb), col = std::min(ra, rb);
          slot[t][s] = static_cast<int>(
              std::lower_bound(inner + outer[col], inner + outer[col + 1], row) - inner);
        }
      }
    }
    Eigen::SimplicialLLT<Eigen::SparseMatrix<double>> solver;
    solver.analyzePattern(normal);

    // Local step output per triangle: the weight matrix W^2 (scaled by w_T) and the block's
    // right side w_T vec(W^2 R G).
    std::vector<Eigen::Matrix2d> weight2(count);
    std::vector<Eigen::Matrix<double, 2, 3>> target(count);
    Eigen::VectorXd rhs(unknowns), solution(unknowns);
    Eigen::MatrixX2d step(mesh.vertex_count, 2);
    for (int iteration = 1; iteration <= options.iterations; ++iteration) {
      // Local step (SLIM, Sec. 4): with J = U diag(s1, s2) V^T, the proxy
      // sum w_T |W_T (J_T - R_T)|^2 with R = U V^T and W = U diag(w1, w2) U^T,
      // w_i = sqrt(1 + s_i^-1 + s_i^-2 + s_i^-3), has the symmetric Dirichlet energy's gradient.
#pragma omp parallel for schedule(static)
      for (Eigen::Index t = 0; t < count; ++t) {
        const Eigen::Matrix2d j = jacobian(uv, mesh.triangles[t], mesh.inverse[t]);
        const Svd2 svd = svd2(j);
        Eigen::Vector2d w2;
        for (int i = 0; i < 2; ++i) {
          const double r = 1 / svd.sigma(i);
          w2(i) = 1 + r + r * r + r * r * r;
        }
        const Eigen::Matrix2d w_squared = svd.u * w2.asDiagonal() * svd.u.transpose();
        weight2[t] = mesh.weight[t] * w_squared;
        target[t] = weight2[t] * svd.rotation * gradient[t];
      }
      // Global step: assemble the normal equations in the fixed pattern and solve.
      std::fill(normal.valuePtr(), normal.valuePtr() + normal.nonZeros(), 0.0);
      rhs.setZero();
      double* values = normal.valuePtr();
      for (Eigen::Index t = 0; t < count; ++t) {
        int s = 0;
        double block[6][6];
        for (int a = 0; a < 6; ++a)
          for (int b = 0; b < 6; ++b)
            block[a][b] = gradient_gram[t](a / 2, b / 2) * weight2[t](a % 2, b % 2);
        for (int a = 0; a < 6; ++a) {
          for (int b = 0; b <= a; ++b, ++s)
            if (slot[t][s] >= 0) values[slot[t][s]] += block[a][b];
          const int ra = unknown(mesh.triangles[t][a / 2], a % 2);
          if (ra < 0) continue;
          double right = target[t](a % 2, a / 2);
          for (int b = 0; b < 6; ++b) {
            const int vertex = mesh.triangles[t][b / 2];
            if (dof[vertex] < 0) right -= block[a][b] * uv(vertex, b % 2);
          }
          rhs(ra) += right;
        }
      }
      solver.factorize(normal);
      if (solver.info() != Eigen::Success)
        throw Error(caller +
                    ": the global step could not be factored; check the mesh for "
                    "near-degenerate faces");
      solution = solver.solve(rhs);
      if (!solution.allFinite())
        throw Error(caller +
                    ": the global step produced non-finite uv coordinates; check the "
                    "mesh for near-degenerate faces");
      for (Eigen::Index v = 0; v < mesh.vertex_count; ++v) {
        if (dof[v] < 0)
          step.row(v).setZero();
        else
          step.row(v) << solution(2 * dof[v]) - uv(v, 0), solution(2 * dof[v] + 1) - uv(v, 1);
      }

      // Line search along the step: stay clear of the first flip, then halve until the
      // energy decreases.
      double alpha = std::min(1.0, 0.8 * flip_free_step(mesh, uv, step));
      double trial = symmetric_dirichlet(mesh, uv + alpha * step);
      for (int halving = 0; halving < 40 && !(trial < energy); ++halving) {
        alpha *= 0.5;
        trial = symmetric_dirichlet(mesh, uv + alpha * step);
      }
      result.iterations = iteration;
      if (!(trial < energy)) {  // no descent left at this precision
        result.converged = true;
        break;
      }
      uv += alpha * step;
      const double previous = energy;
      energy = trial;
      result.energy.push_back(energy);
      if (previous - energy < options.tolerance * previous) {
        result.converged = true;
        break;
      }
    }
  }
  result.uv = uv.topRows(vertices.rows());
}

ArapResult run_arap(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces, int pin_a,
                    int pin_b, const ArapOptions& options, const std::string& caller) {
  detail::validate_mesh(vertices, faces, caller);
  detail::validate_pins(vertices.rows(), pin_a, pin_b, caller);
  detail::validate_pin_positions(options.uv_a, options.uv_b, caller);
  if (options.energy != ArapEnergy::symmetric_dirichlet && options.energy != ArapEnergy::arap)
    throw Error(caller + ": unknown energy " + std::to_string(static_cast<int>(options.energy)));
  if (options.iterations < 0)
    throw Error(caller + ": iterations must be >= 0, got " + std::to_string(options.iterations));
  if (!(options.tolerance >= 0) || !std::isfinite(options.tolerance))
    throw Error(caller + ": tolerance must be a finite number >= 0, got " +
                std::to_string(options.tolerance));
  if (!(options.cap_weight >= 0) || !std::isfinite(options.cap_weight))
    throw Error(caller + ": cap_weight must be a finite number >= 0, got " +
                std::to_string(options.cap_weight));
  const FlatteningInput input = detail::prepare_flattening(vertices, faces, caller, "ARAP");

  ArapResult result;
  if (options.energy == ArapEnergy::arap)
    run_classic(vertices, faces, pin_a, pin_b, input, options, caller, result);
  else
    run_symmetric_dirichlet(vertices, pin_a, input, options, caller, result);
  place_pins(result.uv, pin_a, pin_b, options.uv_a, options.uv_b, caller);
  return result;
}

}  // namespace

ArapResult arap(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces, int pin_a,
                int pin_b, const ArapOptions& options) {
  return run_arap(vertices, faces, pin_a, pin_b, options, "arap");
}

Eigen::MatrixX2d arap_parameterisation(const Eigen::MatrixX3d& vertices,
                                       const Eigen::MatrixXi& faces, int pin_a, int pin_b,
                                       const ArapOptions& options) {
  return run_arap(vertices, faces, pin_a, pin_b, options, "arap_parameterisation").uv;
}

double arap_residual(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
                     const Eigen::MatrixX2d& uv) {
  const std::string caller = "arap_residual";
  detail::validate_mesh(vertices, faces, caller);
  validate_uv(uv, vertices.rows(), caller);
  FlatteningInput input;
  input.triangles = detail::split_into_triangles(vertices, faces);
  input.local.resize(input.triangles.rows());
  for (Eigen::Index t = 0; t < input.triangles.rows(); ++t)
    input.local[t] = detail::flatten_triangle(vertices.row(input.triangles(t, 0)),
                                              vertices.row(input.triangles(t, 1)),
                                              vertices.row(input.triangles(t, 2)));
  const ScaleTerms terms = scale_terms(uv, input);
  if (!(terms.area > 0))
    throw Error(caller + ": all " + std::to_string(input.triangles.rows()) +
                " triangles have zero area; there is nothing to measure");
  if (!(terms.area_jj > 0))
    throw Error(caller +
                ": every uv triangle collapses to a point; there is nothing to "
                "measure");
  // min_s sum A (s^2 |J|^2 - 2 s tr(R^T J) + 2) = 2 sum A - (sum A tr)^2 / sum A |J|^2.
  const double residual =
      1 - terms.area_trace * terms.area_trace / (2 * terms.area * terms.area_jj);
  return std::max(0.0, residual);
}

}  // namespace tsplinemm::param
