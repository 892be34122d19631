#pragma once
// Area-aware local/global parameterisations: as-rigid-as-possible (ARAP; Liu, Zhang, Xu, Gotsman,
// Gortler, "A Local/Global Approach to Mesh Parameterization", SGP 2008) seeded with LSCM, and its
// locally injective, reweighted form for the symmetric Dirichlet energy (SLIM; Rabinovich et al.
// 2017). LSCM (lscm.h) is conformal, so it shrinks tube-like parts exponentially (the ICT-FaceKit
// eyelid strips, deep into the eye sockets, end up far smaller in uv than the rest of the face);
// these maps keep lengths and areas as well as angles, which is what a quad-tree T-mesh
// over the uv (Peng et al. 2017, Sec. 3.1.1) needs to spend its control points evenly.
#include <Eigen/Core>
#include <vector>

namespace tsplinemm::param {

/// What the parameterisation minimises, and how.
enum class ArapEnergy {
  /// The symmetric Dirichlet energy sum_T A_T (|J_T|^2 + |J_T^-1|^2) (4 per unit area for an
  /// isometry; infinite for a collapsed or flipped triangle), minimised by the reweighted
  /// local/global iteration of Rabinovich, Poranne, Panozzo, Sorkine-Hornung, "Scalable Locally
  /// Injective Mappings" (ACM TOG 2017, the ARAP local/global of Liu et al. with per-triangle
  /// weights) from a Tutte embedding, with a line search that never lets a triangle flip. Every
  /// boundary loop but the outer one (the longest in 3D) is closed by a virtual fan of triangles
  /// around its centroid (weighted by cap_weight) while solving, so holes cannot overlap each
  /// other or the rest of the map. Result: no flipped triangles, no overlaps, and tube-like
  /// parts shrunk only as much as they must to fit inside their hole. Needs a disc, possibly
  /// with holes (genus 0) whose boundary loops are simple.
  symmetric_dirichlet,
  /// The ARAP energy sum_T A_T |J_T - R_T|^2 of Liu, Zhang, Xu, Gotsman, Gortler 2008 exactly
  /// as in the paper: LSCM seed, free boundary, one factorisation of the cotangent Laplacian.
  /// Not injective: a tube longer than its hole is wide (the eyelids' and lips' inner strips)
  /// is laid out at full length and folds over the rest of the map.
  arap,
};

struct ArapOptions {
  ArapEnergy energy = ArapEnergy::symmetric_dirichlet;
  /// Most local/global iterations after the seed (0 returns the seed, mapped to the pins).
  int iterations = 100;
  /// Stop early once an iteration lowers the energy by less than this fraction of it
  /// (0 = run until `iterations` or until the energy stops decreasing).
  double tolerance = 1e-5;
  /// symmetric_dirichlet only: weight of the hole-cap triangles relative to the mesh's own
  /// (per unit 3D area); 0 leaves the holes open, and then boundaries may overlap.
  double cap_weight = 1;
  /// Where the two pins land (applied as a final similarity; the map itself is free-boundary).
  Eigen::Vector2d uv_a = Eigen::Vector2d(0, 0);
  Eigen::Vector2d uv_b = Eigen::Vector2d(1, 0);
};

struct ArapResult {
  /// V x 2 uv coordinates; rows pin_a and pin_b equal options.uv_a and options.uv_b exactly.
  Eigen::MatrixX2d uv;
  int iterations = 0;      ///< local/global iterations run
  bool converged = false;  ///< the tolerance (or a stalled energy) stopped the iteration
  /// Energy at the 3D scale after each iteration, entry 0 for the seed. symmetric_dirichlet:
  /// sum w_T (|J_T|^2 + |J_T^-1|^2) / sum w_T over mesh and cap triangles (w_T = weight x area;
  /// 4 = an isometry), the Tutte seed first. arap: sum_T A_T |J_T - R_T|_F^2 / (2 sum_T A_T)
  /// with R_T the rotation closest to J_T (0 = an isometry), the LSCM seed at its best uniform
  /// scale first.
  std::vector<double> energy;
  int holes_capped = 0;  ///< boundary loops closed by caps (symmetric_dirichlet)
};

/// Local/global parameterisation of a mesh to the plane (see ArapEnergy for the two energies).
/// energy = arap is Liu et al. 2008, Sec. 3.2: it alternates a local step, which gives every
/// triangle the rotation closest to the Jacobian of its current uv (analytic 2x2 SVD), with a
/// global step, which solves the cotangent-weighted Poisson system of the energy
/// sum_T sum_edges cot(theta) |(u_i - u_j) - R_T (x_i - x_j)|^2 / 2 for all uv at once; the
/// Laplacian is constant, so it is factored once (sparse Cholesky) and reused; seeded with
/// lscm(vertices, faces, pin_a, pin_b). energy = symmetric_dirichlet (the default) weights the
/// same local/global proxy per triangle (SLIM), so its matrix is refactored each iteration on a
/// pattern analysed once. Local steps run in parallel (OpenMP). The boundary is free; the map
/// is finally moved by the similarity that takes pin_a and pin_b to uv_a and uv_b. Zero-area
/// triangles are skipped. Orientation follows the vertex order, as in lscm.
/// @param vertices V x 3 positions, finite
/// @param faces    F x 3 triangles or F x 4 quads (split as lscm_triangles splits them); the
///                 same mesh requirements as lscm (one edge-connected, manifold, consistently
///                 oriented patch with a boundary, every vertex used)
/// @param pin_a    vertex landing at options.uv_a
/// @param pin_b    vertex landing at options.uv_b, different from pin_a
/// @throws tsplinemm::Error on everything lscm rejects, negative iterations, a negative or
///         non-finite tolerance or cap_weight, non-finite / coincident uv_a and uv_b; with
///         symmetric_dirichlet also on a mesh of genus > 0 or a boundary that touches itself
ArapResult arap(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces, int pin_a,
                int pin_b, const ArapOptions& options = {});

/// arap(...).uv: the ARAP uv map with pin_a at options.uv_a and pin_b at options.uv_b.
Eigen::MatrixX2d arap_parameterisation(const Eigen::MatrixX3d& vertices,
                                       const Eigen::MatrixXi& faces, int pin_a, int pin_b,
                                       const ArapOptions& options = {});

/// Scale-free ARAP residual of any uv map: min over s > 0 of
/// sum_T A_T |s J_T - R_T|_F^2 / (2 sum_T A_T), with J_T the Jacobian 3D -> uv of triangle T
/// and R_T its closest rotation. In [0, 1]; 0 exactly when the map is an isometry up to one
/// global scale (and rigid motion). Zero-area triangles are skipped.
/// @throws tsplinemm::Error on invalid mesh input (as lscm_distortion), mismatched or
///         non-finite uv, or a uv map without area
double arap_residual(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
                     const Eigen::MatrixX2d& uv);

}  // namespace tsplinemm::param
