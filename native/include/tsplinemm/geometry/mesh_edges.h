#pragma once
// Edge topology of triangle meshes: the unique undirected edges (the stiffness graph of nonrigid
// ICP, Amberg et al. 2007) and the vertices on boundary edges (where a scan has missing data, so a
// closest point there is no correspondence: Amberg et al. 2007; Peng et al. 2017, Sec. 3.3.3).
#include <Eigen/Core>

namespace tsplinemm::geometry {

/// Checks an F x 3 triangle array: three columns and every index in 0..vertex_count-1.
/// @param faces        the triangles (0 rows allowed).
/// @param vertex_count number of vertices the indices refer to.
/// @param what         how to name the array in the error message, e.g. "template faces".
/// @throws tsplinemm::Error naming the first bad face.
void check_triangles(const Eigen::MatrixXi& faces, Eigen::Index vertex_count, const char* what);

/// Unique undirected edges of a triangle mesh, each as (a, b) with a < b, sorted.
/// Degenerate corners (a face repeating a vertex) give no edge.
/// @param faces        F x 3 triangles, 0-based.
/// @param vertex_count number of vertices (for the index check).
/// @return E x 2 edges.
Eigen::MatrixX2i mesh_edges(const Eigen::MatrixXi& faces, Eigen::Index vertex_count);

/// The boundary edges of a triangle mesh (used by exactly one triangle), each as (a, b) with
/// a < b, sorted.
/// @param faces        F x 3 triangles, 0-based.
/// @param vertex_count number of vertices (for the index check).
/// @return E x 2 edges.
Eigen::MatrixX2i boundary_edges(const Eigen::MatrixXi& faces, Eigen::Index vertex_count);

/// Which vertices lie on a boundary edge, i.e. an edge used by exactly one triangle.
/// Vertices used by no triangle are not boundary vertices.
/// @param faces        F x 3 triangles, 0-based.
/// @param vertex_count number of vertices V.
/// @return V flags.
Eigen::Matrix<bool, Eigen::Dynamic, 1> boundary_vertex_mask(const Eigen::MatrixXi& faces,
                                                            Eigen::Index vertex_count);

/// Edge rings from a mesh's outer boundary: per vertex the fewest mesh edges to a vertex of its
/// longest boundary loop (the outline where a template ends; its holes, e.g. a face's eyes and
/// mouth, are shorter loops), -1 where no path reaches it (no boundary, another component).
/// @param faces        F x 3 triangles, 0-based.
/// @param vertex_count number of vertices V.
/// @return V ring numbers (0 on the outer boundary).
Eigen::VectorXi outer_boundary_rings(const Eigen::MatrixXi& faces, Eigen::Index vertex_count);

}  // namespace tsplinemm::geometry
