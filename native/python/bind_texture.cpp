// Bindings of the texture bake (texture/bake_texture.h) and of a textured scan's images.
#include <pybind11/eigen.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <filesystem>

#include "bindings.h"
#include "convert.h"
#include "tsplinemm/io/texture_files.h"
#include "tsplinemm/texture/bake_texture.h"
#include "tsplinemm/texture/mirror_texels.h"

namespace tsplinemm::python {

void bind_texture(py::module_& m) {
  m.def(
      "read_textures",
      [](const std::filesystem::path& obj_path, const io::Mesh& mesh) {
        std::vector<py::object> out;
        for (const io::RgbImage& image : io::read_textures(mesh, obj_path.string())) {
          if (image.width == 0) {
            out.push_back(py::none());
            continue;
          }
          py::array_t<uint8_t> a(
              {py::ssize_t(image.height), py::ssize_t(image.width), py::ssize_t(3)});
          std::copy(image.pixels.begin(), image.pixels.end(), a.mutable_data());
          out.push_back(std::move(a));
        }
        return out;
      },
      py::arg("obj_path"), py::arg("mesh"),
      "Per material of a mesh read from obj_path (mesh.material_names), its MTL map_Kd image as "
      "an (H, W, 3) uint8 array (PNG or JPEG), or None. ValueError naming an unreadable file.");

  m.def(
      "mirror_vertices",
      [](const py::handle& vertices, double tolerance) {
        return texture::mirror_vertices(points3(vertices, "mirror_vertices: vertices"), tolerance);
      },
      py::arg("vertices"), py::arg("tolerance") = 0.0,
      "Each vertex's mirror vertex of a left/right symmetric template (V, 3) (x across): the "
      "vertex nearest its reflection in x = mean x, -1 when none lies within tolerance (0: 1 % "
      "of the bounding-box diagonal). For bake_texture's mirror.");

  m.def(
      "bake_texture",
      [](const py::handle& vertices, const py::handle& faces, const py::handle& face_uvs,
         const py::handle& uvs, const io::Mesh& scan, const py::object& textures, int size,
         double max_distance, double max_normal_angle, bool fill, int padding,
         const py::object& mirror) {
        const Eigen::MatrixX3d v = points3(vertices, "bake_texture: vertices");
        const auto quads = [](const py::handle& obj, const char* what) {
          const py::array raw = numpy_array(obj, what);
          const py::ssize_t cols = raw.ndim() == 2 && raw.shape(1) == 4 ? 4 : 3;
          const Eigen::MatrixXi f = int_matrix(obj, what, cols);
          Eigen::MatrixX4i out = Eigen::MatrixX4i::Constant(f.rows(), 4, -1);
          out.leftCols(f.cols()) = f;
          return out;
        };
        const Eigen::MatrixX4i f = quads(faces, "bake_texture: faces");
        const Eigen::MatrixX4i fu = quads(face_uvs, "bake_texture: face_uvs");
        const Eigen::MatrixX2d uv = to_double_matrix<2>(uvs, "bake_texture: uvs");
        std::vector<io::RgbImage> images;
        if (!textures.is_none())
          for (const py::handle& t : textures)
            images.push_back(t.is_none() ? io::RgbImage(0, 0)
                                         : rgb_image(t, "bake_texture: textures"));
        texture::BakeOptions options;
        options.size = size;
        options.max_distance = max_distance;
        options.max_normal_angle = max_normal_angle;
        options.fill = fill;
        options.padding = padding;
        const Eigen::VectorXi mirror_map =
            mirror.is_none() ? Eigen::VectorXi() : int_vector(mirror, "bake_texture: mirror");
        texture::BakeResult result = [&] {
          py::gil_scoped_release release;
          return texture::bake_texture(v, f, fu, uv, scan, images, options, mirror_map);
        }();
        const texture::BakeReport& r = result.report;
        py::dict report;
        report["region_texels"] = r.region_texels;
        report["sampled_texels"] = r.sampled_texels;
        report["mirrored_texels"] = r.mirrored_texels;
        report["filled_texels"] = r.filled_texels;
        report["padded_texels"] = r.padded_texels;
        report["max_distance"] = r.max_distance;
        report["seam_max"] = r.seam_max;
        report["seam_mean"] = r.seam_mean;
        report["seam_max_sampled"] = r.seam_max_sampled;
        report["seam_edges"] = r.seam_edges;
        report["ms"] = r.ms;
        report["stages_ms"] =
            py::dict(py::arg("raster") = r.raster_ms, py::arg("sample") = r.sample_ms,
                     py::arg("fill") = r.fill_ms);
        py::array_t<uint8_t> state({py::ssize_t(size), py::ssize_t(size)});
        std::copy(result.image.state.begin(), result.image.state.end(), state.mutable_data());
        report["state"] = state;
        return py::make_tuple(texel_image_array(result.image), report);
      },
      py::arg("vertices"), py::arg("faces"), py::arg("face_uvs"), py::arg("uvs"), py::arg("scan"),
      py::kw_only(), py::arg("textures") = py::none(),
      py::arg("size") = texture::BakeOptions().size,
      py::arg("max_distance") = texture::BakeOptions().max_distance,
      py::arg("max_normal_angle") = texture::BakeOptions().max_normal_angle,
      py::arg("fill") = texture::BakeOptions().fill,
      py::arg("padding") = texture::BakeOptions().padding, py::arg("mirror") = py::none(),
      "Bakes a scan's colour onto a mesh's UV layout (e.g. the fitted head's face part: "
      "HeadParts.faces / face_uvs / uvs rows of the face, vertices in the scan's frame). "
      "vertices (V, 3); faces and face_uvs (F, 3) or (F, 4) (-1 in column 3: a triangle); uvs "
      "(T, 2), OBJ convention (v up). scan: a Mesh with triangles and colours (vertex colours), "
      "or with texcoords and, in `textures`, one (H, W, 3) image per material "
      "(read_textures(path, scan); None for a material without). size: texels per side "
      "(16-16384); max_distance: farthest hit along the normal in scan units (0: 0.5 % of the "
      "mesh's size); max_normal_angle: degrees; fill: push-pull fill of what the scan misses; "
      "padding: texels of dilation around the islands; mirror: per vertex its mirror vertex "
      "(mirror_vertices; -1 none), so that texels the scan misses take the colour at their "
      "mirror point where it was seen (None: no mirroring). Returns (image (size, size, 3) float32 "
      "0-1, row 0 at the top, report dict: texel counts, seam figures, ms, and state "
      "(size, size) uint8: 0 empty, 1 sampled, 2 filled, 3 padded, 4 mirrored). ValueError for a "
      "scan "
      "without triangles or colours, or bad sizes.");
}

}  // namespace tsplinemm::python
