#pragma once
#include <pybind11/pybind11.h>

namespace tsplinemm::python {
namespace py = pybind11;
/// Maps tsplinemm::Error to ValueError (bad input the user can fix).
void register_errors(py::module_& m);
void bind_spline(py::module_& m);
void bind_lscm(py::module_& m);
void bind_arap(py::module_& m);
void bind_io(py::module_& m);
void bind_model(py::module_& m);
/// ARKit's blend-shape names and the naming styles (model/blendshape_names.h).
void bind_names(py::module_& m);
void bind_fit(py::module_& m);
void bind_fit_blocks(py::module_& m);
/// The scan list of fit-batch, its output names, the options of a command line.
void bind_batch(py::module_& m);
/// The whole head: HeadParts, HeadRig, HeadMesh, add_head_parts.
void bind_head(py::module_& m);
void bind_texture(py::module_& m);
void bind_transfer(py::module_& m);
/// Adds the submodule ibug (core/ibug.h).
void bind_ibug(py::module_& m);
}  // namespace tsplinemm::python
