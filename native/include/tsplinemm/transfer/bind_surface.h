#pragma once
// Binding of any mesh to a surface (the fitted head): each target vertex p to its closest
// surface point x(u) (a triangle and barycentric coordinates) and the offset r = p - x(u), with
// a weight that fades from 1 to 0 over a band of distances (hair, shoulders do not move). A
// triangle is a candidate only where its normal agrees with the target vertex's (an upper lip's
// underside never takes the lower lip's top). Near the mouth and eye openings the surface
// vertices carry a side label (transfer/opening_sides.h): each target vertex binds to one side
// of its opening, the side its target-mesh neighbours mostly bind to where both sides are
// about as near, so an opening's two rims never share a lip or a lid.
#include <Eigen/Core>

namespace tsplinemm::transfer {

/// How bind_to_surface binds.
struct BindOptions {
  /// Full motion up to this distance from the surface (surface units); 0: 5 % of the surface's
  /// bounding-box diagonal.
  double full_distance = 0;
  /// No motion from this distance on, a smoothstep between (surface units); 0: 15 % of the
  /// surface's bounding-box diagonal. Must exceed full_distance.
  double zero_distance = 0;
  /// Surface triangles whose normal differs from the target vertex's by more (degrees) are no
  /// candidates, unless no nearby triangle agrees (target normals: the target's own winding, or
  /// its reverse when most vertices disagree with the surface).
  double max_normal_angle = 75;
  /// Nearest surface vertices whose triangles are the candidates of a target vertex (8-256).
  int candidates = 24;
  /// Passes of the side vote over the target's edges near the openings (0: none).
  int side_passes = 4;
  /// A target vertex takes its neighbours' side when that side's candidate is at most this much
  /// farther than its own (fraction of full_distance): only where both rims are about as near.
  double side_slack = 0.05;
};

/// Where each target vertex is bound.
struct SurfaceBinding {
  Eigen::VectorXi triangle;      ///< V_t surface triangle (row of the surface's faces)
  Eigen::MatrixX3d barycentric;  ///< V_t x 3 its barycentric coordinates
  Eigen::MatrixX3d offset;       ///< V_t x 3 target vertex minus its surface point
  Eigen::VectorXd distance;      ///< V_t |offset|
  Eigen::VectorXd weight;        ///< V_t falloff weight, 1 (full motion) to 0 (none)
  Eigen::VectorXi side;          ///< V_t side label of the bound point (0: not at an opening)
};

/// What a binding found.
struct BindReport {
  int target_vertices = 0;
  int bound = 0;                  ///< vertices with weight > 0
  int full = 0;                   ///< vertices with weight 1
  double bound_fraction = 0;      ///< bound / target_vertices
  double max_distance = 0;        ///< largest distance of a bound vertex
  double mean_distance = 0;       ///< mean distance of the bound vertices
  int normal_fallbacks = 0;       ///< bound vertices no nearby triangle agreed with in normal
  int side_changes = 0;           ///< vertices the side vote moved to the other rim
  bool reversed_normals = false;  ///< the target's winding was taken reversed
  double full_distance = 0, zero_distance = 0;  ///< the distances used
  double ms = 0;
};

/// The binding and its report.
struct BindResult {
  SurfaceBinding binding;
  BindReport report;
};

/// Binds a target mesh (or point cloud) to a surface.
/// @param surface_vertices  S x 3
/// @param surface_faces     F x 3 triangles
/// @param surface_sides     S side labels (opening_sides), or empty: no openings
/// @param target_vertices   V_t x 3, in the surface's frame
/// @param target_faces      T x 3 triangles (normals and the side vote), or empty (a point
///                          cloud: closest points only)
/// @throws tsplinemm::Error for bad sizes, indices, non-finite values or options.
BindResult bind_to_surface(const Eigen::MatrixX3d& surface_vertices,
                           const Eigen::MatrixXi& surface_faces,
                           const Eigen::VectorXi& surface_sides,
                           const Eigen::MatrixX3d& target_vertices,
                           const Eigen::MatrixXi& target_faces, const BindOptions& options = {});

/// The falloff weight at a distance: 1 up to full, 0 from zero on, 1 - smoothstep between.
double falloff_weight(double distance, double full, double zero);

}  // namespace tsplinemm::transfer
