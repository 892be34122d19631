// Algorithm 1 and 2 solvers against brute-force dense solves of the same energies (Eqs. 7, 8)
// on a small synthetic model, and the exact point-to-mesh distance against brute force.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <random>
#ifdef __linux__
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>
#endif

#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/fit_subspace.h"
#include "tsplinemm/fit/masked_modes.h"
#include "tsplinemm/fit/packed_lower.h"
#include "tsplinemm/fit/refine_details.h"
#include "tsplinemm/fit/separate_identity.h"
#include "tsplinemm/geometry/mesh_distance.h"
#include "tsplinemm/model/facekit.h"
#include "tsplinemm/model/model_file.h"
#include "tsplinemm/registration/laplacian_edit.h"

namespace {

using namespace tsplinemm;
using Dense = Eigen::MatrixXd;

// A 6 x 6-cell regular T-mesh with random modes, three shape units (by s) and a 15 x 15 grid
// of template vertices.
model::Model small_model(int identity_modes, int expression_modes, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  auto random = [&](int rows, int cols) {
    Dense m(rows, cols);
    for (int i = 0; i < m.size(); ++i) m.data()[i] = normal(rng);
    return m;
  };
  model::Model m;
  m.tmesh = spline::regular_tmesh({0, 0, 1, 1}, 6, 6);
  const int n = m.control_points();
  m.mean.resize(n, 3);
  for (int i = 0; i < n; ++i)
    m.mean.row(i) << m.tmesh.knots(i, 0), m.tmesh.knots(i, 1),
        0.2 * std::sin(3 * m.tmesh.knots(i, 0)) * std::cos(2 * m.tmesh.knots(i, 1));
  m.identity_basis = 0.05 * random(3 * n, identity_modes);
  m.expression_basis = 0.05 * random(3 * n, expression_modes);
  // Expressions only move the half t > 0.5, so the activity map has both ends.
  for (int i = 0; i < n; ++i)
    if (m.tmesh.knots(i, 1) < 0.5) m.expression_basis.middleRows<3>(3 * i) *= 0.01;
  m.shape_unit.resize(n);
  for (int i = 0; i < n; ++i) {
    const double s = m.tmesh.knots(i, 0);
    m.shape_unit(i) = s < 0.33 ? model::kA : s < 0.66 ? model::kC : model::kF;
  }
  const int g = 15;
  m.template_params.resize(g * g, 2);
  for (int j = 0; j < g; ++j)
    for (int i = 0; i < g; ++i) m.template_params.row(j * g + i) << (i + 0.5) / g, (j + 0.5) / g;
  m.template_faces.resize((g - 1) * (g - 1), 4);
  for (int j = 0; j + 1 < g; ++j)
    for (int i = 0; i + 1 < g; ++i)
      m.template_faces.row(j * (g - 1) + i) << j * g + i, j * g + i + 1, (j + 1) * g + i + 1,
          (j + 1) * g + i;
  m.landmark_vertices = Eigen::VectorXi::Constant(68, -1);
  m.landmark_params.resize(68, 2);
  for (int k = 0; k < 68; ++k)
    m.landmark_params.row(k) << 0.5 + 0.3 * std::cos(k * 0.4), 0.5 + 0.3 * std::sin(k * 0.7);
  return m;
}

// Flattened (3n) vector of an n x 3 matrix, and the operator (A ⊗ I3) on such vectors.
Eigen::VectorXd flat(const Eigen::MatrixX3d& p) {
  Eigen::VectorXd v(3 * p.rows());
  for (int i = 0; i < p.rows(); ++i) v.segment<3>(3 * i) = p.row(i).transpose();
  return v;
}
Dense kron3(const Dense& a) {
  Dense out = Dense::Zero(3 * a.rows(), 3 * a.cols());
  for (int i = 0; i < a.rows(); ++i)
    for (int j = 0; j < a.cols(); ++j)
      for (int c = 0; c < 3; ++c) out(3 * i + c, 3 * j + c) = a(i, j);
  return out;
}

struct Data {
  Eigen::MatrixX3d targets;
  Eigen::VectorXd weights;
};

Data random_data(const fit::FitProblem& p, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  Data d;
  d.targets = Eigen::MatrixX3d(p.basis * p.model->mean);
  for (int i = 0; i < d.targets.size(); ++i) d.targets.data()[i] += 0.03 * normal(rng);
  d.weights.resize(p.basis.rows());
  for (int j = 0; j < d.weights.size(); ++j) d.weights(j) = uniform(rng) < 0.2 ? 0.0 : 1.0;
  return d;
}

// Brute-force Eq. (7): P = P̄ + M x with M the masked modes, unit by unit; μ and the prior's
// scale from `scale_weights` (the weights of the round a SubspaceFitter factorised).
struct DenseSubspace {
  Eigen::VectorXd control_points, identity_control_points;
};
// `held`: coefficients (positions in x) fixed at 0, the rest solved for (the reduced system).
DenseSubspace dense_subspace(const fit::FitProblem& p, const Data& d,
                             const Eigen::VectorXd& scale_weights,
                             const Eigen::MatrixX3d& reference, const fit::SubspaceOptions& o,
                             const std::vector<int>& held = {},
                             const Eigen::MatrixX3d* gap_reference = nullptr) {
  const model::Model& m = *p.model;
  const int n = m.control_points(), n_id = m.identity_modes();
  const int modes = n_id + (o.expressions ? m.expression_modes() : 0);
  const int ng = static_cast<int>(p.unit_groups.size());
  Dense y(3 * n, modes);
  y.leftCols(n_id) = m.identity_basis;
  if (o.expressions) y.rightCols(modes - n_id) = m.expression_basis;
  Dense masked = Dense::Zero(3 * n, ng * modes);
  for (int g = 0; g < ng; ++g)
    for (int i : p.unit_groups[g])
      masked.block(3 * i, g * modes, 3, modes) = y.middleRows<3>(3 * i);
  const Dense b = kron3(Dense(p.basis)), qs = kron3(Dense(p.smoothness));
  auto data_of = [&](const Eigen::VectorXd& w, Eigen::VectorXd& w3) {
    w3.resize(3 * w.size());
    for (int j = 0; j < w.size(); ++j) w3.segment<3>(3 * j).setConstant(w(j));
    return Dense(b.transpose() * w3.asDiagonal() * b);
  };
  Eigen::VectorXd w3, scale_w3;
  const Dense data = data_of(d.weights, w3);
  const Dense scale_data = data_of(scale_weights, scale_w3);
  const double mu = o.smoothness * scale_data.trace() / qs.trace();
  const double mean_diagonal =
      Dense(masked.transpose() * (scale_data + mu * qs) * masked).diagonal().mean();
  Dense a = masked.transpose() * (data + mu * qs) * masked;
  for (int g = 0; g < ng; ++g)
    for (int k = 0; k < modes; ++k)
      a(g * modes + k, g * modes + k) += (k < n_id ? o.prior : o.expression_prior) * mean_diagonal;
  // c Σ_g |β_g - β̄|² = c βᵀ ((I - 11ᵀ/ng) ⊗ I) β, and the same for α over the units not free.
  const std::vector<std::string>& names = model::shape_unit_names();
  std::vector<int> coupled;
  for (int g = 0; g < ng; ++g) {
    const std::string& unit = names[p.group_unit[g]];
    if (std::find(o.free_identity_units.begin(), o.free_identity_units.end(), unit) ==
        o.free_identity_units.end())
      coupled.push_back(g);
  }
  const double nc = static_cast<double>(coupled.size());
  for (int g = 0; g < ng; ++g)
    for (int h = 0; h < ng; ++h) {
      for (int k = n_id; k < modes; ++k)
        a(g * modes + k, h * modes + k) +=
            o.expression_coupling * mean_diagonal * ((g == h ? 1.0 : 0.0) - 1.0 / ng);
      const bool both = std::count(coupled.begin(), coupled.end(), g) &&
                        std::count(coupled.begin(), coupled.end(), h);
      if (both && nc > 1)
        for (int k = 0; k < n_id; ++k)
          a(g * modes + k, h * modes + k) +=
              o.identity_coupling * mean_diagonal * ((g == h ? 1.0 : 0.0) - 1.0 / nc);
    }
  Eigen::VectorXd rhs =
      masked.transpose() * (b.transpose() * w3.asDiagonal() * (flat(d.targets) - b * flat(m.mean)) +
                            mu * qs * (flat(reference) - flat(m.mean)));
  if (o.contour_gaps > 0) {
    // μ_g |G (P - P_g)|² (the identity separation's contour gaps).
    const Dense qg = kron3(Dense(p.contour_gaps));
    const double mu_g = o.contour_gaps * scale_data.trace() / qg.trace();
    a += mu_g * masked.transpose() * qg * masked;
    rhs += mu_g * masked.transpose() * qg * (flat(*gap_reference) - flat(m.mean));
  }
  std::vector<int> free;
  for (int k = 0; k < a.rows(); ++k)
    if (std::find(held.begin(), held.end(), k) == held.end()) free.push_back(k);
  const Dense reduced = a(free, free);
  const Eigen::VectorXd reduced_rhs = rhs(free);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(a.rows());
  const Eigen::VectorXd x_free = reduced.llt().solve(reduced_rhs);
  for (size_t k = 0; k < free.size(); ++k) x(free[k]) = x_free(k);
  // The identity part drops the expression columns.
  Eigen::VectorXd x_id = x;
  for (int g = 0; g < ng; ++g) x_id.segment(g * modes + n_id, modes - n_id).setZero();
  return {flat(m.mean) + masked * x, flat(m.mean) + masked * x_id};
}

// small_model(4, 3, 1) with mode names and template ids, as a model file stores them.
model::Model named_small_model() {
  model::Model m = small_model(4, 3, 1);
  m.identity_names = {"i0", "i1", "i2", "i3"};
  m.expression_names = {"e0", "e1", "e2"};
  m.template_vertex_ids =
      Eigen::VectorXi::LinSpaced(m.template_vertices(), 0, m.template_vertices() - 1);
  return m;
}

TEST(FitProblem, StoredOperatorsSurviveTheFileAndAreReadOnlyForTheirOwnModelAndOptions) {
  model::Model m = named_small_model();
  const fit::FitProblem computed = fit::make_fit_problem(m);
  fit::store_operators(m, computed);
  // Through the file, bit for bit; a set-up reads them (marked here: a read value comes out).
  model::Model back = model::parse_model(model::serialise_model(m));
  ASSERT_TRUE(back.operators.has_value());
  EXPECT_EQ(back.operators->key, fit::operators_key(m));
  const fit::FitProblem read = fit::make_fit_problem(back);
  EXPECT_EQ(read.smoothness_gram, computed.smoothness_gram);
  EXPECT_EQ(read.data_gram, computed.data_gram);
  auto& packed = back.operators->arrays.at("data_gram");
  packed(0, 0) += 1.0;
  EXPECT_EQ(fit::make_fit_problem(back).data_gram.values()(0),
            computed.data_gram.values()(0) + 1.0);
  // Another model's arrays, or other options, miss the key: the operators are computed.
  back.identity_basis(0, 0) += 1e-3;
  const fit::FitProblem changed = fit::make_fit_problem(back);
  back.operators.reset();
  EXPECT_EQ(changed.data_gram, fit::make_fit_problem(back).data_gram);
  EXPECT_NE(changed.data_gram, computed.data_gram);
  fit::FitProblemOptions other;
  other.zeta = 0.1;
  EXPECT_NE(fit::operators_key(m, other), fit::operators_key(m));
  model::Model stored = m;
  stored.operators->arrays.at("smoothness_gram")(0, 0) += 1.0;
  model::Model plain = m;
  plain.operators.reset();
  EXPECT_EQ(fit::make_fit_problem(stored, other).smoothness_gram,
            fit::make_fit_problem(plain, other).smoothness_gram);
}

TEST(FitProblem, StoredLaplacianFactorsAreTheFiveLandmarkSetsAndSpareTheEditsFactorisation) {
  model::Model m = named_small_model();
  // The landmarks of the two five-point sets on template vertices (the rest are not modelled).
  const std::vector<std::pair<int, int>> placed{{30, 112}, {36, 46},  {39, 51}, {42, 54},
                                                {45, 58},  {48, 155}, {54, 163}};
  for (auto [landmark, vertex] : placed) m.landmark_vertices(landmark) = vertex;
  fit::store_operators(m, fit::make_fit_problem(m));
  model::Model plain = m;
  plain.operators.reset();
  EXPECT_TRUE(fit::make_fit_problem(plain).stored_laplacian_factors.empty());
  // Arrays of another shape are skipped (a handle count or handles out of range, not numbers).
  for (const double bad : {std::nan(""), 1e9, -1.0}) {
    for (const int at : {0, 2}) {
      model::Model odd = m;
      odd.operators->arrays.at("laplacian_factor_0")(at) = bad;
      EXPECT_TRUE(fit::make_fit_problem(odd).stored_laplacian_factors.empty());
    }
  }
  // Through the file, read in place; still there once the model lets go of its operators.
  const std::string path = ::testing::TempDir() + "/stored_laplacian.tsmm";
  model::save_model(m, path);
  model::Model mapped = model::load_model(path, {false, true});
  ASSERT_FALSE(mapped.operators->views.empty());
  const std::unique_ptr<fit::FitProblem> problem =
      fit::start_fit_problem(mapped, {}, [&mapped] { mapped.operators.reset(); });
  problem->wait_complete();
  ASSERT_FALSE(mapped.operators.has_value());
  ASSERT_EQ(problem->stored_laplacian_factors.size(), 2u);
  const Eigen::VectorXi inner = (Eigen::VectorXi(5) << 51, 54, 112, 155, 163).finished();
  const Eigen::VectorXi outer = (Eigen::VectorXi(5) << 46, 58, 112, 155, 163).finished();
  EXPECT_EQ(problem->stored_laplacian_factors[0].handles, inner);
  EXPECT_EQ(problem->stored_laplacian_factors[1].handles, outer);
  // Algorithm 1's Gram matrices are read in place too, the values computed ones have.
  const fit::FitProblem computed = fit::make_fit_problem(plain);
  EXPECT_TRUE(problem->smoothness_gram.in_place());
  EXPECT_TRUE(problem->data_gram.in_place());
  EXPECT_FALSE(computed.data_gram.in_place());
  EXPECT_EQ(problem->smoothness_gram, computed.smoothness_gram);
  EXPECT_EQ(problem->data_gram, computed.data_gram);
  // An editor that adopts one edits the mean face with those handles without factorising, as
  // one that factorises does, bit for bit.
  const Eigen::MatrixX3d surface = problem->basis * m.mean;
  const Eigen::VectorXi handles = (Eigen::VectorXi(5) << 58, 112, 46, 163, 155).finished();
  const Eigen::MatrixX3d targets = surface(handles, Eigen::all).array() + 0.01;
  const auto& f = problem->stored_laplacian_factors[1];
  registration::LaplacianEditor adopter(problem->sample_faces, static_cast<int>(surface.rows()));
  ASSERT_TRUE(adopter.adopt_prepared_factor(Eigen::Map<const Eigen::VectorXd>(f.data, f.size)));
  registration::LaplacianEditReport report;
  const Eigen::MatrixX3d edited = adopter.edit(surface, handles, targets, &report);
  EXPECT_TRUE(report.reused_factorisation);
  registration::LaplacianEditor fresh(problem->sample_faces, static_cast<int>(surface.rows()));
  EXPECT_EQ(edited, fresh.edit(surface, handles, targets));
}

// The sparse matrices' patterns and values, as one dense comparison.
template <class Sparse>
Eigen::MatrixXd dense(const Sparse& m) {
  return Eigen::MatrixXd(m);
}

TEST(FitProblem, StartedSetUpMakesTheSameOperatorsAndRunsItsCallbackAfter) {
  model::Model m = named_small_model();
  fit::store_operators(m, fit::make_fit_problem(m));
  const fit::FitProblem whole = fit::make_fit_problem(m);
  std::atomic<bool> done{false};
  std::atomic<int> set_up_nice{-100};
  const std::unique_ptr<fit::FitProblem> started = fit::start_fit_problem(m, {}, [&] {
    m.operators.reset();  // what the CLI does: nothing else reads them meanwhile
#ifdef __linux__
    set_up_nice = getpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)));
#endif
    done = true;
  });
  // The sample operators are there at once.
  EXPECT_EQ(dense(started->basis), dense(whole.basis));
  EXPECT_EQ(started->sample_faces, whole.sample_faces);
  EXPECT_EQ(started->sample_mirror, whole.sample_mirror);
  ASSERT_NE(started->laplacian_editor, nullptr);
  started->wait_complete();
  EXPECT_TRUE(done);
#ifdef __linux__
  // The set-up yields to the fit beside it: its thread's nice value 5 (never raised from the
  // caller's), the caller's left as it was.
  const int caller_nice = getpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)));
  EXPECT_EQ(set_up_nice.load(), std::max(caller_nice, 5));
#endif
  EXPECT_FALSE(m.operators.has_value());
  EXPECT_EQ(dense(started->smoothness), dense(whole.smoothness));
  EXPECT_EQ(dense(started->contour), dense(whole.contour));
  EXPECT_EQ(started->modes, whole.modes);
  ASSERT_EQ(started->data_modes.values.size(), whole.data_modes.values.size());
  for (size_t g = 0; g < whole.data_modes.values.size(); ++g)
    EXPECT_EQ(started->data_modes.values[g], whole.data_modes.values[g]);
  EXPECT_EQ(started->smoothness_gram, whole.smoothness_gram);  // read from the stored block
  EXPECT_EQ(started->data_gram, whole.data_gram);
  EXPECT_EQ(*started->separator_factor, *whole.separator_factor);
  ASSERT_NE(started->detail_operators(), nullptr);
  EXPECT_EQ(started->detail_operators()->smoothness_values,
            whole.detail_operators()->smoothness_values);
  EXPECT_EQ(started->detail_operators()->pair_at, whole.detail_operators()->pair_at);
  // A problem dropped while its set-up runs waits for it, Algorithm 2's operators included (no
  // thread left writing freed memory), also once wait_complete has returned.
  const model::Model other = named_small_model();
  fit::start_fit_problem(other).reset();
  {
    const std::unique_ptr<fit::FitProblem> waited = fit::start_fit_problem(other);
    waited->wait_complete();
  }
  // The set-up's errors come at once for bad inputs.
  fit::FitProblemOptions bad;
  bad.smoothness_grid = 2;
  EXPECT_THROW(fit::start_fit_problem(m, bad), std::exception);
}

TEST(MaskedModes, RowsComputedWhereNeededEqualTheStoredOnes) {
  const model::Model m = named_small_model();
  fit::FitProblemOptions lean;
  lean.keep_data_rows = false;
  const fit::FitProblem kept = fit::make_fit_problem(m), computed = fit::make_fit_problem(m, lean);
  EXPECT_TRUE(computed.data_modes.values.empty());
  ASSERT_FALSE(kept.data_modes.values.empty());
  EXPECT_EQ(computed.data_gram, kept.data_gram);  // every row, weight 1
  // Weighted (some rows 0), on fewer modes: the same Gram matrix and rows, bit for bit.
  const int ng = static_cast<int>(kept.unit_groups.size()), used = kept.data_modes.modes - 1;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  Eigen::VectorXd w(kept.basis.rows());
  for (Eigen::Index j = 0; j < w.size(); ++j) w(j) = unit(rng) < 0.3 ? 0.0 : unit(rng);
  Dense a = Dense::Zero(ng * used, ng * used), b = a;
  fit::add_masked_gram(kept.data_modes, {kept.basis, kept.modes}, w, used, 0.5, a);
  fit::add_masked_gram(computed.data_modes, {computed.basis, computed.modes}, w, used, 0.5, b);
  EXPECT_EQ(a, b);
  EXPECT_GT(a.norm(), 0.0);
  const std::vector<int> at = {0, 2, 3};
  Dense ra, rb;
  fit::masked_rows(kept.data_modes, {kept.basis, kept.modes}, 1, at, w, used, ra);
  fit::masked_rows(computed.data_modes, {computed.basis, computed.modes}, 1, at, w, used, rb);
  EXPECT_EQ(ra.topRows(9), rb.topRows(9));
}

TEST(FitProblem, StoredSeparatorFactorSeparatesAsAComputedOneAndOnlyForItsOptions) {
  model::Model m = named_small_model();
  const fit::FitProblem computed = fit::make_fit_problem(m);
  fit::store_operators(m, computed);
  const model::Model back = model::parse_model(model::serialise_model(m));
  const fit::FitProblem read = fit::make_fit_problem(back);
  ASSERT_TRUE(read.separator_factor);
  ASSERT_EQ(fit::packed_size(read.separator_factor->rows()), read.smoothness_gram.size());
  ASSERT_EQ(read.separator_stamp.size(), 6);
  // A face with expressions on: some held at 0 (negative or weak), some kept.
  Eigen::VectorXd beta(3);
  beta << 0.8, -0.3, 0.05;
  const Eigen::MatrixX3d face = m.control_points_for(0.5 * Eigen::VectorXd::Ones(4), beta) +
                                1e-3 * Eigen::MatrixX3d::Random(m.control_points(), 3);
  const fit::SubspaceOptions subspace;
  const fit::SeparationOptions options;
  fit::IdentitySeparator stored(read, subspace, options);
  EXPECT_TRUE(stored.factorised());  // adopted, not factorised
  fit::IdentitySeparator fresh(computed, subspace, options);
  EXPECT_FALSE(fresh.factorised());
  const fit::IdentitySeparation a = stored.separate(face), b = fresh.separate(face);
  EXPECT_LT((a.expression - b.expression).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((a.identity_control_points - b.identity_control_points).cwiseAbs().maxCoeff(), 1e-9);
  // Both sides of the constraint: some weights held at 0, some kept.
  EXPECT_EQ(a.expression.minCoeff(), 0.0);
  EXPECT_GT(a.expression.maxCoeff(), 0.0);
  // Other separation options do not read it.
  fit::SeparationOptions other = options;
  other.prior = 0.2;
  EXPECT_FALSE(fit::IdentitySeparator(read, subspace, other).factorised());
}

TEST(FitSubspace, PerUnitSolutionEqualsDenseSolveOfEquation7) {
  const model::Model m = small_model(4, 3, 1);
  const fit::FitProblem p = fit::make_fit_problem(m);
  ASSERT_EQ(p.unit_groups.size(), 3u);
  Data d = random_data(p, 2);
  const Eigen::MatrixX3d reference = m.mean + 0.01 * Eigen::MatrixX3d::Ones(m.control_points(), 3);
  // 20 % missing (data Gram = all samples' minus the missing ones'), none missing, 60 % missing
  // (built from the weighted rows).
  const Eigen::VectorXd some_missing = d.weights;
  const Eigen::VectorXd none_missing = Eigen::VectorXd::Ones(some_missing.size());
  const Eigen::VectorXd mostly_missing = [&] {
    Eigen::VectorXd w = some_missing;
    for (int j = 1; j < w.size(); j += 2) w(j) = 0;
    return w;
  }();
  for (const Eigen::VectorXd* w : {&some_missing, &none_missing, &mostly_missing}) {
    d.weights = *w;
    for (bool expressions : {true, false}) {
      fit::SubspaceOptions o;
      o.expressions = expressions;
      o.prior = 1e-3;
      o.expression_prior = 3e-2;
      o.identity_coupling = 0.5;
      // One of the model's units left free of the identity coupling on the second pass.
      if (!expressions) o.free_identity_units = {model::shape_unit_names()[p.group_unit[1]]};
      const fit::SubspaceSolution sol = fit::fit_subspace(p, d.targets, d.weights, reference, o);
      const DenseSubspace expected = dense_subspace(p, d, d.weights, reference, o);
      const double scale = expected.control_points.norm();
      EXPECT_LT((flat(sol.control_points) - expected.control_points).norm(), 1e-9 * scale)
          << expressions;
      EXPECT_LT((flat(sol.identity_control_points) - expected.identity_control_points).norm(),
                1e-9 * scale);
      EXPECT_EQ(sol.iterations, 0);
    }
  }
}

// Later rounds: a few changed weights are solved by conjugate gradients on the first round's
// factor (μ and prior kept from it); many changed weights refactorise. Identity-only fits use
// the leading columns of the per-model mode rows (the changed rows gathered from those).
TEST(FitSubspace, LaterRoundsMatchDenseSolveWithTheFactorisedRoundsScale) {
  const model::Model m = small_model(4, 3, 7);
  const fit::FitProblem p = fit::make_fit_problem(m);
  const Eigen::MatrixX3d reference = m.mean;
  for (bool expressions : {true, false}) {
    fit::SubspaceOptions o;
    o.tolerance = 1e-12;
    o.max_iterations = 200;
    o.expressions = expressions;
    fit::SubspaceFitter fitter(p, o);
    const Data first = random_data(p, 8);
    fitter.solve(first.targets, first.weights, reference);

    Data second = random_data(p, 9);  // new targets
    second.weights = first.weights;
    for (int j = 0; j < second.weights.size(); j += 19) second.weights(j) = 1 - second.weights(j);
    const fit::SubspaceSolution sol = fitter.solve(second.targets, second.weights, reference);
    EXPECT_GT(sol.iterations, 0) << expressions;
    const DenseSubspace expected = dense_subspace(p, second, first.weights, reference, o);
    const double scale = expected.control_points.norm();
    EXPECT_LT((flat(sol.control_points) - expected.control_points).norm(), 1e-8 * scale)
        << expressions;
    EXPECT_LT((flat(sol.identity_control_points) - expected.identity_control_points).norm(),
              1e-8 * scale)
        << expressions;

    Data third = random_data(p, 10);  // ~35 % of the weights differ from the first round's
    const fit::SubspaceSolution fresh = fitter.solve(third.targets, third.weights, reference);
    EXPECT_EQ(fresh.iterations, 0) << expressions;
    const DenseSubspace refactorised = dense_subspace(p, third, third.weights, reference, o);
    EXPECT_LT((flat(fresh.control_points) - refactorised.control_points).norm(),
              1e-9 * refactorised.control_points.norm())
        << expressions;
  }
}

TEST(FitSubspace, GlobalGroupDiffersFromPerUnit) {
  const model::Model m = small_model(4, 3, 3);
  const fit::FitProblem p = fit::make_fit_problem(m);
  const Data d = random_data(p, 4);
  fit::SubspaceOptions per_unit, global;
  global.per_unit = false;
  const auto a = fit::fit_subspace(p, d.targets, d.weights, m.mean, per_unit);
  const auto b = fit::fit_subspace(p, d.targets, d.weights, m.mean, global);
  EXPECT_EQ(a.identity.cols(), model::kShapeUnitCount);
  EXPECT_EQ(b.identity.cols(), 1);
  // Nine times the freedom fits the noise at least as well.
  EXPECT_LE(a.data_energy, b.data_energy * (1 + 1e-12));
  EXPECT_GT((a.control_points - b.control_points).norm(), 1e-6);
}

TEST(FitProblem, ExpressionActivityIsRelativeAndZeroWithoutExpressions) {
  const model::Model m = small_model(3, 2, 5);
  const fit::FitProblem p = fit::make_fit_problem(m);
  ASSERT_EQ(p.expression_activity.size(), m.control_points());
  EXPECT_GE(p.expression_activity.minCoeff(), 0.0);
  EXPECT_DOUBLE_EQ(p.expression_activity.maxCoeff(), 1.0);
  for (int i = 0; i < m.control_points(); ++i)
    if (m.tmesh.knots(i, 1) < 0.5) EXPECT_LT(p.expression_activity(i), 0.1);
  const model::Model none = small_model(3, 0, 5);
  EXPECT_EQ(fit::make_fit_problem(none).expression_activity.cwiseAbs().maxCoeff(), 0.0);
}

// Eq. (8) as one dense 2n x 2n system in (ξ_id, ξ_ex), per coordinate.
fit::DetailSolution dense_details(const fit::FitProblem& p, const Data& d,
                                  const Eigen::MatrixX3d& full, const Eigen::MatrixX3d& identity,
                                  const Eigen::MatrixX3d& ref_full, const Eigen::MatrixX3d& ref_id,
                                  const fit::DetailOptions& o) {
  const int n = p.model->control_points();
  const Dense b = p.basis, qs = p.smoothness, qc = p.contour;
  const Dense f = b.transpose() * d.weights.asDiagonal() * b;
  const double unit = f.trace() / n;
  const double mu2 = o.smoothness * f.trace() / qs.trace(),
               mu3 = o.identity_smoothness * f.trace() / qs.trace();
  const double mu4 = o.contour * f.trace() / qc.trace();
  // The ridges: ρ + r (1 - seen)^power, with seen a control point's share of basis mass on
  // valid correspondences and the power the face's and the outer one mixed by its share of
  // basis mass on the face; on ξ_ex that plus x (1 - activity) + y activity.
  const Eigen::VectorXd act = p.expression_activity;
  const Dense squares = b.cwiseAbs2();
  const Eigen::VectorXd mass = squares.colwise().sum().transpose().cwiseMax(1e-300);
  const Eigen::VectorXd seen = (squares.transpose() * d.weights).cwiseQuotient(mass);
  const Eigen::VectorXd face = (squares.transpose() * p.sample_in_face).cwiseQuotient(mass);
  Eigen::VectorXd ra(n);
  for (int i = 0; i < n; ++i) {
    const double power = face(i) * o.unobserved_power + (1 - face(i)) * o.outer_unobserved_power;
    ra(i) = unit *
            (o.ridge + o.unobserved_ridge * std::pow(std::clamp(1.0 - seen(i), 0.0, 1.0), power));
  }
  const Eigen::VectorXd re =
      ra + unit * (o.expression_ridge * (1 - act.array()) + o.active_expression_ridge * act.array())
                      .matrix();
  const Eigen::MatrixX3d r_data = b.transpose() * d.weights.asDiagonal() * (d.targets - b * full);
  const Eigen::MatrixX3d r_full = r_data + mu2 * qs * (ref_full - full);
  const Eigen::MatrixX3d r_id = mu3 * qs * (ref_id - identity);
  fit::DetailSolution out;
  if (!o.expressions) {
    const Dense k = f + (mu2 + mu3) * qs + mu4 * qc + Dense(ra.asDiagonal());
    out.identity_detail = k.llt().solve(Dense(r_full + r_id));
    out.expression_detail = Eigen::MatrixX3d::Zero(n, 3);
    return out;
  }
  Dense k(2 * n, 2 * n);
  const Dense g = f + mu2 * qs;
  k.topLeftCorner(n, n) = g + mu3 * qs + mu4 * qc + Dense(ra.asDiagonal());
  k.topRightCorner(n, n) = g;
  k.bottomLeftCorner(n, n) = g;
  k.bottomRightCorner(n, n) = g + Dense(re.asDiagonal());
  Dense rhs(2 * n, 3);
  rhs.topRows(n) = r_full + r_id;
  rhs.bottomRows(n) = r_full;
  const Dense x = k.llt().solve(rhs);
  out.identity_detail = x.topRows(n);
  out.expression_detail = x.bottomRows(n);
  if (o.contour_reference_mean) {
    // The same fitted detail, split by E_c toward the mean face's contours: ξ_ex minimises the
    // identity part's terms and the ridges for the fixed sum ξ_id + ξ_ex.
    const Dense c = mu3 * qs + mu4 * qc + Dense(ra.asDiagonal());
    const Eigen::MatrixX3d sum = out.identity_detail + out.expression_detail;
    const Eigen::MatrixX3d r_mean = r_id + mu4 * qc * (p.model->mean - identity);
    out.expression_detail = (c + Dense(re.asDiagonal())).llt().solve(Dense(c * sum - r_mean));
    out.identity_detail = sum - out.expression_detail;
  }
  return out;
}

TEST(RefineDetails, SchurConjugateGradientsEqualDenseSolveOfEquation8) {
  // ICT's template ids, the upper half of the grid around the face (ears, neck, scalp).
  model::Model m = small_model(3, 2, 7);
  const int samples = m.template_vertices();
  m.template_vertex_ids = Eigen::VectorXi::LinSpaced(samples, 0, samples - 1);
  m.template_vertex_ids.tail(samples / 2).array() += model::kNarrowFaceVertices;
  const fit::FitProblem p = fit::make_fit_problem(m);
  ASSERT_EQ(p.sample_in_face.sum(), samples - samples / 2);
  const Data d = random_data(p, 8);
  const int n = m.control_points();
  const Eigen::MatrixX3d full = m.mean + 0.02 * Eigen::MatrixX3d::Random(n, 3);
  const Eigen::MatrixX3d identity = m.mean + 0.01 * Eigen::MatrixX3d::Random(n, 3);
  const Eigen::MatrixX3d ref_full = full + 0.005 * Eigen::MatrixX3d::Random(n, 3);
  const Eigen::MatrixX3d ref_id = identity + 0.005 * Eigen::MatrixX3d::Random(n, 3);
  struct Case {
    bool expressions, to_mean;
    double unobserved_ridge, unobserved_power, outer_unobserved_power;
  };
  for (const Case c :
       {Case{true, true, 0, 1, 1}, Case{true, false, 0, 1, 1}, Case{false, true, 0, 1, 1},
        Case{true, true, 1.5, 1, 1}, Case{true, true, 1.5, 3, 1}, Case{true, true, 1.5, 1, 6}}) {
    const auto [expressions, to_mean, unobserved_ridge, unobserved_power, outer_power] = c;
    fit::DetailOptions o;
    o.contour_reference_mean = to_mean;
    o.unobserved_ridge = unobserved_ridge;
    o.unobserved_power = unobserved_power;
    o.outer_unobserved_power = outer_power;
    o.ridge = 1e-4;
    o.active_expression_ridge = 0.05;
    o.expressions = expressions;
    o.tolerance = 1e-12;
    fit::DetailRefiner refiner(p, o);
    const fit::DetailSolution got =
        refiner.solve(d.targets, d.weights, full, identity, ref_full, ref_id);
    const fit::DetailSolution want = dense_details(p, d, full, identity, ref_full, ref_id, o);
    const double scale = want.identity_detail.norm() + want.expression_detail.norm();
    ASSERT_GT(scale, 1e-6);
    EXPECT_LT((got.identity_detail - want.identity_detail).norm(), 1e-7 * scale)
        << expressions << to_mean << unobserved_power << outer_power;
    EXPECT_LT((got.expression_detail - want.expression_detail).norm(), 1e-7 * scale)
        << expressions << to_mean << unobserved_power << outer_power;
    if (expressions) {
      EXPECT_GT(got.iterations, 0);
      EXPECT_LT(got.iterations, o.max_iterations);
      // A second round from the first round's answer converges at once.
      const fit::DetailSolution again =
          refiner.solve(d.targets, d.weights, full, identity, ref_full, ref_id, &got);
      EXPECT_LE(again.iterations, 2);
    } else {
      EXPECT_EQ(got.expression_detail.norm(), 0.0);
    }
  }
}

TEST(RefineDetails, ExpressionRidgeMovesDetailToIdentityWhereExpressionsDoNotAct) {
  const model::Model m = small_model(3, 2, 9);
  const fit::FitProblem p = fit::make_fit_problem(m);
  const Data d = random_data(p, 10);
  const int n = m.control_points();
  fit::DetailOptions free, pinned;
  free.expression_ridge = 0;
  pinned.expression_ridge = 50;
  const auto a = fit::refine_details(p, d.targets, d.weights, m.mean, m.mean, m.mean, m.mean, free);
  const auto b =
      fit::refine_details(p, d.targets, d.weights, m.mean, m.mean, m.mean, m.mean, pinned);
  double still_a = 0, still_b = 0;
  for (int i = 0; i < n; ++i)
    if (p.expression_activity(i) < 0.05) {
      still_a += a.expression_detail.row(i).squaredNorm();
      still_b += b.expression_detail.row(i).squaredNorm();
    }
  EXPECT_GT(still_a, 0);
  EXPECT_LT(still_b, 0.05 * still_a);
}

// The model's mean with small random offsets: a fitted surface for the separation tests.
Eigen::MatrixX3d perturbed_mean(const model::Model& m, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixX3d fitted = m.mean;
  for (int i = 0; i < fitted.size(); ++i) fitted.data()[i] += 0.02 * normal(rng);
  return fitted;
}

// Algorithm 1's options with the separation's priors (what the separator solves).
fit::SubspaceOptions with_separation_priors(fit::SubspaceOptions o,
                                            const fit::SeparationOptions& separation) {
  o.prior = separation.prior;
  o.expression_prior = separation.expression_prior;
  o.expression_coupling = separation.expression_coupling;
  o.contour_gaps = separation.contour_gaps;
  o.identity_coupling = 0;  // as separation_subspace: the separation keeps its units uncoupled
  return o;
}

// The separation is Eq. (7) on the fitted surface itself (all weights 1, reference = the fit)
// with the separation's priors; a model's separator is made once and reused.
TEST(SeparateIdentity, EqualsDenseSolveOnTheFittedSurfaceAndIsSharedPerModel) {
  const model::Model m = small_model(4, 3, 21);
  const fit::FitProblem p = fit::make_fit_problem(m);
  const Eigen::MatrixX3d fitted = perturbed_mean(m, 22);
  const fit::SubspaceOptions subspace;
  fit::SeparationOptions separation;
  separation.nonnegative_expressions = false;  // (the constrained solve: the next test)
  const auto separator = fit::identity_separator(p, subspace, separation);
  const fit::IdentitySeparation got = separator->separate(fitted);

  const fit::SubspaceOptions o = with_separation_priors(subspace, separation);
  ASSERT_GT(o.expression_coupling, 0);
  Data d{Eigen::MatrixX3d(p.basis * fitted), Eigen::VectorXd::Ones(p.basis.rows())};
  ASSERT_GT(o.contour_gaps, 0);
  const DenseSubspace expected = dense_subspace(p, d, d.weights, fitted, o, {}, &fitted);
  const Eigen::VectorXd expected_offset =
      expected.control_points - expected.identity_control_points;
  EXPECT_LT((flat(got.expression_offset) - expected_offset).norm(), 1e-9 * expected_offset.norm());
  EXPECT_LT((flat(got.identity_control_points) - expected.identity_control_points).norm(),
            1e-9 * expected.identity_control_points.norm());
  // (The contour-gap term is part of that solve: without it the answer is another.)
  fit::SubspaceOptions no_gaps = o;
  no_gaps.contour_gaps = 0;
  const DenseSubspace without = dense_subspace(p, d, d.weights, fitted, no_gaps);
  EXPECT_GT((without.control_points - without.identity_control_points - expected_offset).norm(),
            1e-4 * expected_offset.norm());

  // Shared: the same separator (and the same answer from its kept factor) until a fit asks for
  // other priors.
  EXPECT_EQ(fit::identity_separator(p, subspace, separation), separator);
  EXPECT_EQ((separator->separate(fitted).expression_offset - got.expression_offset).norm(), 0.0);
  fit::SeparationOptions other = separation;
  other.expression_prior *= 2;
  EXPECT_NE(fit::identity_separator(p, subspace, other), separator);
  EXPECT_TRUE(fit::identity_separator(p, subspace, other)->made_for(p, subspace, other));
}

// Blend-shape weights are >= 0: the separation holds the negative ones at 0, and its answer is
// the dense solve of the system without them.
TEST(SeparateIdentity, NonnegativeExpressionsEqualTheReducedDenseSolve) {
  const model::Model m = small_model(4, 3, 21);
  const fit::FitProblem p = fit::make_fit_problem(m);
  const fit::SubspaceOptions subspace;
  const fit::SeparationOptions separation;  // nonnegative by default
  ASSERT_TRUE(separation.nonnegative_expressions);
  fit::SeparationOptions unconstrained = separation;
  unconstrained.nonnegative_expressions = false;
  const fit::IdentitySeparation free =
      fit::identity_separator(p, subspace, unconstrained)->separate(perturbed_mean(m, 24));
  ASSERT_LT(free.expression.minCoeff(), 0) << "the test needs some negative weights";

  // One separator for several faces: later ones reuse the A⁻¹ columns earlier ones computed.
  const auto separator = fit::identity_separator(p, subspace, separation);
  const fit::SubspaceOptions o = with_separation_priors(subspace, separation);
  const int n_id = m.identity_modes(), modes = n_id + m.expression_modes();
  for (unsigned seed : {24u, 25u, 26u, 24u}) {
    const Eigen::MatrixX3d fitted = perturbed_mean(m, seed);
    const fit::IdentitySeparation got = separator->separate(fitted);
    EXPECT_GE(got.expression.minCoeff(), 0.0) << seed;
    std::vector<int> held;
    for (size_t g = 0; g < p.group_unit.size(); ++g)
      for (int e = 0; e < m.expression_modes(); ++e)
        if (got.expression(e, p.group_unit[g]) == 0.0)
          held.push_back(static_cast<int>(g) * modes + n_id + e);
    ASSERT_FALSE(held.empty()) << seed;
    Data d{Eigen::MatrixX3d(p.basis * fitted), Eigen::VectorXd::Ones(p.basis.rows())};
    const DenseSubspace expected = dense_subspace(p, d, d.weights, fitted, o, held, &fitted);
    EXPECT_LT((flat(got.identity_control_points) - expected.identity_control_points).norm(),
              1e-9 * expected.identity_control_points.norm())
        << seed;
    const Eigen::VectorXd expected_offset =
        expected.control_points - expected.identity_control_points;
    EXPECT_LT((flat(got.expression_offset) - expected_offset).norm(),
              1e-9 * std::max(1e-12, expected_offset.norm()))
        << seed;
  }
}

// An expression the separation finds weaker than the smallest weight it takes for one stays in
// the neutral face (held at 0 in every unit); a strong one is still taken away.
TEST(SeparateIdentity, ExpressionsBelowTheSmallestWeightStayInTheNeutralFace) {
  const model::Model m = small_model(4, 3, 23);
  const fit::FitProblem p = fit::make_fit_problem(m);
  const int n = m.control_points();
  auto expression = [&](int e) {
    Eigen::MatrixX3d x(n, 3);
    for (int i = 0; i < n; ++i) x.row(i) = m.expression_basis.block<3, 1>(3 * i, e).transpose();
    return x;
  };
  const Eigen::MatrixX3d fitted = m.mean + 0.1 * expression(0) + 0.8 * expression(2);
  fit::SeparationOptions all;
  all.min_expression_weight = 0;
  const fit::IdentitySeparation kept = fit::identity_separator(p, {}, all)->separate(fitted);
  const fit::SeparationOptions defaults;
  ASSERT_GT(defaults.min_expression_weight, 0);
  const fit::IdentitySeparation sep = fit::identity_separator(p, {}, defaults)->separate(fitted);
  // Without the smallest weight the weak one is found (weaker than it is: the prior)...
  EXPECT_GT(kept.expression.row(0).mean(), 0.01);
  EXPECT_LT(kept.expression.row(0).mean(), defaults.min_expression_weight);
  // ...with it, it is not, and the strong one still is.
  EXPECT_EQ(sep.expression.row(0).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_GE(sep.expression.row(2).mean(), defaults.min_expression_weight);
  EXPECT_LT((sep.identity_control_points - m.mean - 0.1 * expression(0)).norm(),
            (kept.identity_control_points - m.mean - 0.1 * expression(0)).norm());
}

// A face that is the mean plus one expression at full weight: the separation takes most of it
// away as expression and leaves the identity part near the mean.
TEST(SeparateIdentity, ExpressionOfTheModelIsTakenAsExpression) {
  const model::Model m = small_model(4, 3, 23);
  const fit::FitProblem p = fit::make_fit_problem(m);
  const int n = m.control_points();
  Eigen::MatrixX3d expression(n, 3);
  for (int i = 0; i < n; ++i)
    expression.row(i) = m.expression_basis.block<3, 1>(3 * i, 1).transpose();
  const fit::IdentitySeparation sep =
      fit::identity_separator(p, {}, {})->separate(Eigen::MatrixX3d(m.mean + expression));
  EXPECT_LT((sep.expression_offset - expression).norm(), 0.5 * expression.norm());
  EXPECT_LT((sep.identity_control_points - m.mean).norm(), 0.5 * expression.norm());
  for (int u = 0; u < sep.expression.cols(); ++u)
    if (sep.expression.col(u).cwiseAbs().sum() > 0) EXPECT_GT(sep.expression(1, u), 0.5) << u;
}

TEST(MeshDistance, EqualsBruteForceOverAllTriangles) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  Eigen::MatrixX3d v(60, 3);
  for (int i = 0; i < v.size(); ++i) v.data()[i] = u(rng);
  Eigen::MatrixXi f(80, 3);
  for (int k = 0; k < f.rows(); ++k) f.row(k) << k % 60, (k * 7 + 1) % 60, (k * 13 + 5) % 60;
  f.row(0) << 0, 0, 1;  // a degenerate one too
  Eigen::MatrixX3d q(200, 3);
  for (int i = 0; i < q.size(); ++i) q.data()[i] = 2 * u(rng);
  const Eigen::VectorXd got = geometry::MeshDistance(v, f).distances(q);
  for (int i = 0; i < q.rows(); ++i) {
    double best = 1e300;
    for (int k = 0; k < f.rows(); ++k) {
      // Brute force by dense sampling of the triangle plus its exact closest point.
      const Eigen::Vector3d p = q.row(i).transpose();
      const Eigen::Vector3d a = v.row(f(k, 0)), b = v.row(f(k, 1)), c = v.row(f(k, 2));
      best = std::min(best, (geometry::closest_point_on_triangle(p, a, b, c) - p).norm());
      for (int s = 0; s <= 20; ++s)
        for (int t = 0; s + t <= 20; ++t)
          EXPECT_LE(got(i), (a + (b - a) * s / 20.0 + (c - a) * t / 20.0 - p).norm() + 1e-12);
    }
    EXPECT_NEAR(got(i), best, 1e-12);
  }
}

TEST(MeshDistance, RejectsMeshesWithoutTrianglesOrWithBadIndices) {
  Eigen::MatrixX3d v = Eigen::MatrixX3d::Zero(3, 3);
  EXPECT_THROW(geometry::MeshDistance(v, Eigen::MatrixXi(0, 3)), std::exception);
  Eigen::MatrixXi bad(1, 3);
  bad << 0, 1, 3;
  EXPECT_THROW(geometry::MeshDistance(v, bad), std::exception);
}

}  // namespace

namespace {

TEST(MeshDistance, NearbyTrianglesGiveTheExactClosestPointOnAnEvenMesh) {
  // A bumpy 30 x 30 height field; queries within a cell's size of it.
  const int g = 30;
  Eigen::MatrixX3d v(g * g, 3);
  for (int j = 0; j < g; ++j)
    for (int i = 0; i < g; ++i) {
      const double x = i / (g - 1.0), y = j / (g - 1.0);
      v.row(j * g + i) << x, y, 0.1 * std::sin(6 * x) * std::cos(5 * y);
    }
  Eigen::MatrixXi f(2 * (g - 1) * (g - 1), 3);
  int k = 0;
  for (int j = 0; j + 1 < g; ++j)
    for (int i = 0; i + 1 < g; ++i) {
      f.row(k++) << j * g + i, j * g + i + 1, (j + 1) * g + i + 1;
      f.row(k++) << j * g + i, (j + 1) * g + i + 1, (j + 1) * g + i;
    }
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(0.1, 0.9), h(-0.03, 0.03);
  Eigen::MatrixX3d q(500, 3);
  for (int i = 0; i < q.rows(); ++i) {
    q(i, 0) = u(rng), q(i, 1) = u(rng);
    q(i, 2) = 0.1 * std::sin(6 * q(i, 0)) * std::cos(5 * q(i, 1)) + h(rng);
  }
  const geometry::MeshDistance mesh(v, f);
  const Eigen::MatrixX3d exact = mesh.closest_points(q), near = mesh.closest_points_near(q);
  EXPECT_LT((exact - near).rowwise().norm().maxCoeff(), 1e-12);
  EXPECT_LT(((exact - q).rowwise().norm() - mesh.distances(q)).cwiseAbs().maxCoeff(), 1e-12);
}

}  // namespace
