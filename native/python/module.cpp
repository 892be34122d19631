// The _tsplinemm Python module: bindings only (conversion + docstrings), no logic.
// Each layer binds itself in its own bind_*.cpp; add one line per layer here.
#include <pybind11/pybind11.h>

#include "bindings.h"

PYBIND11_MODULE(_tsplinemm, m) {
  m.doc() = "tsplinemm native core: T-spline face morphable model (Peng et al., CVPR 2017)";
  m.attr("__version__") = TSPLINEMM_VERSION;
  tsplinemm::python::register_errors(m);
  tsplinemm::python::bind_spline(m);
  tsplinemm::python::bind_lscm(m);
  tsplinemm::python::bind_arap(m);
  tsplinemm::python::bind_io(m);
  tsplinemm::python::bind_model(m);
  tsplinemm::python::bind_names(m);
  tsplinemm::python::bind_fit_blocks(m);  // the registration options FitOptions nests
  tsplinemm::python::bind_fit(m);
  tsplinemm::python::bind_batch(m);
  tsplinemm::python::bind_head(m);
  tsplinemm::python::bind_texture(m);
  tsplinemm::python::bind_transfer(m);
  tsplinemm::python::bind_ibug(m);
}
