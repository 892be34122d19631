#pragma once
// ICT-FaceKit "Face Model Light" reader (github.com/ICT-VGL/ICT-FaceKit, MIT, (c) 2020 USC
// Institute for Creative Technologies): the pre-learnt vertex 3DMM S = S_mean + B_id a_id +
// B_ex a_ex that the T-spline model is built from (Peng et al. 2017, Sec. 3.2 "Building model").
// A FaceXModel folder holds generic_neutral_mesh.obj (positions, UVs, quad/triangle faces),
// identity000..099.obj (PCA modes: mode_i = identity_i - neutral), ARKit-named expression
// blendshapes (NAME.obj - neutral) and vertex_indices.json.
#include <Eigen/Core>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace tsplinemm::model {

/// The 68 iBUG/Multi-PIE landmark vertex indices (0-based) of the ICT topology, as listed in the
/// ICT-FaceKit README ("Multi-PIE 68 point facial landmarks indices"); part of the model's
/// definition (MIT).
extern const int kIctLandmarks68[68];

/// The nose tip as people place it (pronasale: the neutral face's most anterior vertex), which the
/// model takes for iBUG 30. ICT-FaceKit's listed 30 (vertex 4857) lies on the tip's dome 3 mm
/// above it: a fit given the tip people click would pull the template's nose down by that much.
inline constexpr int kIctPronasale = 4841;

/// ICT-FaceKit's face areas: vertices 0..9408 (full: with the ears, neck and scalp around the
/// face) and 0..6705 (narrow: the face itself).
inline constexpr int kFullFaceVertices = 9409;
inline constexpr int kNarrowFaceVertices = 6706;

/// A vertex morphable model read from an ICT-FaceKit FaceXModel folder.
struct FaceKit {
  /// The folder the model was read from.
  std::string folder;
  /// N x 3 neutral positions (cm, Y up, face toward +Z).
  Eigen::MatrixX3d neutral;
  /// F x 4 faces (0-based vertex indices); the 4th column is -1 for a triangle.
  Eigen::MatrixX4i faces;
  /// T x 2 texture coordinates (the OBJ's vt list; UV seams give some vertices several).
  Eigen::MatrixX2d uvs;
  /// F x 4 indices into `uvs` per face corner, -1 where a corner has none (and for triangles).
  Eigen::MatrixX4i face_uvs;
  /// Identity mode names ("identity000", ...), in PCA order.
  std::vector<std::string> identity_names;
  /// Identity modes: identity_i - neutral, each N x 3 (weights ~ N(0, 1) per the ICT README).
  std::vector<Eigen::MatrixX3d> identity_modes;
  /// Expression names (ARKit-style, "_L"/"_R"), sorted unless the caller chose the order.
  std::vector<std::string> expression_names;
  /// Expression modes: NAME - neutral, each N x 3.
  std::vector<Eigen::MatrixX3d> expression_modes;
  /// 68 iBUG landmark vertex indices: kIctLandmarks68 for the ICT topology (26,719 vertices;
  /// vertex_indices.json must agree) with kIctPronasale as 30, otherwise the json's
  /// idx_to_landmark_verts when it has 68 entries, otherwise empty.
  Eigen::VectorXi landmarks68;
  /// Every integer list in vertex_indices.json by its key: "idx_to_fitting_verts",
  /// "idx_to_rigid_verts", "idx_to_lap_rigid_verts", "idx_to_landmark_verts" (vertex indices,
  /// checked in range) and "idx_to_rigid_landmark_idx" (indices into the 68 landmarks). Empty when
  /// the folder has no vertex_indices.json.
  std::map<std::string, Eigen::VectorXi> vertex_sets;
};

/// What read_facekit loads.
struct FaceKitOptions {
  /// How many identity modes to read (the first ones, identity000 onward); -1 reads all found.
  int identity_mode_count = -1;
  /// Which expressions to read, in this order. Unset reads the model's expression set: the
  /// "expressions" list of vertex_indices.json (53 in FaceKit Light) or, without the json, every
  /// expression OBJ in the folder, sorted. An empty list reads none.
  std::optional<std::vector<std::string>> expressions;
};

/// Reads an ICT-FaceKit FaceXModel folder as downloaded (or its parent, the repository root).
/// Mode OBJs may be full OBJs or `v` lines only; each must list the neutral's vertex count. Files
/// are parsed in parallel (OpenMP) with a dedicated `v`-line parser.
/// @param folder the FaceXModel folder.
/// @param options which modes to read.
/// @return the model; modes are differences to the neutral.
/// @throws tsplinemm::Error naming the file for a missing neutral, a wrong vertex count, a
///         malformed line, an unknown expression name (listing the available ones), gaps in the
///         identity numbering, or a vertex_indices.json that is malformed, holds out-of-range
///         indices or disagrees with the ICT landmark list.
FaceKit read_facekit(const std::string& folder, const FaceKitOptions& options = {});

/// Lists the expression OBJs of a FaceXModel folder: every .obj other than generic_neutral_mesh
/// and identityNNN, sorted. These names are all valid in FaceKitOptions::expressions.
/// @param folder the FaceXModel folder (or the repository root holding it).
std::vector<std::string> list_facekit_expressions(const std::string& folder);

}  // namespace tsplinemm::model
