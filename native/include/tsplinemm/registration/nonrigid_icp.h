#pragma once
// Optimal-step nonrigid ICP (Amberg, Romdhani, Vetter, "Optimal step nonrigid ICP algorithms for
// surface registration", CVPR 2007): a template triangle mesh is deformed onto a target point set
// by affine transforms X_k that minimise
//   E(X) = 1/n sum_i w_i^2 |x_i(X) - u_i|^2 + alpha^2 sum_(k,l) |G (X_k - X_l)|^2
//          + beta^2 / L sum_l |x_l(X) - p_l|^2,   G = diag(1, 1, 1, gamma),
// for a decreasing stiffness schedule alpha, re-pairing every template vertex with its closest
// target point u_i between solves. Pairs get w_i = 0 beyond a distance epsilon, at target boundary
// vertices and where normals disagree, so missing data is handled (Amberg et al.; Peng et al.
// 2017, Sec. 3.3.3).
//
// The transforms live on the nodes of a deformation graph (Sumner, Schmid, Pauly, "Embedded
// deformation for shape manipulation", SIGGRAPH 2007): up to max_nodes template vertices chosen
// by farthest-point sampling, each vertex blending its nearest nodes, nodes linked when their
// geodesic regions touch. With max_nodes >= V every vertex is a node and this is exactly Amberg's
// per-vertex formulation with the mesh edges as the stiffness graph; the graph keeps a 10k-vertex
// template fast (the per-vertex system, 4 V unknowns, is costly to factorise). All
// coordinates are normalised by the template's centroid and RMS radius, so the options are unit
// free. The sparsity pattern is fixed: it is analysed once, each stiffness step (or change of
// weights) only refactorises numerically (by 4 x 4 node blocks, geometry/block_cholesky.h), and
// inner iterations with unchanged weights only re-solve.
#include <Eigen/Core>
#include <memory>
#include <vector>

#include "tsplinemm/geometry/kdtree.h"

namespace tsplinemm::registration {

/// The deformation graph of a template (nodes, node edges, per-vertex blending weights) and the
/// block pattern of its normal equations. They depend only on the template's triangles and the
/// shape it was built on, so a template deformed again and again (every round of a scan fit)
/// passes the first call's graph (NicpReport::graph) to the later ones (NicpOptions::graph).
struct NicpGraph;

/// Options of nonrigid_icp.
struct NicpOptions {
  /// Stiffness schedule alpha, decreasing (normalised units: alpha = 1 keeps the template nearly
  /// affine, 0.01 lets it follow the target closely).
  std::vector<double> stiffness = {1.0, 0.5, 0.25, 0.1, 0.05, 0.02};
  /// Most closest-point iterations per stiffness step; 3 by default.
  int max_inner_iterations = 3;
  /// An inner loop stops when the RMS change of the transforms falls below this; 1e-3.
  double inner_tolerance = 1e-3;
  /// Weight of the translation part in the stiffness, Amberg's gamma; 1 by default.
  double gamma = 1.0;
  /// Landmark weight beta (per landmark, relative to the data term); 1 by default.
  double landmark_weight = 1.0;
  /// Scale beta with alpha / alpha_0 so landmarks guide the stiff start and fade, as Amberg et al.
  /// suggest for the landmark term; true by default.
  bool fade_landmarks = true;
  /// epsilon, the largest distance of a valid pair (target units); 0 (default): use
  /// max_distance_relative.
  double max_distance = 0;
  /// epsilon as a fraction of the template's bounding-box diagonal; 0.05 by default.
  double max_distance_relative = 0.05;
  /// Pairs whose normals differ by more than this angle get w = 0 (when the target has
  /// normals); 60 by default, >= 180 disables.
  double max_normal_angle_degrees = 60;
  /// A vertex whose closest target point fails the normal test is paired with the nearest of
  /// this many closest points that passes it and whose normal its offset is within that angle
  /// of (the closest compatible point); 0 (default) or 1: none. A vertex whose closest point is
  /// on the target's boundary with its offset within 15° of that point's tangent plane (past the
  /// scan's edge, as where a crop ends short of the template) searches not.
  int compatible_neighbors = 0;
  /// The compatible point is searched for only by template vertices within this many edge rings
  /// of the template's outer boundary (geometry::outer_boundary_rings: where the template ends
  /// and a scan goes on, at the neck and ears; not at holes such as the eyes and mouth, nor over
  /// closed surface such as the nostrils, where a scan bridges what the template's walls hide);
  /// 3 by default (about one deformation-graph node spacing on a face); < 0: every vertex.
  int compatible_boundary_rings = 3;
  /// The normal test's angle for template vertices within edge_normal_rings of its outer
  /// boundary (where the template ends and a scan goes on, at the neck); 0 (default): the
  /// same test as everywhere (max_normal_angle_degrees).
  double edge_normal_angle_degrees = 0;
  /// Edge rings of the template's outer boundary that edge_normal_angle_degrees holds for; 2.
  int edge_normal_rings = 2;
  /// Flip the target normals when most close pairs disagree in sign; true by default.
  bool auto_flip_normals = true;
  /// u_i is the closest target point moved into its tangent plane (the closest point on the
  /// surface to first order) when the target has normals; otherwise the closest point itself.
  bool project_to_tangent_plane = true;
  /// false (default): w is decided by the first closest-point pass of each stiffness step and
  /// kept for its inner iterations, so a step factorises once; a vertex whose pair turns invalid
  /// later in the step is held where it is (target = its current position), one whose pair turns
  /// valid waits for the next step. true: Amberg's scheme verbatim, refactorising whenever w
  /// changes.
  bool reweight_every_iteration = false;
  /// Deformation graph size; >= V gives per-vertex transforms (Amberg's original). 600 by
  /// default (~1 cm spacing on a face; the final T(u_j) are closest points, so finer graphs
  /// change them little and cost ~K^1.5 per factorisation).
  int max_nodes = 600;
  /// Nodes blended per vertex (graph mode); 3 by default (4 nearly doubles the fill).
  int node_neighbors = 3;
  /// Parallel closest-point queries (OpenMP); true by default.
  bool parallel = true;
  /// The graph of an earlier call on this template (NicpReport::graph; same triangles,
  /// max_nodes and node_neighbors); null (default) or not matching: built from this call's
  /// template vertices.
  std::shared_ptr<const NicpGraph> graph;
};

/// What nonrigid_icp did.
struct NicpReport {
  std::vector<int> iterations;  ///< inner iterations per stiffness step
  int nodes = 0;                ///< transforms solved for (graph nodes or vertices)
  int factorizations = 0;       ///< numeric factorisations
  double max_distance = 0;      ///< epsilon used (target units)
  double rms = 0;               ///< RMS |x_i - u_i| over pairs with w = 1 at the end
  double inlier_fraction = 0;   ///< fraction of template vertices with w = 1 at the end
  bool target_normals_flipped = false;
  double graph_ms = 0;                     ///< deformation graph and pattern analysis
  double correspond_ms = 0;                ///< closest points and weights
  double assemble_ms = 0;                  ///< normal equations
  double factorize_ms = 0;                 ///< numeric factorisations
  double solve_ms = 0;                     ///< triangular solves
  double total_ms = 0;                     ///< wall time
  std::shared_ptr<const NicpGraph> graph;  ///< the graph used (for NicpOptions::graph)
};

/// Per-template-vertex correspondences (Peng et al. 2017, Sec. 3.3.3).
struct Correspondences {
  Eigen::MatrixX3d deformed;       ///< V x 3 deformed template S_deformed(u_j)
  Eigen::MatrixX3d points;         ///< V x 3 correspondence points T(u_j) on the target
  Eigen::VectorXd weights;         ///< V, w(u_j): 1 valid, 0 missing
  Eigen::VectorXi target_indices;  ///< V, the closest target point of each deformed vertex
  Eigen::VectorXd distances;       ///< V, |S_deformed(u_j) - T(u_j)|
};

/// Deforms a template onto a target (optimal-step nonrigid ICP) and returns the correspondences.
/// @param template_vertices V x 3 template positions, already roughly aligned to the target
///                          (e.g. by icp_similarity).
/// @param template_faces    F x 3 triangles of the template (F >= 1).
/// @param target            index over target_points.
/// @param target_points     M x 3, the points `target` was built from.
/// @param target_normals    M x 3 unit normals, or empty.
/// @param target_boundary   M flags (vertices on the scan's boundary edges, boundary_vertex_mask),
///                          or empty (point clouds).
/// @param landmark_vertices L template vertex indices with known target positions (may be 0).
/// @param landmark_targets  L x 3 target positions of those vertices.
/// @param vertex_weights    V prior weights >= 0 multiplying w_i (0 excludes a vertex), or empty.
/// @param options           see NicpOptions.
/// @param report            receives iterations and timings when not null.
/// @throws tsplinemm::Error for mismatched sizes, bad indices, non-finite input or bad options.
Correspondences nonrigid_icp(const Eigen::MatrixX3d& template_vertices,
                             const Eigen::MatrixXi& template_faces,
                             const geometry::PointCloudIndex& target,
                             const Eigen::MatrixX3d& target_points,
                             const Eigen::MatrixX3d& target_normals,
                             const Eigen::Matrix<bool, Eigen::Dynamic, 1>& target_boundary,
                             const Eigen::VectorXi& landmark_vertices,
                             const Eigen::MatrixX3d& landmark_targets,
                             const Eigen::VectorXd& vertex_weights, const NicpOptions& options = {},
                             NicpReport* report = nullptr);

/// Correspondences of a surface as it is, without deforming it (Peng et al. 2017, Sec. 3.3.3):
/// T(u_j) = the closest target point of vertex j (tangent-plane projected when enabled), w(u_j) =
/// 1 when closer than epsilon, not at a target boundary vertex, normals compatible and the prior
/// weight positive, else 0. Uses the options' max_distance, max_distance_relative,
/// max_normal_angle_degrees, auto_flip_normals, project_to_tangent_plane and parallel.
/// @param vertices       V x 3 surface points (e.g. the deformed template).
/// @param faces          F x 3 triangles (for the normals), or empty: no normal test.
/// @param target         index over target_points.
/// @param target_points  M x 3.
/// @param target_normals M x 3 or empty.
/// @param target_boundary M flags or empty.
/// @param vertex_weights V prior weights or empty.
/// @param options        see above.
/// @param normals_flipped receives whether the target normals were taken as flipped.
Correspondences closest_correspondences(
    const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
    const geometry::PointCloudIndex& target, const Eigen::MatrixX3d& target_points,
    const Eigen::MatrixX3d& target_normals,
    const Eigen::Matrix<bool, Eigen::Dynamic, 1>& target_boundary,
    const Eigen::VectorXd& vertex_weights, const NicpOptions& options = {},
    bool* normals_flipped = nullptr);

}  // namespace tsplinemm::registration
