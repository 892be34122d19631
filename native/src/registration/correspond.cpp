#include "tsplinemm/registration/correspond.h"

#include <algorithm>
#include <chrono>
#include <string>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/timing.h"

namespace tsplinemm::registration {
namespace {

bool made_for(const LaplacianEditor& editor, const Eigen::MatrixXi& faces, int vertices,
              const LaplacianEditOptions& options) {
  const LaplacianEditOptions& o = editor.options();
  return editor.vertex_count() == vertices && editor.faces().rows() == faces.rows() &&
         editor.faces().cols() == faces.cols() && editor.faces() == faces &&
         o.weighting == options.weighting && o.handle_weight == options.handle_weight &&
         o.boundary_weight == options.boundary_weight &&
         o.rotation_iterations == options.rotation_iterations;
}

}  // namespace

Correspondences find_correspondences(const Eigen::MatrixX3d& template_vertices,
                                     const Eigen::MatrixXi& template_faces,
                                     const geometry::PointCloudIndex& target,
                                     const Eigen::MatrixX3d& target_points,
                                     const Eigen::MatrixX3d& target_normals,
                                     const Eigen::Matrix<bool, Eigen::Dynamic, 1>& target_boundary,
                                     const Eigen::VectorXi& landmark_vertices,
                                     const Eigen::MatrixX3d& landmark_targets,
                                     const Eigen::VectorXd& vertex_weights,
                                     const CorrespondOptions& options, CorrespondReport* report) {
  const auto start = Clock::now();
  if (landmark_targets.rows() != landmark_vertices.size())
    throw Error("find_correspondences: " + std::to_string(landmark_vertices.size()) +
                " landmark vertices but " + std::to_string(landmark_targets.rows()) +
                " landmark targets");
  CorrespondReport local;
  Eigen::MatrixX3d surface = template_vertices;
  const Eigen::Index handles =
      options.laplacian_handles < 0
          ? landmark_vertices.size()
          : std::min<Eigen::Index>(options.laplacian_handles, landmark_vertices.size());
  if (options.laplacian_edit && handles > 0) {
    const Eigen::VectorXi handle_vertices = landmark_vertices.head(handles);
    const Eigen::MatrixX3d handle_targets = landmark_targets.topRows(handles);
    const LaplacianEditor* kept = options.editor.get();
    if (kept && made_for(*kept, template_faces, static_cast<int>(template_vertices.rows()),
                         options.laplacian))
      surface = options.editor->edit(template_vertices, handle_vertices, handle_targets,
                                     &local.laplacian);
    else
      surface = laplacian_edit(template_vertices, template_faces, handle_vertices, handle_targets,
                               options.laplacian, &local.laplacian);
    local.laplacian_used = true;
  }
  Correspondences out;
  if (options.nonrigid) {
    out = nonrigid_icp(surface, template_faces, target, target_points, target_normals,
                       target_boundary, landmark_vertices, landmark_targets, vertex_weights,
                       options.nicp, &local.nicp);
  } else {
    bool flipped = false;
    out = closest_correspondences(surface, template_faces, target, target_points, target_normals,
                                  target_boundary, vertex_weights, options.nicp, &flipped);
    local.nicp.target_normals_flipped = flipped;
  }
  local.total_ms = ms_since(start);
  if (report) *report = local;
  return out;
}

}  // namespace tsplinemm::registration
