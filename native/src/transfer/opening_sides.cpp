#include "tsplinemm/transfer/opening_sides.h"

#include <algorithm>
#include <array>
#include <limits>
#include <queue>
#include <string>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/ibug.h"
#include "tsplinemm/geometry/mesh_edges.h"

namespace tsplinemm::transfer {
namespace {

// An opening by its iBUG-68 landmarks: the two corners, points on the upper and lower rims.
struct Opening {
  const char* name;
  int corners[2];
  std::array<int, 3> upper, lower;
  int upper_label;
};

const Opening kOpenings[] = {
    {"mouth", {60, 64}, {61, 62, 63}, {65, 66, 67}, kUpperLip},
    {"right eye",
     {ibug::kRightEyeOuter, ibug::kRightEyeInner},
     {37, 38, 38},
     {40, 41, 41},
     kRightUpperLid},
    {"left eye",
     {ibug::kLeftEyeInner, ibug::kLeftEyeOuter},
     {43, 44, 44},
     {46, 47, 47},
     kLeftUpperLid},
};

// The boundary loops of a triangle mesh, each as its vertices in order.
std::vector<std::vector<int>> boundary_loops(const Eigen::MatrixXi& faces, Eigen::Index vertices) {
  const Eigen::MatrixX2i edges = geometry::boundary_edges(faces, vertices);
  std::vector<std::vector<std::pair<int, int>>> at(vertices);  // (neighbour, edge)
  for (int e = 0; e < edges.rows(); ++e) {
    at[edges(e, 0)].push_back({edges(e, 1), e});
    at[edges(e, 1)].push_back({edges(e, 0), e});
  }
  std::vector<bool> used(edges.rows(), false);
  std::vector<std::vector<int>> loops;
  for (int e = 0; e < edges.rows(); ++e) {
    if (used[e]) continue;
    std::vector<int> loop{edges(e, 0)};
    int v = edges(e, 1);
    used[e] = true;
    while (v != loop.front()) {
      loop.push_back(v);
      int step = -1;
      for (const auto& [w, f] : at[v])
        if (!used[f]) {
          step = f;
          used[f] = true;
          v = w;
          break;
        }
      if (step < 0) break;  // an open chain (non-manifold boundary): keep what was walked
    }
    loops.push_back(std::move(loop));
  }
  return loops;
}

double distance_to(const Eigen::MatrixX3d& vertices, const std::vector<int>& points,
                   const Eigen::Vector3d& p) {
  double best = std::numeric_limits<double>::infinity();
  for (const int v : points) best = std::min(best, (vertices.row(v).transpose() - p).norm());
  return best;
}

}  // namespace

Eigen::VectorXi opening_sides(const Eigen::MatrixX3d& surface_vertices,
                              const Eigen::MatrixXi& surface_faces,
                              const Eigen::MatrixXi& face_faces,
                              const Eigen::VectorXi& landmark_vertices,
                              const OpeningOptions& options) {
  const Eigen::Index n = surface_vertices.rows();
  if (landmark_vertices.size() != ibug::kCount)
    throw Error("opening sides: 68 landmark vertices needed (got " +
                std::to_string(landmark_vertices.size()) + ")");
  if (!(options.reach > 0)) throw Error("opening sides: reach must be positive");
  const std::vector<std::vector<int>> loops = boundary_loops(face_faces, n);
  auto landmark = [&](int i, const char* opening) -> Eigen::Vector3d {
    const int v = landmark_vertices[i];
    if (v < 0 || v >= n)
      throw Error(std::string("opening sides: the ") + opening + "'s landmark " +
                  std::to_string(i) + " has no surface vertex");
    return surface_vertices.row(v).transpose();
  };

  // Sources of the Dijkstra: each rim vertex with its label, and how far each opening reaches.
  std::vector<std::pair<int, int>> sources;  // (vertex, label)
  std::vector<double> reach_of(7, 0);
  for (const Opening& o : kOpenings) {
    const Eigen::Vector3d c0 = landmark(o.corners[0], o.name), c1 = landmark(o.corners[1], o.name);
    std::vector<Eigen::Vector3d> marks{c0, c1};
    for (int i : o.upper) marks.push_back(landmark(i, o.name));
    for (int i : o.lower) marks.push_back(landmark(i, o.name));
    // The rim: the loop nearest to the opening's landmarks.
    int best = -1;
    double best_score = std::numeric_limits<double>::infinity();
    for (size_t l = 0; l < loops.size(); ++l) {
      if (loops[l].size() < 6) continue;
      double score = 0;
      for (const Eigen::Vector3d& p : marks) score += distance_to(surface_vertices, loops[l], p);
      if (score < best_score) best_score = score, best = static_cast<int>(l);
    }
    const double width = (c1 - c0).norm();
    if (best < 0 || !(width > 0) || best_score / marks.size() > width)
      throw Error(std::string("opening sides: no rim of the ") + o.name +
                  " (a hole of the face's triangles at its landmarks)");
    const std::vector<int>& loop = loops[best];
    auto nearest = [&](const Eigen::Vector3d& p) {
      size_t at = 0;
      for (size_t i = 1; i < loop.size(); ++i)
        if ((surface_vertices.row(loop[i]).transpose() - p).squaredNorm() <
            (surface_vertices.row(loop[at]).transpose() - p).squaredNorm())
          at = i;
      return at;
    };
    size_t a = nearest(c0), b = nearest(c1);
    if (a == b) throw Error(std::string("opening sides: the ") + o.name + "'s corners meet");
    if (a > b) std::swap(a, b);
    std::vector<int> arc[2];
    for (size_t i = a + 1; i < b; ++i) arc[0].push_back(loop[i]);
    for (size_t i = b + 1; i < loop.size() + a; ++i) arc[1].push_back(loop[i % loop.size()]);
    double near[2] = {0, 0};
    for (int s = 0; s < 2; ++s)
      for (int i : o.upper) near[s] += distance_to(surface_vertices, arc[s], landmark(i, o.name));
    const int upper = near[0] <= near[1] ? 0 : 1;
    for (int s = 0; s < 2; ++s)
      for (const int v : arc[s]) sources.push_back({v, o.upper_label + (s == upper ? 0 : 1)});
    reach_of[o.upper_label] = reach_of[o.upper_label + 1] = options.reach * width;
  }

  // Multi-source Dijkstra over the surface's edges, each opening within its reach.
  const Eigen::MatrixX2i edges = geometry::mesh_edges(surface_faces, n);
  std::vector<int> first(n + 1, 0), next(2 * edges.rows());
  std::vector<double> length(2 * edges.rows());
  for (Eigen::Index e = 0; e < edges.rows(); ++e)
    ++first[edges(e, 0) + 1], ++first[edges(e, 1) + 1];
  for (Eigen::Index i = 0; i < n; ++i) first[i + 1] += first[i];
  std::vector<int> fill(first.begin(), first.end() - 1);
  for (Eigen::Index e = 0; e < edges.rows(); ++e) {
    const double l = (surface_vertices.row(edges(e, 0)) - surface_vertices.row(edges(e, 1))).norm();
    length[fill[edges(e, 0)]] = l;
    next[fill[edges(e, 0)]++] = edges(e, 1);
    length[fill[edges(e, 1)]] = l;
    next[fill[edges(e, 1)]++] = edges(e, 0);
  }
  std::vector<double> dist(n, std::numeric_limits<double>::infinity());
  Eigen::VectorXi label = Eigen::VectorXi::Zero(n);
  using Item = std::pair<double, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> queue;
  for (const auto& [v, l] : sources) {
    dist[v] = 0;
    label[v] = l;
    queue.push({0.0, v});
  }
  while (!queue.empty()) {
    const auto [d, v] = queue.top();
    queue.pop();
    if (d > dist[v]) continue;
    for (int j = first[v]; j < first[v + 1]; ++j) {
      const int w = next[j];
      const double dw = d + length[j];
      if (dw < dist[w] && dw <= reach_of[label[v]]) {
        dist[w] = dw;
        label[w] = label[v];
        queue.push({dw, w});
      }
    }
  }
  return label;
}

}  // namespace tsplinemm::transfer
