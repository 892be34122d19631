// Bindings of the io layer (meshes, landmarks) and the ICT-FaceKit reader. Arrays come back as
// read-only numpy views of the C++ objects (no copies); arrays going in are shape-checked here so
// a wrong shape or dtype is a ValueError, never a crash.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <filesystem>
#include <limits>

#include "bindings.h"
#include "convert.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/model/facekit.h"

namespace tsplinemm::python {
namespace {

namespace fs = std::filesystem;

io::Mesh make_mesh(const py::object& vertices, const py::object& faces, const py::object& normals,
                   const py::object& polygons) {
  io::Mesh mesh;
  mesh.vertices = to_double_matrix<3>(vertices, "vertices");
  mesh.faces = to_int_matrix<3>(faces, "faces");
  mesh.normals = to_double_matrix<3>(normals, "normals");
  mesh.polygons = to_int_matrix<4>(polygons, "polygons");
  io::validate_mesh(mesh, "Mesh");
  if (mesh.faces.rows() == 0 && mesh.polygons.rows() > 0) {
    mesh.faces = io::triangulate_polygons(mesh.polygons);
  }
  return mesh;
}

io::PlyFormat ply_format_from_name(const std::string& name) {
  if (name == "ascii") return io::PlyFormat::kAscii;
  if (name == "binary_little_endian") return io::PlyFormat::kBinaryLittleEndian;
  if (name == "binary_big_endian") return io::PlyFormat::kBinaryBigEndian;
  throw Error("unknown PLY format '" + name +
              "' (use binary_little_endian, binary_big_endian or ascii)");
}

void bind_mesh(py::module_& m) {
  py::class_<io::Mesh>(m, "Mesh",
                       "Indexed triangle mesh or point cloud. Array attributes are read-only "
                       "views; assign a new array to change one (it is validated).")
      .def(py::init(&make_mesh), py::arg("vertices"), py::arg("faces") = py::none(),
           py::arg("normals") = py::none(), py::arg("polygons") = py::none(),
           "Mesh(vertices (n, 3) float, faces (f, 3) int = None, normals (n, 3) = None, "
           "polygons (p, 4) int = None). Polygons are triangles or quads with -1 in column 3 "
           "for a triangle; when only polygons are given, faces are their triangulation. "
           "Raises ValueError for wrong shapes, non-finite values or out-of-range indices.")
      .def_property(
          "vertices", [](const io::Mesh& mesh) -> const Eigen::MatrixX3d& { return mesh.vertices; },
          [](io::Mesh& mesh, const py::object& value) {
            io::Mesh changed = mesh;
            changed.vertices = to_double_matrix<3>(value, "vertices");
            io::validate_mesh(changed, "Mesh");
            mesh = std::move(changed);
          },
          "(n, 3) float64 vertex positions")
      .def_property(
          "faces", [](const io::Mesh& mesh) -> const Eigen::MatrixXi& { return mesh.faces; },
          [](io::Mesh& mesh, const py::object& value) {
            io::Mesh changed = mesh;
            changed.faces = to_int_matrix<3>(value, "faces");
            changed.polygons.resize(0, 4);  // they would no longer describe the same faces
            io::validate_mesh(changed, "Mesh");
            mesh = std::move(changed);
          },
          "(f, 3) int32 triangles, 0-based; assigning clears `polygons`")
      .def_property(
          "polygons", [](const io::Mesh& mesh) -> const Eigen::MatrixX4i& { return mesh.polygons; },
          [](io::Mesh& mesh, const py::object& value) {
            io::Mesh changed = mesh;
            changed.polygons = to_int_matrix<4>(value, "polygons");
            if (changed.polygons.rows() > 0)
              changed.faces = io::triangulate_polygons(changed.polygons);
            io::validate_mesh(changed, "Mesh");
            mesh = std::move(changed);
          },
          "(p, 4) int32 original triangles/quads (-1 in column 3 for a triangle) when the file "
          "had quads and nothing larger, else (0, 4); assigning also sets `faces`")
      .def_property(
          "normals", [](const io::Mesh& mesh) -> const Eigen::MatrixX3d& { return mesh.normals; },
          [](io::Mesh& mesh, const py::object& value) {
            io::Mesh changed = mesh;
            changed.normals = to_double_matrix<3>(value, "normals");
            io::validate_mesh(changed, "Mesh");
            mesh = std::move(changed);
          },
          "(n, 3) float64 per-vertex normals, or (0, 3) when the file had none")
      .def_property(
          "colours", [](const io::Mesh& mesh) -> const Eigen::MatrixX3d& { return mesh.colours; },
          [](io::Mesh& mesh, const py::object& value) {
            io::Mesh changed = mesh;
            changed.colours = to_double_matrix<3>(value, "colours");
            io::validate_mesh(changed, "Mesh");
            mesh = std::move(changed);
          },
          "(n, 3) float64 per-vertex colours in 0-1 (PLY red/green/blue, OBJ v x y z r g b), or "
          "(0, 3) when the file had none")
      .def_readonly("texcoords", &io::Mesh::texcoords, "(t, 2) OBJ texture coordinates (vt)")
      .def_readonly("face_texcoords", &io::Mesh::face_texcoords,
                    "(f, 3) per triangle the corners' indices into texcoords (-1: none)")
      .def_readonly("material_names", &io::Mesh::material_names, "OBJ usemtl names")
      .def_readonly("face_materials", &io::Mesh::face_materials,
                    "(f,) per triangle an index into material_names (-1: none)")
      .def(
          "set_texture_coordinates",
          [](io::Mesh& mesh, const py::object& texcoords, const py::object& face_texcoords,
             const py::object& face_materials, const std::vector<std::string>& material_names) {
            io::Mesh changed = mesh;
            changed.texcoords = to_double_matrix<2>(texcoords, "texcoords");
            changed.face_texcoords = to_int_matrix<3>(face_texcoords, "face_texcoords");
            changed.material_names = material_names;
            changed.face_materials =
                face_materials.is_none()
                    ? Eigen::VectorXi(Eigen::VectorXi::Zero(changed.faces.rows()))
                    : Eigen::VectorXi(int_matrix(face_materials, "face_materials", 1).col(0));
            if (changed.material_names.empty()) changed.material_names = {"material"};
            io::validate_mesh(changed, "Mesh");
            mesh = std::move(changed);
          },
          py::arg("texcoords"), py::arg("face_texcoords"), py::arg("face_materials") = py::none(),
          py::arg("material_names") = std::vector<std::string>{},
          "Sets the texture coordinates as an OBJ's vt would (e.g. a Blender UV map): texcoords "
          "(t, 2), face_texcoords (f, 3) per triangle, face_materials (f,) into material_names "
          "(None: every triangle the first material). ValueError for inconsistent sizes.")
      .def("__repr__", [](const io::Mesh& mesh) {
        return "<Mesh " + std::to_string(mesh.vertices.rows()) + " vertices, " +
               std::to_string(mesh.faces.rows()) + " triangles, " +
               std::to_string(mesh.polygons.rows()) + " polygons" +
               (mesh.normals.rows() ? ", normals>" : ">");
      });

  m.def(
      "read_mesh", [](const fs::path& path) { return io::read_mesh(path.string()); },
      py::arg("path"), py::call_guard<py::gil_scoped_release>(),
      "Reads an .obj, .ply (ascii or binary) or .stl (ascii or binary) file into a Mesh. STL "
      "corners are welded into shared vertices. Raises ValueError with the reason for an "
      "unreadable, truncated or invalid file.");
  m.def(
      "write_obj",
      [](const fs::path& path, const io::Mesh& mesh) { io::write_obj(path.string(), mesh); },
      py::arg("path"), py::arg("mesh"),
      "Writes a Wavefront OBJ (polygons when present, else triangles; normals as vn). Written "
      "to a temporary file and renamed: a failure leaves no partial file.");
  m.def(
      "write_ply",
      [](const fs::path& path, const io::Mesh& mesh, const std::string& format) {
        io::write_ply(path.string(), mesh, ply_format_from_name(format));
      },
      py::arg("path"), py::arg("mesh"), py::arg("format") = "binary_little_endian",
      "Writes a PLY file with double coordinates; format is 'binary_little_endian' (default), "
      "'binary_big_endian' or 'ascii'. Atomic like write_obj.");
  m.def(
      "write_stl",
      [](const fs::path& path, const io::Mesh& mesh) { io::write_stl(path.string(), mesh); },
      py::arg("path"), py::arg("mesh"),
      "Writes a binary STL (float32 triangles with facet normals). Atomic like write_obj.");
}

void bind_landmarks(py::module_& m) {
  py::class_<io::Landmarks>(m, "Landmarks", "iBUG-68 landmarks read from a file, in file order.")
      .def_readonly("indices", &io::Landmarks::indices, "(l,) int32 0-based iBUG-68 indices")
      .def_readonly("positions", &io::Landmarks::positions, "(l, 3) float64 positions")
      .def("__len__", [](const io::Landmarks& l) { return l.indices.size(); })
      .def("__repr__", [](const io::Landmarks& l) {
        return "<Landmarks " + std::to_string(l.indices.size()) + " of 68>";
      });

  m.def(
      "read_landmarks", [](const fs::path& path) { return io::read_landmarks(path.string()); },
      py::arg("path"),
      "Reads `INDEX X Y Z` lines (0-based iBUG-68 index; '#' comments, blank lines, commas or "
      "whitespace allowed). Raises ValueError naming the line of a bad entry.");
  m.def(
      "write_landmarks",
      [](const fs::path& path, const py::object& indices, const py::object& positions) {
        io::Landmarks landmarks;
        const py::array index_array = py::module_::import("numpy").attr("asarray")(indices);
        if (index_array.ndim() != 1 ||
            (index_array.size() > 0 && index_array.dtype().kind() != 'i' &&
             index_array.dtype().kind() != 'u')) {
          throw py::value_error("indices must be a 1-D integer array, got shape " +
                                shape_of(index_array));
        }
        const Eigen::MatrixXi as_column =
            to_int_matrix<1>(index_array.attr("reshape")(-1, 1), "indices");
        landmarks.indices = as_column.col(0);
        landmarks.positions = to_double_matrix<3>(positions, "positions");
        io::write_landmarks(path.string(), landmarks);
      },
      py::arg("path"), py::arg("indices"), py::arg("positions"),
      "Writes landmarks as `INDEX X Y Z` lines; indices (l,) in 0..67 without repeats, "
      "positions (l, 3). Atomic: a failure leaves no partial file.");
}

void bind_facekit(py::module_& m) {
  using model::FaceKit;
  py::class_<FaceKit>(m, "FaceKit",
                      "ICT-FaceKit vertex morphable model (MIT, (c) 2020 USC ICT). Arrays are "
                      "read-only views; np.stack(kit.identity_modes) gives a (k, n, 3) array.")
      .def_readonly("folder", &FaceKit::folder, "the FaceXModel folder read")
      .def_readonly("neutral", &FaceKit::neutral, "(n, 3) neutral positions (cm)")
      .def_readonly("faces", &FaceKit::faces, "(f, 4) faces, -1 in column 3 for a triangle")
      .def_readonly("uvs", &FaceKit::uvs, "(t, 2) texture coordinates (OBJ vt)")
      .def_readonly("face_uvs", &FaceKit::face_uvs, "(f, 4) per-corner indices into uvs, -1: none")
      .def_readonly("identity_names", &FaceKit::identity_names, "identity000, identity001, ...")
      .def_readonly("identity_modes", &FaceKit::identity_modes,
                    "list of (n, 3) arrays: identity_i - neutral")
      .def_readonly("expression_names", &FaceKit::expression_names, "expression names")
      .def_readonly("expression_modes", &FaceKit::expression_modes,
                    "list of (n, 3) arrays: NAME - neutral")
      .def_readonly("landmarks68", &FaceKit::landmarks68, "(68,) iBUG-68 landmark vertex indices")
      .def_readonly("vertex_sets", &FaceKit::vertex_sets,
                    "integer lists of vertex_indices.json by key (e.g. idx_to_fitting_verts)")
      .def_property_readonly(
          "triangles", [](const FaceKit& kit) { return io::triangulate_polygons(kit.faces); },
          "(t, 3) triangulation of faces (a new array)")
      .def("__repr__", [](const FaceKit& kit) {
        return "<FaceKit " + std::to_string(kit.neutral.rows()) + " vertices, " +
               std::to_string(kit.identity_modes.size()) + " identity modes, " +
               std::to_string(kit.expression_modes.size()) + " expressions>";
      });

  m.def(
      "read_facekit",
      [](const fs::path& folder, std::optional<int> identity_modes,
         std::optional<std::vector<std::string>> expressions) {
        model::FaceKitOptions options;
        options.identity_mode_count = identity_modes.value_or(-1);
        if (identity_modes && *identity_modes < 0) {
          throw Error("identity_modes must be None (all) or >= 0, got " +
                      std::to_string(*identity_modes));
        }
        options.expressions = std::move(expressions);
        return model::read_facekit(folder.string(), options);
      },
      py::arg("folder"), py::arg("identity_modes") = py::none(),
      py::arg("expressions") = py::none(), py::call_guard<py::gil_scoped_release>(),
      "Reads an ICT-FaceKit FaceXModel folder (or the repository root holding it). "
      "identity_modes: how many (None = all found); expressions: list of names in the order "
      "wanted (None = the model's set from vertex_indices.json, [] = none). Mode OBJs may be "
      "full OBJs or v-lines only. Raises ValueError naming the file or the unknown name.");
  m.def(
      "list_facekit_expressions",
      [](const fs::path& folder) { return model::list_facekit_expressions(folder.string()); },
      py::arg("folder"),
      "Names of every expression OBJ in a FaceXModel folder, sorted (all valid for "
      "read_facekit's expressions).");
}

}  // namespace

void bind_io(py::module_& m) {
  bind_mesh(m);
  bind_landmarks(m);
  bind_facekit(m);
}

}  // namespace tsplinemm::python
