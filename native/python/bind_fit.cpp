// Bindings of the fitting pipeline: a Fitter per model, progress callback and cancellation.
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <cmath>
#include <map>
#include <sstream>
#include <string>

#include "bindings.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/fit/fit_scan.h"

namespace tsplinemm::python {
namespace {

struct Fitter {
  explicit Fitter(const model::Model& m) : model(m), problem(fit::make_fit_problem(model)) {
    problem.model = &model;  // the problem points at this copy
  }
  model::Model model;
  fit::FitProblem problem;
};

// Tuning options of Fitter.fit (experiments and the evaluation script): name -> the range a
// value must lie in (outside it a fit would fail deep inside a solver, or never end) and its
// setter. Weights and priors are >= 0; switches 0 or 1.
struct TuningOption {
  double min, max;
  void (*set)(fit::FitOptions&, double);
};
constexpr double kHuge = 1e300;

const std::map<std::string, TuningOption>& tuning_options() {
  static const std::map<std::string, TuningOption> options = {
      {"subspace_smoothness",
       {0, kHuge, [](fit::FitOptions& o, double v) { o.subspace.smoothness = v; }}},
      {"subspace_prior", {0, kHuge, [](fit::FitOptions& o, double v) { o.subspace.prior = v; }}},
      {"mirror_weight", {0, 1, [](fit::FitOptions& o, double v) { o.mirror_weight = v; }}},
      {"expression_prior",
       {0, kHuge, [](fit::FitOptions& o, double v) { o.subspace.expression_prior = v; }}},
      {"detail_smoothness",
       {0, kHuge, [](fit::FitOptions& o, double v) { o.details.smoothness = v; }}},
      {"identity_smoothness",
       {0, kHuge, [](fit::FitOptions& o, double v) { o.details.identity_smoothness = v; }}},
      {"contour", {0, kHuge, [](fit::FitOptions& o, double v) { o.details.contour = v; }}},
      {"subspace_rounds",
       {1, 100, [](fit::FitOptions& o, double v) { o.subspace_rounds = static_cast<int>(v); }}},
      {"detail_rounds",
       {0, 10, [](fit::FitOptions& o, double v) { o.detail_rounds = static_cast<int>(v); }}},
      {"trim_factor", {1, kHuge, [](fit::FitOptions& o, double v) { o.trim_factor = v; }}},
      {"max_scan_points",
       {1000, 1e9,
        [](fit::FitOptions& o, double v) { o.prepare.max_points = static_cast<int>(v); }}},
      {"unobserved_ridge",
       {0, kHuge, [](fit::FitOptions& o, double v) { o.details.unobserved_ridge = v; }}},
      {"ridge", {0, kHuge, [](fit::FitOptions& o, double v) { o.details.ridge = v; }}},
      {"expression_ridge",
       {0, kHuge, [](fit::FitOptions& o, double v) { o.details.expression_ridge = v; }}},
      {"active_expression_ridge",
       {0, kHuge, [](fit::FitOptions& o, double v) { o.details.active_expression_ridge = v; }}},
      {"separation_prior",
       {0, kHuge, [](fit::FitOptions& o, double v) { o.separation.prior = v; }}},
      {"separation_expression_prior",
       {0, kHuge, [](fit::FitOptions& o, double v) { o.separation.expression_prior = v; }}},
      {"separation_expression_coupling",
       {0, kHuge, [](fit::FitOptions& o, double v) { o.separation.expression_coupling = v; }}},
      {"separation_nonnegative",
       {0, 1, [](fit::FitOptions& o, double v) { o.separation.nonnegative_expressions = v != 0; }}},
      {"separation_min_expression_weight",
       {0, 1, [](fit::FitOptions& o, double v) { o.separation.min_expression_weight = v; }}},
      {"separation_contour_gaps",
       {0, kHuge, [](fit::FitOptions& o, double v) { o.separation.contour_gaps = v; }}},
      {"contour_reference_mean",
       {0, 1, [](fit::FitOptions& o, double v) { o.details.contour_reference_mean = v != 0; }}},
      {"separate_identity",
       {0, 1, [](fit::FitOptions& o, double v) { o.separation.enabled = v != 0; }}},
      {"jaw_start", {0, 1, [](fit::FitOptions& o, double v) { o.jaw_start = v != 0; }}},
      {"smile_start",
       {0, 1,
        [](fit::FitOptions& o, double v) {
          if (v == 0) o.jaw.smile_weights.clear();
        }}},
      {"segments_as_shape_units",
       {0, 1, [](fit::FitOptions& o, double v) { o.segments_as_shape_units = v != 0; }}},
      {"try_common_axes", {0, 1, [](fit::FitOptions& o, double v) { o.try_common_axes = v != 0; }}},
      {"detail_tolerance", {0, 1, [](fit::FitOptions& o, double v) { o.details.tolerance = v; }}},
      {"subspace_tolerance",
       {0, 1, [](fit::FitOptions& o, double v) { o.subspace.tolerance = v; }}},
  };
  return options;
}

}  // namespace

void bind_fit(py::module_& m) {
  static py::exception<fit::Cancelled> cancelled(m, "FitCancelled", PyExc_RuntimeError);
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const fit::Cancelled& e) {
      cancelled(e.what());
    }
  });

  py::class_<Fitter>(m, "Fitter", "Fits one model to scans (operators computed once).")
      .def(py::init<const model::Model&>(), py::arg("model"))
      .def_property_readonly("model", [](const Fitter& f) { return f.model; })
      .def(
          "fit",
          [](Fitter& self, const Eigen::MatrixXd& vertices, py::object faces,
             py::object landmark_indices, py::object landmark_positions, const std::string& method,
             const Eigen::Vector3d& up, const Eigen::Vector3d& forward, bool identity_only,
             py::object progress, const py::dict& tuning) {
            if (vertices.cols() != 3) throw Error("vertices must have shape (n, 3)");
            io::Mesh scan;
            scan.vertices = vertices;
            if (!faces.is_none()) {
              const Eigen::MatrixXi f = faces.cast<Eigen::MatrixXi>();
              if (f.size() && f.cols() != 3) throw Error("faces must have shape (f, 3)");
              scan.faces = f;
            }
            io::Landmarks lm;
            const bool has_landmarks = !landmark_indices.is_none();
            if (has_landmarks) {
              lm.indices = landmark_indices.cast<Eigen::VectorXi>();
              const Eigen::MatrixXd pos = landmark_positions.cast<Eigen::MatrixXd>();
              if (pos.cols() != 3 || pos.rows() != lm.indices.size())
                throw Error("landmark_positions must have shape (len(landmark_indices), 3)");
              lm.positions = pos;
            }
            fit::FitOptions o;
            o.method = fit::fit_method_from_name(method);
            o.up = up;
            o.forward = forward;
            o.expressions = !identity_only;
            for (const auto& [key, value] : tuning) {
              const std::string k = py::str(key);
              const auto option = tuning_options().find(k);
              if (option == tuning_options().end())
                throw Error("unknown tuning option '" + k + "'");
              const double v = value.cast<double>();
              if (!std::isfinite(v))
                throw Error("tuning option '" + k + "' must be a finite number");
              const TuningOption& t = option->second;
              if (v < t.min || v > t.max) {
                std::ostringstream range;
                range << "tuning option '" << k << "' must be "
                      << (t.max == kHuge ? "at least " : "in [") << t.min;
                if (t.max != kHuge) range << ", " << t.max << "]";
                throw Error(range.str() + " (got " + py::str(value).cast<std::string>() + ")");
              }
              t.set(o, v);
            }
            if (!progress.is_none()) {
              o.progress = [progress](const std::string& stage, double fraction) {
                py::gil_scoped_acquire gil;
                const py::object r = progress(stage, fraction);
                return r.is_none() || r.cast<bool>();
              };
            }
            fit::FitResult r;
            {
              py::gil_scoped_release release;
              r = fit::fit_scan(self.problem, scan, has_landmarks ? &lm : nullptr, o);
            }
            py::dict out;
            out["fitted"] = r.fitted;
            out["neutral"] = r.neutral;
            out["vertex_distance"] = r.vertex_distance;
            out["vertex_weight"] = r.vertex_weight;
            out["identity"] = r.identity;
            out["expression"] = r.expression;
            out["control_points"] = r.control_points;
            out["identity_control_points"] = r.identity_control_points;
            out["identity_detail"] = r.identity_detail;
            out["expression_detail"] = r.expression_detail;
            out["model_to_scan"] = r.model_to_scan.matrix();
            out["converged"] = r.converged;
            out["report"] = py::module_::import("json").attr("loads")(r.report_json);
            return out;
          },
          py::arg("vertices"), py::arg("faces") = py::none(),
          py::arg("landmark_indices") = py::none(), py::arg("landmark_positions") = py::none(),
          py::arg("method") = "tsmm-ref", py::arg("up") = Eigen::Vector3d(0, 1, 0),
          py::arg("forward") = Eigen::Vector3d(0, 0, 1), py::arg("identity_only") = false,
          py::arg("progress") = py::none(), py::arg("tuning") = py::dict(),
          "Fit a scan (vertices (n, 3), optional triangles (f, 3), optional iBUG-68 landmarks).\n"
          "method: tsmm-ref | tsmm-su | 3dmm-global | 3dmm-segments. progress(stage, fraction)\n"
          "may return False to cancel (raises FitCancelled). Returns a dict: fitted, neutral "
          "(template\n"
          "vertices in the scan frame), coefficients, control points, report. tuning: dict of\n"
          "subspace_smoothness, subspace_prior, expression_prior, detail_smoothness,\n"
          "identity_smoothness, contour, contour_reference_mean (0/1: E_c toward the mean face's\n"
          "contours, or toward Algorithm 1's identity part), subspace_rounds, detail_rounds, "
          "trim_factor,\n"
          "unobserved_ridge, ridge, expression_ridge, active_expression_ridge,\n"
          "separation_prior, separation_expression_prior, separation_expression_coupling,\n"
          "separation_nonnegative (0/1: blend-shape weights >= 0), "
          "separation_min_expression_weight\n"
          "(0..1: weaker expressions stay in the neutral face), separate_identity (0/1),\n"
          "try_common_axes (0/1: without landmarks, also try other axis conventions when\n"
          "up/forward find no face), jaw_start (0/1: without landmarks, start from the jaw\n"
          "opening that meets the scan best), smile_start (0/1: then also from a smile of the\n"
          "mean face), detail_tolerance, subspace_tolerance (0..1),\n"
          "mirror_weight (0..1; 0: no mirrored targets for the side a scan misses),\n"
          "segments_as_shape_units (0/1: 3dmm-segments on the nine shape units instead of\n"
          "Blanz & Vetter's four segments),\n"
          "max_scan_points; values must be finite numbers in the option's range (weights and\n"
          "priors >= 0, subspace_rounds 1..100, detail_rounds 0..10, trim_factor >= 1).");
}

}  // namespace tsplinemm::python
