#include "tsplinemm/registration/nonrigid_icp.h"

#include <Eigen/OrderingMethods>
#include <Eigen/SparseCore>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <queue>
#include <string>
#include <utility>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/timing.h"
#include "tsplinemm/geometry/block_cholesky.h"
#include "tsplinemm/geometry/mesh_edges.h"
#include "tsplinemm/geometry/normals.h"

namespace tsplinemm::registration {
namespace {

using BoolVector = Eigen::Matrix<bool, Eigen::Dynamic, 1>;
constexpr double kPi = 3.14159265358979323846;

// Pull of every transform toward its previous value: keeps the normal equations positive
// definite for nodes no data reaches (an isolated vertex), negligible otherwise.
constexpr double kRegularisation = 1e-8;

// A vertex lies past a scan's edge when its offset from the edge point is within 15° of that
// point's tangent plane: sin 15°.
constexpr double kPastEdgeSine = 0.25881904510252074;

// ---------------------------------------------------------------------------------------------
// Deformation graph

struct Graph {
  int nodes = 0;
  std::vector<int> node_vertex;  // template vertex of each node
  std::vector<std::pair<int, int>> edges;
  std::vector<int> support_offset;  // per vertex into support_node / support_weight (CSR)
  std::vector<int> support_node;
  std::vector<double> support_weight;
};

struct Adjacency {
  std::vector<int> offset, neighbor;
  std::vector<double> length;
};

Adjacency adjacency_of(const Eigen::MatrixX3d& vertices, const Eigen::MatrixX2i& edges) {
  const int n = static_cast<int>(vertices.rows());
  Adjacency a;
  a.offset.assign(n + 1, 0);
  for (Eigen::Index e = 0; e < edges.rows(); ++e) {
    ++a.offset[edges(e, 0) + 1];
    ++a.offset[edges(e, 1) + 1];
  }
  for (int i = 0; i < n; ++i) a.offset[i + 1] += a.offset[i];
  a.neighbor.resize(a.offset[n]);
  a.length.resize(a.offset[n]);
  std::vector<int> fill(a.offset.begin(), a.offset.end() - 1);
  for (Eigen::Index e = 0; e < edges.rows(); ++e) {
    const int i = edges(e, 0), j = edges(e, 1);
    const double l = (vertices.row(i) - vertices.row(j)).norm();
    a.neighbor[fill[i]] = j;
    a.length[fill[i]++] = l;
    a.neighbor[fill[j]] = i;
    a.length[fill[j]++] = l;
  }
  return a;
}

Graph per_vertex_graph(int n, const Eigen::MatrixX2i& edges) {
  Graph g;
  g.nodes = n;
  g.node_vertex.resize(n);
  for (int i = 0; i < n; ++i) g.node_vertex[i] = i;
  g.edges.reserve(edges.rows());
  for (Eigen::Index e = 0; e < edges.rows(); ++e) g.edges.emplace_back(edges(e, 0), edges(e, 1));
  g.support_offset.resize(n + 1);
  g.support_node.resize(n);
  g.support_weight.assign(n, 1.0);
  for (int i = 0; i <= n; ++i) g.support_offset[i] = i;
  for (int i = 0; i < n; ++i) g.support_node[i] = i;
  return g;
}

// Farthest-point nodes, geodesic (mesh-edge Dijkstra) regions, node edges between touching
// regions, and per-vertex blending weights (1 - d / d_max)^2 over the nearest nodes among the own
// node and its graph neighbours (Sumner et al. 2007).
Graph sampled_graph(const Eigen::MatrixX3d& vertices, const Eigen::MatrixX2i& edges, int max_nodes,
                    int blend) {
  const int n = static_cast<int>(vertices.rows());
  Graph g;
  // Farthest-point sampling from the vertex nearest the centroid (coordinates in contiguous
  // arrays so the distance update and the arg-max vectorise).
  const Eigen::RowVector3d centroid = vertices.colwise().mean();
  Eigen::Index next = 0;
  (vertices.rowwise() - centroid).rowwise().squaredNorm().minCoeff(&next);
  const Eigen::VectorXd xs = vertices.col(0), ys = vertices.col(1), zs = vertices.col(2);
  Eigen::VectorXd nearest = Eigen::VectorXd::Constant(n, std::numeric_limits<double>::infinity());
  for (int k = 0; k < max_nodes; ++k) {
    g.node_vertex.push_back(static_cast<int>(next));
    const double px = xs[next], py = ys[next], pz = zs[next];
    nearest = nearest.cwiseMin(
        ((xs.array() - px).square() + (ys.array() - py).square() + (zs.array() - pz).square())
            .matrix());
    if (!(nearest.maxCoeff(&next) > 0)) break;  // every vertex is a node already
  }

  // Geodesic regions by multi-source Dijkstra; components without a node get one.
  const Adjacency adjacency = adjacency_of(vertices, edges);
  std::vector<int> owner(n, -1);
  std::vector<double> distance(n, std::numeric_limits<double>::infinity());
  using Item = std::pair<double, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> queue;
  auto seed = [&](int node) {
    const int v = g.node_vertex[node];
    owner[v] = node;
    distance[v] = 0;
    queue.emplace(0.0, v);
  };
  for (int k = 0; k < static_cast<int>(g.node_vertex.size()); ++k) seed(k);
  int scan_from = 0;
  while (true) {
    while (!queue.empty()) {
      const auto [d, v] = queue.top();
      queue.pop();
      if (d > distance[v]) continue;
      for (int a = adjacency.offset[v]; a < adjacency.offset[v + 1]; ++a) {
        const int w = adjacency.neighbor[a];
        const double candidate = d + adjacency.length[a];
        if (candidate < distance[w]) {
          distance[w] = candidate;
          owner[w] = owner[v];
          queue.emplace(candidate, w);
        }
      }
    }
    while (scan_from < n && owner[scan_from] >= 0) ++scan_from;
    if (scan_from == n) break;
    g.node_vertex.push_back(scan_from);
    seed(static_cast<int>(g.node_vertex.size()) - 1);
  }
  g.nodes = static_cast<int>(g.node_vertex.size());

  // Node edges: regions joined by a mesh edge.
  std::vector<uint64_t> keys;
  for (Eigen::Index e = 0; e < edges.rows(); ++e) {
    const int a = owner[edges(e, 0)], b = owner[edges(e, 1)];
    if (a == b) continue;
    keys.push_back(static_cast<uint64_t>(std::min(a, b)) << 32 |
                   static_cast<uint32_t>(std::max(a, b)));
  }
  std::sort(keys.begin(), keys.end());
  keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  std::vector<std::vector<int>> node_neighbors(g.nodes);
  for (uint64_t key : keys) {
    const int a = static_cast<int>(key >> 32), b = static_cast<int>(key & 0xffffffffu);
    g.edges.emplace_back(a, b);
    node_neighbors[a].push_back(b);
    node_neighbors[b].push_back(a);
  }

  // Blending weights.
  g.support_offset.assign(n + 1, 0);
  std::vector<std::pair<double, int>> candidates;
  for (int i = 0; i < n; ++i) {
    const int own = owner[i];
    candidates.clear();
    candidates.emplace_back((vertices.row(i) - vertices.row(g.node_vertex[own])).norm(), own);
    for (int k : node_neighbors[own])
      candidates.emplace_back((vertices.row(i) - vertices.row(g.node_vertex[k])).norm(), k);
    std::sort(candidates.begin(), candidates.end());
    const int used = std::min<int>(blend, static_cast<int>(candidates.size()));
    const double d_max = static_cast<int>(candidates.size()) > used
                             ? candidates[used].first
                             : 1.5 * candidates[used - 1].first;
    double sum = 0;
    const size_t begin = g.support_node.size();
    for (int k = 0; k < used; ++k) {
      const double w = d_max > 0 ? std::pow(std::max(0.0, 1.0 - candidates[k].first / d_max), 2)
                                 : (k == 0 ? 1.0 : 0.0);
      if (!(w > 0)) continue;
      g.support_node.push_back(candidates[k].second);
      g.support_weight.push_back(w);
      sum += w;
    }
    if (!(sum > 0)) {  // all candidates equally far: the own node alone
      g.support_node.resize(begin);
      g.support_weight.resize(begin);
      g.support_node.push_back(own);
      g.support_weight.push_back(1.0);
      sum = 1.0;
    }
    for (size_t k = begin; k < g.support_weight.size(); ++k) g.support_weight[k] /= sum;
    g.support_offset[i + 1] = static_cast<int>(g.support_node.size());
  }
  return g;
}

// ---------------------------------------------------------------------------------------------
// Fixed block pattern of the normal equations (4 unknowns per node and output column).

uint64_t block_key(int r, int c) {  // upper triangle: column = max, row = min
  if (r > c) std::swap(r, c);
  return static_cast<uint64_t>(c) << 32 | static_cast<uint32_t>(r);
}

// Node pairs coupled by the normal equations: every node with itself, graph edges, and nodes
// blended by a common vertex. Sorted column-major (upper triangle).
std::vector<uint64_t> coupled_node_pairs(const Graph& g, int n) {
  std::vector<uint64_t> keys;
  for (int k = 0; k < g.nodes; ++k) keys.push_back(block_key(k, k));
  for (const auto& [a, b] : g.edges) keys.push_back(block_key(a, b));
  for (int i = 0; i < n; ++i) {
    for (int a = g.support_offset[i]; a < g.support_offset[i + 1]; ++a)
      for (int b = g.support_offset[i]; b < a; ++b)
        keys.push_back(block_key(g.support_node[a], g.support_node[b]));
  }
  std::sort(keys.begin(), keys.end());
  keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  return keys;
}

// Renumbers the nodes by an approximate minimum degree ordering of their coupling graph, so the
// 4 x 4 block system factorises with little fill in its natural order (ordering the K-node graph
// is far cheaper than ordering the 4K unknowns, and keeps each node's unknowns together).
void reorder_nodes(Graph& g, int n) {
  const std::vector<uint64_t> keys = coupled_node_pairs(g, n);
  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(2 * keys.size());
  for (uint64_t key : keys) {
    const int c = static_cast<int>(key >> 32), r = static_cast<int>(key & 0xffffffffu);
    triplets.emplace_back(r, c, 1.0);
    if (r != c) triplets.emplace_back(c, r, 1.0);
  }
  Eigen::SparseMatrix<double> coupling(g.nodes, g.nodes);
  coupling.setFromTriplets(triplets.begin(), triplets.end());
  Eigen::AMDOrdering<int> amd;
  Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> inverse;
  amd(coupling, inverse);
  // The ordering gives P^-1 (Eigen's convention): node k moves to position P[k].
  const Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> order = inverse.inverse();
  const Eigen::VectorXi& to = order.indices();
  std::vector<int> node_vertex(g.nodes);
  for (int k = 0; k < g.nodes; ++k) node_vertex[to[k]] = g.node_vertex[k];
  g.node_vertex = std::move(node_vertex);
  for (auto& [a, b] : g.edges) {
    a = to[a];
    b = to[b];
  }
  for (int& k : g.support_node) k = to[k];
}

struct Pattern {
  // Upper block triangle by block columns (geometry::BlockCholesky's layout): per block its
  // row, blocks of column c from offsets[c]; the blocks in the order of coupled_node_pairs.
  std::vector<int> offsets, rows;
  std::vector<int> diagonal_block;           // per node
  std::vector<int> edge_block;               // per graph edge
  std::vector<int> pair_offset, pair_block;  // per vertex: blocks of its support pairs
};

Pattern build_pattern(const Graph& g, int n) {
  const std::vector<uint64_t> keys = coupled_node_pairs(g, n);
  auto find = [&](int r, int c) {
    return static_cast<int>(std::lower_bound(keys.begin(), keys.end(), block_key(r, c)) -
                            keys.begin());
  };
  Pattern p;
  p.offsets.assign(g.nodes + 1, 0);
  p.rows.reserve(keys.size());
  for (uint64_t key : keys) {
    ++p.offsets[(key >> 32) + 1];
    p.rows.push_back(static_cast<int>(key & 0xffffffffu));
  }
  for (int c = 0; c < g.nodes; ++c) p.offsets[c + 1] += p.offsets[c];

  p.diagonal_block.resize(g.nodes);
  for (int k = 0; k < g.nodes; ++k) p.diagonal_block[k] = find(k, k);
  for (const auto& [a, b] : g.edges) p.edge_block.push_back(find(a, b));
  p.pair_offset.assign(n + 1, 0);
  for (int i = 0; i < n; ++i) {
    for (int a = g.support_offset[i]; a < g.support_offset[i + 1]; ++a)
      for (int b = g.support_offset[i]; b <= a; ++b)
        p.pair_block.push_back(find(g.support_node[a], g.support_node[b]));
    p.pair_offset[i + 1] = static_cast<int>(p.pair_block.size());
  }
  return p;
}

// ---------------------------------------------------------------------------------------------
// Correspondences

struct Rules {
  double max_distance = 0;
  double cos_limit = -2;  // < -1: no normal test
  bool auto_flip = true;
  bool project = true;
  bool parallel = true;
  int compatible_neighbors = 0;  // k nearest searched for a compatible point; 0: none
  BoolVector compatible_at;      // the vertices that may search; empty: all
  double edge_cos_limit = -2;    // the normal test's limit at the vertices of edge_at
  BoolVector edge_at;            // the template's edge rings; empty: none
};

// Pairs every vertex with its closest target point and decides w. `flip` is -1 while undecided.
// `search`, when given, limits the compatible-point search to the vertices it weights > 0 (the
// others' w is decided elsewhere).
void pair_up(const Eigen::MatrixX3d& vertices, const Eigen::MatrixX3d& normals,
             const geometry::PointCloudIndex& target, const Eigen::MatrixX3d& target_normals,
             const BoolVector& boundary, const Eigen::VectorXd& prior, const Rules& rules,
             int& flip, Correspondences& out, const Eigen::VectorXd* search = nullptr) {
  const Eigen::Index n = vertices.rows();
  Eigen::VectorXd squared;
  // `out` from the last iteration of a loop holds that iteration's pairs: hints for the search.
  target.nearest_into(vertices, out.target_indices, squared, rules.parallel,
                      out.target_indices.size() == n);
  const bool test_normals =
      rules.cos_limit >= -1 && normals.rows() == n && target_normals.rows() > 0;
  if (test_normals && flip < 0) {
    int negative = 0, valid = 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      if (squared[i] > rules.max_distance * rules.max_distance) continue;
      const double dot = normals.row(i).dot(target_normals.row(out.target_indices[i]));
      if (dot == 0) continue;
      ++valid;
      negative += dot < 0;
    }
    flip = (rules.auto_flip && 2 * negative > valid) ? 1 : 0;
  }
  const double sign = flip == 1 ? -1.0 : 1.0;
  out.points.resize(n, 3);
  out.weights.resize(n);
  out.distances.resize(n);
  const bool project = rules.project && target_normals.rows() > 0;
  const geometry::RowPoints& points = target.points();
#pragma omp parallel for schedule(static) if (rules.parallel && n > 2048)
  for (Eigen::Index i = 0; i < n; ++i) {
    const int t = out.target_indices[i];
    const Eigen::Vector3d x = vertices.row(i).transpose();
    Eigen::Vector3d u = points.row(t).transpose();
    bool valid = squared[i] <= rules.max_distance * rules.max_distance;
    if (prior.size() && !(prior[i] > 0)) valid = false;
    const bool valid_except_normal = valid;
    if (boundary.size() && boundary[t]) valid = false;
    if (target_normals.rows() > 0) {
      const Eigen::Vector3d ns =
          test_normals ? Eigen::Vector3d(normals.row(i).transpose()) : Eigen::Vector3d::Zero();
      const double cos_limit =
          rules.edge_at.size() && rules.edge_at[i] ? rules.edge_cos_limit : rules.cos_limit;
      auto compatible = [&](int k) {
        const Eigen::Vector3d nk = target_normals.row(k).transpose();
        const double len = std::sqrt(ns.squaredNorm() * nk.squaredNorm());
        return !(len > 0 && sign * ns.dot(nk) < cos_limit * len);
      };
      // The vertex's offset from target point k leaves k's tangent plane at an angle whose sine
      // is at least `sine` (the vertex lies over k rather than beside it).
      auto over = [&](int k, double sine) {
        const Eigen::Vector3d nk = target_normals.row(k).transpose();
        const Eigen::Vector3d offset = x - points.row(k).transpose();
        return !(std::abs(offset.dot(nk)) <
                 sine * std::sqrt(offset.squaredNorm() * nk.squaredNorm()));
      };
      int chosen = t;
      if (test_normals && !compatible(t)) {
        valid = false;
        // The closest compatible point (Allen, Curless, Popović 2003): the nearest of the k
        // closest target points whose normal agrees and that the vertex lies over (its offset
        // within the same angle of that normal), so at a concave crease a vertex is paired with
        // the wall it runs along, never slid sideways onto it. It is for a scan going on past
        // the template's edge: a vertex past the scan's own edge (its closest point on the
        // boundary, its offset from it within 15° of that point's tangent plane, as where a crop
        // ends short of the template) searches not.
        if (rules.compatible_neighbors > 1 && valid_except_normal &&
            !(boundary.size() && boundary[t] && !over(t, kPastEdgeSine)) &&
            !(search && !((*search)[i] > 0)) &&
            !(rules.compatible_at.size() && !rules.compatible_at[i])) {
          for (const auto& [k, d2] : target.nearest_k(x, rules.compatible_neighbors)) {
            if (d2 > rules.max_distance * rules.max_distance) break;
            if ((boundary.size() && boundary[k]) || !compatible(k) || !over(k, rules.cos_limit))
              continue;
            chosen = k;
            valid = true;
            break;
          }
        }
      }
      if (chosen != t) u = points.row(chosen).transpose();
      const Eigen::Vector3d nt = target_normals.row(chosen).transpose();
      if (project && nt.squaredNorm() > 0) u = x - (x - u).dot(nt) / nt.squaredNorm() * nt;
    }
    out.points.row(i) = u.transpose();
    out.distances[i] = (x - u).norm();
    out.weights[i] = valid ? 1.0 : 0.0;
  }
}

void check_common(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
                  const geometry::PointCloudIndex& target, const Eigen::MatrixX3d& target_points,
                  const Eigen::MatrixX3d& target_normals, const BoolVector& target_boundary,
                  const Eigen::VectorXd& vertex_weights, const NicpOptions& o,
                  const std::string& caller) {
  if (vertices.rows() < 3)
    throw Error(caller + ": the template needs at least 3 vertices, got " +
                std::to_string(vertices.rows()));
  if (!vertices.allFinite()) throw Error(caller + ": template vertices must be finite");
  geometry::check_triangles(faces, vertices.rows(), (caller + ": template faces").c_str());
  if (target_points.rows() != target.size())
    throw Error(caller + ": target_points has " + std::to_string(target_points.rows()) +
                " rows but the index holds " + std::to_string(target.size()) +
                " points; pass the points the index was built from");
  if (target_normals.rows() != 0 && target_normals.rows() != target_points.rows())
    throw Error(caller + ": target_normals has " + std::to_string(target_normals.rows()) +
                " rows for " + std::to_string(target_points.rows()) + " target points");
  if (target_normals.rows() && !target_normals.allFinite())
    throw Error(caller + ": target_normals must be finite");
  if (target_boundary.size() != 0 && target_boundary.size() != target_points.rows())
    throw Error(caller + ": target_boundary has " + std::to_string(target_boundary.size()) +
                " entries for " + std::to_string(target_points.rows()) + " target points");
  if (vertex_weights.size() != 0 && vertex_weights.size() != vertices.rows())
    throw Error(caller + ": vertex_weights has " + std::to_string(vertex_weights.size()) +
                " entries for " + std::to_string(vertices.rows()) + " template vertices");
  for (Eigen::Index i = 0; i < vertex_weights.size(); ++i) {
    if (!std::isfinite(vertex_weights[i]) || vertex_weights[i] < 0)
      throw Error(caller + ": vertex_weights[" + std::to_string(i) + "] is negative or not finite");
  }
  if (!(o.max_distance >= 0) || !std::isfinite(o.max_distance))
    throw Error(caller + ": max_distance must be finite and >= 0 (0: use max_distance_relative)");
  if (o.max_distance == 0 && !(o.max_distance_relative > 0))
    throw Error(caller + ": max_distance_relative must be > 0");
  if (!(o.max_normal_angle_degrees > 0))
    throw Error(caller + ": max_normal_angle_degrees must be > 0");
  if (!(o.edge_normal_angle_degrees >= 0 && o.edge_normal_angle_degrees <= 180))
    throw Error(caller + ": edge_normal_angle_degrees must be in [0, 180] (0: off)");
}

// The vertices within options.compatible_boundary_rings of the outer boundary (empty: all).
BoolVector compatible_at(const Eigen::VectorXi& rings, const NicpOptions& o) {
  if (o.compatible_boundary_rings < 0 || o.compatible_neighbors <= 1) return {};
  return (rings.array() >= 0 && rings.array() <= o.compatible_boundary_rings).matrix();
}

// The vertices within options.edge_normal_rings of the outer boundary when their normal test
// has an angle of its own (empty: none).
BoolVector edge_at(const Eigen::VectorXi& rings, const NicpOptions& o) {
  if (!(o.edge_normal_angle_degrees > 0) || o.edge_normal_rings < 0) return {};
  return (rings.array() >= 0 && rings.array() <= o.edge_normal_rings).matrix();
}

double cos_of_limit(double degrees) { return degrees < 180 ? std::cos(degrees * kPi / 180) : -2.0; }

Rules rules_of(const NicpOptions& o, const Eigen::MatrixX3d& vertices) {
  Rules r;
  const double diagonal = (vertices.colwise().maxCoeff() - vertices.colwise().minCoeff()).norm();
  r.max_distance = o.max_distance > 0 ? o.max_distance : o.max_distance_relative * diagonal;
  r.cos_limit = cos_of_limit(o.max_normal_angle_degrees);
  r.edge_cos_limit = cos_of_limit(o.edge_normal_angle_degrees);
  r.auto_flip = o.auto_flip_normals;
  r.project = o.project_to_tangent_plane;
  r.parallel = o.parallel;
  r.compatible_neighbors = o.compatible_neighbors;
  return r;
}

}  // namespace

Correspondences closest_correspondences(
    const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
    const geometry::PointCloudIndex& target, const Eigen::MatrixX3d& target_points,
    const Eigen::MatrixX3d& target_normals, const BoolVector& target_boundary,
    const Eigen::VectorXd& vertex_weights, const NicpOptions& options, bool* normals_flipped) {
  check_common(vertices, faces, target, target_points, target_normals, target_boundary,
               vertex_weights, options, "closest_correspondences");
  Rules rules = rules_of(options, vertices);
  if (faces.rows() && ((options.compatible_boundary_rings >= 0 && options.compatible_neighbors > 1) ||
                       options.edge_normal_angle_degrees > 0)) {
    const Eigen::VectorXi rings = geometry::outer_boundary_rings(faces, vertices.rows());
    rules.compatible_at = compatible_at(rings, options);
    rules.edge_at = edge_at(rings, options);
  }
  const Eigen::MatrixX3d normals =
      faces.rows() ? geometry::vertex_normals(vertices, faces) : Eigen::MatrixX3d(0, 3);
  int flip = -1;
  Correspondences out;
  out.deformed = vertices;
  pair_up(vertices, normals, target, target_normals, target_boundary, vertex_weights, rules, flip,
          out);
  if (normals_flipped) *normals_flipped = flip == 1;
  return out;
}

struct NicpGraph {
  int vertices = 0, max_nodes = 0, node_neighbors = 0;
  Eigen::MatrixXi faces;
  Eigen::VectorXi outer_rings;  // geometry::outer_boundary_rings of the faces
  Graph graph;
  Pattern pattern;
  geometry::BlockCholesky analysed;  // the normal equations' symbolic analysis
};

namespace {
// Graph and pattern of a template (nodes sampled on `vertices`).
std::shared_ptr<NicpGraph> build_graph(const Eigen::MatrixX3d& vertices,
                                       const Eigen::MatrixXi& faces, const NicpOptions& options) {
  const int n = static_cast<int>(vertices.rows());
  auto out = std::make_shared<NicpGraph>();
  out->vertices = n;
  out->max_nodes = options.max_nodes;
  out->node_neighbors = options.node_neighbors;
  out->faces = faces;
  out->outer_rings = geometry::outer_boundary_rings(faces, n);
  const Eigen::MatrixX2i edges = geometry::mesh_edges(faces, n);
  out->graph = options.max_nodes >= n
                   ? per_vertex_graph(n, edges)
                   : sampled_graph(vertices, edges, options.max_nodes, options.node_neighbors);
  reorder_nodes(out->graph, n);
  out->pattern = build_pattern(out->graph, n);
  out->analysed.analyse(out->pattern.offsets, out->pattern.rows);
  return out;
}
}  // namespace

Correspondences nonrigid_icp(
    const Eigen::MatrixX3d& template_vertices, const Eigen::MatrixXi& template_faces,
    const geometry::PointCloudIndex& target, const Eigen::MatrixX3d& target_points,
    const Eigen::MatrixX3d& target_normals, const BoolVector& target_boundary,
    const Eigen::VectorXi& landmark_vertices, const Eigen::MatrixX3d& landmark_targets,
    const Eigen::VectorXd& vertex_weights, const NicpOptions& options, NicpReport* report) {
  const auto start = Clock::now();
  const std::string caller = "nonrigid_icp";
  check_common(template_vertices, template_faces, target, target_points, target_normals,
               target_boundary, vertex_weights, options, caller);
  if (template_faces.rows() == 0)
    throw Error(caller + ": template_faces is empty; the stiffness term needs the triangulation");
  if (options.stiffness.empty()) throw Error(caller + ": the stiffness schedule is empty");
  for (double a : options.stiffness)
    if (!(a > 0) || !std::isfinite(a))
      throw Error(caller + ": stiffness values must be finite and > 0");
  if (options.max_inner_iterations < 1) throw Error(caller + ": max_inner_iterations must be >= 1");
  if (!(options.inner_tolerance >= 0)) throw Error(caller + ": inner_tolerance must be >= 0");
  if (!(options.gamma > 0)) throw Error(caller + ": gamma must be > 0");
  if (!(options.landmark_weight >= 0)) throw Error(caller + ": landmark_weight must be >= 0");
  if (options.max_nodes < 1 || options.node_neighbors < 1)
    throw Error(caller + ": max_nodes and node_neighbors must be >= 1");
  const int n = static_cast<int>(template_vertices.rows());
  if (landmark_targets.rows() != landmark_vertices.size())
    throw Error(caller + ": " + std::to_string(landmark_vertices.size()) +
                " landmark vertices but " + std::to_string(landmark_targets.rows()) +
                " landmark targets");
  for (Eigen::Index l = 0; l < landmark_vertices.size(); ++l) {
    if (landmark_vertices[l] < 0 || landmark_vertices[l] >= n)
      throw Error(caller + ": landmark " + std::to_string(l) + " is vertex " +
                  std::to_string(landmark_vertices[l]) + ", outside 0.." + std::to_string(n - 1));
  }
  if (!landmark_targets.allFinite()) throw Error(caller + ": landmark targets must be finite");

  NicpReport local;
  Rules rules = rules_of(options, template_vertices);
  local.max_distance = rules.max_distance;

  // Normalised frame: centroid at 0, RMS radius 1.
  const Eigen::RowVector3d center = template_vertices.colwise().mean();
  const double radius =
      std::sqrt((template_vertices.rowwise() - center).rowwise().squaredNorm().mean());
  if (!(radius > 0)) throw Error(caller + ": the template vertices all coincide");
  const Eigen::MatrixX3d normalised = (template_vertices.rowwise() - center) / radius;

  // Graph and pattern: the given one when it was made for this template, else built here.
  auto phase = Clock::now();
  std::shared_ptr<const NicpGraph> cached = options.graph;
  if (!cached || cached->vertices != n || cached->max_nodes != options.max_nodes ||
      cached->node_neighbors != options.node_neighbors ||
      cached->faces.rows() != template_faces.rows() ||
      cached->faces.cols() != template_faces.cols() || cached->faces != template_faces)
    cached = build_graph(normalised, template_faces, options);
  local.graph = cached;
  rules.compatible_at = compatible_at(cached->outer_rings, options);
  rules.edge_at = edge_at(cached->outer_rings, options);
  const Graph& graph = cached->graph;
  const Pattern& pattern = cached->pattern;
  geometry::BlockCholesky solver = cached->analysed;
  local.graph_ms = ms_since(phase);
  local.nodes = graph.nodes;
  const int unknowns = 4 * graph.nodes;

  // Homogeneous normalised template positions.
  Eigen::MatrixX4d homogeneous(n, 4);
  homogeneous.leftCols<3>() = normalised;
  homogeneous.col(3).setOnes();

  // X: per node a 4 x 3 block [A^T; t^T], identity to start.
  Eigen::MatrixXd x = Eigen::MatrixXd::Zero(unknowns, 3);
  for (int k = 0; k < graph.nodes; ++k) x.block<3, 3>(4 * k, 0).setIdentity();

  auto deform = [&](const Eigen::MatrixXd& transforms) {
    Eigen::MatrixX3d out(n, 3);
#pragma omp parallel for schedule(static) if (n > 4096)
    for (int i = 0; i < n; ++i) {
      Eigen::RowVector3d p = Eigen::RowVector3d::Zero();
      for (int a = graph.support_offset[i]; a < graph.support_offset[i + 1]; ++a) {
        p += graph.support_weight[a] *
             (homogeneous.row(i) * transforms.block<4, 3>(4 * graph.support_node[a], 0));
      }
      out.row(i) = p * radius + center;
    }
    return out;
  };

  const double data_scale = 1.0 / n;
  const double landmark_scale =
      landmark_vertices.size() ? 1.0 / static_cast<double>(landmark_vertices.size()) : 0.0;
  const Eigen::Vector4d g2(1, 1, 1, options.gamma * options.gamma);
  std::vector<Eigen::Matrix4d> blocks(pattern.rows.size());
  Eigen::VectorXd factored_weights;
  double factored_alpha = -1, factored_beta = -1;
  int flip = -1;
  Correspondences pairs;
  const Eigen::MatrixX3d landmark_normalised =
      landmark_vertices.size() ? Eigen::MatrixX3d((landmark_targets.rowwise() - center) / radius)
                               : Eigen::MatrixX3d(0, 3);

  const double alpha0 = options.stiffness.front();
  for (double alpha : options.stiffness) {
    const double beta = options.landmark_weight * (options.fade_landmarks ? alpha / alpha0 : 1.0);
    int inner = 0;
    for (; inner < options.max_inner_iterations;) {
      // Correspondences at the current transforms.
      phase = Clock::now();
      const Eigen::MatrixX3d deformed = deform(x);
      const Eigen::MatrixX3d normals = geometry::vertex_normals(deformed, template_faces);
      // Later inner iterations keep the step's weights: only vertices weighted in it may use a
      // compatible point.
      const bool kept = !options.reweight_every_iteration && inner > 0;
      pair_up(deformed, normals, target, target_normals, target_boundary, vertex_weights, rules,
              flip, pairs, kept ? &factored_weights : nullptr);
      Eigen::VectorXd weights = pairs.weights;
      if (vertex_weights.size()) weights = weights.cwiseProduct(vertex_weights);
      if (!options.reweight_every_iteration && inner > 0) {
        // Keep this step's weights (and factorisation): a pair that became invalid holds its
        // vertex in place, a pair that became valid waits for the next step.
        for (int i = 0; i < n; ++i) {
          if (factored_weights[i] > 0 && !(weights[i] > 0)) pairs.points.row(i) = deformed.row(i);
          weights[i] = factored_weights[i];
        }
      }
      local.correspond_ms += ms_since(phase);

      // Normal matrix, refactorised only when alpha, beta or the weights changed.
      const bool refactor = alpha != factored_alpha || beta != factored_beta ||
                            factored_weights.size() != weights.size() ||
                            factored_weights != weights;
      phase = Clock::now();
      if (refactor) {
        for (auto& b : blocks) b.setZero();
        const double a2 = alpha * alpha;
        for (size_t e = 0; e < graph.edges.size(); ++e) {
          const auto [k, l] = graph.edges[e];
          blocks[pattern.diagonal_block[k]].diagonal() += a2 * g2;
          blocks[pattern.diagonal_block[l]].diagonal() += a2 * g2;
          blocks[pattern.edge_block[e]].diagonal() -= a2 * g2;
        }
        auto add_vertex = [&](int i, double w) {
          const Eigen::Vector4d h = homogeneous.row(i).transpose();
          const Eigen::Matrix4d outer = h * h.transpose();
          int pair = pattern.pair_offset[i];
          for (int a = graph.support_offset[i]; a < graph.support_offset[i + 1]; ++a)
            for (int b = graph.support_offset[i]; b <= a; ++b)
              blocks[pattern.pair_block[pair++]] +=
                  (w * graph.support_weight[a] * graph.support_weight[b]) * outer;
        };
        for (int i = 0; i < n; ++i)
          if (weights[i] > 0) add_vertex(i, data_scale * weights[i] * weights[i]);
        for (Eigen::Index l = 0; l < landmark_vertices.size(); ++l)
          add_vertex(landmark_vertices[l], beta * beta * landmark_scale);
        for (int k = 0; k < graph.nodes; ++k)
          blocks[pattern.diagonal_block[k]].diagonal().array() += kRegularisation;
      }
      local.assemble_ms += ms_since(phase);
      if (refactor) {
        phase = Clock::now();
        const bool factorised = solver.factorise(blocks);
        local.factorize_ms += ms_since(phase);
        ++local.factorizations;
        if (!factorised) throw Error(caller + ": the normal equations could not be factorised");
        factored_alpha = alpha;
        factored_beta = beta;
        factored_weights = weights;
      }

      // Right-hand side and solve.
      phase = Clock::now();
      Eigen::MatrixXd rhs = kRegularisation * x;
      auto add_target = [&](int i, double w, const Eigen::RowVector3d& u) {
        const Eigen::Vector4d h = homogeneous.row(i).transpose();
        for (int a = graph.support_offset[i]; a < graph.support_offset[i + 1]; ++a)
          rhs.block<4, 3>(4 * graph.support_node[a], 0) += (w * graph.support_weight[a]) * h * u;
      };
      for (int i = 0; i < n; ++i) {
        if (weights[i] > 0)
          add_target(i, data_scale * weights[i] * weights[i],
                     (pairs.points.row(i) - center) / radius);
      }
      for (Eigen::Index l = 0; l < landmark_vertices.size(); ++l)
        add_target(landmark_vertices[l], beta * beta * landmark_scale, landmark_normalised.row(l));
      const Eigen::MatrixXd solved = solver.solve(rhs);
      local.solve_ms += ms_since(phase);
      if (!solved.allFinite()) throw Error(caller + ": the solve produced non-finite transforms");
      const double change = std::sqrt((solved - x).squaredNorm() / graph.nodes);
      x = solved;
      ++inner;
      if (change < options.inner_tolerance) break;
    }
    local.iterations.push_back(inner);
  }

  // Final correspondences of the deformed template.
  phase = Clock::now();
  Correspondences out;
  out.deformed = deform(x);
  out.target_indices = pairs.target_indices;
  const Eigen::MatrixX3d normals = geometry::vertex_normals(out.deformed, template_faces);
  pair_up(out.deformed, normals, target, target_normals, target_boundary, vertex_weights, rules,
          flip, out);
  local.correspond_ms += ms_since(phase);
  int valid = 0;
  double sum = 0;
  for (int i = 0; i < n; ++i) {
    if (out.weights[i] > 0) {
      ++valid;
      sum += out.distances[i] * out.distances[i];
    }
  }
  local.rms = valid ? std::sqrt(sum / valid) : 0;
  local.inlier_fraction = static_cast<double>(valid) / n;
  local.target_normals_flipped = flip == 1;
  local.total_ms = ms_since(start);
  if (report) *report = local;
  return out;
}

}  // namespace tsplinemm::registration
