// Bindings of the model layer's blend-shape names: ARKit's 52, the ICT-FaceKit expressions of
// each, and the naming styles ("arkit", "ict", "capitalised") of shape keys and reports.
#include <pybind11/stl.h>

#include "bindings.h"
#include "tsplinemm/model/blendshape_names.h"

namespace tsplinemm::python {

void bind_names(py::module_& m) {
  using model::BlendShapeKey;
  m.attr("ARKIT_NAMES") = model::arkit_names();
  m.attr("NAME_STYLES") = py::make_tuple("arkit", "ict", "capitalised");
  py::class_<BlendShapeKey>(m, "BlendShapeKey", "One shape key made from a model's expressions.")
      .def_readonly("name", &BlendShapeKey::name, "the key's name in the style asked for")
      .def_readonly("arkit", &BlendShapeKey::arkit,
                    "its ARKit name ('' for an expression ARKit does not name)")
      .def_readonly("expressions", &BlendShapeKey::expressions,
                    "indices of the model expressions in it, each at weight 1 (none: tongueOut)")
      .def("__repr__", [](const BlendShapeKey& k) {
        return "BlendShapeKey(name='" + k.name + "', arkit='" + k.arkit + "')";
      });
  m.def("ict_sources", &model::ict_sources, py::arg("arkit_name"),
        "The ICT-FaceKit expressions that make an ARKit shape (both halves for browInnerUp and "
        "cheekPuff, none for tongueOut).");
  m.def(
      "blendshape_keys",
      [](const std::vector<std::string>& expression_names, const std::string& style) {
        return model::blendshape_keys(expression_names, model::name_style_from_name(style));
      },
      py::arg("expression_names"), py::arg("style") = "arkit",
      "The shape keys of a model with these expressions in a naming style ('arkit': ARKit's "
      "shapes in Apple's order, tongueOut when the model makes the 51 others, then the "
      "expressions ARKit does not name; 'capitalised': the same as 'EyeBlinkLeft'; 'ict': one "
      "key per expression).");
  m.def(
      "expression_label",
      [](const std::string& ict_name, const std::string& style) {
        return model::expression_label(ict_name, model::name_style_from_name(style));
      },
      py::arg("ict_name"), py::arg("style") = "arkit",
      "The name of one model expression in a style ('eyeBlink_L' -> 'eyeBlinkLeft'; "
      "'browInnerUp_L' -> 'browInnerUp (left half)').");
  m.def(
      "shape_of_name",
      [](const std::string& name) {
        const model::NamedShape s = model::shape_of_name(name);
        return py::make_tuple(s.arkit, s.expressions);
      },
      py::arg("name"),
      "(ARKit name or '', ICT-FaceKit expressions) a name of any style stands for, "
      "case-sensitive per style; ('', []) for an unknown name.");
}

}  // namespace tsplinemm::python
