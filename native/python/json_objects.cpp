#include "json_objects.h"

#include <string>

#include "tsplinemm/core/error.h"

namespace tsplinemm::python {

py::object to_python(const nlohmann::json& v) {
  switch (v.type()) {
    case nlohmann::json::value_t::object: {
      py::dict d;
      for (const auto& item : v.items()) d[py::str(item.key())] = to_python(item.value());
      return std::move(d);
    }
    case nlohmann::json::value_t::array: {
      py::list l;
      for (const auto& e : v) l.append(to_python(e));
      return std::move(l);
    }
    case nlohmann::json::value_t::string:
      return py::str(v.get<std::string>());
    case nlohmann::json::value_t::boolean:
      return py::bool_(v.get<bool>());
    case nlohmann::json::value_t::number_integer:
      return py::int_(v.get<std::int64_t>());
    case nlohmann::json::value_t::number_unsigned:
      return py::int_(v.get<std::uint64_t>());
    case nlohmann::json::value_t::number_float:
      return py::float_(v.get<double>());
    default:
      return py::none();
  }
}

nlohmann::json from_python(const py::handle& v, const std::string& what) {
  if (v.is_none()) return nullptr;
  if (py::isinstance<py::bool_>(v)) return v.cast<bool>();
  if (py::isinstance<py::int_>(v)) return v.cast<std::int64_t>();
  if (py::isinstance<py::float_>(v)) return v.cast<double>();
  if (py::isinstance<py::str>(v)) return v.cast<std::string>();
  if (py::isinstance<py::dict>(v)) {
    nlohmann::json out = nlohmann::json::object();
    for (const auto& item : v.cast<py::dict>()) {
      if (!py::isinstance<py::str>(item.first)) throw Error(what + ": keys must be strings");
      const std::string key = item.first.cast<std::string>();
      out[key] = from_python(item.second, what);
    }
    return out;
  }
  // numpy scalars and sequences (lists, tuples, arrays)
  if (py::hasattr(v, "item") && py::hasattr(v, "ndim") && v.attr("ndim").cast<int>() == 0)
    return from_python(v.attr("item")(), what);
  if (py::isinstance<py::sequence>(v) || py::hasattr(v, "tolist")) {
    py::object seq =
        py::hasattr(v, "tolist") ? v.attr("tolist")() : py::reinterpret_borrow<py::object>(v);
    nlohmann::json out = nlohmann::json::array();
    for (const auto& e : seq) out.push_back(from_python(e, what));
    return out;
  }
  throw Error(what + ": " + std::string(py::str(v.get_type().attr("__name__"))) +
              " is not an option value");
}

}  // namespace tsplinemm::python
