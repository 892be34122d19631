#include "tsplinemm/io/mesh_io.h"

#include <cctype>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>

#include "mesh_formats.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/io/files.h"
#include "tsplinemm/io/mapped_file.h"

namespace tsplinemm::io {
namespace {

namespace fs = std::filesystem;

std::string lowercase(std::string text) {
  for (char& c : text) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return text;
}

std::string describe_row(const Eigen::RowVector3d& p) {
  std::string text = "(";
  for (int k = 0; k < 3; ++k) {
    if (k) text += ", ";
    append_number(text, p[k]);
  }
  return text + ")";
}

// What every reader promises: at least one vertex and a valid mesh.
Mesh checked_mesh(Mesh mesh, const std::string& path) {
  if (mesh.vertices.rows() == 0) {
    throw Error("scan '" + path + "' has 0 vertices: is the file a point cloud without a header?");
  }
  validate_mesh(mesh, "'" + path + "'");
  return mesh;
}

}  // namespace

void validate_mesh(const Mesh& mesh, const std::string& what) {
  const Eigen::Index n = mesh.vertices.rows();
  if (n == 0) throw Error(what + " has 0 vertices");
  if (n > kMaxIndex) throw Error(what + " has more vertices than int indices can address");
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!mesh.vertices.row(i).allFinite()) {
      throw Error(what + ": vertex " + std::to_string(i) + " has a non-finite coordinate " +
                  describe_row(mesh.vertices.row(i)));
    }
  }
  if (mesh.normals.rows() != 0 && mesh.normals.rows() != n) {
    throw Error(what + ": has " + std::to_string(mesh.normals.rows()) + " normals for " +
                std::to_string(n) + " vertices");
  }
  if (!mesh.normals.allFinite()) throw Error(what + ": normals contain non-finite values");
  if (mesh.colours.rows() != 0 && (mesh.colours.rows() != n || !mesh.colours.allFinite())) {
    throw Error(what + ": needs one finite colour per vertex (" +
                std::to_string(mesh.colours.rows()) + " for " + std::to_string(n) + " vertices)");
  }
  if (mesh.face_texcoords.size() > 0 &&
      (mesh.face_texcoords.rows() != mesh.faces.rows() || mesh.face_texcoords.cols() != 3 ||
       mesh.face_texcoords.minCoeff() < -1 ||
       mesh.face_texcoords.maxCoeff() >= mesh.texcoords.rows() || !mesh.texcoords.allFinite())) {
    throw Error(what + ": texture coordinate indices must be F x 3, -1 or in range");
  }
  if (mesh.face_materials.size() > 0 &&
      (mesh.face_materials.size() != mesh.faces.rows() || mesh.face_materials.minCoeff() < -1 ||
       mesh.face_materials.maxCoeff() >= static_cast<int>(mesh.material_names.size()))) {
    throw Error(what + ": material indices must be one per triangle, -1 or in range");
  }
  if (mesh.faces.rows() > 0 && mesh.faces.cols() != 3) {
    throw Error(what + ": faces must be F x 3 triangles, got " + std::to_string(mesh.faces.cols()) +
                " columns");
  }
  for (Eigen::Index f = 0; f < mesh.faces.rows(); ++f) {
    for (Eigen::Index k = 0; k < mesh.faces.cols(); ++k) {
      const int v = mesh.faces(f, k);
      if (v < 0 || v >= n) {
        throw Error(what + ": face " + std::to_string(f) + " refers to vertex " +
                    std::to_string(v) + " but there are " + std::to_string(n) + " vertices");
      }
    }
  }
  for (Eigen::Index f = 0; f < mesh.polygons.rows(); ++f) {
    for (int k = 0; k < 4; ++k) {
      const int v = mesh.polygons(f, k);
      if ((k == 3 && v == -1)) continue;
      if (v < 0 || v >= n) {
        throw Error(what + ": polygon " + std::to_string(f) + " refers to vertex " +
                    std::to_string(v) + " but there are " + std::to_string(n) + " vertices" +
                    (k == 3 ? " (use -1 in the 4th column for a triangle)" : ""));
      }
    }
  }
}

Eigen::MatrixXi triangulate_polygons(const Eigen::MatrixX4i& polygons) {
  const Eigen::Index quads = (polygons.col(3).array() >= 0).count();
  Eigen::MatrixXi triangles(polygons.rows() + quads, 3);
  Eigen::Index t = 0;
  for (Eigen::Index f = 0; f < polygons.rows(); ++f) {
    triangles.row(t++) << polygons(f, 0), polygons(f, 1), polygons(f, 2);
    if (polygons(f, 3) >= 0) triangles.row(t++) << polygons(f, 0), polygons(f, 2), polygons(f, 3);
  }
  return triangles;
}

Mesh read_mesh(const std::string& path) {
  const std::string extension = lowercase(fs::path(path).extension().string());
  if (extension == ".obj" || extension == ".ply" || extension == ".stl") {
    const MappedFile file(path);
    const MeshFormat format = extension == ".obj"   ? MeshFormat::kObj
                              : extension == ".ply" ? MeshFormat::kPly
                                                    : MeshFormat::kStl;
    return parse_mesh(file.bytes(), format, path);
  }
  throw Error("cannot read '" + path + "': unknown mesh extension '" + extension +
              "' (use .obj, .ply or .stl)");
}

Mesh parse_mesh(std::string_view bytes, MeshFormat format, const std::string& name) {
  switch (format) {
    case MeshFormat::kObj:
      return checked_mesh(parse_obj(bytes, name), name);
    case MeshFormat::kPly:
      return checked_mesh(parse_ply(bytes, name), name);
    case MeshFormat::kStl:
      return checked_mesh(parse_stl(bytes, name), name);
  }
  throw Error("'" + name + "': unknown mesh format");
}

std::optional<MeshFormat> mesh_format_of(const std::string& path) {
  const std::string extension = lowercase(fs::path(path).extension().string());
  if (extension == ".obj") return MeshFormat::kObj;
  if (extension == ".ply") return MeshFormat::kPly;
  if (extension == ".stl") return MeshFormat::kStl;
  return std::nullopt;
}

void write_mesh(const std::string& path, const Mesh& mesh) {
  const std::optional<MeshFormat> format = mesh_format_of(path);
  if (!format)
    throw Error("cannot write '" + path + "': unknown mesh extension '" +
                fs::path(path).extension().string() + "' (use .obj, .ply or .stl)");
  switch (*format) {
    case MeshFormat::kObj:
      return write_obj(path, mesh);
    case MeshFormat::kPly:
      return write_ply(path, mesh);
    case MeshFormat::kStl: {
      // STL holds triangles only: quads are split.
      Mesh triangles = mesh;
      if (triangles.polygons.rows() > 0) triangles.faces = triangulate_polygons(mesh.polygons);
      return write_stl(path, triangles);
    }
  }
}
}  // namespace tsplinemm::io
