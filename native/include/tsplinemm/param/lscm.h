#pragma once
// Least squares conformal maps (Levy, Petitjean, Ray, Maillot, SIGGRAPH 2002): flattens a
// disc-like triangle or quad mesh onto the plane with two pinned vertices. The T-spline face model
// (Peng et al. 2017, Sec. 3.1.1) pins the outer eye corners and builds its T-mesh on this map.
#include <Eigen/Core>

namespace tsplinemm::param {

/// The triangles LSCM works on: triangles as given, quads (q0 q1 q2 q3) split into two triangles
/// along their shorter diagonal (q0-q2 or q1-q3; q0-q2 on a tie). Orientation is kept.
/// @param vertices V x 3 positions (used only to compare diagonal lengths)
/// @param faces    F x 3 triangles or F x 4 quads, 0-based vertex indices
/// @return         T x 3 triangles, T = F for triangles and 2F for quads, face f giving rows 2f,
/// 2f+1
/// @throws tsplinemm::Error if faces is not F x 3 or F x 4 or an index is out of range
Eigen::MatrixXi lscm_triangles(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces);

/// Least squares conformal map of a mesh to the plane (Levy et al. 2002, Sec. 3, the discrete
/// Cauchy-Riemann residual): minimises sum_T |sum_j W_j U_j|^2 / (2 A_T) over the uv
/// coordinates U of all vertices except the two pins, solved by sparse normal equations (LDLT).
/// Zero-area triangles are skipped. uv orientation follows the vertex order (counter-clockwise
/// about the right-hand normal stays counter-clockwise).
/// @param vertices V x 3 positions, finite
/// @param faces    F x 3 triangles or F x 4 quads (split as in lscm_triangles), 0-based; every
///                 vertex must be used, and the mesh must be one edge-connected, manifold,
///                 consistently oriented piece with a boundary (a disc-like patch such as a face)
/// @param pin_a    index of the first pinned vertex (Peng et al.: one outer eye corner)
/// @param pin_b    index of the second pinned vertex, different from pin_a
/// @param uv_a     where pin_a lands in the plane
/// @param uv_b     where pin_b lands in the plane, different from uv_a
/// @return         V x 2 uv coordinates; rows pin_a and pin_b equal uv_a and uv_b exactly
/// @throws tsplinemm::Error on empty or non-finite input, bad indices or pins, unused vertices,
///         a disconnected, non-manifold, inconsistently oriented or closed mesh, or vertices (or
///         the whole mesh) with no non-degenerate area
Eigen::MatrixX2d lscm(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces, int pin_a,
                      int pin_b, const Eigen::Vector2d& uv_a = Eigen::Vector2d(0, 0),
                      const Eigen::Vector2d& uv_b = Eigen::Vector2d(1, 0));

/// How far a parameterisation is from conformal and from area preserving, per triangle of
/// lscm_triangles(vertices, faces) and summarised. Summaries are weighted by 3D triangle area and
/// skip triangles that are degenerate in 3D (their per-triangle entries are NaN).
struct LscmDistortion {
  Eigen::MatrixXi triangles;  ///< T x 3, the triangles measured (quads split as lscm splits them)
  /// Mean over the 3 corners of |uv angle - 3D angle|, radians (0 = angles kept).
  Eigen::VectorXd angle_error;
  /// Quasi-conformal ratio sigma_max / sigma_min of the 3D -> uv Jacobian (1 = conformal,
  /// infinity when the uv triangle is degenerate).
  Eigen::VectorXd conformal_error;
  /// 3D area / signed uv area (negative for flipped triangles, infinity for zero uv area).
  Eigen::VectorXd area_ratio;
  /// Per triangle: the uv triangle has the opposite orientation of the 3D one.
  Eigen::Matrix<bool, Eigen::Dynamic, 1> flipped;

  double mean_angle_error = 0;      ///< radians, area weighted
  double max_angle_error = 0;       ///< radians
  double mean_conformal_error = 0;  ///< area weighted, >= 1
  double max_conformal_error = 0;
  /// Total 3D area / total |uv| area: the overall scale, which the statistics below divide out
  /// (infinity, and the statistics NaN, when the uv map has no area at all).
  double area_ratio_total = 0;
  /// Statistics of area_ratio / area_ratio_total (1 everywhere = area preserving up to scale);
  /// flipped triangles enter with their negative ratio.
  double area_ratio_min = 0, area_ratio_max = 0;
  double area_ratio_mean = 0, area_ratio_stddev = 0;  ///< area weighted
  int flipped_count = 0;                              ///< triangles with flipped == true
  int degenerate_count = 0;  ///< triangles with zero 3D area, left out of every statistic
};

/// Measures angle and area distortion of any uv map of a mesh (LSCM or another one), so
/// parameterisations can be compared on the same triangles.
/// @param vertices V x 3 positions, finite
/// @param faces    F x 3 triangles or F x 4 quads, 0-based (split as in lscm_triangles)
/// @param uv       V x 2 uv coordinates, finite
/// @throws tsplinemm::Error on empty or non-finite input, mismatched sizes or bad indices
LscmDistortion lscm_distortion(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
                               const Eigen::MatrixX2d& uv);

}  // namespace tsplinemm::param
