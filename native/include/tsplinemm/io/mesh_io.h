#pragma once
// Scan and mesh files: OBJ (via tinyobjloader), PLY (ascii, binary little/big endian) and STL
// (ascii, binary), read into one indexed value type. Every failure throws tsplinemm::Error with a
// one-line message that names the file.
#include <Eigen/Core>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "tsplinemm/io/files.h"  // the writers are atomic (write_file_atomically)

namespace tsplinemm::io {

/// An indexed triangle mesh or point cloud, as read from a scan file.
struct Mesh {
  /// N x 3 vertex positions, in the file's units.
  Eigen::MatrixX3d vertices;
  /// F x 3 triangles (0-based vertex indices); polygons are fan-triangulated. Empty for a point
  /// cloud.
  Eigen::MatrixXi faces;
  /// The file's own faces when it has quads and nothing larger: P x 4 (0-based), the 4th column
  /// -1 for a triangle. Empty when every face is a triangle (`faces` says it all), when the file
  /// has larger polygons, or no faces. Writers prefer it over `faces` so quads survive.
  Eigen::MatrixX4i polygons;
  /// N x 3 per-vertex normals when the file has them; otherwise empty.
  Eigen::MatrixX3d normals;
  /// N x 3 per-vertex colours in 0-1 when the file has them (PLY red/green/blue, scaled by the
  /// integer type's range; OBJ `v x y z r g b`); otherwise empty.
  Eigen::MatrixX3d colours;
  /// T x 2 texture coordinates (OBJ `vt` u v, v up) and, per triangle of `faces`, the indices
  /// of its corners' coordinates (F x 3, -1 where a corner has none). Both empty without `vt`.
  Eigen::MatrixX2d texcoords;
  Eigen::MatrixXi face_texcoords;
  /// OBJ materials: the `mtllib` files as written (relative to the OBJ's folder; texture_files
  /// in io/texture_files.h reads them), the `usemtl` names, and per triangle of `faces` an index
  /// into `material_names` (-1: none). Empty for other formats.
  std::vector<std::string> material_libraries, material_names;
  Eigen::VectorXi face_materials;
};

/// Byte layout for write_ply.
enum class PlyFormat { kAscii, kBinaryLittleEndian, kBinaryBigEndian };

/// File format for parse_mesh (read_mesh chooses it by extension).
enum class MeshFormat { kObj, kPly, kStl };

/// Reads a mesh or point cloud, choosing the reader by extension (case-insensitive): .obj, .ply,
/// .stl. STL triangles are welded (bit-identical corners become one vertex) into an indexed mesh.
/// OBJ goes through tinyobjloader (its double-precision build), whose number parser is not
/// correctly rounded: a decimal may come back a few ULPs off. PLY and STL keep full precision.
/// Text numbers must be whole fields (no "1,5", "1.5abc" or missing coordinates) and finite; a
/// leading UTF-8 byte order mark is skipped.
/// @param path the file to read.
/// @return the mesh, validated: at least one vertex, finite coordinates, face indices in range.
/// @throws tsplinemm::Error for an unreadable file, an unknown extension, or invalid content.
Mesh read_mesh(const std::string& path);

/// Parses the bytes of a mesh file, exactly as read_mesh parses the file (read_mesh calls it):
/// for scans that arrive in memory, and for the fuzz targets.
/// @param bytes the file's contents; PLY may be ascii or binary, STL ascii or binary.
/// @param format how to read them.
/// @param name how to name the source in error messages (quoted), e.g. the file path.
/// @return the mesh, validated as by read_mesh.
/// @throws tsplinemm::Error for invalid content; never anything else for any bytes.
Mesh parse_mesh(std::string_view bytes, MeshFormat format, const std::string& name);

/// Writes a Wavefront OBJ (v, optional vn, f lines; 1-based indices; shortest round-trip decimal).
/// Writes `polygons` when present, else `faces`. The file is written to a temporary name and
/// renamed, so a failure leaves no partial file.
/// @param path the destination file.
/// @param mesh the mesh to write; validated first.
void write_obj(const std::string& path, const Mesh& mesh);

/// Writes a PLY file: double x y z (and nx ny nz when normals are present) and, when the mesh has
/// faces, a face element `list uchar int vertex_indices` (`polygons` when present, else `faces`).
/// Atomic like write_obj.
/// @param path the destination file.
/// @param mesh the mesh to write; validated first.
/// @param format ascii or binary (little endian by default).
void write_ply(const std::string& path, const Mesh& mesh,
               PlyFormat format = PlyFormat::kBinaryLittleEndian);

/// Writes a binary STL (single-precision triangles with facet normals). Atomic like write_obj.
/// @param path the destination file.
/// @param mesh the mesh to write; it must have triangles.
void write_stl(const std::string& path, const Mesh& mesh);

/// The mesh format a path's extension names (case-insensitive .obj, .ply, .stl), if any.
/// @param path a file path.
std::optional<MeshFormat> mesh_format_of(const std::string& path);

/// Writes a mesh in the format its extension names: OBJ, binary PLY, or binary STL (quads split
/// into triangles). Atomic like write_obj.
/// @param path the destination file (.obj, .ply or .stl, case-insensitive).
/// @param mesh the mesh to write.
/// @throws tsplinemm::Error for another extension or a failed write.
void write_mesh(const std::string& path, const Mesh& mesh);

/// Checks a mesh's invariants: at least one vertex, finite coordinates, faces F x 3 with indices in
/// range, polygons with 3 or 4 valid corners, normals and colours empty or N x 3, texture
/// coordinate and material indices in range.
/// @param mesh the mesh to check.
/// @param what how to name the mesh in the error message, e.g. the file path.
/// @throws tsplinemm::Error naming the first violation.
void validate_mesh(const Mesh& mesh, const std::string& what);

/// Splits triangles-or-quads (4th column -1 for a triangle) into triangles: quad (a, b, c, d)
/// becomes (a, b, c) and (a, c, d).
/// @param polygons P x 4 0-based corner indices.
/// @return T x 3 triangles in polygon order.
Eigen::MatrixXi triangulate_polygons(const Eigen::MatrixX4i& polygons);

}  // namespace tsplinemm::io
