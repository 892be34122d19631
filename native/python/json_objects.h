#pragma once
// nlohmann::json <-> Python objects (dict, list, str, bool, int, float, None), for the typed
// results the core serialises to JSON (fit reports) and the options read from dicts.
#include <pybind11/pybind11.h>

#include <nlohmann/json.hpp>

namespace tsplinemm::python {
namespace py = pybind11;

py::object to_python(const nlohmann::json& value);
/// Raises ValueError naming `what` for objects JSON cannot hold.
nlohmann::json from_python(const py::handle& value, const std::string& what);

}  // namespace tsplinemm::python
