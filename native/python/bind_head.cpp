// Bindings of the whole head (fit/whole_head.h, fit/make_head_parts.h, model/head_parts.h).
#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include "bindings.h"
#include "convert.h"
#include "tsplinemm/fit/make_head_parts.h"
#include "tsplinemm/fit/whole_head.h"
#include "tsplinemm/io/gltf.h"

namespace tsplinemm::python {

void bind_head(py::module_& m) {
  using model::HeadParts;
  py::class_<HeadParts>(m, "HeadParts",
                        "ICT-FaceKit's whole head around the face (model/head_parts.h): parts, "
                        "topology, UVs and what makes the parts follow the face.")
      .def_readonly("names", &HeadParts::names, "part names in ICT's order (part 0: the face)")
      .def_readonly("vertex_begin", &HeadParts::vertex_begin,
                    "(parts + 1,) part k owns vertices [vertex_begin[k], vertex_begin[k+1])")
      .def_readonly("face_begin", &HeadParts::face_begin,
                    "(parts + 1,) part k owns faces [face_begin[k], face_begin[k+1])")
      .def_readonly("neutral", &HeadParts::neutral, "(V, 3) ICT's generic neutral")
      .def_readonly("faces", &HeadParts::faces, "(F, 4) ICT's faces, -1 for triangles")
      .def_readonly("uvs", &HeadParts::uvs, "(T, 2) texture coordinates (the OBJ's vt)")
      .def_readonly("face_uvs", &HeadParts::face_uvs, "(F, 4) index into uvs per face corner")
      .def_readonly("rigid_ranges", &HeadParts::rigid_ranges,
                    "(R, 2) vertex ranges [begin, end) moved rigidly (eyeballs, teeth)")
      .def_readonly("identity_modes", &HeadParts::identity_modes,
                    "(3P, K) the model's first K identity modes on the part vertices")
      .def_readonly("expression_deltas", &HeadParts::expression_deltas,
                    "(3P, E) the model's expressions on the part vertices")
      .def_property_readonly("face_vertices", &HeadParts::face_vertices)
      .def_property_readonly(
          "vertex_uvs", [](const HeadParts& p) { return model::vertex_uvs(p); },
          "(V, 2) one texture coordinate per vertex (its first corner's)");

  py::class_<fit::HeadMesh>(m, "HeadMesh", "The whole head of a face (fit/whole_head.h).")
      .def_readonly("vertices", &fit::HeadMesh::vertices,
                    "(V, 3) in the face's frame; rows [0, V_face) are the given face")
      .def_readonly("expression_deltas", &fit::HeadMesh::expression_deltas,
                    "per model expression, (V, 3) deltas from vertices")
      .def_readonly("identity", &fit::HeadMesh::identity, "ICT identity coefficients found")
      .def_readonly("model_to_face", &fit::HeadMesh::model_to_face);

  py::class_<fit::HeadRig>(m, "HeadRig",
                           "What the parts of a model need, prepared once (like Fitter).")
      .def(py::init([](const model::Model& model, double identity_prior, double screening) {
             fit::HeadOptions options;
             options.identity_prior = identity_prior;
             options.screening = screening;
             py::gil_scoped_release release;
             return fit::make_head_rig(model, options);
           }),
           py::arg("model"), py::arg("identity_prior") = fit::HeadOptions().identity_prior,
           py::arg("screening") = fit::HeadOptions().screening,
           "HeadRig(model, identity_prior=1e-3, screening=1e-3); ValueError for a model "
           "without head parts.")
      .def_readonly("parts", &fit::HeadRig::parts)
      .def_readonly("attached", &fit::HeadRig::attached,
                    "(P,) face vertex each part vertex coincides with, -1 for none")
      .def(
          "whole_head",
          [](const fit::HeadRig& rig, const py::handle& neutral_face,
             const py::object& model_to_face, const py::object& expression_deltas,
             bool with_expressions) {
            const Eigen::MatrixX3d neutral = points3(neutral_face, "whole_head: neutral_face");
            std::optional<registration::Similarity> frame;
            if (!model_to_face.is_none()) frame = model_to_face.cast<registration::Similarity>();
            std::vector<Eigen::MatrixX3d> deltas;
            if (!expression_deltas.is_none())
              for (const py::handle& d : expression_deltas)
                deltas.push_back(points3(d, "whole_head: expression_deltas"));
            py::gil_scoped_release release;
            return fit::whole_head(rig, neutral, frame, deltas, with_expressions);
          },
          py::arg("neutral_face"), py::arg("model_to_face") = py::none(),
          py::arg("expression_deltas") = py::none(), py::arg("with_expressions") = true,
          "The whole head (HeadMesh) for a (V_face, 3) neutral face. model_to_face: the face's "
          "frame (a Similarity; None: estimated from the face); expression_deltas: per model "
          "expression a (V_face, 3) face delta in that frame (None: the model's own keys); "
          "with_expressions=False: the neutral head alone (expression_deltas left empty).")
      .def(
          "pose_head",
          [](const fit::HeadRig& rig, const fit::HeadMesh& head, const py::handle& posed_face,
             const Eigen::VectorXd& weights) {
            const Eigen::MatrixX3d posed = points3(posed_face, "pose_head: posed_face");
            py::gil_scoped_release release;
            return fit::pose_head(rig, head, posed, weights);
          },
          py::arg("head"), py::arg("posed_face"), py::arg("weights"),
          "(V, 3) vertices of the head posed like `posed_face` ((V_face, 3), the head's frame): "
          "the parts moved by head.expression_deltas weighted by `weights` (one per model "
          "expression), then made to meet the posed face exactly at the seam (a head made "
          "with_expressions=False: the deltas of the weighted expressions are made for it).")
      .def(
          "expression_delta",
          [](const fit::HeadRig& rig, const fit::HeadMesh& head, int expression) {
            py::gil_scoped_release release;
            return fit::expression_delta(rig, head, expression);
          },
          py::arg("head"), py::arg("expression"),
          "(V, 3) one model expression's delta of the whole head (what whole_head stores in "
          "expression_deltas[expression] when given no face deltas).");

  m.def("part_base_color", &io::part_base_color, py::arg("part"),
        "(r, g, b, a) linear base colour of a head part's default material, by its name (the "
        ".glb's and the add-on's); alpha < 1 for the see-through parts.");

  m.def(
      "add_head_parts",
      [](const model::Model& model, const model::FaceKit& facekit) {
        model::Model out = model;
        py::gil_scoped_release release;
        out.head = fit::make_head_parts(facekit, out);
        return out;
      },
      py::arg("model"), py::arg("facekit"),
      "A copy of a full-region model with the head block built from its FaceKit "
      "(what build-model does).");
}

}  // namespace tsplinemm::python
