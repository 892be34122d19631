// Bindings of the model layer: building, loading, saving and evaluating T-spline face models.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "bindings.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/model/build_model.h"
#include "tsplinemm/model/model_file.h"
#include "tsplinemm/model/model_pictures.h"
#include "tsplinemm/model/morphable_model.h"
#include "tsplinemm/model/shape_units.h"
#include "tsplinemm/spline/basis.h"

namespace tsplinemm::python {

void bind_model(py::module_& m) {
  using model::Model;
  m.attr("SHAPE_UNIT_NAMES") = model::shape_unit_names();
  py::class_<Model>(m, "Model", "T-spline morphable model (paper Eqs. 2-3).")
      .def_readonly("tmesh", &Model::tmesh)
      .def_readonly("mean", &Model::mean, "(n, 3) mean control points")
      .def_readonly("identity_names", &Model::identity_names)
      .def_readonly("identity_basis", &Model::identity_basis,
                    "(3n, N_id) identity bases, column i flattened [x0, y0, z0, x1, ...]")
      .def_readonly("expression_names", &Model::expression_names)
      .def_readonly("expression_basis", &Model::expression_basis, "(3n, N_ex) expression bases")
      .def_readonly("shape_unit", &Model::shape_unit, "shape unit (0..8) of each control point")
      .def_readonly("template_faces", &Model::template_faces, "(F, 4) faces, -1 for triangles")
      .def_readonly("template_params", &Model::template_params, "(V, 2) template parameter points")
      .def_readonly("template_vertex_ids", &Model::template_vertex_ids)
      .def_readonly("landmark_vertices", &Model::landmark_vertices)
      .def_readonly("landmark_params", &Model::landmark_params)
      .def_readonly("interior_vertices", &Model::interior_vertices,
                    "template vertices inside the nose (the nasal passage no scan sees), ascending")
      .def_readonly("lip_seam_vertices", &Model::lip_seam_vertices,
                    "template vertices along the closed lips' seam, ascending")
      .def_readonly("metadata_json", &Model::metadata_json)
      .def_readonly("head", &Model::head, "HeadParts of the whole head, or None")
      .def_property_readonly(
          "stored_operators_key",
          [](const Model& self) -> py::object {
            return self.operators ? py::cast(self.operators->key) : py::none();
          },
          "The key of the fit operators stored with the model (build-model stores them), or None")
      .def(
          "without_stored_operators",
          [](const Model& self) {
            Model copy = self;
            copy.operators.reset();
            return copy;
          },
          "A copy without the stored fit operators (a Fitter of it computes them).")
      .def_property_readonly("control_points", &Model::control_points)
      .def_property_readonly("template_vertices", &Model::template_vertices)
      .def(
          "control_points_for",
          [](const Model& self, const Eigen::VectorXd& identity,
             const Eigen::VectorXd& expression) {
            return self.control_points_for(identity, expression);
          },
          py::arg("identity") = Eigen::VectorXd(), py::arg("expression") = Eigen::VectorXd(),
          "P = P̄ + Σ α_i P_id(i) + Σ β_i P_ex(i) (Eq. 2)")
      .def(
          "control_points_for_units",
          [](const Model& self, const Eigen::MatrixXd& identity,
             const Eigen::MatrixXd& expression) {
            return self.control_points_for_units(identity, expression);
          },
          py::arg("identity") = Eigen::MatrixXd(), py::arg("expression") = Eigen::MatrixXd(),
          "Per-shape-unit coefficients (Eq. 3): (N_id, 9) and (N_ex, 9) arrays")
      .def(
          "evaluate",
          [](const Model& self, const Eigen::MatrixXd& control_points, py::object params) {
            if (control_points.rows() != self.control_points() || control_points.cols() != 3)
              throw Error("control_points must have shape (" +
                          std::to_string(self.control_points()) + ", 3)");
            const spline::Basis basis(self.tmesh);
            Eigen::MatrixXd uv = self.template_params;
            if (!params.is_none()) uv = params.cast<Eigen::MatrixXd>();
            if (uv.cols() != 2) throw Error("params must have shape (m, 2)");
            return spline::evaluate(basis.matrix(uv), control_points);
          },
          py::arg("control_points"), py::arg("params") = py::none(),
          "Surface S(u; P) at the template vertices (default) or at (m, 2) params.")
      .def(
          "save", [](const Model& self, const std::string& path) { model::save_model(self, path); },
          py::arg("path"), "Write the model file atomically.")
      .def(
          "to_bytes", [](const Model& self) { return py::bytes(model::serialise_model(self)); },
          "The model file's bytes.")
      .def(
          "write_shape_unit_map",
          [](const Model& self, const std::string& path, int size) {
            model::write_shape_unit_map(self, path, size);
          },
          py::arg("path"), py::arg("size") = 900, "PNG of the shape units over the T-mesh.")
      .def(
          "write_heat_map",
          [](const Model& self, const Eigen::VectorXd& values, double max_value,
             const std::string& path,
             int size) { model::write_template_heat_map(self, values, max_value, path, size); },
          py::arg("values"), py::arg("max_value"), py::arg("path"), py::arg("size") = 900,
          "PNG heat map of one value per template vertex at its parameter point.");

  m.def(
      "load_model", [](const std::string& path) { return model::load_model(path); },
      py::arg("path"),
      "Read a .tsmm model file (ValueError for truncated, corrupt or wrong-version files).");
  m.def(
      "model_from_bytes",
      [](const py::bytes& data) { return model::parse_model(std::string(data), "model bytes"); },
      py::arg("data"), "Parse the bytes of a model file.");
  m.def(
      "build_model",
      [](const model::FaceKit& facekit, const std::string& region, int max_points_per_cell,
         int target_control_points, double smoothness, py::object model_expressions,
         const std::string& parameterisation) {
        model::BuildOptions o;
        if (region != "full" && region != "narrow") throw Error("region must be full or narrow");
        if (parameterisation != "area-aware" && parameterisation != "lscm")
          throw Error("parameterisation must be area-aware or lscm");
        o.parameterisation = parameterisation == "lscm" ? model::Parameterisation::lscm
                                                        : model::Parameterisation::area_aware;
        o.region = region == "narrow" ? model::FaceRegion::narrow : model::FaceRegion::full;
        o.max_points_per_cell = max_points_per_cell;
        o.target_control_points = target_control_points;
        o.smoothness = smoothness;
        if (!model_expressions.is_none())
          o.model_expressions = model_expressions.cast<std::vector<std::string>>();
        model::BuildReport r;
        model::Model built;
        {
          py::gil_scoped_release release;
          built = model::build_model(facekit, o, &r);
        }
        py::dict report;
        report["max_points_per_cell"] = r.max_points_per_cell;
        report["eye_corner_distance"] = r.eye_corner_distance;
        report["mean_error_pct"] = r.mean_error_pct;
        report["p95_error_pct"] = r.p95_error_pct;
        report["max_error_pct"] = r.max_error_pct;
        report["identity_error_pct"] = r.identity_error_pct;
        report["expression_error_pct"] = r.expression_error_pct;
        report["worst_region"] = r.worst_region;
        report["vertex_error_pct"] = r.vertex_error_pct;
        return py::make_tuple(built, report);
      },
      py::arg("facekit"), py::arg("region") = "full", py::arg("max_points_per_cell") = 0,
      py::arg("target_control_points") = 3300, py::arg("smoothness") = 1e-4,
      py::arg("model_expressions") = py::none(), py::arg("parameterisation") = "area-aware",
      "Build a model from a FaceKit (read_facekit); returns (model, report dict).\n"
      "parameterisation: area-aware (default) or lscm.");
  m.def(
      "shape_unit_at",
      [](const Eigen::Vector2d& u, const Eigen::MatrixXd& landmarks) {
        if (landmarks.rows() != 68 || landmarks.cols() != 2)
          throw Error("landmarks must have shape (68, 2)");
        return model::shape_unit_at(u, landmarks);
      },
      py::arg("u"), py::arg("landmarks68"), "Shape unit (0..8) of a parameter point.");
}

}  // namespace tsplinemm::python
