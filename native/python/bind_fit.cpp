// Bindings of the fitting pipeline: the options tree as typed classes (from the core's
// describe_options tables), a Fitter per model, progress callback and cancellation.
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <deque>
#include <optional>
#include <string>

#include "bindings.h"
#include "convert.h"
#include "tsplinemm/batch/fit_files.h"
#include "tsplinemm/batch/resume.h"
#include "tsplinemm/batch/sequence_files.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/fit/expression_weights.h"
#include "tsplinemm/fit/fit_scan.h"
#include "tsplinemm/fit/fit_sequence.h"
#include "tsplinemm/json/fit_json.h"

namespace tsplinemm::python {
namespace {

struct Fitter {
  explicit Fitter(const model::Model& m) : model(m), problem(fit::make_fit_problem(model)) {
    problem.model = &model;  // the problem points at this copy
  }
  model::Model model;
  fit::FitProblem problem;
};

// Docstrings outlive the binding calls.
const char* keep(std::string text) {
  static std::deque<std::string> texts;
  texts.push_back(std::move(text));
  return texts.back().c_str();
}

template <class V>
std::string default_text(const V& value) {
  return py::repr(py::cast(value));
}
std::string default_text(fit::FitMethod m) {
  return "'" + fit::fit_method_name(m) + "'";
}

// One Python class per options struct, a property per field of its describe_options table.
template <class S>
struct ClassBinder {
  py::class_<S>& cls;
  S defaults{};

  static std::string doc(const char* text, const std::string& default_value,
                         const fit::Range& range) {
    std::string out = std::string(text) + " (default " + default_value;
    if (!(std::isinf(range.min) && std::isinf(range.max)))
      out += "; " + fit::range_description(range);
    return out + ")";
  }
  template <class M>
  void field(const char* name, M S::*member, const fit::Range& range, const char* text) {
    cls.def_readwrite(name, member, keep(doc(text, default_text(defaults.*member), range)));
  }
  void field(const char* name, fit::FitMethod S::*member, const fit::Range& range,
             const char* text) {
    cls.def_property(
        name, [member](const S& s) { return fit::fit_method_name(s.*member); },
        [member](S& s, const std::string& v) { s.*member = fit::fit_method_from_name(v); },
        keep(doc(text, default_text(defaults.*member), range)));
  }
  template <class G>
  void group(const char* name, G S::*member, const char* text) {
    cls.def_readwrite(name, member, text);
  }
};

template <class S>
py::class_<S> bind_options(py::module_& m, const char* name, const char* doc) {
  py::class_<S> cls(m, name, doc);
  cls.def(py::init<>());
  ClassBinder<S> binder{cls};
  fit::describe_options(binder, fit::Of<S>{});
  return cls;
}

// A FitOptions from None (the defaults), a FitOptions, or a dict of options by name.
fit::FitOptions options_from(const py::object& options) {
  if (options.is_none()) return {};
  if (py::isinstance<fit::FitOptions>(options)) return options.cast<fit::FitOptions>();
  if (py::isinstance<py::dict>(options)) {
    fit::FitOptions o;
    json::read_options(from_python(options, "options"), o);
    return o;
  }
  throw Error("options must be a FitOptions, a dict of options or None (got " +
              std::string(py::str(options.get_type().attr("__name__"))) + ")");
}

// A scan from numpy arrays: vertices (n, 3), optional triangles (f, 3).
io::Mesh scan_from(const Eigen::MatrixXd& vertices, const py::object& faces) {
  if (vertices.cols() != 3) throw Error("vertices must have shape (n, 3)");
  io::Mesh scan;
  scan.vertices = vertices;
  if (!faces.is_none()) {
    const Eigen::MatrixXi f = faces.cast<Eigen::MatrixXi>();
    if (f.size() && f.cols() != 3) throw Error("faces must have shape (f, 3)");
    scan.faces = f;
  }
  return scan;
}

// Landmarks from iBUG numbers and positions (None: none); whether there are any.
bool landmarks_from(const py::object& indices, const py::object& positions, io::Landmarks& lm) {
  if (indices.is_none()) return false;
  lm.indices = indices.cast<Eigen::VectorXi>();
  const Eigen::MatrixXd pos = positions.cast<Eigen::MatrixXd>();
  if (pos.cols() != 3 || pos.rows() != lm.indices.size())
    throw Error("landmark_positions must have shape (len(landmark_indices), 3)");
  lm.positions = pos;
  return true;
}

// progress(stage, fraction) -> options.progress (None: none); False cancels.
void set_progress(fit::FitOptions& o, const py::object& progress) {
  if (progress.is_none()) return;
  o.progress = [progress](const std::string& stage, double fraction) {
    py::gil_scoped_acquire gil;
    const py::object r = progress(stage, fraction);
    return r.is_none() || r.cast<bool>();
  };
}

// Fitter.fit's dict of a result.
py::dict result_dict(const fit::FitResult& r, const fit::FitProblem& problem) {
  py::dict out;
  out["fitted"] = r.fitted;
  out["neutral"] = r.neutral;
  out["vertex_distance"] = r.vertex_distance;
  out["vertex_weight"] = r.vertex_weight;
  out["vertex_past_scan_edge"] = r.vertex_past_scan_edge;
  out["identity"] = r.identity;
  out["expression"] = r.expression;
  out["control_points"] = r.control_points;
  out["identity_control_points"] = r.identity_control_points;
  out["identity_detail"] = r.identity_detail;
  out["expression_detail"] = r.expression_detail;
  out["model_to_scan"] = r.model_to_scan.matrix();
  out["converged"] = r.converged;
  nlohmann::json report = json::to_json(r.report);
  report["expressions"] = json::expression_weights_json(r.report, problem.model->expression_names,
                                                        model::NameStyle::arkit);
  out["report"] = to_python(report);
  out["expression_weights"] = r.report.expression_weights;
  return out;
}

// A frame's fit as pickled (FrameFit, for a Dask worker's result): its surfaces, coefficients,
// control points, pose and what fit-sequence's files report of it.
py::dict frame_state(const fit::FitResult& r) {
  py::dict d;
  d["fitted"] = r.fitted;
  d["neutral"] = r.neutral;
  d["vertex_distance"] = r.vertex_distance;
  d["vertex_weight"] = r.vertex_weight;
  d["identity"] = r.identity;
  d["expression"] = r.expression;
  d["control_points"] = r.control_points;
  d["identity_control_points"] = r.identity_control_points;
  d["identity_detail"] = r.identity_detail;
  d["expression_detail"] = r.expression_detail;
  d["scale"] = r.model_to_scan.scale;
  d["rotation"] = r.model_to_scan.rotation;
  d["translation"] = r.model_to_scan.translation;
  d["converged"] = r.converged;
  d["method"] = r.report.method;
  d["mean_distance"] = r.report.mean_distance;
  d["doubtful"] = r.report.reliability.doubtful;
  d["reasons"] = r.report.reliability.reasons;
  d["total_ms"] = r.report.stages.total_ms;
  d["expression_weights"] = r.report.expression_weights;
  return d;
}

fit::FitResult frame_from_state(const py::dict& d) {
  fit::FitResult r;
  r.fitted = d["fitted"].cast<Eigen::MatrixX3d>();
  r.neutral = d["neutral"].cast<Eigen::MatrixX3d>();
  r.vertex_distance = d["vertex_distance"].cast<Eigen::VectorXd>();
  r.vertex_weight = d["vertex_weight"].cast<Eigen::VectorXd>();
  r.identity = d["identity"].cast<Eigen::MatrixXd>();
  r.expression = d["expression"].cast<Eigen::MatrixXd>();
  r.control_points = d["control_points"].cast<Eigen::MatrixX3d>();
  r.identity_control_points = d["identity_control_points"].cast<Eigen::MatrixX3d>();
  r.identity_detail = d["identity_detail"].cast<Eigen::MatrixX3d>();
  r.expression_detail = d["expression_detail"].cast<Eigen::MatrixX3d>();
  r.model_to_scan.scale = d["scale"].cast<double>();
  r.model_to_scan.rotation = d["rotation"].cast<Eigen::Matrix3d>();
  r.model_to_scan.translation = d["translation"].cast<Eigen::Vector3d>();
  r.converged = d["converged"].cast<bool>();
  r.report.model_to_scan = r.model_to_scan;
  r.report.converged = r.converged;
  r.report.method = d["method"].cast<std::string>();
  r.report.mean_distance = d["mean_distance"].cast<double>();
  r.report.reliability.doubtful = d["doubtful"].cast<bool>();
  r.report.reliability.reasons = d["reasons"].cast<std::vector<std::string>>();
  r.report.stages.total_ms = d["total_ms"].cast<double>();
  r.report.expression_weights = d["expression_weights"].cast<std::vector<double>>();
  return r;
}

// Fitter.fit_sequence's dict of the frames fitted alone and their join.
py::dict sequence_dict(const std::vector<fit::FitResult>& results, const fit::SequenceFit& seq,
                       const fit::FitProblem& problem) {
  py::list out_frames;
  for (size_t k = 0; k < results.size(); ++k) {
    py::dict d = result_dict(results[k], problem);
    const fit::SequenceFrame& f = seq.frames[k];
    d["own_neutral"] = d["neutral"];
    d["own_expression_weights"] = d["expression_weights"];
    d["neutral"] = f.neutral;
    d["model_to_scan"] = f.model_to_scan.matrix();
    d["control_points"] = f.control_points;
    d["expression"] = f.expression;
    d["expression_detail"] = f.expression_detail;
    const std::vector<double> w(f.weights.data(), f.weights.data() + f.weights.size());
    d["expression_weights"] = w;
    d["expressions"] = to_python(
        json::expression_weights_json(w, problem.model->expression_names, model::NameStyle::arkit));
    out_frames.append(d);
  }
  py::dict out;
  out["frames"] = out_frames;
  out["identity"] = seq.identity;
  out["identity_control_points"] = seq.identity_control_points;
  out["identity_detail"] = seq.identity_detail;
  out["neutral"] = seq.frames[0].neutral;
  out["weight_change"] = seq.weight_change;
  out["join_ms"] = seq.join_ms;
  return out;
}

fit::SequenceOptions sequence_options(double smooth, int rounds, double expression_prior) {
  fit::SequenceOptions so;
  so.smoothness = smooth;
  so.rounds = rounds;
  so.expression_prior = expression_prior;
  return so;
}

// Per frame whether a cut comes before it, from the frames listed in `cuts`.
std::vector<bool> cut_flags(const std::vector<int>& cuts, size_t frames) {
  std::vector<bool> cut(frames, false);
  for (int k : cuts) {
    if (k < 0 || k >= static_cast<int>(frames))
      throw Error("cut " + std::to_string(k) + " is not a frame of the sequence");
    cut[k] = true;
  }
  return cut;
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

  bind_options<fit::PrepareScanOptions>(m, "PrepareScanOptions",
                                        "Welding, normalisation and the point budget of a scan.");
  bind_options<fit::AlignmentOptions>(
      m, "AlignmentOptions", "π: landmarks or the automatic start, then robust ICP (Sec. 3.3.1).");
  bind_options<fit::JawStartOptions>(m, "JawStartOptions",
                                     "The landmark-free jaw and smile start (jaw_start.h).");
  bind_options<fit::TargetOptions>(
      m, "TargetOptions", "Each round's correspondences and what the solves take (Sec. 3.3.3).");
  bind_options<fit::SubspaceOptions>(m, "SubspaceOptions",
                                     "Algorithm 1: per-shape-unit coefficients (Sec. 3.3.2).");
  bind_options<fit::DetailOptions>(m, "DetailOptions",
                                   "Algorithm 2: details ξ_id, ξ_ex and the contour term (Eq. 8).");
  bind_options<fit::SeparationOptions>(m, "SeparationOptions",
                                       "The neutral face's separation from the expression.");
  bind_options<fit::FitOptions>(
      m, "FitOptions",
      "Every setting of a fit (FitOptions in fit_options.h), by the names the CLI's --options "
      "file uses.\nFitOptions() holds the defaults; FitOptions.from_dict({...}) sets any subset "
      "by name.")
      .def_static(
          "from_dict", [](const py::dict& d) { return options_from(d); }, py::arg("options"),
          "Options from a nested dict of names (as to_dict() returns); unknown names and wrong "
          "types raise ValueError.")
      .def(
          "to_dict", [](const fit::FitOptions& o) { return to_python(json::to_json(o)); },
          "Every option by name, as a nested dict.")
      .def(
          "validate", [](const fit::FitOptions& o) { fit::validate(o); },
          "Raise ValueError naming the first option outside its range.")
      .def("__repr__", [](const fit::FitOptions& o) {
        return "FitOptions.from_dict(" + json::to_json(o).dump() + ")";
      });

  py::class_<fit::FitResult>(
      m, "FrameFit",
      "One frame's fit (Fitter.fit_frame) for Fitter.join_sequence_files; pickles its surfaces,\n"
      "coefficients, control points, pose and the figures fit-sequence reports of it.")
      .def_property_readonly("converged", [](const fit::FitResult& r) { return r.converged; })
      .def_property_readonly("doubtful",
                             [](const fit::FitResult& r) { return r.report.reliability.doubtful; })
      .def_property_readonly("mean_distance",
                             [](const fit::FitResult& r) { return r.report.mean_distance; })
      .def_property_readonly("fit_ms",
                             [](const fit::FitResult& r) { return r.report.stages.total_ms; })
      .def(py::pickle([](const fit::FitResult& r) { return frame_state(r); },
                      [](const py::dict& d) { return frame_from_state(d); }));

  py::class_<Fitter>(m, "Fitter", "Fits one model to scans (operators computed once).")
      .def(py::init<const model::Model&>(), py::arg("model"))
      .def_property_readonly("model", [](const Fitter& f) { return f.model; })
      .def(
          "fit",
          [](Fitter& self, const Eigen::MatrixXd& vertices, py::object faces,
             py::object landmark_indices, py::object landmark_positions, py::object method,
             py::object up, py::object forward, py::object identity_only, py::object progress,
             py::object options) {
            const io::Mesh scan = scan_from(vertices, faces);
            io::Landmarks lm;
            const bool has_landmarks = landmarks_from(landmark_indices, landmark_positions, lm);
            fit::FitOptions o = options_from(options);
            if (!method.is_none()) o.method = fit::fit_method_from_name(method.cast<std::string>());
            if (!up.is_none()) o.alignment.up = up.cast<Eigen::Vector3d>();
            if (!forward.is_none()) o.alignment.forward = forward.cast<Eigen::Vector3d>();
            if (!identity_only.is_none()) o.expressions = !identity_only.cast<bool>();
            set_progress(o, progress);
            fit::FitResult r;
            {
              py::gil_scoped_release release;
              r = fit::fit_scan(self.problem, scan, has_landmarks ? &lm : nullptr, o);
            }
            return result_dict(r, self.problem);
          },
          py::arg("vertices"), py::arg("faces") = py::none(),
          py::arg("landmark_indices") = py::none(), py::arg("landmark_positions") = py::none(),
          py::arg("method") = py::none(), py::arg("up") = py::none(),
          py::arg("forward") = py::none(), py::arg("identity_only") = py::none(),
          py::arg("progress") = py::none(), py::arg("options") = py::none(),
          "Fit a scan (vertices (n, 3), optional triangles (f, 3), optional iBUG-68 landmarks).\n"
          "options: a FitOptions, a dict of options by name (FitOptions.from_dict) or None (the\n"
          "defaults); method (tsmm-ref | tsmm-su | 3dmm-global | 3dmm-segments), up, forward\n"
          "(the scan's axes for the landmark-free start) and identity_only override it when\n"
          "given. progress(stage, fraction) may return False to cancel (raises FitCancelled).\n"
          "Returns a dict: fitted, neutral (template vertices in the scan frame), "
          "vertex_distance,\n"
          "vertex_weight, vertex_past_scan_edge (past the scan's own edge: no data, not fit\n"
          "error), coefficients, control points, model_to_scan, converged, report\n"
          "(its 'expressions': the weights by ARKit name), expression_weights (model order).")
      .def(
          "fit_sequence",
          [](Fitter& self, const py::list& frames, py::object options, double smooth,
             const std::vector<int>& cuts, int jobs, int rounds, double expression_prior,
             py::object progress) {
            fit::FitOptions o = options_from(options);
            set_progress(o, progress);
            std::vector<io::Mesh> scans;
            std::vector<io::Landmarks> marks(frames.size());
            std::vector<const io::Landmarks*> landmarks;
            std::vector<std::string> names;
            for (size_t k = 0; k < frames.size(); ++k) {
              const py::dict f = frames[k].cast<py::dict>();
              auto get = [&](const char* key) {
                return f.contains(key) ? py::object(f[key]) : py::object(py::none());
              };
              names.push_back(get("name").is_none() ? "" : get("name").cast<std::string>());
              scans.push_back(scan_from(get("vertices").cast<Eigen::MatrixXd>(), get("faces")));
              landmarks.push_back(
                  landmarks_from(get("landmark_indices"), get("landmark_positions"), marks[k])
                      ? &marks[k]
                      : nullptr);
            }
            const std::vector<bool> cut = cut_flags(cuts, frames.size());
            const fit::SequenceOptions so = sequence_options(smooth, rounds, expression_prior);
            std::vector<fit::FitResult> results;
            fit::SequenceFit seq;
            {
              py::gil_scoped_release release;
              results = fit::fit_frames(self.problem, scans, landmarks, o, jobs, names);
              fit::report_progress(o, "joining the frames", 1.0);
              seq = fit::join_sequence(self.problem, o, results, cut, so);
            }
            return sequence_dict(results, seq, self.problem);
          },
          py::arg("frames"), py::arg("options") = py::none(),
          py::arg("smooth") = fit::SequenceOptions().smoothness,
          py::arg("cuts") = std::vector<int>(), py::arg("jobs") = 0,
          py::arg("rounds") = fit::SequenceOptions().rounds,
          py::arg("expression_prior") = fit::SequenceOptions().expression_prior,
          py::arg("progress") = py::none(),
          "Fit the frames of one person (a list of dicts: vertices, optional faces,\n"
          "landmark_indices, landmark_positions, name: the frame's in an error) with one identity: "
          "each frame fitted alone\n"
          "(jobs at a time; 0: one per core, as many as memory allows), then the shared α and ξ_id "
          "and per-frame β with the weights'\n"
          "frame-to-frame change weighted by smooth (none across the frames listed in cuts, each\n"
          "starting a new shot). progress(stage, fraction) may return False to cancel (raises\n"
          "FitCancelled). Returns a dict: neutral (the shared neutral in frame 0's scan frame),\n"
          "identity, identity_control_points, identity_detail, weight_change, join_ms, and\n"
          "frames: per frame Fitter.fit's dict with the sequence's neutral (in its own scan\n"
          "frame), model_to_scan and control_points (the sequence's model frame), expression, "
          "expression_detail, expression_weights and expressions (by ARKit\n"
          "name); own_neutral and own_expression_weights are the frame's fitted alone.")
      .def(
          "join_sequence",
          [](Fitter& self, const std::vector<fit::FitResult>& frames, py::object options,
             double smooth, const std::vector<int>& cuts, int rounds, double expression_prior) {
            const fit::FitOptions o = options_from(options);
            const fit::SequenceOptions so = sequence_options(smooth, rounds, expression_prior);
            const std::vector<bool> cut = cut_flags(cuts, frames.size());
            fit::SequenceFit seq;
            {
              py::gil_scoped_release release;
              seq = fit::join_sequence(self.problem, o, frames, cut, so);
            }
            return sequence_dict(frames, seq, self.problem);
          },
          py::arg("frames"), py::arg("options") = py::none(),
          py::arg("smooth") = fit::SequenceOptions().smoothness,
          py::arg("cuts") = std::vector<int>(), py::arg("rounds") = fit::SequenceOptions().rounds,
          py::arg("expression_prior") = fit::SequenceOptions().expression_prior,
          "fit_sequence's second half: joins frames fitted alone (FrameFits of fit_frame, with\n"
          "the options they were fitted with) into one identity; returns fit_sequence's dict.")
      .def(
          "fit_frame",
          [](Fitter& self, const std::string& scan, const std::string& landmarks,
             py::object options) {
            const fit::FitOptions o = options_from(options);
            py::gil_scoped_release release;
            return batch::fit_scan_file(self.problem, scan, landmarks, o);
          },
          py::arg("scan"), py::arg("landmarks") = "", py::arg("options") = py::none(),
          "Fit one frame of a sequence from its scan file (and landmark file, '' for none) as\n"
          "fit-sequence fits each frame; returns a FrameFit (picklable: a Dask task's result)\n"
          "for join_sequence_files.")
      .def(
          "join_sequence_files",
          [](Fitter& self, const std::string& list, const std::vector<fit::FitResult>& frames,
             const std::string& out_dir, py::object options, double smooth,
             const std::string& neutral, double fps, bool frames_out, const std::string& names) {
            const fit::FitOptions o = options_from(options);
            const fit::SequenceOptions so = sequence_options(
                smooth, fit::SequenceOptions().rounds, fit::SequenceOptions().expression_prior);
            const batch::SequenceFiles files{out_dir, neutral, frames_out, fps};
            const model::NameStyle style = model::name_style_from_name(names);
            nlohmann::json line;
            {
              py::gil_scoped_release release;
              line = batch::join_sequence_files(self.problem, o, batch::read_sequence_list(list),
                                                frames, so, files, style);
            }
            return to_python(line);
          },
          py::arg("list"), py::arg("frames"), py::arg("out_dir"), py::arg("options") = py::none(),
          py::arg("smooth") = fit::SequenceOptions().smoothness, py::arg("neutral") = "neutral.obj",
          py::arg("fps") = 30.0, py::arg("frames_out") = false, py::arg("names") = "arkit",
          "fit-sequence after its frames are fitted (fit_frame, one per frame of list, e.g. on\n"
          "Dask workers): joins them into one identity (smooth: the weights' frame-to-frame\n"
          "change; list's cuts) and writes out_dir/neutral (.glb: the whole head),\n"
          "weights.csv, weights.json and with frames_out <stem>.obj per frame, as fit-sequence\n"
          "writes them (each atomic, all or none). options: the frames' fit options. Returns\n"
          "fit-sequence's line without the run's times (neutral, csv, frames, doubtful, join_ms).")
      .def(
          "fit_files",
          [](Fitter& self, const std::string& scan, const std::string& out,
             const std::string& landmarks, const std::string& neutral_out,
             const std::string& report, const std::string& landmarks_out, py::object options,
             const std::string& names, const std::string& report_output,
             const std::string& run_key) {
            const fit::FitOptions o = options_from(options);
            const model::NameStyle style = model::name_style_from_name(names);
            batch::FitFiles files;
            files.out = out;
            files.neutral_out = neutral_out;
            files.report = report;
            files.landmarks_out = landmarks_out;
            files.report_output = report_output;
            files.run_key = run_key;
            nlohmann::json line;
            {
              py::gil_scoped_release release;
              line = batch::fit_scan_files(self.problem, scan, landmarks, o, files, style);
            }
            return to_python(line);
          },
          py::arg("scan"), py::arg("out"), py::arg("landmarks") = "", py::arg("neutral_out") = "",
          py::arg("report") = "", py::arg("landmarks_out") = "", py::arg("options") = py::none(),
          py::arg("names") = "arkit", py::arg("report_output") = "", py::arg("run_key") = "",
          "Fit a scan file (and its landmark file) and write its files as `tsplinemm fit-batch`\n"
          "does (out: .obj, .ply or .stl; an empty path is not written; each file atomic, all or\n"
          "none). report_output: the report's 'output' when the files are written under temporary\n"
          "names (default out); run_key: the report's (batch_run_key). Returns fit-batch's line\n"
          "for the scan as a dict.");

  m.def(
      "batch_run_key",
      [](const std::string& model, py::object options, const std::string& names) {
        return batch::batch_run_key(model, options_from(options),
                                    model::name_style_from_name(names));
      },
      py::arg("model"), py::arg("options") = py::none(), py::arg("names") = "arkit",
      "What makes a batch's fits the same (batch/resume.h): the model file's checksum, the\n"
      "options (None, a FitOptions or a dict) and the name style, as 16 hex digits; each batch\n"
      "report carries it as 'run_key'.");
  m.def(
      "batch_resumed_line",
      [](const std::string& scan, const std::string& landmarks, const std::string& stem,
         const std::string& out_dir, bool write_landmarks,
         const std::string& run_key) -> py::object {
        batch::BatchEntry entry;
        entry.scan = scan;
        entry.landmarks = landmarks;
        entry.stem = stem;
        const std::optional<nlohmann::json> line =
            batch::resumed_line(entry, out_dir, write_landmarks, run_key);
        return line ? to_python(*line) : py::none();
      },
      py::arg("scan"), py::arg("landmarks"), py::arg("stem"), py::arg("out_dir"),
      py::arg("write_landmarks"), py::arg("run_key"),
      "fit-batch --resume's test for one scan: its line (a dict, 'resumed': True) when a run\n"
      "with run_key left all its files in out_dir, its report no older than the scan and its\n"
      "landmarks; None when it must be fitted.");
  m.def(
      "expression_weights",
      [](const model::Model& model, const Eigen::MatrixXd& beta) {
        return fit::expression_weights(model, beta);
      },
      py::arg("model"), py::arg("beta"),
      "One weight per expression from per-shape-unit β (N_ex, 9) or (N_ex, 1): the least-squares "
      "weight of the whole mode, the unit weights weighted by the mode's motion in each unit.");
}

}  // namespace tsplinemm::python
