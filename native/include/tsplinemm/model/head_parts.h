#pragma once
// The whole ICT-FaceKit head around the T-spline face: the other 16 geometry parts (head and
// neck, mouth socket, eye sockets, gums and tongue, teeth, eyeballs, lacrimal fluid, eye blend,
// eye occlusion, eyelashes) in ICT's topology with its UV layout, and what makes them follow the
// face: the model's own identity modes and expressions on the parts. Stored in the model file
// (model_file.h, block "head"); built by fit::make_head_parts, used by fit::whole_head.
#include <Eigen/Core>
#include <string>
#include <vector>

namespace tsplinemm::model {

/// Version of the model file's "head" block.
constexpr int kHeadPartsVersion = 1;

/// The parts of the whole head. Vertices are ICT's, in ICT's order: rows [0, face_vertices())
/// are the face (the model's template vertices), the parts follow.
struct HeadParts {
  /// Part names in ICT's order ("face", "head_and_neck", ..., "eyelashes_right").
  std::vector<std::string> names;
  /// Part k owns vertices [vertex_begin[k], vertex_begin[k+1]) and faces [face_begin[k],
  /// face_begin[k+1]); both have names.size() + 1 entries.
  Eigen::VectorXi vertex_begin, face_begin;
  /// V x 3 ICT generic neutral (cm, Y up, face toward +Z), the face's rows included.
  Eigen::MatrixX3d neutral;
  /// F x 4 ICT faces over the whole head (-1 in column 3 for a triangle); faces of the head and
  /// neck, mouth socket and eye sockets use face vertices along the seam.
  Eigen::MatrixX4i faces;
  /// T x 2 texture coordinates (the neutral OBJ's vt) and F x 4 indices into them per corner.
  Eigen::MatrixX2d uvs;
  Eigen::MatrixX4i face_uvs;
  /// R x 2 vertex ranges [begin, end) moved rigidly (eyeballs, upper teeth, lower teeth).
  Eigen::MatrixX2i rigid_ranges;
  /// 3P x K identity modes on the part vertices (P = V - face_vertices()), flattened
  /// [x0, y0, z0, x1, ...]: the model's first K identity modes (ICT's PCA modes); float32, as
  /// stored.
  Eigen::MatrixXf identity_modes;
  /// 3P x E the model's expressions on the part vertices, corrected so that parts meet the
  /// face's own key (the T-spline expression mode) exactly at the seam; rigid ranges rigid.
  Eigen::MatrixXf expression_deltas;

  int parts() const { return static_cast<int>(names.size()); }
  int vertices() const { return static_cast<int>(neutral.rows()); }
  int face_vertices() const { return vertex_begin.size() > 1 ? vertex_begin[1] : 0; }
  int part_vertices() const { return vertices() - face_vertices(); }
};

/// One texture coordinate per vertex (V x 2): the first corner's vt for a vertex UV seams give
/// several (exporters that need per-vertex UVs split vertices by face_uvs instead).
Eigen::MatrixX2d vertex_uvs(const HeadParts& parts);

/// Checks the block's sizes and indices; throws tsplinemm::Error naming `what` and the problem.
void validate_head_parts(const HeadParts& parts, int template_vertices, int identity_modes,
                         int expressions, const std::string& what);

}  // namespace tsplinemm::model
