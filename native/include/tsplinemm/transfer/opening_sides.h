#pragma once
// Side labels of a face's mouth and eye openings, for bind_to_surface: the rim of each opening
// (a boundary loop of the face's triangles, the one the opening's iBUG-68 landmarks lie on) is
// cut at the opening's two corners; the half nearer the upper lip's (upper lid's) landmarks is
// the upper rim. Every surface vertex within reach of a rim (along the surface's edges, by a
// multi-source Dijkstra) takes the label of the nearer rim: the upper lip and lid regions one
// label, the lower ones the other. Derived from the landmarks and the topology only.
#include <Eigen/Core>

namespace tsplinemm::transfer {

/// Side labels: an opening k has labels 2k + 1 (upper rim) and 2k + 2 (lower rim); 0 none.
enum OpeningSide : int {
  kNoSide = 0,
  kUpperLip = 1,
  kLowerLip = 2,
  kRightUpperLid = 3,
  kRightLowerLid = 4,
  kLeftUpperLid = 5,
  kLeftLowerLid = 6,
};

/// How far the labels reach.
struct OpeningOptions {
  /// Labels reach this far from a rim along the surface, as a fraction of the opening's width
  /// (corner to corner): the lips' and lids' depth.
  double reach = 0.6;
};

/// Side labels of the surface's vertices.
/// @param surface_vertices  S x 3
/// @param surface_faces     F x 3 triangles: the graph the labels spread over (the face and
///                          whatever parts share its rim vertices, e.g. the mouth socket)
/// @param face_faces        the face's own triangles (indices into the same vertices): the
///                          openings are holes of this mesh
/// @param landmark_vertices 68 surface vertices of the iBUG-68 landmarks (core/ibug.h)
/// @return S labels (OpeningSide)
/// @throws tsplinemm::Error when an opening's landmarks are missing (-1) or no rim is found.
Eigen::VectorXi opening_sides(const Eigen::MatrixX3d& surface_vertices,
                              const Eigen::MatrixXi& surface_faces,
                              const Eigen::MatrixXi& face_faces,
                              const Eigen::VectorXi& landmark_vertices,
                              const OpeningOptions& options = {});

}  // namespace tsplinemm::transfer
