#pragma once
// Updating {T(u_j)} and {w(u_j)} (Peng et al. 2017, Sec. 3.3.3): Laplacian surface editing of
// the model surface S with the landmark constraints (so S takes the scan's expression), then
// optimal-step nonrigid ICP, then per sample the closest target point T(u_j) and w(u_j) = 1 when
// it is closer than epsilon (and not at a scan boundary, normals compatible), else 0.
#include <Eigen/Core>
#include <memory>

#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/registration/laplacian_edit.h"
#include "tsplinemm/registration/nonrigid_icp.h"

namespace tsplinemm::registration {

/// Options of find_correspondences.
struct CorrespondOptions {
  /// Run Laplacian editing first when landmarks are given; true by default.
  bool laplacian_edit = true;
  LaplacianEditOptions laplacian = {};
  /// An editor kept across calls (for these triangles and `laplacian` options; otherwise a fresh
  /// one per call): it skips the factorisation when handles and rest shape repeat.
  std::shared_ptr<LaplacianEditor> editor;
  /// The first this many landmarks are the Laplacian edit's handles (-1: all); the others guide
  /// nonrigid ICP only.
  int laplacian_handles = -1;
  /// Run nonrigid ICP; true by default (false: closest points of the edited surface only).
  bool nonrigid = true;
  NicpOptions nicp = {};
};

/// What find_correspondences did.
struct CorrespondReport {
  bool laplacian_used = false;
  LaplacianEditReport laplacian;
  NicpReport nicp;
  double total_ms = 0;
};

/// T(u_j) and w(u_j) for the samples u_j of the model surface (Peng et al. 2017, Sec. 3.3.3).
/// The template is the current surface S evaluated at the sampling points, with a triangulation
/// of them, already posed in the target's frame (apply pi first).
/// @param template_vertices V x 3 samples S(u_j).
/// @param template_faces    F x 3 triangles over the samples.
/// @param target            index over target_points.
/// @param target_points     M x 3 scan points.
/// @param target_normals    M x 3 scan normals or empty.
/// @param target_boundary   M flags (boundary_vertex_mask of the scan mesh) or empty.
/// @param landmark_vertices L sample indices with known scan positions (may be 0).
/// @param landmark_targets  L x 3 scan positions of those samples.
/// @param vertex_weights    V prior weights (0 excludes a sample) or empty.
/// @param options           see CorrespondOptions.
/// @param report            receives the stages' reports when not null.
/// @return deformed template, T(u_j), w(u_j), closest target indices and distances.
Correspondences find_correspondences(
    const Eigen::MatrixX3d& template_vertices, const Eigen::MatrixXi& template_faces,
    const geometry::PointCloudIndex& target, const Eigen::MatrixX3d& target_points,
    const Eigen::MatrixX3d& target_normals,
    const Eigen::Matrix<bool, Eigen::Dynamic, 1>& target_boundary,
    const Eigen::VectorXi& landmark_vertices, const Eigen::MatrixX3d& landmark_targets,
    const Eigen::VectorXd& vertex_weights, const CorrespondOptions& options = {},
    CorrespondReport* report = nullptr);

}  // namespace tsplinemm::registration
