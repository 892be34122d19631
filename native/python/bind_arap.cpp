// Bindings of the ARAP parameterisation (spline/arap.h): numpy arrays in and out, shapes checked
// here so a wrong array raises ValueError (same rules and messages as bind_lscm.cpp).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <limits>
#include <sstream>
#include <string>

#include "bindings.h"
#include "convert.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/param/arap.h"

namespace tsplinemm::python {
namespace {

param::ArapOptions arap_options(const std::string& caller, const std::string& energy,
                                int iterations, double tolerance, double cap_weight,
                                const py::object& uv_a, const py::object& uv_b) {
  param::ArapOptions options;
  if (energy == "symmetric_dirichlet")
    options.energy = param::ArapEnergy::symmetric_dirichlet;
  else if (energy == "arap")
    options.energy = param::ArapEnergy::arap;
  else
    throw Error(caller + ": energy must be 'symmetric_dirichlet' or 'arap', got '" + energy + "'");
  options.iterations = iterations;
  options.tolerance = tolerance;
  options.cap_weight = cap_weight;
  options.uv_a = uv_point(uv_a, caller + ": uv_a");
  options.uv_b = uv_point(uv_b, caller + ": uv_b");
  return options;
}

constexpr const char* kArgs = R"doc(
Args:
    vertices: (V, 3) float64 positions.
    faces: (F, 3) triangles or (F, 4) quads, integer 0-based indices; quads are split along
        their shorter diagonal (as lscm). The mesh must be one connected, manifold,
        consistently oriented patch with a boundary (like a face), using every vertex.
    pin_a, pin_b: vertices that land at uv_a and uv_b (a final similarity; the map itself
        has a free boundary). Peng et al. 2017 pin the outer eye corners.
    energy: 'symmetric_dirichlet' (default): locally injective SLIM (Rabinovich et al. 2017)
        from a Tutte embedding, holes capped, no flips or overlaps; needs genus 0.
        'arap': Liu et al. 2008 exactly (LSCM seed, one Cholesky factorisation); not
        injective, so tubes longer than their hole fold over the map.
    iterations: most local/global iterations after the seed (0 = the seed itself).
    tolerance: stop once an iteration lowers the energy by less than this fraction
        (0 = run until the energy stops decreasing).
    cap_weight: symmetric_dirichlet only: weight of the virtual triangles closing every
        boundary loop but the outer (longest) one; 0 = leave the holes open.
    uv_a, uv_b: where pin_a and pin_b land; must differ.
)doc";

}  // namespace

void bind_arap(py::module_& m) {
  using param::ArapOptions;
  using param::ArapResult;
  const param::ArapOptions defaults;
  py::class_<param::ArapResult>(m, "ArapResult",
                                "Result of arap(): the uv map and its convergence.")
      .def_readonly("uv", &param::ArapResult::uv, "(V, 2) uv; the pins at uv_a and uv_b exactly")
      .def_readonly("iterations", &param::ArapResult::iterations, "local/global iterations run")
      .def_readonly("converged", &param::ArapResult::converged,
                    "True when the tolerance stopped the iteration")
      .def_readonly("energy", &param::ArapResult::energy,
                    "energy after each iteration, entry 0 for the seed: mean symmetric "
                    "Dirichlet (4 = isometry) or ARAP sum A |J - R|^2 / (2 sum A) (0 = isometry)")
      .def_readonly("holes_capped", &param::ArapResult::holes_capped,
                    "boundary loops closed by caps (symmetric_dirichlet)")
      .def("__repr__", [](const param::ArapResult& r) {
        std::ostringstream out;
        out << "ArapResult(vertices=" << r.uv.rows() << ", iterations=" << r.iterations
            << ", converged=" << (r.converged ? "True" : "False")
            << ", energy=" << (r.energy.empty() ? 0.0 : r.energy.back()) << ")";
        return out.str();
      });

  m.def(
      "arap",
      [](const py::object& vertices, const py::object& faces, int pin_a, int pin_b,
         const std::string& energy, int iterations, double tolerance, double cap_weight,
         const py::object& uv_a, const py::object& uv_b) {
        const Eigen::MatrixX3d v = float_matrix(vertices, "arap: vertices", 3);
        const Eigen::MatrixXi f = face_matrix(faces, "arap");
        const param::ArapOptions options =
            arap_options("arap", energy, iterations, tolerance, cap_weight, uv_a, uv_b);
        py::gil_scoped_release release;
        return param::arap(v, f, pin_a, pin_b, options);
      },
      py::arg("vertices"), py::arg("faces"), py::arg("pin_a"), py::arg("pin_b"),
      py::arg("energy") = "symmetric_dirichlet", py::arg("iterations") = defaults.iterations,
      py::arg("tolerance") = defaults.tolerance, py::arg("cap_weight") = defaults.cap_weight,
      py::arg("uv_a") = py::make_tuple(0.0, 0.0), py::arg("uv_b") = py::make_tuple(1.0, 0.0),
      (std::string("Area-aware local/global parameterisation (see arap_parameterisation) with "
                   "its convergence record (ArapResult).\n") +
       kArgs +
       "\nRaises:\n    ValueError: bad shapes, input lscm rejects, an unknown energy, negative "
       "iterations, tolerance or cap_weight, bad uv_a / uv_b; with symmetric_dirichlet also a "
       "mesh of genus > 0.")
          .c_str());

  m.def(
      "arap_parameterisation",
      [](const py::object& vertices, const py::object& faces, int pin_a, int pin_b,
         const std::string& energy, int iterations, double tolerance, double cap_weight,
         const py::object& uv_a, const py::object& uv_b) {
        const std::string caller = "arap_parameterisation";
        const Eigen::MatrixX3d v = float_matrix(vertices, caller + ": vertices", 3);
        const Eigen::MatrixXi f = face_matrix(faces, caller);
        const param::ArapOptions options =
            arap_options(caller, energy, iterations, tolerance, cap_weight, uv_a, uv_b);
        py::gil_scoped_release release;
        return param::arap_parameterisation(v, f, pin_a, pin_b, options);
      },
      py::arg("vertices"), py::arg("faces"), py::arg("pin_a"), py::arg("pin_b"),
      py::arg("energy") = "symmetric_dirichlet", py::arg("iterations") = defaults.iterations,
      py::arg("tolerance") = defaults.tolerance, py::arg("cap_weight") = defaults.cap_weight,
      py::arg("uv_a") = py::make_tuple(0.0, 0.0), py::arg("uv_b") = py::make_tuple(1.0, 0.0),
      (std::string("Area-aware parameterisation of a mesh to the plane: keeps lengths and "
                   "areas, not only angles, so tubes and deep pockets are not shrunk "
                   "exponentially as LSCM shrinks them.\n") +
       kArgs +
       "\nReturns:\n    (V, 2) float64 uv; rows pin_a and pin_b equal uv_a and uv_b exactly.\n"
       "\nRaises:\n    ValueError: bad shapes, input lscm rejects, an unknown energy, negative "
       "iterations, tolerance or cap_weight, bad uv_a / uv_b; with symmetric_dirichlet also a "
       "mesh of genus > 0.")
          .c_str());

  m.def(
      "arap_residual",
      [](const py::object& vertices, const py::object& faces, const py::object& uv) {
        const Eigen::MatrixX3d v = float_matrix(vertices, "arap_residual: vertices", 3);
        const Eigen::MatrixXi f = face_matrix(faces, "arap_residual");
        const Eigen::MatrixX2d u = float_matrix(uv, "arap_residual: uv", 2);
        py::gil_scoped_release release;
        return param::arap_residual(v, f, u);
      },
      py::arg("vertices"), py::arg("faces"), py::arg("uv"),
      "Scale-free ARAP residual of any uv map: min over s of sum A |s J - R|^2 / (2 sum A), in "
      "[0, 1]; 0 exactly for an isometry up to one global scale.");
}

}  // namespace tsplinemm::python
