// Fitting-layer building blocks on synthetic data (no files): KD-tree against brute force,
// Umeyama exactness, ICP on a smooth bumpy surface, Laplacian editing of a grid, nonrigid ICP in
// per-vertex and graph mode, the boundary / epsilon rules of the correspondences, the scan
// features the reliability check compares (nose tip, lip line), the crease targets' bounds and the
// bridged pairs dropped.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <cmath>
#include <random>

#include "tsplinemm/core/error.h"
#include "tsplinemm/fit/crease_targets.h"
#include "tsplinemm/fit/scan_features.h"
#include "tsplinemm/geometry/block_cholesky.h"
#include "tsplinemm/geometry/dense_cholesky.h"
#include "tsplinemm/geometry/elimination_tree.h"
#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/geometry/mesh_edges.h"
#include "tsplinemm/geometry/normals.h"
#include "tsplinemm/geometry/supernodal_cholesky.h"
#include "tsplinemm/registration/align.h"
#include "tsplinemm/registration/correspond.h"
#include "tsplinemm/registration/landmark_align.h"
#include "tsplinemm/registration/laplacian_edit.h"
#include "tsplinemm/registration/mirror_targets.h"
#include "tsplinemm/registration/nonrigid_icp.h"
#include "tsplinemm/registration/similarity.h"

namespace {

using namespace tsplinemm;

// A bumpy height field z = f(x, y) over an nx x ny grid on [-1, 1]^2, triangulated.
struct Grid {
  Eigen::MatrixX3d vertices;
  Eigen::MatrixXi faces;
};

Grid bumpy_grid(int nx, int ny) {
  Grid g;
  g.vertices.resize(nx * ny, 3);
  for (int j = 0; j < ny; ++j) {
    for (int i = 0; i < nx; ++i) {
      const double x = -1 + 2.0 * i / (nx - 1), y = -1 + 2.0 * j / (ny - 1);
      g.vertices.row(j * nx + i) << x, y,
          0.3 * std::exp(-4 * (x * x + y * y)) + 0.1 * std::sin(3 * x) * std::cos(2 * y);
    }
  }
  g.faces.resize(2 * (nx - 1) * (ny - 1), 3);
  int f = 0;
  for (int j = 0; j + 1 < ny; ++j) {
    for (int i = 0; i + 1 < nx; ++i) {
      const int v = j * nx + i;
      g.faces.row(f++) << v, v + 1, v + nx + 1;
      g.faces.row(f++) << v, v + nx + 1, v + nx;
    }
  }
  return g;
}

Eigen::Matrix3d random_rotation(std::mt19937& random) {
  std::normal_distribution<double> normal;
  Eigen::Quaterniond q(normal(random), normal(random), normal(random), normal(random));
  return q.normalized().toRotationMatrix();
}

TEST(FitKdTree, NearestMatchesBruteForce) {
  std::mt19937 random(1);
  std::uniform_real_distribution<double> uniform(-1, 1);
  Eigen::MatrixX3d points(3000, 3), queries(500, 3);
  for (Eigen::Index i = 0; i < points.size(); ++i) points.data()[i] = uniform(random);
  for (Eigen::Index i = 0; i < queries.size(); ++i) queries.data()[i] = 1.5 * uniform(random);
  const geometry::PointCloudIndex index(points);
  const geometry::NearestNeighbors found = index.nearest(queries);
  const geometry::KNearestNeighbors knn = index.k_nearest(queries, 4);
  for (Eigen::Index q = 0; q < queries.rows(); ++q) {
    Eigen::Index best = 0;
    const double d2 = (points.rowwise() - queries.row(q)).rowwise().squaredNorm().minCoeff(&best);
    EXPECT_EQ(found.indices[q], best);
    EXPECT_DOUBLE_EQ(found.squared_distances[q], d2);
    EXPECT_EQ(knn.indices(q, 0), best);
    EXPECT_LE(knn.squared_distances(q, 0), knn.squared_distances(q, 3));
  }
  EXPECT_THROW(geometry::PointCloudIndex(Eigen::MatrixX3d(0, 3)), tsplinemm::Error);
}

TEST(FitKdTree, HintedSearchFindsTheSameNearestPoints) {
  std::mt19937 random(2);
  std::uniform_real_distribution<double> uniform(-1, 1);
  Eigen::MatrixX3d points(2000, 3), queries(3000, 3);
  for (Eigen::Index i = 0; i < points.size(); ++i) points.data()[i] = uniform(random);
  for (Eigen::Index i = 0; i < queries.size(); ++i) queries.data()[i] = 1.2 * uniform(random);
  const geometry::PointCloudIndex index(points);
  Eigen::VectorXi plain, hinted;
  Eigen::VectorXd plain_d2, hinted_d2;
  index.nearest_into(queries, plain, plain_d2);
  // Hints anywhere (a poor start), then the answer itself (an ICP loop that has converged).
  std::uniform_int_distribution<int> any(0, static_cast<int>(points.rows()) - 1);
  hinted.resize(queries.rows());
  for (Eigen::Index q = 0; q < queries.rows(); ++q) hinted[q] = any(random);
  for (int pass = 0; pass < 2; ++pass) {
    index.nearest_into(queries, hinted, hinted_d2, true, true);
    EXPECT_EQ(hinted, plain);
    EXPECT_EQ(hinted_d2, plain_d2);
  }
  Eigen::VectorXi short_hints = Eigen::VectorXi::Zero(3);
  EXPECT_THROW(index.nearest_into(queries, short_hints, hinted_d2, true, true), tsplinemm::Error);
  Eigen::VectorXi bad_hints = Eigen::VectorXi::Constant(queries.rows(), 2000);
  EXPECT_THROW(index.nearest_into(queries, bad_hints, hinted_d2, true, true), tsplinemm::Error);
}

TEST(FitDenseCholesky, EqualsEigensLltAndLeavesTheUpperTriangle) {
  std::mt19937 random(3);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (int n : {1, 5, 64, 129, 300}) {
    for (int block : {8, 128}) {
      Eigen::MatrixXd x(n, n + 3);
      for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = normal(random);
      const Eigen::MatrixXd spd = x * x.transpose() + 1e-3 * Eigen::MatrixXd::Identity(n, n);
      Eigen::MatrixXd a = spd;
      a.triangularView<Eigen::StrictlyUpper>().setConstant(7.0);  // must stay as it is
      ASSERT_TRUE(geometry::llt_in_place(a, block));
      const Eigen::MatrixXd l = spd.llt().matrixL();
      EXPECT_LT((Eigen::MatrixXd(a.triangularView<Eigen::Lower>()) - l).cwiseAbs().maxCoeff(),
                1e-9 * l.cwiseAbs().maxCoeff())
          << "n " << n << " block " << block;
      for (int r = 0; r < n; ++r)
        for (int c = r + 1; c < n; ++c) ASSERT_EQ(a(r, c), 7.0);
    }
  }
  // Indefinite (the last pivot is negative): reported, not a NaN factor.
  Eigen::MatrixXd indefinite = Eigen::MatrixXd::Identity(200, 200);
  indefinite(199, 199) = -1;
  EXPECT_FALSE(geometry::llt_in_place(indefinite, 64));
}

// A sparse SPD matrix of 4 x 4 blocks (a chain with random long-range couplings, so the factor
// fills in): the block factorisation solves it as a dense LLT does.
// A 5 x 5 pattern: 0-2, 1-2, 2-4, 3-4 above the diagonal. Eliminating 0 and 1 fills nothing new,
// so parent = 2 for both, 2 -> 4, 3 -> 4, 4 the root; a tridiagonal pattern gives a path.
TEST(FitEliminationTree, ParentsOfAKnownPatternAndAPath) {
  // For each column k, the rows i < k of its entries above the diagonal.
  const std::vector<int> offsets = {0, 0, 0, 2, 2, 4}, rows = {0, 1, 2, 3};
  EXPECT_EQ(tsplinemm::geometry::elimination_tree(offsets, rows),
            (std::vector<int>{2, 2, 4, 4, -1}));
  const std::vector<int> path_offsets = {0, 0, 1, 2, 3}, path_rows = {0, 1, 2};
  EXPECT_EQ(tsplinemm::geometry::elimination_tree(path_offsets, path_rows),
            (std::vector<int>{1, 2, 3, -1}));
}

TEST(FitBlockCholesky, SolvesASparseBlockSystemLikeADenseFactorisation) {
  std::mt19937 random(4);
  std::normal_distribution<double> normal(0.0, 1.0);
  const int nodes = 40;
  std::vector<std::vector<int>> upper(nodes);  // rows above the diagonal, per block column
  for (int c = 1; c < nodes; ++c) upper[c].push_back(c - 1);
  for (int k = 0; k < 30; ++k) {
    const int a = static_cast<int>(random() % nodes), b = static_cast<int>(random() % nodes);
    if (a != b) upper[std::max(a, b)].push_back(std::min(a, b));
  }
  std::vector<int> offsets{0}, rows;
  for (int c = 0; c < nodes; ++c) {
    std::sort(upper[c].begin(), upper[c].end());
    upper[c].erase(std::unique(upper[c].begin(), upper[c].end()), upper[c].end());
    rows.insert(rows.end(), upper[c].begin(), upper[c].end());
    rows.push_back(c);
    offsets.push_back(static_cast<int>(rows.size()));
  }
  // Random symmetric blocks on the pattern, made diagonally dominant (so positive definite).
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(4 * nodes, 4 * nodes);
  for (int c = 0; c < nodes; ++c)
    for (int p = offsets[c]; p < offsets[c + 1]; ++p)
      for (int e = 0; e < 16; ++e) a(4 * rows[p] + e / 4, 4 * c + e % 4) = normal(random);
  a = Eigen::MatrixXd(a + a.transpose());
  a.diagonal().array() += a.cwiseAbs().rowwise().sum().array();
  std::vector<geometry::BlockCholesky::Block> blocks;
  for (int c = 0; c < nodes; ++c)
    for (int p = offsets[c]; p < offsets[c + 1]; ++p)
      blocks.push_back(a.block<4, 4>(4 * rows[p], 4 * c));
  geometry::BlockCholesky solver;
  solver.analyse(offsets, rows);
  ASSERT_TRUE(solver.factorise(blocks));
  EXPECT_GT(solver.factor_blocks(), static_cast<int>(rows.size()));  // fill-in happened
  Eigen::MatrixXd b(4 * nodes, 3);
  for (Eigen::Index i = 0; i < b.size(); ++i) b.data()[i] = normal(random);
  const Eigen::MatrixXd expected = a.llt().solve(b);
  EXPECT_LT((solver.solve(b) - expected).cwiseAbs().maxCoeff(), 1e-10 * expected.norm());
  // Indefinite: reported. A pattern without its diagonal block: refused.
  blocks.back() = -blocks.back();
  EXPECT_FALSE(solver.factorise(blocks));
  rows.back() = nodes - 2;
  EXPECT_THROW(solver.analyse(offsets, rows), tsplinemm::Error);
}

// n x 3 right-hand sides of independent standard normal entries.
Eigen::MatrixX3d random_columns(Eigen::Index n, std::mt19937& random) {
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixX3d b(n, 3);
  for (Eigen::Index i = 0; i < b.size(); ++i) b.data()[i] = normal(random);
  return b;
}

// A random SPD matrix on a grid's 5 x 5 stencil (Algorithm 2's systems couple control points so),
// both triangles given: the supernodal factor has SimplicialLLT's nonzeros (the same ordering)
// and solves as it does; a matrix of another pattern is analysed anew; indefinite is reported.
Eigen::SparseMatrix<double> grid_system(int side, int reach, std::mt19937& random) {
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<Eigen::Triplet<double>> t;
  const int n = side * side;
  for (int i = 0; i < n; ++i)
    for (int dy = -reach; dy <= reach; ++dy)
      for (int dx = -reach; dx <= reach; ++dx) {
        const int x = i % side + dx, y = i / side + dy, j = y * side + x;
        if (x < 0 || y < 0 || x >= side || y >= side || j >= i) continue;
        const double v = normal(random);
        t.emplace_back(i, j, v);
        t.emplace_back(j, i, v);
      }
  Eigen::SparseMatrix<double> a(n, n);
  a.setFromTriplets(t.begin(), t.end());
  Eigen::VectorXd dominance = Eigen::VectorXd::Zero(n);
  for (int c = 0; c < n; ++c)
    for (Eigen::SparseMatrix<double>::InnerIterator it(a, c); it; ++it)
      dominance(c) += std::abs(it.value());
  Eigen::SparseMatrix<double> d(n, n);
  d.setIdentity();
  return a + Eigen::SparseMatrix<double>(d * (dominance + Eigen::VectorXd::Ones(n)).asDiagonal());
}

TEST(FitSupernodalCholesky, FactorisesAsSimplicialLltAndSolvesThreeColumns) {
  std::mt19937 random(5);
  const Eigen::SparseMatrix<double> a = grid_system(30, 2, random);
  const Eigen::MatrixX3d b = random_columns(a.rows(), random);
  const Eigen::SimplicialLLT<Eigen::SparseMatrix<double>> reference(a);
  ASSERT_EQ(reference.info(), Eigen::Success);
  const Eigen::MatrixX3d expected = reference.solve(b);
  geometry::SupernodalCholesky solver;
  solver.analyse(a);
  ASSERT_TRUE(solver.factorise(a));
  EXPECT_EQ(solver.factor_nonzeros(), reference.matrixL().nestedExpression().nonZeros());
  EXPECT_LT(solver.supernodes(), solver.rows() / 2);  // columns do share panels
  EXPECT_LT((solver.solve(b) - expected).cwiseAbs().maxCoeff(), 1e-12 * expected.norm());
  // The lower triangle alone is the same matrix.
  const Eigen::SparseMatrix<double> lower = a.triangularView<Eigen::Lower>();
  ASSERT_TRUE(solver.factorise(lower));
  EXPECT_LT((solver.solve(b) - expected).cwiseAbs().maxCoeff(), 1e-12 * expected.norm());
  // Another pattern (a wider stencil) without a call to analyse: analysed anew.
  const Eigen::SparseMatrix<double> wider = grid_system(20, 3, random);
  ASSERT_TRUE(solver.factorise(wider));
  const Eigen::MatrixX3d small = b.topRows(wider.rows());
  const Eigen::MatrixX3d wider_expected =
      Eigen::SimplicialLLT<Eigen::SparseMatrix<double>>(wider).solve(small);
  EXPECT_LT((solver.solve(small) - wider_expected).cwiseAbs().maxCoeff(),
            1e-12 * wider_expected.norm());
  // Indefinite: reported, and no solve with the failed factor.
  Eigen::SparseMatrix<double> indefinite = wider;
  indefinite.coeffRef(7, 7) = -1.0;
  EXPECT_FALSE(solver.factorise(indefinite));
  EXPECT_THROW(solver.solve(small), tsplinemm::Error);
}

TEST(FitSimilarity, UmeyamaIsExact) {
  std::mt19937 random(2);
  std::normal_distribution<double> normal;
  Eigen::MatrixX3d source(40, 3);
  for (Eigen::Index i = 0; i < source.size(); ++i) source.data()[i] = normal(random);
  registration::Similarity truth;
  truth.scale = 3.25;
  truth.rotation = random_rotation(random);
  truth.translation << 4, -5, 6;
  // Qualified: with Eigen arguments, unqualified calls could find Eigen::umeyama by ADL.
  const registration::Similarity found = registration::umeyama(source, truth.apply(source));
  EXPECT_NEAR(found.scale, truth.scale, 1e-12);
  EXPECT_LT((found.rotation - truth.rotation).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((found.translation - truth.translation).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT(
      (found.compose(found.inverse()).matrix() - Eigen::Matrix4d::Identity()).cwiseAbs().maxCoeff(),
      1e-12);
  const Eigen::MatrixX3d two = source.topRows(2);
  EXPECT_THROW(registration::umeyama(two, two), tsplinemm::Error);
}

TEST(FitLandmarks, MirroredSetIsDetected) {
  Eigen::MatrixX3d model(5, 3);  // eyes, nose tip (out of plane), mouth corners
  model << -3, 3, 9, 3, 3, 9, 0, 0, 13, -2.5, -3.5, 10, 2.5, -3.5, 10;
  registration::LandmarkAlignOptions options;
  options.mirror_rows.resize(5);
  options.mirror_rows << 1, 0, 2, 4, 3;
  registration::LandmarkAlignReport report;
  registration::landmark_similarity(model, 10 * model, options, &report);
  EXPECT_FALSE(report.mirrored);
  Eigen::MatrixX3d swapped = 10 * model;
  swapped.row(0).swap(swapped.row(1));
  swapped.row(3).swap(swapped.row(4));
  registration::landmark_similarity(model, swapped, options, &report);
  EXPECT_TRUE(report.mirrored);
  EXPECT_TRUE(report.swap_test);
}

TEST(FitIcp, RecoversASimilarityOfABumpySurface) {
  const Grid grid = bumpy_grid(60, 60);
  std::mt19937 random(3);
  registration::Similarity truth;
  truth.scale = 2.0;
  truth.rotation = random_rotation(random);
  truth.translation << 1, 2, 3;
  const Eigen::MatrixX3d target = truth.apply(grid.vertices);
  const geometry::PointCloudIndex index(target);
  registration::Similarity perturbation;
  perturbation.scale = 1.02;
  perturbation.rotation = Eigen::AngleAxisd(0.08, Eigen::Vector3d(1, 2, 3).normalized()).matrix();
  perturbation.translation << 0.05, -0.04, 0.03;
  // With normals the default metric is point-to-plane (here on the source normals): the exact
  // pose in a few steps, where point-to-point only creeps along this smooth surface.
  registration::IcpReport report;
  const registration::Similarity found = registration::icp_similarity(
      grid.vertices, geometry::vertex_normals(grid.vertices, grid.faces), index, target,
      Eigen::MatrixX3d(0, 3), truth.compose(perturbation), {}, &report);
  EXPECT_TRUE(report.converged);
  EXPECT_LT(report.iterations, 10);
  EXPECT_LT((found.apply(grid.vertices) - target).rowwise().norm().maxCoeff(), 1e-8);
}

TEST(FitLaplacianEdit, TranslatesExactlyAndMovesHandles) {
  const Grid grid = bumpy_grid(30, 30);
  Eigen::VectorXi handles(4);
  handles << 0, 29, 870, 899;  // the corners
  Eigen::MatrixX3d targets(4, 3);
  for (int k = 0; k < 4; ++k) targets.row(k) = grid.vertices.row(handles[k]);
  targets.rowwise() += Eigen::RowVector3d(0.5, -0.25, 1.0);
  const Eigen::MatrixX3d moved =
      registration::laplacian_edit(grid.vertices, grid.faces, handles, targets);
  Eigen::MatrixX3d expected = grid.vertices;
  expected.rowwise() += Eigen::RowVector3d(0.5, -0.25, 1.0);
  EXPECT_LT((moved - expected).cwiseAbs().maxCoeff(), 1e-6);

  // Lift the centre: handles reach their targets, the corners stay.
  Eigen::VectorXi lift(5);
  lift << 0, 29, 870, 899, 435;
  Eigen::MatrixX3d lifted(5, 3);
  for (int k = 0; k < 5; ++k) lifted.row(k) = grid.vertices.row(lift[k]);
  lifted(4, 2) += 0.5;
  registration::LaplacianEditReport report;
  const Eigen::MatrixX3d edited =
      registration::laplacian_edit(grid.vertices, grid.faces, lift, lifted, {}, &report);
  EXPECT_LT(report.handle_max, 0.01);
  EXPECT_NEAR(edited(435, 2) - grid.vertices(435, 2), 0.5, 0.01);
  EXPECT_THROW(registration::laplacian_edit(grid.vertices, grid.faces, Eigen::VectorXi(0),
                                            Eigen::MatrixX3d(0, 3)),
               tsplinemm::Error);
}

TEST(FitCorrespondences, OnlyTheFirstLaplacianHandlesEditTheSurface) {
  // Five landmarks: the corners stay, the centre is lifted. With the first four as the edit's
  // only handles the centre stays down (the fifth is left to nonrigid ICP, off here).
  const Grid grid = bumpy_grid(30, 30);
  Eigen::VectorXi landmarks(5);
  landmarks << 0, 29, 870, 899, 435;
  Eigen::MatrixX3d targets(5, 3);
  for (int k = 0; k < 5; ++k) targets.row(k) = grid.vertices.row(landmarks[k]);
  targets(4, 2) += 0.5;
  const geometry::PointCloudIndex index(grid.vertices);
  registration::CorrespondOptions options;
  options.nonrigid = false;
  const auto lifted_centre = [&](int handles) {
    options.laplacian_handles = handles;
    const registration::Correspondences c = registration::find_correspondences(
        grid.vertices, grid.faces, index, grid.vertices, Eigen::MatrixX3d(),
        Eigen::Matrix<bool, Eigen::Dynamic, 1>(), landmarks, targets, Eigen::VectorXd(), options);
    return c.deformed(435, 2) - grid.vertices(435, 2);
  };
  EXPECT_NEAR(lifted_centre(-1), 0.5, 0.01);
  EXPECT_NEAR(lifted_centre(5), 0.5, 0.01);
  EXPECT_LT(std::abs(lifted_centre(4)), 1e-6);
}

// Smooth nonrigid deformation of the grid: a bend and a bump.
Eigen::MatrixX3d deform(const Eigen::MatrixX3d& v) {
  Eigen::MatrixX3d out = v;
  for (Eigen::Index i = 0; i < v.rows(); ++i) {
    const double x = v(i, 0), y = v(i, 1);
    out(i, 2) += 0.15 * x * x + 0.1 * std::exp(-8 * ((x - 0.3) * (x - 0.3) + y * y));
  }
  return out;
}

TEST(FitSupernodalCholesky, PackedSolverSolvesBitForBitAndRefactorisesWithoutItsPattern) {
  std::mt19937 random(7);
  const Eigen::SparseMatrix<double> a = grid_system(20, 2, random);
  const Eigen::MatrixX3d b = random_columns(a.rows(), random);
  geometry::SupernodalCholesky solver;
  ASSERT_TRUE(solver.factorise(a));
  const Eigen::MatrixX3d expected = solver.solve(b);
  for (const bool with_pattern : {true, false}) {
    geometry::SupernodalCholesky copy =
        geometry::SupernodalCholesky::unpacked(solver.packed(with_pattern));
    EXPECT_TRUE(copy.factorised());
    EXPECT_EQ(copy.solve(b), expected);  // bit for bit
    EXPECT_EQ(copy.factor_nonzeros(), solver.factor_nonzeros());
    // Another matrix of the same pattern: factorised as a fresh solver factorises it.
    Eigen::SparseMatrix<double> shifted = a;
    shifted.diagonal().array() += 0.5;
    geometry::SupernodalCholesky fresh;
    ASSERT_TRUE(fresh.factorise(shifted));
    ASSERT_TRUE(copy.factorise(shifted));
    EXPECT_EQ(copy.solve(b), fresh.solve(b));
  }
  // Analysed only: unpacked, it factorises.
  geometry::SupernodalCholesky analysed;
  analysed.analyse(a);
  geometry::SupernodalCholesky later = geometry::SupernodalCholesky::unpacked(analysed.packed());
  EXPECT_FALSE(later.factorised());
  ASSERT_TRUE(later.factorise(a));
  EXPECT_EQ(later.solve(b), expected);
  // Damaged or foreign arrays are refused, not read past their end.
  Eigen::VectorXd packed = solver.packed();
  EXPECT_THROW(geometry::SupernodalCholesky::unpacked(packed.head(packed.size() - 1)),
               tsplinemm::Error);
  packed(3) += 1;  // the pattern's length
  EXPECT_THROW(geometry::SupernodalCholesky::unpacked(packed), tsplinemm::Error);
  EXPECT_THROW(geometry::SupernodalCholesky::unpacked(Eigen::VectorXd::Constant(8, 2.0)),
               tsplinemm::Error);
  // Lengths that agree but indices that do not (a permutation with a repeat, or past the end):
  // refused before a solve could follow them.
  const Eigen::VectorXd whole = solver.packed(false);  // no pattern: the permutation at 6
  ASSERT_EQ(whole(3), 0);
  ASSERT_EQ(whole(4), 0);
  ASSERT_EQ(whole(5), a.rows());
  for (const double bad : {whole(7), static_cast<double>(a.rows())}) {
    Eigen::VectorXd broken = whole;
    broken(6) = bad;
    EXPECT_THROW(geometry::SupernodalCholesky::unpacked(broken), tsplinemm::Error);
  }
}

TEST(FitLaplacianEdit, AdoptedPreparedFactorIsReusedForItsHandlesOnly) {
  const Grid grid = bumpy_grid(20, 20);
  const int n = static_cast<int>(grid.vertices.rows());
  const Eigen::VectorXi handles = (Eigen::VectorXi(3) << 0, 210, 399).finished();
  Eigen::MatrixX3d targets(3, 3);
  for (int k = 0; k < 3; ++k)
    targets.row(k) = grid.vertices.row(handles(k)) + Eigen::RowVector3d(0.1 * k, 0, 0.1);
  registration::LaplacianEditor original(grid.faces, n);
  EXPECT_EQ(original.prepared_factor().size(), 0);  // nothing factorised yet
  original.prepare(grid.vertices, handles);
  const Eigen::VectorXd stored = original.prepared_factor();
  ASSERT_GT(stored.size(), 0);
  const Eigen::MatrixX3d expected = original.edit(grid.vertices, handles, targets);

  registration::LaplacianEditor adopter(grid.faces, n);
  ASSERT_TRUE(adopter.adopt_prepared_factor(stored));
  registration::LaplacianEditReport report;
  EXPECT_EQ(adopter.edit(grid.vertices, handles, targets, &report), expected);  // bit for bit
  EXPECT_TRUE(report.reused_factorisation);
  // Adopted again (the next fit of the same model): still reused, the same edit.
  ASSERT_TRUE(adopter.adopt_prepared_factor(stored));
  registration::LaplacianEditReport again;
  EXPECT_EQ(adopter.edit(grid.vertices, handles, targets, &again), expected);
  EXPECT_TRUE(again.reused_factorisation);
  // Other handles: factorised anew, as a fresh editor does.
  const Eigen::VectorXi other = (Eigen::VectorXi(3) << 1, 210, 399).finished();
  registration::LaplacianEditor fresh(grid.faces, n), adopted_again(grid.faces, n);
  ASSERT_TRUE(adopted_again.adopt_prepared_factor(stored));
  registration::LaplacianEditReport other_report;
  EXPECT_EQ(adopted_again.edit(grid.vertices, other, targets, &other_report),
            fresh.edit(grid.vertices, other, targets));
  EXPECT_FALSE(other_report.reused_factorisation);
  // An editor of other options or size does not take it; a damaged array is refused.
  registration::LaplacianEditOptions stiffer;
  stiffer.handle_weight = 20;
  registration::LaplacianEditor other_options(grid.faces, n, stiffer);
  EXPECT_FALSE(other_options.adopt_prepared_factor(stored));
  EXPECT_THROW(adopter.adopt_prepared_factor(stored.head(stored.size() - 3)), tsplinemm::Error);
}

// An editor reuses its factorisation for the same handles on the same rest shape moved by a
// similarity (the cotangent Laplacian does not change), with the same result as a fresh editor;
// other handles refactorise.
TEST(FitLaplacianEdit, EditorReusesItsFactorisationForTheSameHandlesAndShape) {
  const Grid grid = bumpy_grid(25, 25);
  const Eigen::VectorXi handles = (Eigen::VectorXi(3) << 0, 300, 624).finished();
  Eigen::MatrixX3d targets(3, 3);
  for (int k = 0; k < 3; ++k)
    targets.row(k) = grid.vertices.row(handles(k)) + Eigen::RowVector3d(0, 0, 0.1 * (k + 1));
  std::mt19937 random(5);
  const Eigen::Matrix3d r = random_rotation(random);
  const double scale = 3.0;
  const Eigen::RowVector3d t(1, -2, 0.5);
  auto move = [&](const Eigen::MatrixX3d& v) -> Eigen::MatrixX3d {
    return Eigen::MatrixX3d((scale * v * r.transpose()).rowwise() + t);
  };
  registration::LaplacianEditor editor(grid.faces, static_cast<int>(grid.vertices.rows()));
  registration::LaplacianEditReport first, second, third;
  editor.edit(grid.vertices, handles, targets, &first);
  EXPECT_FALSE(first.reused_factorisation);
  const Eigen::MatrixX3d moved = editor.edit(move(grid.vertices), handles, move(targets), &second);
  EXPECT_TRUE(second.reused_factorisation);
  EXPECT_EQ(second.factorize_ms, 0.0);
  const Eigen::MatrixX3d fresh =
      registration::laplacian_edit(move(grid.vertices), grid.faces, handles, move(targets));
  EXPECT_LT((moved - fresh).cwiseAbs().maxCoeff(), 1e-9);
  const Eigen::VectorXi other = (Eigen::VectorXi(3) << 1, 300, 624).finished();
  editor.edit(grid.vertices, other, targets, &third);
  EXPECT_FALSE(third.reused_factorisation);

  // prepare() factorises ahead: the first edit (the shape moved) reuses it, with the same result.
  registration::LaplacianEditor prepared(grid.faces, static_cast<int>(grid.vertices.rows()));
  prepared.prepare(grid.vertices, handles);
  registration::LaplacianEditReport after_prepare;
  const Eigen::MatrixX3d edited =
      prepared.edit(move(grid.vertices), handles, move(targets), &after_prepare);
  EXPECT_TRUE(after_prepare.reused_factorisation);
  EXPECT_LT((edited - fresh).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_THROW(prepared.prepare(grid.vertices, Eigen::VectorXi::Zero(2)), tsplinemm::Error);
}

// The grid deformed (deform), with what nonrigid ICP needs of a target.
struct Target {
  Eigen::MatrixX3d points, normals;
  geometry::PointCloudIndex index;
  Eigen::Matrix<bool, Eigen::Dynamic, 1> boundary;
  explicit Target(const Grid& grid)
      : points(deform(grid.vertices)),
        normals(geometry::vertex_normals(points, grid.faces)),
        index(points),
        boundary(geometry::boundary_vertex_mask(grid.faces, points.rows())) {}
  // Nonrigid ICP of a template onto this target, without landmarks.
  registration::Correspondences nicp(const Eigen::MatrixX3d& start, const Eigen::MatrixXi& faces,
                                     const registration::NicpOptions& options,
                                     registration::NicpReport* report) const {
    return registration::nonrigid_icp(start, faces, index, points, normals, boundary,
                                      Eigen::VectorXi(0), Eigen::MatrixX3d(0, 3),
                                      Eigen::VectorXd(0), options, report);
  }
};

TEST(FitNonrigidIcp, PerVertexAndGraphModesFollowADeformation) {
  const Grid grid = bumpy_grid(40, 40);
  const Target t(grid);
  const auto& boundary = t.boundary;
  for (int nodes : {2000, 150}) {  // >= V: per-vertex transforms; else a deformation graph
    registration::NicpOptions options;
    options.max_nodes = nodes;
    registration::NicpReport report;
    const registration::Correspondences c = t.nicp(grid.vertices, grid.faces, options, &report);
    EXPECT_EQ(report.nodes, std::min(nodes, 1600));
    EXPECT_GT(report.inlier_fraction, 0.85);
    EXPECT_LT(report.rms, 0.01);
    for (Eigen::Index i = 0; i < c.weights.size(); ++i) {
      if (boundary[c.target_indices[i]]) EXPECT_EQ(c.weights[i], 0.0);
    }
  }
}

// A later call given the first call's graph uses it (no graph cost) and fits as well as one that
// builds its own; a graph made for other triangles is ignored (built anew), not misused.
TEST(FitNonrigidIcp, GraphOfAnEarlierCallIsReused) {
  const Grid grid = bumpy_grid(30, 30);
  const Target t(grid);
  auto run = [&](const Eigen::MatrixX3d& start, const Eigen::MatrixXi& faces,
                 registration::NicpOptions options, registration::NicpReport* report) {
    options.max_nodes = 120;
    return t.nicp(start, faces, options, report);
  };
  registration::NicpReport first;
  run(grid.vertices, grid.faces, {}, &first);
  ASSERT_TRUE(first.graph);
  // A second start, moved a little: with the first graph, and with its own.
  Eigen::MatrixX3d moved = grid.vertices;
  moved.col(2) += 0.02 * moved.col(0).array().square().matrix();
  registration::NicpOptions reuse;
  reuse.graph = first.graph;
  registration::NicpReport again;
  const registration::Correspondences a = run(moved, grid.faces, reuse, &again);
  EXPECT_EQ(again.graph, first.graph);
  EXPECT_LT(again.graph_ms, first.graph_ms);
  registration::NicpReport own;
  const registration::Correspondences b = run(moved, grid.faces, {}, &own);
  EXPECT_NE(own.graph, first.graph);
  EXPECT_LT((a.deformed - b.deformed).rowwise().norm().mean(), 0.01);
  EXPECT_LT(own.rms, 0.01);
  EXPECT_LT(again.rms, 0.01);
  // Other triangles (one face dropped): the given graph does not fit and is not used.
  const Eigen::MatrixXi fewer = grid.faces.topRows(grid.faces.rows() - 1);
  registration::NicpReport other;
  run(grid.vertices, fewer, reuse, &other);
  EXPECT_NE(other.graph, first.graph);
}

TEST(FitMeshEdges, OuterBoundaryRingsCountFromTheLongestLoopNotAHole) {
  // A 9 x 9 grid with the centre cell's two triangles cut out: a 4-edge hole inside the 32-edge
  // outline. Rings count grid steps from the outline; the hole's corners keep theirs (3 and 4),
  // not 0.
  const Grid grid = bumpy_grid(9, 9);
  Eigen::MatrixXi faces(grid.faces.rows() - 2, 3);
  const int centre = 2 * (3 * 8 + 3);  // the first triangle of the cell (3, 3)-(4, 4)
  faces << grid.faces.topRows(centre), grid.faces.bottomRows(grid.faces.rows() - centre - 2);
  ASSERT_EQ(geometry::boundary_edges(faces, 81).rows(), 36);
  const Eigen::VectorXi ring = geometry::outer_boundary_rings(faces, 81);
  for (int j = 0; j < 9; ++j)
    for (int i = 0; i < 9; ++i)
      EXPECT_EQ(ring[j * 9 + i], std::min(std::min(i, 8 - i), std::min(j, 8 - j)))
          << i << ", " << j;
}

TEST(FitNonrigidIcp, PairsBeyondEpsilonHaveZeroWeight) {
  const Grid grid = bumpy_grid(20, 20);
  Eigen::MatrixX3d target = grid.vertices;
  target.col(2).array() += 0.2;  // the whole target 0.2 away
  const geometry::PointCloudIndex index(target);
  registration::NicpOptions options;
  options.max_distance = 0.1;
  const registration::Correspondences c = registration::closest_correspondences(
      grid.vertices, grid.faces, index, target, Eigen::MatrixX3d(0, 3),
      Eigen::Matrix<bool, Eigen::Dynamic, 1>(0), Eigen::VectorXd(0), options);
  EXPECT_EQ(c.weights.sum(), 0.0);
  options.max_distance = 0.3;
  const registration::Correspondences d = registration::closest_correspondences(
      grid.vertices, grid.faces, index, target, Eigen::MatrixX3d(0, 3),
      Eigen::Matrix<bool, Eigen::Dynamic, 1>(0), Eigen::VectorXd(0), options);
  EXPECT_EQ(d.weights.sum(), static_cast<double>(grid.vertices.rows()));
}

}  // namespace

namespace {

// Samples of a shape symmetric about x = 0.3, one on the plane, one without a mirror partner.
Eigen::MatrixX3d symmetric_samples() {
  Eigen::MatrixX3d p(6, 3);
  p << 0.3, 0, 0,  // on the plane
      1.3, 1, 0,   // pair (1, 2)
      -0.7, 1, 0,  //
      0.8, 2, 1,   // pair (3, 4)
      -0.2, 2, 1,  //
      2.0, 5, 5;   // no partner
  return p;
}

}  // namespace

TEST(FitMirrorTargets, FindsMirrorPairsAcrossTheGivenPlane) {
  const Eigen::VectorXi m = registration::sample_mirrors(symmetric_samples(), 0.3, 1e-9);
  ASSERT_EQ(m.size(), 6);
  EXPECT_EQ(m(0), 0);
  EXPECT_EQ(m(1), 2);
  EXPECT_EQ(m(2), 1);
  EXPECT_EQ(m(3), 4);
  EXPECT_EQ(m(4), 3);
  EXPECT_EQ(m(5), -1);
  // Across another plane nothing pairs up (an asymmetric model gets no mirrored targets).
  const Eigen::VectorXi none = registration::sample_mirrors(symmetric_samples(), 0.0, 1e-3);
  EXPECT_EQ((none.array() >= 0).count(), 0);
}

TEST(FitMirrorTargets, OnlySamplesWithoutDataGetTheirMirrorsReflectedCorrection) {
  const Eigen::VectorXi m = registration::sample_mirrors(symmetric_samples(), 0.3, 1e-9);
  const Eigen::MatrixX3d surface = Eigen::MatrixX3d::Random(6, 3);
  Eigen::MatrixX3d targets = Eigen::MatrixX3d::Random(6, 3);
  const Eigen::MatrixX3d before = targets;
  Eigen::VectorXd weights(6);
  weights << 0, 1, 0, 0, 0, 0;  // 2's mirror was seen; 3 and 4 both missing; 0 on the plane
  EXPECT_EQ(registration::add_mirrored_targets(m, 0.25, surface, targets, weights), 1);
  EXPECT_DOUBLE_EQ(weights(2), 0.25);
  // Sample 2 moves as its mirror 1 is asked to, reflected in x.
  EXPECT_DOUBLE_EQ(targets(2, 0) - surface(2, 0), -(before(1, 0) - surface(1, 0)));
  EXPECT_DOUBLE_EQ(targets(2, 1) - surface(2, 1), before(1, 1) - surface(1, 1));
  EXPECT_DOUBLE_EQ(targets(2, 2) - surface(2, 2), before(1, 2) - surface(1, 2));
  for (int j : {0, 1, 3, 4, 5}) EXPECT_TRUE(targets.row(j) == before.row(j)) << j;
  EXPECT_EQ(weights(0) + weights(3) + weights(4) + weights(5), 0);
  EXPECT_EQ(weights(1), 1);  // real data are never replaced
  // Weight 0 leaves everything as it was; a weight outside [0, 1] is an error.
  Eigen::VectorXd w2(6);
  w2 << 0, 1, 0, 0, 0, 0;
  Eigen::MatrixX3d t2 = before;
  EXPECT_EQ(registration::add_mirrored_targets(m, 0.0, surface, t2, w2), 0);
  EXPECT_TRUE(t2 == before);
  EXPECT_THROW(registration::add_mirrored_targets(m, 1.5, surface, t2, w2), tsplinemm::Error);
}

TEST(FitMirrorTargets, MissingSideIsTheSeenSideReflectedInTheScansOwnPlane) {
  // Samples symmetric about x = 0; the "scan" is that shape moved by a rigid transform, so its
  // symmetry plane is tilted and off-centre; one side is partly missing.
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  const int half = 200;
  Eigen::MatrixX3d samples(2 * half, 3);
  for (int k = 0; k < half; ++k) {
    samples.row(k) << 0.1 + std::abs(u(rng)), u(rng), 0.3 * u(rng);
    samples.row(half + k) << -samples(k, 0), samples(k, 1), samples(k, 2);
  }
  const Eigen::VectorXi mirror = registration::sample_mirrors(samples, 0.0, 1e-12);
  ASSERT_EQ((mirror.array() < 0).count(), 0);
  registration::Similarity pose;
  pose.rotation =
      Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.3, 1, 0.2).normalized()).toRotationMatrix();
  pose.translation = Eigen::Vector3d(2, -1, 0.5);
  const Eigen::MatrixX3d truth = pose.apply(samples);
  Eigen::MatrixX3d targets = truth;
  Eigen::VectorXd weights = Eigen::VectorXd::Ones(2 * half);
  for (int k = 0; k < half / 2; ++k) {
    weights(k) = 0;
    targets.row(k).setZero();
  }
  const Eigen::MatrixX3d surface = Eigen::MatrixX3d::Zero(2 * half, 3);  // not used with a plane
  EXPECT_EQ(registration::add_mirrored_targets(mirror, 0.5, surface, targets, weights), half / 2);
  EXPECT_LT((targets - truth).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_DOUBLE_EQ(weights.head(half / 2).maxCoeff(), 0.5);
  EXPECT_DOUBLE_EQ(weights.tail(2 * half - half / 2).minCoeff(), 1.0);
}

namespace {

// A face-like height field over [-1, 1]^2 in eye-corner distances, seen from +z: the nose tip at
// the origin, the lip line (a narrow crease between the lips) 0.38 below it, the mentolabial
// sulcus 0.58 below, on a gently curved face; sampled every `spacing`. With `shallow_crease` the
// lips are two bumps (0.33 and 0.45 below the tip) that meet in a valley 0.39 below it, shallower
// than a deeper sulcus.
double profile_height(double x, double y, bool shallow_crease = false) {
  const auto g = [](double t, double s) { return std::exp(-t * t / (2 * s * s)); };
  const double nose = 0.25 * g(x, 0.06) * g(y, 0.06);
  const double lips =
      g(x, 0.15) *
      (shallow_crease
           ? 0.03 * g(y + 0.33, 0.035) + 0.03 * g(y + 0.45, 0.035) - 0.05 * g(y + 0.58, 0.02)
           : 0.06 * g(y + 0.38, 0.09) - 0.03 * g(y + 0.38, 0.012) - 0.03 * g(y + 0.58, 0.02));
  return nose + lips - 0.3 * y * y - 0.5 * x * x;
}

Eigen::MatrixX3d profile_face(double spacing, bool shallow_crease = false) {
  const int n = static_cast<int>(std::lround(2 / spacing)) + 1;
  Eigen::MatrixX3d p(n * n, 3);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const double x = -1 + spacing * i, y = -1 + spacing * j;
      p.row(j * n + i) << x, y, profile_height(x, y, shallow_crease);
    }
  return p;
}

TEST(FitScanFeatures, FindTheNoseTipAndTheLipLineNearAMisplacedFit) {
  fit::FaceFrame frame;  // x, y, z as the height field's, the eye distance 1
  frame.eye = 1;
  const Eigen::MatrixX3d face = profile_face(0.005);
  for (const Eigen::Vector3d fitted_tip :
       {Eigen::Vector3d(0, 0, 0.2), Eigen::Vector3d(0.1, -0.3, 0)}) {
    const fit::ScanFeatures found = fit::detect_scan_features(face, frame, fitted_tip);
    ASSERT_TRUE(found.nose_tip && found.lip_line_below_nose);
    EXPECT_LT(found.nose_tip->head<2>().norm(), 0.006);
    EXPECT_NEAR(*found.lip_line_below_nose, 0.38, 0.01);
  }
  // Closed lips meeting in a crease shallower than the sulcus below: the crease between the
  // lips' convexities, not the sulcus.
  const fit::ScanFeatures shallow =
      fit::detect_scan_features(profile_face(0.005, true), frame, {0, 0, 0.2});
  ASSERT_TRUE(shallow.lip_line_below_nose);
  EXPECT_NEAR(*shallow.lip_line_below_nose, 0.39, 0.01);
  // Its upper lip's apex: the upper bump's top, 0.33 below the tip (not the nose's slope above).
  ASSERT_TRUE(shallow.upper_lip);
  EXPECT_NEAR(shallow.upper_lip->y(), -0.33, 0.015);
  EXPECT_NEAR(shallow.upper_lip->x(), 0, 0.006);
  // A hole in the band one step below the tip that shows a point far behind the surface (as a
  // scanner's hole shows the nostril's wall): a dip in the profile, not the subnasale.
  std::vector<Eigen::Index> kept;
  for (Eigen::Index i = 0; i < face.rows(); ++i)
    if (!(std::abs(face(i, 0)) < 0.05 && face(i, 1) < -0.06 && face(i, 1) > -0.07))
      kept.push_back(i);
  Eigen::MatrixX3d holed(kept.size() + 1, 3);
  for (size_t k = 0; k < kept.size(); ++k) holed.row(k) = face.row(kept[k]);
  holed.row(kept.size()) << 0, -0.065, -0.15;
  const fit::ScanFeatures dipped = fit::detect_scan_features(holed, frame, {0, 0, 0.2});
  ASSERT_TRUE(dipped.lip_line_below_nose);
  EXPECT_NEAR(*dipped.lip_line_below_nose, 0.38, 0.01);
  // A scan too coarse for the crease: the nose tip, no lip line; no points: nothing.
  const fit::ScanFeatures coarse = fit::detect_scan_features(profile_face(0.04), frame, {0, 0, 0});
  EXPECT_TRUE(coarse.nose_tip && !coarse.lip_line_below_nose && !coarse.upper_lip);
  EXPECT_FALSE(fit::detect_scan_features(Eigen::MatrixX3d(0, 3), frame, {0, 0, 0}).nose_tip);
}

TEST(FitScanFeatures, TheSubnasaleAndTheLipLineArePointsOfTheProfileInTheScansFrame) {
  // The height field turned, scaled to mm and moved: the points found come back in that frame,
  // on the surface, on the midline, at the heights found.
  const Eigen::Matrix3d turn =
      Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.2, 1, 0.1).normalized()).toRotationMatrix();
  const double scale = 80;
  const Eigen::Vector3d shift(5, -3, 100);
  const Eigen::MatrixX3d scan =
      ((scale * profile_face(0.005)) * turn.transpose()).rowwise() + shift.transpose();
  fit::FaceFrame frame;
  frame.axes = turn.transpose();  // rows: the field's x, y, z in the scan's frame
  frame.eye = scale;
  const fit::ScanFeatures found = fit::detect_scan_features(
      scan, frame, scale * turn * Eigen::Vector3d(0.02, -0.01, 0.2) + shift);
  ASSERT_TRUE(found.subnasale && found.lip_line && found.lip_line_below_nose && found.upper_lip);
  const auto local = [&](const Eigen::Vector3d& p) -> Eigen::Vector3d {
    return turn.transpose() * (p - shift) / scale;
  };
  const Eigen::Vector3d line = local(*found.lip_line), below_nose = local(*found.subnasale);
  EXPECT_NEAR(line.x(), 0, 0.01);
  EXPECT_NEAR(line.y(), -*found.lip_line_below_nose, 0.006);
  EXPECT_NEAR(line.y(), -0.38, 0.015);
  EXPECT_NEAR(line.z(), profile_height(line.x(), line.y()), 0.01);  // a step's front-most point
  EXPECT_NEAR(below_nose.x(), 0, 0.01);
  EXPECT_GT(below_nose.y(), -0.3);
  EXPECT_LT(below_nose.y(), -0.05);
  EXPECT_NEAR(below_nose.z(), profile_height(below_nose.x(), below_nose.y()), 0.01);
  // The upper lip's apex between the two, on the surface.
  const Eigen::Vector3d apex = local(*found.upper_lip);
  EXPECT_NEAR(apex.x(), 0, 0.01);
  EXPECT_LT(apex.y(), below_nose.y() - 0.05);
  EXPECT_GT(apex.y(), line.y() + 0.01);
  EXPECT_NEAR(apex.z(), profile_height(apex.x(), apex.y()), 0.01);
}

TEST(FitScanFeatures, FaceFrameFromTheLandmarks) {
  const fit::FaceFrame f =
      fit::face_frame({-1, 0, 0}, {1, 0, 0}, {-0.5, -1, 0}, {0.5, -1, 0}, {0, -0.5, 0.6});
  EXPECT_DOUBLE_EQ(f.eye, 2);
  EXPECT_TRUE(f.axes.isApprox(Eigen::Matrix3d::Identity(), 1e-12));
  EXPECT_EQ(fit::face_frame({0, 0, 0}, {0, 0, 0}, {0, -1, 0}, {0, -1, 0}, {0, 0, 1}).eye, 0);
}

// A 41 x 41 grid on [-1, 1]^2 facing +Z with a groove z = -0.3 exp(-(x / 0.08)^2) along y: the
// groove's floor is a crease, the flat sides are not.
Grid grooved_grid() {
  Grid g = bumpy_grid(41, 41);
  for (Eigen::Index v = 0; v < g.vertices.rows(); ++v) {
    const double x = g.vertices(v, 0);
    g.vertices(v, 2) = -0.3 * std::exp(-(x / 0.08) * (x / 0.08));
  }
  return g;
}

TEST(FitCreaseTargets, TheGroovesFloorIsACreaseAndTheFlatIsNot) {
  const Grid g = grooved_grid();
  const int centre = 20 * 41 + 20;  // (0, 0), on the groove's floor
  const fit::Creases creases = fit::find_creases(g.vertices, g.faces, centre,
                                                 static_cast<int>(g.vertices.rows()), 0.15, 0.08);
  ASSERT_FALSE(creases.samples.empty());
  for (const int j : creases.samples) EXPECT_LT(std::abs(g.vertices(j, 0)), 0.2) << j;
  EXPECT_NE(std::find(creases.samples.begin(), creases.samples.end(), centre),
            creases.samples.end());
  // The same grid with the groove turned into a ridge has none on it (its feet are creases).
  Grid ridge = g;
  ridge.vertices.col(2) *= -1;
  const fit::Creases none = fit::find_creases(ridge.vertices, ridge.faces, centre,
                                              static_cast<int>(ridge.vertices.rows()), 0.15, 0.08);
  for (const int j : none.samples) EXPECT_GT(std::abs(ridge.vertices(j, 0)), 0.06) << j;
  // Only the first `candidates` samples are looked at.
  EXPECT_TRUE(fit::find_creases(g.vertices, g.faces, centre, 10, 0.15, 0.08).samples.empty());
}

TEST(FitCreaseTargets, ABridgesTargetInFrontOfACreaseIsBroughtBackToTheDepth) {
  const Grid g = grooved_grid();
  const int centre = 20 * 41 + 20, flat = 20 * 41 + 2;
  fit::Creases creases = fit::find_creases(g.vertices, g.faces, centre,
                                           static_cast<int>(g.vertices.rows()), 0.15, 0.08);
  creases.samples.push_back(flat);  // a crease sample whose target lies behind it, below
  const Eigen::Index n = g.vertices.rows();
  Eigen::MatrixX3d targets = g.vertices;
  targets(centre, 2) = 0.0;  // on a bridge over the groove, 0.3 in front
  targets(flat, 2) = -0.2;   // behind the surface
  const Eigen::VectorXi target_index = Eigen::VectorXi::LinSpaced(n, 0, static_cast<int>(n) - 1);
  const Eigen::VectorXd weights = Eigen::VectorXd::Ones(n);
  std::vector<double> longest = fit::longest_vertex_edges(g.vertices, g.faces);
  EXPECT_NEAR(fit::median_edge_length(g.vertices, g.faces), 0.05, 0.03);
  Eigen::MatrixX3d capped = targets;
  // Every target counts as on a bridge (bridge length 0): the crease's moves back to 0.05 in front.
  fit::cap_crease_targets(creases, g.vertices, g.faces, target_index, weights, longest, 0, 0.05,
                          capped);
  EXPECT_NEAR(capped(centre, 2), g.vertices(centre, 2) + 0.05, 1e-9);
  EXPECT_NEAR(capped(centre, 0), 0.0, 1e-9);
  EXPECT_EQ(capped.row(flat), targets.row(flat));  // behind: left as it is
  // Other samples are not creases and keep their targets.
  capped.row(centre) = targets.row(centre);
  EXPECT_EQ(capped, targets);
  // A target whose scan vertex has no edge longer than the bridge length is the scan's own crease.
  Eigen::MatrixX3d kept = targets;
  fit::cap_crease_targets(creases, g.vertices, g.faces, target_index, weights, longest,
                          longest[centre] + 1, 0.05, kept);
  EXPECT_EQ(kept, targets);
  // Nor is a target with no weight moved.
  Eigen::VectorXd unweighted = weights;
  unweighted(centre) = 0;
  fit::cap_crease_targets(creases, g.vertices, g.faces, target_index, unweighted, longest, 0, 0.05,
                          kept);
  EXPECT_EQ(kept, targets);
  // Nor are a point cloud's (no edges: no bridges).
  fit::cap_crease_targets(creases, g.vertices, g.faces, target_index, weights, {}, 0, 0.05, kept);
  EXPECT_EQ(kept, targets);
}

TEST(FitCreaseTargets, OnlyTheListedSamplesPairsOnLongEdgesAreDropped) {
  const Eigen::VectorXi target_indices = (Eigen::VectorXi(5) << 0, 1, 2, 3, 1).finished();
  const std::vector<double> longest = {0.5, 2.0, 0.9, 3.0};  // per scan vertex
  Eigen::VectorXd weights = (Eigen::VectorXd(5) << 1, 1, 1, 0, 1).finished();
  // Samples 0-3 are listed: 1 is on a long edge, 3 is on one but has no pair; 4 is not listed.
  fit::drop_bridged_pairs({0, 1, 2, 3}, target_indices, longest, 1.0, weights);
  EXPECT_EQ(weights, (Eigen::VectorXd(5) << 1, 0, 1, 0, 1).finished());
  // A point cloud (no edges) keeps every pair.
  Eigen::VectorXd cloud = Eigen::VectorXd::Ones(5);
  fit::drop_bridged_pairs({0, 1, 2, 3}, target_indices, {}, 1.0, cloud);
  EXPECT_EQ(cloud, Eigen::VectorXd::Ones(5));
}

}  // namespace
