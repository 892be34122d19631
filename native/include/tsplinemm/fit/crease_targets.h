#pragma once
// Targets at the template's creases (Sec. 3.3.3's correspondences, bounded): a scanner spans a
// crease from outside (a single view's triangles bridge the inner eye corners' pits and the
// alar creases), so a target on that bridge lies in front of where the crease is. Pulled all the
// way out onto it, the crease's samples sit on the bridge and the features with them (the inner
// eye corners 2 % of the eye distance in front of where they are). At a crease whose target lies
// on a bridge's long triangles, the target pulls the surface out only so far.
#include <Eigen/Core>
#include <vector>

namespace tsplinemm::fit {

/// The template's creases, from its mean face.
struct Creases {
  std::vector<int> samples;  ///< samples whose neighbourhood lies in front of them
  double outward = 1;        ///< turns vertex_normals(samples, faces) outward
};

/// The samples among the first `candidates` of `mean` (samples x 3, faces over them, the face
/// toward +Z at `nose_tip`) whose neighbours within `radius` have their centroid in front of
/// them by more than `concavity` x `radius` along the outward normal.
Creases find_creases(const Eigen::MatrixX3d& mean, const Eigen::MatrixXi& faces, int nose_tip,
                     int candidates, double radius, double concavity);

/// The median length of the edges of `faces` over `points`, each counted per face (0: none).
double median_edge_length(const Eigen::MatrixX3d& points, const Eigen::MatrixXi& faces);

/// Per vertex of `points`, its longest edge in `faces` (0 for a vertex on none).
std::vector<double> longest_vertex_edges(const Eigen::MatrixX3d& points,
                                         const Eigen::MatrixXi& faces);

/// Moves the target `points.row(j)` of each crease sample j with weight > 0 that lies more than
/// `depth` in front of `surface.row(j)` (along the outward normal) back to `depth` in front, when
/// the scan vertex nearest to it (`target_indices(j)`) has an edge longer than `bridge_edge`
/// (`longest_edges`, per scan vertex; empty, as for a point cloud, which has no bridges: none).
void cap_crease_targets(const Creases& creases, const Eigen::MatrixX3d& surface,
                        const Eigen::MatrixXi& faces, const Eigen::VectorXi& target_indices,
                        const Eigen::VectorXd& weights, const std::vector<double>& longest_edges,
                        double bridge_edge, double depth, Eigen::MatrixX3d& points);

/// Sets weights(j) = 0 for each sample j of `samples` whose scan vertex `target_indices(j)` has
/// an edge longer than `bridge_edge` (`longest_edges`, per scan vertex; empty: none): the pairs
/// of a concavity the scan's triangles span rather than show (the lips' seam).
void drop_bridged_pairs(const std::vector<int>& samples, const Eigen::VectorXi& target_indices,
                        const std::vector<double>& longest_edges, double bridge_edge,
                        Eigen::VectorXd& weights);

}  // namespace tsplinemm::fit
