#pragma once
// glTF 2.0 binary (.glb) output of a mesh made of named parts, with texture coordinates and
// named morph targets (tinygltf, Debian's libtinygltf-dev). Each part is one mesh and node;
// vertices are split where a vertex has several texture coordinates, so every glTF vertex has
// one; each part keeps the morph targets that move it (by more than 1e-6 of the mesh's size),
// their names in the mesh's extras.targetNames (the convention Blender's and three.js'
// importers read). A target that moves fewer than 3/4 of a part's vertices is a sparse accessor
// (glTF 2.0 Sec. 3.6.2.3) of the vertices it moves: the others (moved by at most 1e-6 of the
// mesh's size) read as zero.
#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

namespace tsplinemm::io {

/// A mesh of parts with UVs and morph targets, as gltf_binary writes it.
struct PartMesh {
  /// V x 3 positions.
  Eigen::MatrixX3d vertices;
  /// F x 4 faces (-1 in column 3 for a triangle), F x 4 indices into `uvs` per corner (-1:
  /// none, (0, 0) is written), T x 2 texture coordinates (none: no TEXCOORD_0 is written).
  Eigen::MatrixX4i faces, face_uvs;
  Eigen::MatrixX2d uvs;
  /// Part k owns faces [part_face_begin[k], part_face_begin[k+1]).
  std::vector<std::string> part_names;
  Eigen::VectorXi part_face_begin;
  /// Morph targets: names and V x 3 position deltas.
  std::vector<std::string> target_names;
  std::vector<Eigen::MatrixX3d> target_deltas;
  /// true: every part keeps every target, still ones too (a mesh whose key set must be whole,
  /// e.g. the 52 ARKit keys of a transferred mesh, tongueOut empty).
  bool keep_still_targets = false;
  /// Name of the root node and the scene.
  std::string root_name = "head";
  /// A PNG file's bytes, embedded as the base-colour texture (TEXCOORD_0) of the materials of
  /// the parts named in `textured_parts`; empty: no texture.
  std::string base_colour_png;
  std::vector<std::string> textured_parts;
};

/// The .glb file's bytes (one scene, a root node (root_name) with one child node and mesh per part,
/// a material per part).
/// @throws tsplinemm::Error for inconsistent sizes or non-finite values.
std::string gltf_binary(const PartMesh& mesh);

/// True for a path ending in .glb (any case).
bool is_glb_path(const std::string& path);

/// Writes gltf_binary(mesh) atomically (io/files.h).
void write_glb(const std::string& path, const PartMesh& mesh);

/// Linear RGBA base colour of a head part's default material, by the part's name (ICT's part
/// names: skin unless it names teeth, gums, eyeball, lacrimal, eye_blend, occlusion, eyelashes
/// or socket); alpha < 1 for the see-through parts. The add-on's materials use the same.
std::array<float, 4> part_base_color(const std::string& part);

}  // namespace tsplinemm::io
