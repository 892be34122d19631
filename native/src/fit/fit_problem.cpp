#include "tsplinemm/fit/fit_problem.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <future>
#include <vector>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/ibug.h"
#include "tsplinemm/core/median.h"
#include "tsplinemm/core/thread_priority.h"
#include "tsplinemm/fit/packed_lower.h"
#include "tsplinemm/fit/refine_details.h"
#include "tsplinemm/fit/separate_identity.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/model/facekit.h"
#include "tsplinemm/registration/mirror_targets.h"

namespace tsplinemm::fit {
namespace {

using Triplets = std::vector<Eigen::Triplet<double>>;

// Closed loops of iBUG-68 landmarks that form the contours of Fig. 3.
const std::vector<std::vector<int>>& contour_loops() {
  static const std::vector<std::vector<int>> loops{
      {36, 37, 38, 39, 40, 41},                          // right eye
      {42, 43, 44, 45, 46, 47},                          // left eye
      {48, 49, 50, 51, 52, 53, 54, 55, 56, 57, 58, 59},  // outer lips
      {60, 61, 62, 63, 64, 65, 66, 67}};                 // inner lips
  return loops;
}

// The rows of several operators over the same columns, one under the other.
spline::SparseMatrixR stack_rows(const std::vector<spline::SparseMatrixR>& parts) {
  Triplets t;
  int row0 = 0;
  for (const auto& m : parts) {
    for (int r = 0; r < m.outerSize(); ++r)
      for (spline::SparseMatrixR::InnerIterator it(m, r); it; ++it)
        t.emplace_back(row0 + r, it.col(), it.value());
    row0 += static_cast<int>(m.rows());
  }
  spline::SparseMatrixR out(row0, parts.front().cols());
  out.setFromTriplets(t.begin(), t.end());
  return out;
}

Eigen::VectorXd expression_activity(const model::Model& model) {
  const int n = model.control_points();
  Eigen::VectorXd rms = Eigen::VectorXd::Zero(n);
  if (model.expression_modes() == 0) return rms;
  for (int i = 0; i < n; ++i)
    rms(i) = std::sqrt(model.expression_basis.middleRows<3>(3 * i).squaredNorm() /
                       model.expression_modes());
  std::vector<double> sorted(rms.data(), rms.data() + n);
  const double high = nth_value(sorted, (9 * n) / 10);
  return high > 0 ? Eigen::VectorXd((rms / high).cwiseMin(1.0)) : rms;
}

// A 64-bit fingerprint of arrays' bytes (FNV-1a over 8-byte words, with a final mix).
struct Fingerprint {
  uint64_t h = 1469598103934665603ull;
  template <class Derived>
  void add(const Eigen::DenseBase<Derived>& a) {
    const auto& m = a.derived().eval();
    add_bytes(reinterpret_cast<const char*>(m.data()),
              sizeof(typename Derived::Scalar) * static_cast<size_t>(m.size()));
    add_word(static_cast<uint64_t>(m.rows()) * 1000003u + static_cast<uint64_t>(m.cols()));
  }
  void add_bytes(const char* data, size_t size) {
    size_t i = 0;
    for (; i + 8 <= size; i += 8) {
      uint64_t word;
      std::memcpy(&word, data + i, 8);
      add_word(word);
    }
    uint64_t tail = 0;
    std::memcpy(&tail, data + i, size - i);
    add_word(tail);
  }
  void add_word(uint64_t word) { h = (h ^ word) * 1099511628211ull; }
  uint64_t value() const { return h ^ (h >> 29); }
};

// Bump when the stored operators' computation (or anything they are computed from) changes:
// files with another version compute them again.
constexpr int kOperatorsVersion = 1;

// Stored Laplacian-edit factorisations: laplacian_factor_0, _1, ... (StoredLaplacianFactor).
const std::string kLaplacianFactorName = "laplacian_factor_";

// start_fit_problem's set-up thread (and the threads it starts): 5 lets the fit's own threads
// take three turns in four on a core they share with it, and still keeps it going when other
// processes keep the cores busy.
constexpr int kSetUpNice = 5;

}  // namespace

std::string operators_key(const model::Model& model, const FitProblemOptions& options) {
  Fingerprint f;
  const auto& t = model.tmesh;
  Eigen::MatrixXd cells(t.cells.size(), 4);
  for (size_t i = 0; i < t.cells.size(); ++i)
    cells.row(i) << t.cells[i].s0, t.cells[i].t0, t.cells[i].s1, t.cells[i].t1;
  f.add(cells);
  f.add(Eigen::Vector4d(t.domain.s0, t.domain.t0, t.domain.s1, t.domain.t1));
  f.add(t.knots);
  f.add(t.knot_s);
  f.add(t.knot_t);
  f.add(t.copy_of);
  f.add(model.identity_basis);
  f.add(model.expression_basis);
  f.add(model.shape_unit);
  f.add(model.template_params);
  char hex[17];
  std::snprintf(hex, sizeof(hex), "%016llx", static_cast<unsigned long long>(f.value()));
  char number[64];
  std::snprintf(number, sizeof(number), "grid %d zeta %.17g", options.smoothness_grid,
                options.zeta);
  return "fit operators " + std::to_string(kOperatorsVersion) + "; " + number + "; model " + hex;
}

void store_operators(model::Model& model, const FitProblem& problem,
                     const FitProblemOptions& options) {
  model::StoredOperators o;
  o.key = operators_key(model, options);
  // The first round's Laplacian edit's factorisation for the landmark sets fits are most often
  // given: the five with the inner (the MeshMonk scan's) or the outer eye corners.
  int stored_factors = 0;
  for (const std::array<int, 5> five :
       {std::array<int, 5>{ibug::kRightEyeInner, ibug::kLeftEyeInner, ibug::kNoseTip,
                           ibug::kMouthRight, ibug::kMouthLeft},
        std::array<int, 5>{ibug::kRightEyeOuter, ibug::kLeftEyeOuter, ibug::kNoseTip,
                           ibug::kMouthRight, ibug::kMouthLeft}}) {
    std::vector<int> handles;
    for (int landmark : five)
      if (problem.landmark_samples.size() > landmark && problem.landmark_samples(landmark) >= 0)
        handles.push_back(problem.landmark_samples(landmark));
    if (handles.size() != five.size() || !problem.laplacian_editor) continue;
    std::sort(handles.begin(), handles.end());
    const Eigen::VectorXi h = Eigen::Map<const Eigen::VectorXi>(handles.data(), 5);
    registration::LaplacianEditor editor(problem.laplacian_editor->faces(),
                                         problem.laplacian_editor->vertex_count(),
                                         problem.laplacian_editor->options());
    editor.prepare(problem.basis * model.mean, h);
    const Eigen::VectorXd factor = editor.prepared_factor();
    if (factor.size() == 0) continue;
    Eigen::VectorXd stored(1 + h.size() + factor.size());
    stored << static_cast<double>(h.size()), h.cast<double>(), factor;
    o.arrays[kLaplacianFactorName + std::to_string(stored_factors++)] = stored;
  }
  o.arrays["smoothness_gram"] = problem.smoothness_gram.values();
  o.arrays["data_gram"] = problem.data_gram.values();
  // The identity separation's factor for the default options (the one every fit uses unless
  // told otherwise), with the options it is for.
  const SubspaceOptions separation = separation_subspace(SubspaceOptions(), SeparationOptions());
  const StoredFactor f =
      IdentitySeparator(problem, SubspaceOptions(), SeparationOptions()).stored_factor();
  o.arrays["separator_factor"] = packed_lower(*f.factor);
  o.arrays["separator_held_inverse"] = packed_lower(f.held_inverse);
  Eigen::VectorXd stamp(separator_stamp(separation).size() + 1);
  stamp << separator_stamp(separation), f.mean_diagonal;
  o.arrays["separator_stamp"] = stamp;
  model.operators = std::move(o);
}

namespace {

void check_problem_inputs(const model::Model& model, const FitProblemOptions& options) {
  if (options.smoothness_grid < 4) throw Error("smoothness_grid must be at least 4");
  if (model.identity_modes() < 1)
    throw Error("the model has no identity modes: rebuild it with --identity-modes 1 or more");
}

// What the scan's preparation, alignment and correspondences read: the basis at the samples,
// their triangles, landmarks and mirror pairs, and the Laplacian editor.
void make_sample_operators(FitProblem& p, const model::Model& model, const spline::Basis& basis) {
  p.model = &model;
  p.basis = basis.matrix(model.template_params);
  p.sample_faces = io::triangulate_polygons(model.template_faces);
  p.landmark_samples = model.landmark_vertices;
  p.sample_in_face = Eigen::VectorXd::Ones(p.basis.rows());
  if (model.template_vertex_ids.size() == p.basis.rows())
    for (int j = 0; j < p.basis.rows(); ++j)
      if (model.template_vertex_ids(j) >= model::kNarrowFaceVertices) p.sample_in_face(j) = 0;
  {
    // Mirror pairs of the mean face, within 0.5 % of its size of an exact reflection.
    const Eigen::MatrixX3d mean_surface = p.basis * model.mean;
    const double size =
        (mean_surface.colwise().maxCoeff() - mean_surface.colwise().minCoeff()).norm();
    p.sample_mirror =
        registration::sample_mirrors(mean_surface, mean_surface.col(0).mean(), 0.005 * size);
  }
  p.laplacian_editor = std::make_shared<registration::LaplacianEditor>(
      p.sample_faces, static_cast<int>(p.basis.rows()));
  // The editor's stored factorisations (read by the Laplacian edit's own thread, perhaps after
  // the CLI has released the model's stored operators: the file's mapping, or a copy, stays
  // with them). No key needed: the editor reuses one only for a normal matrix equal to its own.
  if (model.operators)
    for (int k = 0;; ++k) {
      const std::string name = kLaplacianFactorName + std::to_string(k);
      const auto stored = model.operators->find(name);
      if (!stored || stored->cols() != 1 || stored->size() < 1) break;
      // (An array of another shape is skipped: the casts below read only in-range integers.)
      const double first = (*stored)(0);
      if (!(first >= 1) || first + 1 >= static_cast<double>(stored->size())) break;
      const Eigen::Index count = static_cast<Eigen::Index>(first);
      const auto handles = stored->col(0).segment(1, count).array();
      if (!(handles >= 0).all() || !(handles < static_cast<double>(p.basis.rows())).all()) break;
      FitProblem::StoredLaplacianFactor f;
      f.handles = handles.cast<int>();
      const bool viewed = model.operators->views.count(name) > 0;
      std::shared_ptr<const Eigen::VectorXd> copy;
      if (!viewed) copy = std::make_shared<const Eigen::VectorXd>(stored->col(0));
      f.data = (viewed ? stored->data() : copy->data()) + count + 1;
      f.size = stored->size() - count - 1;
      f.keep = viewed ? model.operators->file : std::shared_ptr<const void>(copy);
      p.stored_laplacian_factors.push_back(std::move(f));
    }
}

// The rest: E_s, E_c, Algorithm 1's per-unit modes and Gram matrices, Algorithm 2's pattern.
// Writes no member make_sample_operators makes.
// `details_later`: return before Algorithm 2's operators are made (a problem that stays where
// it is: their thread reads its members); else they are made before it returns.
void make_solver_operators(FitProblem& p, const model::Model& model, const spline::Basis& basis,
                           const FitProblemOptions& options, bool details_later) {
  // E_s (Eq. 5) on a uniform grid over the whole domain, so control points no sample reaches
  // (holes, the domain's corners) stay smooth too.
  const spline::Rect& d = model.tmesh.domain;
  const int g = options.smoothness_grid;
  Eigen::MatrixX2d grid(g * g, 2);
  for (int j = 0; j < g; ++j)
    for (int i = 0; i < g; ++i)
      grid.row(j * g + i) << d.s0 + d.width() * (i + 0.5) / g, d.t0 + d.height() * (j + 0.5) / g;
  const spline::SparseMatrixR lap = basis.matrix(grid, spline::BasisQuantity::laplacian);
  const double grid_weight = d.width() * d.height() / (g * g);
  // Plus, at every cell centre (weighted by the cell's size): ΔS, so the control stencil_points of
  // cells smaller than the grid spacing are held by E_s too where data are missing, and ζ Δ²S by
  // the 5-point Laplacian of ΔS at half the cell's size. A stencil sized to the cell keeps Q_s as
  // local as the basis (a grid-spaced stencil would couple control stencil_points several fine
  // cells apart and make every factorisation several times denser).
  const auto& cells = model.tmesh.cells;
  const int nc = static_cast<int>(cells.size());
  Eigen::MatrixX2d stencil_points(5 * nc, 2);
  Eigen::VectorXd size(nc);
  Triplets stencil;
  for (int c = 0; c < nc; ++c) {
    const Eigen::RowVector2d centre(0.5 * (cells[c].s0 + cells[c].s1),
                                    0.5 * (cells[c].t0 + cells[c].t1));
    const double hs = 0.5 * cells[c].width(), ht = 0.5 * cells[c].height();
    size(c) = std::sqrt(cells[c].width() * cells[c].height());
    stencil_points.row(5 * c) = centre;
    stencil_points.row(5 * c + 1) = centre + Eigen::RowVector2d(hs, 0);
    stencil_points.row(5 * c + 2) = centre - Eigen::RowVector2d(hs, 0);
    stencil_points.row(5 * c + 3) = centre + Eigen::RowVector2d(0, ht);
    stencil_points.row(5 * c + 4) = centre - Eigen::RowVector2d(0, ht);
    stencil.emplace_back(c, 5 * c, -2.0 / (hs * hs) - 2.0 / (ht * ht));
    for (int k = 1; k <= 2; ++k) stencil.emplace_back(c, 5 * c + k, 1.0 / (hs * hs));
    for (int k = 3; k <= 4; ++k) stencil.emplace_back(c, 5 * c + k, 1.0 / (ht * ht));
  }
  // Stencil stencil_points on the domain's edge stay inside it (one-sided there).
  for (int k = 0; k < stencil_points.rows(); ++k) {
    stencil_points(k, 0) = std::clamp(stencil_points(k, 0), d.s0, d.s1);
    stencil_points(k, 1) = std::clamp(stencil_points(k, 1), d.t0, d.t1);
  }
  const spline::SparseMatrixR point_lap =
      basis.matrix(stencil_points, spline::BasisQuantity::laplacian);
  spline::SparseMatrixR five_point(nc, 5 * nc);
  five_point.setFromTriplets(stencil.begin(), stencil.end());
  spline::SparseMatrixR centre_pick(nc, 5 * nc);
  Triplets pick;
  for (int c = 0; c < nc; ++c) pick.emplace_back(c, 5 * c, 1.0);
  centre_pick.setFromTriplets(pick.begin(), pick.end());
  const spline::SparseMatrixR cell_lap = size.asDiagonal() * (centre_pick * point_lap);
  const spline::SparseMatrixR cell_bilap =
      (std::sqrt(options.zeta) * size).asDiagonal() * (five_point * point_lap);
  p.smoothness_rows = stack_rows({std::sqrt(grid_weight) * lap, cell_lap, cell_bilap});
  p.smoothness = Eigen::SparseMatrix<double>(p.smoothness_rows.transpose()) * p.smoothness_rows;

  // E_c (Eq. 8): contour points sampled along each landmark loop, ΔC_j = 2 S(u_j) - S(u_j-1) -
  // S(u_j+1).
  std::vector<Eigen::Vector2d> points;
  Triplets d2;
  int rows = 0;
  for (const auto& loop : contour_loops()) {
    const int first = static_cast<int>(points.size());
    const int per = std::max(1, options.contour_samples_per_segment);
    for (size_t k = 0; k < loop.size(); ++k) {
      const Eigen::Vector2d a = model.landmark_params.row(loop[k]).transpose();
      const Eigen::Vector2d b = model.landmark_params.row(loop[(k + 1) % loop.size()]).transpose();
      for (int s = 0; s < per; ++s) points.push_back(a + (b - a) * (static_cast<double>(s) / per));
    }
    const int count = static_cast<int>(points.size()) - first;
    for (int k = 0; k < count; ++k) {
      d2.emplace_back(rows, first + k, 2.0);
      d2.emplace_back(rows, first + (k + count - 1) % count, -1.0);
      d2.emplace_back(rows, first + (k + 1) % count, -1.0);
      ++rows;
    }
  }
  Eigen::MatrixX2d contour_params(points.size(), 2);
  for (size_t k = 0; k < points.size(); ++k) contour_params.row(k) = points[k].transpose();
  Eigen::SparseMatrix<double> second(rows, static_cast<int>(points.size()));
  second.setFromTriplets(d2.begin(), d2.end());
  const Eigen::SparseMatrix<double> dc =
      second * Eigen::SparseMatrix<double>(basis.matrix(contour_params));
  p.contour = Eigen::SparseMatrix<double>(dc.transpose()) * dc;

  // The contours' openings: facing landmarks of the inner lips and of each eye's lids.
  {
    const std::vector<std::pair<int, int>> facing{{61, 67}, {62, 66}, {63, 65}, {37, 41},
                                                  {38, 40}, {43, 47}, {44, 46}};
    const spline::SparseMatrixR at = basis.matrix(model.landmark_params);
    Triplets t;
    for (size_t k = 0; k < facing.size(); ++k)
      for (auto [landmark, sign] : {std::pair{facing[k].first, 1.0}, {facing[k].second, -1.0}})
        for (spline::SparseMatrixR::InnerIterator it(at, landmark); it; ++it)
          t.emplace_back(static_cast<int>(k), static_cast<int>(it.col()), sign * it.value());
    Eigen::SparseMatrix<double> gaps(static_cast<int>(facing.size()), model.control_points());
    gaps.setFromTriplets(t.begin(), t.end());
    p.contour_gaps = Eigen::SparseMatrix<double>(gaps.transpose()) * gaps;
  }

  // Algorithm 2's operators read only the basis, E_s and E_c: they are made on a thread of their
  // own while the modes are set up (which writes none of those members), and while the fit runs
  // Algorithm 1 (which does not read them).
  p.detail_operators_ready =
      std::async(std::launch::async, [&p] {
        return std::make_shared<const DetailOperators>(make_detail_operators(p));
      }).share();

  p.unit_rows.assign(model::kShapeUnitCount, {});
  for (int i = 0; i < model.control_points(); ++i) p.unit_rows[model.shape_unit(i)].push_back(i);
  for (int u = 0; u < model::kShapeUnitCount; ++u)
    if (!p.unit_rows[u].empty()) {
      p.unit_groups.push_back(p.unit_rows[u]);
      p.group_unit.push_back(u);
    }

  p.expression_activity = expression_activity(model);
  p.modes = stacked_modes(model, true);
  p.data_modes = masked_mode_rows(p.basis, p.modes, p.unit_groups, options.keep_data_rows);
  const int unknowns = static_cast<int>(p.unit_groups.size()) * p.data_modes.modes;
  // Algorithm 1's Gram matrices: stored with the model (store_operators) or computed.
  if (model.operators && model.operators->key == operators_key(model, options)) {
    const model::StoredOperators& arrays = *model.operators;
    const auto stored = [&](const char* name) {
      const auto a = arrays.find(name);
      return a ? unpacked_lower(*a, unknowns) : Eigen::MatrixXd();
    };
    // The Gram matrices stay packed, as stored, and are read in place from a mapped file (kept
    // mapped by the problem after the CLI releases the model's stored operators).
    const auto stored_packed = [&](const char* name) -> PackedLower {
      const auto a = arrays.find(name);
      if (!a || a->cols() != 1 || a->rows() != packed_size(unknowns)) return {};
      if (arrays.views.count(name) && arrays.file) return {a->data(), a->rows(), arrays.file};
      return Eigen::VectorXd(a->col(0));
    };
    p.smoothness_gram = stored_packed("smoothness_gram");
    p.data_gram = stored_packed("data_gram");
    const auto stamp = arrays.find("separator_stamp");
    const Eigen::Index expressions =
        static_cast<Eigen::Index>(p.unit_groups.size()) * model.expression_modes();
    if (options.stored_separator && stamp && stamp->cols() == 1) {
      p.separator_factor = std::make_shared<const Eigen::MatrixXd>(stored("separator_factor"));
      const auto held = arrays.find("separator_held_inverse");
      if (held) p.separator_held_inverse = unpacked_lower(*held, expressions);
      p.separator_held_inverse.triangularView<Eigen::StrictlyUpper>() =
          p.separator_held_inverse.transpose();
      if (p.separator_factor->rows() == unknowns) p.separator_stamp = stamp->col(0);
    }
  }
  if (p.smoothness_gram.size() != packed_size(unknowns)) {
    Eigen::MatrixXd gram = Eigen::MatrixXd::Zero(unknowns, unknowns);
    add_masked_quadratic_gram(p.smoothness, p.modes, p.unit_groups, gram);
    p.smoothness_gram = packed_lower(gram);
  }
  if (p.data_gram.size() != packed_size(unknowns)) {
    Eigen::MatrixXd gram = Eigen::MatrixXd::Zero(unknowns, unknowns);
    add_masked_gram(p.data_modes, {p.basis, p.modes}, Eigen::VectorXd(), p.data_modes.modes, 1.0,
                    gram);
    p.data_gram = packed_lower(gram);
  }
  p.separator_slot = std::make_shared<SeparatorSlot>();
  if (!details_later) p.detail_operators_ready.wait();
}

}  // namespace

FitProblem make_fit_problem(const model::Model& model, const FitProblemOptions& options) {
  check_problem_inputs(model, options);
  FitProblem p;
  const spline::Basis basis(model.tmesh);
  make_sample_operators(p, model, basis);
  make_solver_operators(p, model, basis, options, false);
  return p;
}

std::unique_ptr<FitProblem> start_fit_problem(const model::Model& model,
                                              const FitProblemOptions& options,
                                              std::function<void()> done) {
  check_problem_inputs(model, options);
  auto p = std::make_unique<FitProblem>();
  auto basis = std::make_shared<const spline::Basis>(model.tmesh);
  make_sample_operators(*p, model, *basis);
  FitProblem* q = p.get();
  q->completion =
      std::async(std::launch::async, [q, &model, basis, options, done = std::move(done)] {
        // (As many OpenMP threads as make_fit_problem's: the same rounding.)
        // The set-up yields to the fit it runs beside: it is needed only at Algorithm 1.
        lower_thread_priority(kSetUpNice);
        make_solver_operators(*q, model, *basis, options, true);
        if (done) done();
      }).share();
  return p;
}

}  // namespace tsplinemm::fit
