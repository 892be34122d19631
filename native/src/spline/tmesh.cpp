#include "tsplinemm/spline/tmesh.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <string>
#include <utility>

#include "tsplinemm/core/error.h"

namespace tsplinemm::spline {
namespace {

struct QuadNode {
  Rect box;
  int depth = 0;
  int first_child = -1;
  std::vector<int> points;
};

bool is_leaf(const QuadNode& n) {
  return n.first_child < 0;
}

// Splits node `index` into four children, handing its points to the child that holds them
// (half-open cells, so every point lands in exactly one child).
void split(std::vector<QuadNode>& nodes, int index, const Eigen::MatrixX2d& points) {
  const Rect box = nodes[index].box;
  const double sm = 0.5 * (box.s0 + box.s1), tm = 0.5 * (box.t0 + box.t1);
  const int first = static_cast<int>(nodes.size());
  const int depth = nodes[index].depth + 1;
  const Rect boxes[4] = {{box.s0, box.t0, sm, tm},
                         {sm, box.t0, box.s1, tm},
                         {box.s0, tm, sm, box.t1},
                         {sm, tm, box.s1, box.t1}};
  std::vector<int> pts = std::move(nodes[index].points);
  nodes[index].points.clear();
  nodes[index].first_child = first;
  for (const Rect& b : boxes) {
    QuadNode child;
    child.box = b;
    child.depth = depth;
    nodes.push_back(std::move(child));
  }
  for (int p : pts) {
    const int q = (points(p, 0) >= sm ? 1 : 0) + (points(p, 1) >= tm ? 2 : 0);
    nodes[first + q].points.push_back(p);
  }
}

// Leaves whose box touches the segment [a, b] of the horizontal (horizontal = true, at t = c)
// or vertical (at s = c) line from the outside of `self`, overlapping it with positive length.
void neighbours_across(const std::vector<QuadNode>& nodes, int node, bool horizontal, double c,
                       double a, double b, std::vector<int>& out) {
  const Rect& r = nodes[node].box;
  const double lo = horizontal ? r.s0 : r.t0, hi = horizontal ? r.s1 : r.t1;
  const double n0 = horizontal ? r.t0 : r.s0, n1 = horizontal ? r.t1 : r.s1;
  if (hi <= a || lo >= b || c < n0 || c > n1) return;
  if (is_leaf(nodes[node])) {
    out.push_back(node);
    return;
  }
  for (int k = 0; k < 4; ++k)
    neighbours_across(nodes, nodes[node].first_child + k, horizontal, c, a, b, out);
}

// 2:1 balance: a leaf is split while an edge neighbour is more than one level finer.
void balance(std::vector<QuadNode>& nodes, const Eigen::MatrixX2d& points, int max_depth) {
  bool changed = true;
  std::vector<int> found;
  while (changed) {
    changed = false;
    const int count = static_cast<int>(nodes.size());
    for (int i = 0; i < count; ++i) {
      if (!is_leaf(nodes[i]) || nodes[i].depth >= max_depth) continue;
      const Rect r = nodes[i].box;
      found.clear();
      neighbours_across(nodes, 0, true, r.t0, r.s0, r.s1, found);
      neighbours_across(nodes, 0, true, r.t1, r.s0, r.s1, found);
      neighbours_across(nodes, 0, false, r.s0, r.t0, r.t1, found);
      neighbours_across(nodes, 0, false, r.s1, r.t0, r.t1, found);
      for (int f : found) {
        if (f != i && nodes[f].depth > nodes[i].depth + 1) {
          split(nodes, i, points);
          changed = true;
          break;
        }
      }
    }
  }
}

// Sorted distinct values of a list of doubles.
std::vector<double> sorted_unique(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  v.erase(std::unique(v.begin(), v.end()), v.end());
  return v;
}

// Positions of the edges perpendicular to a line that the line meets (crossing or touching at
// a T-junction): for a horizontal line t = c, the s of every vertical cell side spanning c.
std::vector<double> edges_met_by_line(const std::vector<Rect>& cells, bool horizontal, double c) {
  std::vector<double> pos;
  for (const Rect& r : cells) {
    const double n0 = horizontal ? r.t0 : r.s0, n1 = horizontal ? r.t1 : r.s1;
    if (c < n0 || c > n1) continue;
    pos.push_back(horizontal ? r.s0 : r.t0);
    pos.push_back(horizontal ? r.s1 : r.t1);
  }
  return sorted_unique(std::move(pos));
}

// Sederberg et al. 2003: the knot vector of a knot at x is found by casting rays along its
// line; the first two perpendicular edges met each way give the outer knots. A ray that leaves
// the domain repeats the boundary value (the boundary is a knot line of multiplicity four).
LocalKnots cast_rays(const std::vector<double>& edges, double x, double lo, double hi) {
  const auto it = std::lower_bound(edges.begin(), edges.end(), x);
  const long at = it - edges.begin();
  const long n = static_cast<long>(edges.size());
  auto pick = [&](long k, double fallback) { return (k >= 0 && k < n) ? edges[k] : fallback; };
  return {pick(at - 2, lo), pick(at - 1, lo), x, pick(at + 1, hi), pick(at + 2, hi)};
}

// Knots, knot vectors, boundary copies and cage edges of a tiling (shared by every builder).
TMesh finalize(const Rect& domain, std::vector<Rect> cells, std::vector<int> depth) {
  TMesh mesh;
  mesh.domain = domain;
  mesh.cells = std::move(cells);
  mesh.cell_depth = std::move(depth);

  // Knots: every cell corner, once (quad-tree coordinates are exact binary fractions).
  std::map<std::pair<double, double>, int> knot_index;
  std::vector<std::pair<double, double>> corners;
  for (const Rect& r : mesh.cells) {
    for (auto c : {std::make_pair(r.s0, r.t0), std::make_pair(r.s1, r.t0),
                   std::make_pair(r.s0, r.t1), std::make_pair(r.s1, r.t1)}) {
      if (knot_index.emplace(c, static_cast<int>(corners.size())).second) corners.push_back(c);
    }
  }
  const int n_mesh = static_cast<int>(corners.size());

  // Ray casting, one edge list per distinct line.
  std::map<double, std::vector<double>> vertical_edges_on_row, horizontal_edges_on_column;
  std::vector<LocalKnots> ks(n_mesh), kt(n_mesh);
  for (int i = 0; i < n_mesh; ++i) {
    const auto [s, t] = corners[i];
    auto row = vertical_edges_on_row.find(t);
    if (row == vertical_edges_on_row.end())
      row = vertical_edges_on_row.emplace(t, edges_met_by_line(mesh.cells, true, t)).first;
    auto col = horizontal_edges_on_column.find(s);
    if (col == horizontal_edges_on_column.end())
      col = horizontal_edges_on_column.emplace(s, edges_met_by_line(mesh.cells, false, s)).first;
    ks[i] = cast_rays(row->second, s, domain.s0, domain.s1);
    kt[i] = cast_rays(col->second, t, domain.t0, domain.t1);
  }

  // Boundary copies: one per boundary side a knot lies on, with four-fold boundary knots.
  std::vector<std::pair<double, double>> pos(corners);
  std::vector<int> copy_of(n_mesh, -1);
  // copies[i] = {s-copy, t-copy, st-copy} indices (or -1).
  std::vector<std::array<int, 3>> copies(n_mesh, {-1, -1, -1});
  auto clamp_outer = [](const LocalKnots& k, double lo, double hi, double x) -> LocalKnots {
    if (x == lo) return {lo, lo, lo, lo, k[3]};
    return {k[1], hi, hi, hi, hi};
  };
  auto add_copy = [&](int of, const LocalKnots& s, const LocalKnots& t) {
    pos.push_back(corners[of]);
    copy_of.push_back(of);
    ks.push_back(s);
    kt.push_back(t);
    return static_cast<int>(pos.size()) - 1;
  };
  for (int i = 0; i < n_mesh; ++i) {
    const auto [s, t] = corners[i];
    const bool on_s = (s == domain.s0 || s == domain.s1);
    const bool on_t = (t == domain.t0 || t == domain.t1);
    const LocalKnots s_out = on_s ? clamp_outer(ks[i], domain.s0, domain.s1, s) : ks[i];
    const LocalKnots t_out = on_t ? clamp_outer(kt[i], domain.t0, domain.t1, t) : kt[i];
    if (on_s) copies[i][0] = add_copy(i, s_out, kt[i]);
    if (on_t) copies[i][1] = add_copy(i, ks[i], t_out);
    if (on_s && on_t) copies[i][2] = add_copy(i, s_out, t_out);
  }

  const int n = static_cast<int>(pos.size());
  mesh.knots.resize(n, 2);
  mesh.knot_s.resize(n, 5);
  mesh.knot_t.resize(n, 5);
  mesh.copy_of.resize(n);
  for (int i = 0; i < n; ++i) {
    mesh.knots(i, 0) = pos[i].first;
    mesh.knots(i, 1) = pos[i].second;
    for (int k = 0; k < 5; ++k) {
      mesh.knot_s(i, k) = ks[i][k];
      mesh.knot_t(i, k) = kt[i][k];
    }
    mesh.copy_of(i) = copy_of[i];
  }

  // Cage edges: consecutive knots along every cell side, then the boundary copies' ring.
  std::map<double, std::vector<std::pair<double, int>>> on_row, on_column;
  for (int i = 0; i < n_mesh; ++i) {
    on_row[corners[i].second].push_back({corners[i].first, i});
    on_column[corners[i].first].push_back({corners[i].second, i});
  }
  for (auto* lines : {&on_row, &on_column})
    for (auto& [c, list] : *lines) std::sort(list.begin(), list.end());
  std::set<std::pair<int, int>> edge_set;
  auto add_edge = [&](int a, int b) {
    if (a >= 0 && b >= 0 && a != b) edge_set.insert({std::min(a, b), std::max(a, b)});
  };
  auto chain = [&](const std::vector<std::pair<double, int>>& list, double a, double b) {
    auto it = std::lower_bound(list.begin(), list.end(), std::make_pair(a, -1));
    int prev = -1;
    for (; it != list.end() && it->first <= b; ++it) {
      add_edge(prev, it->second);
      prev = it->second;
    }
  };
  for (const Rect& r : mesh.cells) {
    chain(on_row[r.t0], r.s0, r.s1);
    chain(on_row[r.t1], r.s0, r.s1);
    chain(on_column[r.s0], r.t0, r.t1);
    chain(on_column[r.s1], r.t0, r.t1);
  }
  const auto mesh_edges = edge_set;
  for (auto [a, b] : mesh_edges) {
    for (int k = 0; k < 3; ++k) add_edge(copies[a][k], copies[b][k]);
  }
  for (int i = 0; i < n_mesh; ++i) {
    add_edge(i, copies[i][0]);
    add_edge(i, copies[i][1]);
    add_edge(copies[i][0], copies[i][2]);
    add_edge(copies[i][1], copies[i][2]);
  }
  mesh.edges.resize(static_cast<int>(edge_set.size()), 2);
  int e = 0;
  for (auto [a, b] : edge_set) {
    mesh.edges(e, 0) = a;
    mesh.edges(e, 1) = b;
    ++e;
  }
  return mesh;
}

void check_rect(const Rect& r, const std::string& what) {
  if (!std::isfinite(r.s0) || !std::isfinite(r.s1) || !std::isfinite(r.t0) ||
      !std::isfinite(r.t1) || !(r.s1 > r.s0) || !(r.t1 > r.t0))
    throw Error(what + " must be a finite rectangle with positive width and height");
}

}  // namespace

LocalKnots TMesh::local_s(int i) const {
  return {knot_s(i, 0), knot_s(i, 1), knot_s(i, 2), knot_s(i, 3), knot_s(i, 4)};
}
LocalKnots TMesh::local_t(int i) const {
  return {knot_t(i, 0), knot_t(i, 1), knot_t(i, 2), knot_t(i, 3), knot_t(i, 4)};
}

// Paper Sec. 3.1.1: quad-tree division of the parameter plane until every region holds at most
// K points; the edges of all rectangles form the T-mesh and their corners are the knots.
TMesh build_tmesh(const Eigen::MatrixX2d& points, const TMeshOptions& options) {
  if (points.rows() == 0) throw Error("cannot build a T-mesh from 0 parameter points");
  if (!points.allFinite()) throw Error("parameter points contain NaN or infinite values");
  if (options.max_points_per_cell < 1)
    throw Error("max_points_per_cell must be at least 1 (got " +
                std::to_string(options.max_points_per_cell) + ")");
  if (options.max_depth < 1 || options.max_depth > 24)
    throw Error("max_depth must be between 1 and 24");
  if (!(options.margin >= 0) || !std::isfinite(options.margin))
    throw Error("margin must be a finite number >= 0");

  const Eigen::Vector2d lo = points.colwise().minCoeff(), hi = points.colwise().maxCoeff();
  double side = (hi - lo).maxCoeff();
  if (!(side > 0)) side = 1.0;  // a single point (or all equal): a unit cell around it
  side *= 1.0 + 2.0 * options.margin;
  const Eigen::Vector2d centre = 0.5 * (lo + hi);
  // Square domain, so quad-tree cells are squares in parameter space (LSCM is conformal).
  std::vector<QuadNode> nodes(1);
  nodes[0].box = {centre.x() - 0.5 * side, centre.y() - 0.5 * side, centre.x() + 0.5 * side,
                  centre.y() + 0.5 * side};
  nodes[0].points.resize(points.rows());
  for (int i = 0; i < points.rows(); ++i) nodes[0].points[i] = i;

  for (size_t i = 0; i < nodes.size(); ++i) {
    if (static_cast<int>(nodes[i].points.size()) > options.max_points_per_cell &&
        nodes[i].depth < options.max_depth)
      split(nodes, static_cast<int>(i), points);
  }
  if (options.balance) balance(nodes, points, options.max_depth);

  std::vector<Rect> cells;
  std::vector<int> depth;
  for (const QuadNode& n : nodes) {
    if (!is_leaf(n)) continue;
    cells.push_back(n.box);
    depth.push_back(n.depth);
  }
  return finalize(nodes[0].box, std::move(cells), std::move(depth));
}

TMesh tmesh_from_cells(const Rect& domain, const std::vector<Rect>& cells) {
  check_rect(domain, "the T-mesh domain");
  if (cells.empty()) throw Error("a T-mesh needs at least one cell");
  double area = 0;
  for (const Rect& r : cells) {
    check_rect(r, "every T-mesh cell");
    if (r.s0 < domain.s0 || r.s1 > domain.s1 || r.t0 < domain.t0 || r.t1 > domain.t1)
      throw Error("a T-mesh cell lies outside the domain");
    area += r.width() * r.height();
  }
  const double domain_area = domain.width() * domain.height();
  if (std::abs(area - domain_area) > 1e-9 * domain_area)
    throw Error("the cells do not tile the domain (their areas add up to " + std::to_string(area) +
                ", the domain's is " + std::to_string(domain_area) + ")");
  for (size_t a = 0; a < cells.size(); ++a) {
    for (size_t b = a + 1; b < cells.size(); ++b) {
      const Rect &p = cells[a], &q = cells[b];
      if (p.s0 < q.s1 && q.s0 < p.s1 && p.t0 < q.t1 && q.t0 < p.t1)
        throw Error("T-mesh cells " + std::to_string(a) + " and " + std::to_string(b) + " overlap");
    }
  }
  return finalize(domain, cells, {});
}

TMesh regular_tmesh(const Rect& domain, int cells_s, int cells_t) {
  check_rect(domain, "the T-mesh domain");
  if (cells_s < 1 || cells_t < 1) throw Error("a regular T-mesh needs at least 1 x 1 cells");
  std::vector<Rect> cells;
  auto at = [](double a, double b, int i, int n) { return i == n ? b : a + (b - a) * i / n; };
  for (int j = 0; j < cells_t; ++j)
    for (int i = 0; i < cells_s; ++i)
      cells.push_back({at(domain.s0, domain.s1, i, cells_s), at(domain.t0, domain.t1, j, cells_t),
                       at(domain.s0, domain.s1, i + 1, cells_s),
                       at(domain.t0, domain.t1, j + 1, cells_t)});
  return finalize(domain, std::move(cells), {});
}

}  // namespace tsplinemm::spline
