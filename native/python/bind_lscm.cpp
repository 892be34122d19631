// Bindings of LSCM (spline/lscm.h): numpy arrays in and out, shapes checked here so a wrong array
// raises ValueError instead of reaching Eigen.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>

#include <cstdint>
#include <limits>
#include <sstream>
#include <string>

#include "bindings.h"
#include "convert.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/param/lscm.h"

namespace tsplinemm::python {
namespace {}  // namespace

void bind_lscm(py::module_& m) {
  using param::LscmDistortion;
  py::class_<param::LscmDistortion>(
      m, "LscmDistortion",
      "Angle and area distortion of a uv map, per triangle (quads split as lscm splits them) and "
      "summarised. Means are weighted by 3D triangle area; triangles with zero 3D area are NaN "
      "per triangle and left out of the statistics.")
      .def_readonly("triangles", &param::LscmDistortion::triangles, "(T, 3) triangles measured")
      .def_readonly("angle_error", &param::LscmDistortion::angle_error,
                    "(T,) mean |uv angle - 3D angle| over the corners, radians")
      .def_readonly("conformal_error", &param::LscmDistortion::conformal_error,
                    "(T,) sigma_max / sigma_min of the Jacobian; 1 = conformal")
      .def_readonly("area_ratio", &param::LscmDistortion::area_ratio,
                    "(T,) 3D area / signed uv area (negative when flipped)")
      .def_readonly("flipped", &param::LscmDistortion::flipped,
                    "(T,) True where the uv triangle is flipped")
      .def_readonly("mean_angle_error", &param::LscmDistortion::mean_angle_error, "radians")
      .def_readonly("max_angle_error", &param::LscmDistortion::max_angle_error, "radians")
      .def_readonly("mean_conformal_error", &param::LscmDistortion::mean_conformal_error)
      .def_readonly("max_conformal_error", &param::LscmDistortion::max_conformal_error)
      .def_readonly("area_ratio_total", &param::LscmDistortion::area_ratio_total,
                    "total 3D area / total uv area (the overall scale)")
      .def_readonly("area_ratio_min", &param::LscmDistortion::area_ratio_min,
                    "min of area_ratio / area_ratio_total")
      .def_readonly("area_ratio_max", &param::LscmDistortion::area_ratio_max,
                    "max of area_ratio / area_ratio_total")
      .def_readonly("area_ratio_mean", &param::LscmDistortion::area_ratio_mean,
                    "area-weighted mean of area_ratio / area_ratio_total")
      .def_readonly("area_ratio_stddev", &param::LscmDistortion::area_ratio_stddev,
                    "area-weighted standard deviation of area_ratio / area_ratio_total")
      .def_readonly("flipped_count", &param::LscmDistortion::flipped_count)
      .def_readonly("degenerate_count", &param::LscmDistortion::degenerate_count)
      .def("__repr__", [](const param::LscmDistortion& d) {
        std::ostringstream out;
        out << "LscmDistortion(triangles=" << d.triangles.rows()
            << ", mean_angle_error=" << d.mean_angle_error
            << ", mean_conformal_error=" << d.mean_conformal_error
            << ", area_ratio_stddev=" << d.area_ratio_stddev << ", flipped=" << d.flipped_count
            << ", degenerate=" << d.degenerate_count << ")";
        return out.str();
      });

  m.def(
      "lscm",
      [](const py::object& vertices, const py::object& faces, int pin_a, int pin_b,
         const py::object& uv_a, const py::object& uv_b) {
        const Eigen::MatrixX3d v = float_matrix(vertices, "lscm: vertices", 3);
        const Eigen::MatrixXi f = face_matrix(faces, "lscm");
        const Eigen::Vector2d a = uv_point(uv_a, "lscm: uv_a"), b = uv_point(uv_b, "lscm: uv_b");
        py::gil_scoped_release release;
        return param::lscm(v, f, pin_a, pin_b, a, b);
      },
      py::arg("vertices"), py::arg("faces"), py::arg("pin_a"), py::arg("pin_b"),
      py::arg("uv_a") = py::make_tuple(0.0, 0.0), py::arg("uv_b") = py::make_tuple(1.0, 0.0),
      R"doc(Least squares conformal map (Levy et al. 2002) of a mesh to the plane.

Args:
    vertices: (V, 3) float64 positions.
    faces: (F, 3) triangles or (F, 4) quads, integer 0-based indices; quads are split along
        their shorter diagonal. The mesh must be one connected, manifold, consistently
        oriented patch with a boundary (like a face), using every vertex.
    pin_a, pin_b: the two pinned vertices (Peng et al. 2017 pin the outer eye corners).
    uv_a, uv_b: where pin_a and pin_b land; must differ.

Returns:
    (V, 2) float64 uv coordinates; rows pin_a and pin_b equal uv_a and uv_b exactly.

Raises:
    ValueError: bad shapes, empty or non-finite input, bad indices or pins, unused vertices,
        a disconnected, non-manifold, inconsistently oriented, closed or zero-area mesh.)doc");

  m.def(
      "lscm_distortion",
      [](const py::object& vertices, const py::object& faces, const py::object& uv) {
        const Eigen::MatrixX3d v = float_matrix(vertices, "lscm_distortion: vertices", 3);
        const Eigen::MatrixXi f = face_matrix(faces, "lscm_distortion");
        const Eigen::MatrixX2d u = float_matrix(uv, "lscm_distortion: uv", 2);
        py::gil_scoped_release release;
        return param::lscm_distortion(v, f, u);
      },
      py::arg("vertices"), py::arg("faces"), py::arg("uv"),
      R"doc(Angle and area distortion of any uv map of a mesh, as an LscmDistortion.

Args:
    vertices: (V, 3) float64 positions.
    faces: (F, 3) or (F, 4) integer indices (quads split as lscm splits them).
    uv: (V, 2) float64 uv coordinates.)doc");

  m.def(
      "lscm_triangles",
      [](const py::object& vertices, const py::object& faces) {
        return param::lscm_triangles(float_matrix(vertices, "lscm_triangles: vertices", 3),
                                     face_matrix(faces, "lscm_triangles"));
      },
      py::arg("vertices"), py::arg("faces"),
      "(T, 3) triangles lscm works on: triangles as given, each quad split along its shorter "
      "diagonal into rows 2f and 2f + 1.");
}

}  // namespace tsplinemm::python
