#include "convert.h"

#include <cstdint>
#include <limits>
#include <sstream>

#include "tsplinemm/core/error.h"

namespace tsplinemm::python {
namespace {
using DoubleArray = py::array_t<double, py::array::c_style | py::array::forcecast>;
using IndexArray = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;
}  // namespace

std::string shape_of(const py::array& a) {
  std::ostringstream out;
  out << "(";
  for (py::ssize_t d = 0; d < a.ndim(); ++d) out << (d ? ", " : "") << a.shape(d);
  out << (a.ndim() == 1 ? ",)" : ")");
  return out.str();
}

py::array as_array(const py::handle& obj, const std::string& what, const std::string& expected) {
  py::array a = py::array::ensure(obj);
  if (!a) throw Error(what + " must be a numpy array of shape " + expected);
  return a;
}

// (rows, cols) real array -> column-major Eigen matrix; `what` is "arap: vertices".
Eigen::MatrixXd float_matrix(const py::handle& obj, const std::string& what, py::ssize_t cols) {
  const std::string expected = "(n, " + std::to_string(cols) + ")";
  const py::array raw = as_array(obj, what, expected);
  if (raw.ndim() != 2 || raw.shape(1) != cols)
    throw Error(what + " must have shape " + expected + ", got " + shape_of(raw));
  const char kind = raw.dtype().kind();
  if (kind != 'f' && kind != 'i' && kind != 'u')
    throw Error(what + " must hold real numbers, got dtype " + std::string(py::str(raw.dtype())));
  const DoubleArray a = DoubleArray::ensure(raw);
  if (!a) throw Error(what + " could not be converted to float64");
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  return Eigen::Map<const RowMajor>(a.data(), a.shape(0), cols);
}

Eigen::MatrixXi face_matrix(const py::handle& obj, const std::string& caller) {
  const std::string what = caller + ": faces";
  const py::array raw = as_array(obj, what, "(F, 3) or (F, 4)");
  if (raw.ndim() != 2 || (raw.shape(1) != 3 && raw.shape(1) != 4))
    throw Error(what + " must have shape (F, 3) for triangles or (F, 4) for quads, got " +
                shape_of(raw));
  if (raw.shape(0) == 0) return Eigen::MatrixXi(0, raw.shape(1));  // the core explains emptiness
  const char kind = raw.dtype().kind();
  if (kind != 'i' && kind != 'u')
    throw Error(what + " must hold integer vertex indices, got dtype " +
                std::string(py::str(raw.dtype())));
  const IndexArray a = IndexArray::ensure(raw);
  if (!a) throw Error(what + " could not be converted to int64");
  Eigen::MatrixXi faces(a.shape(0), a.shape(1));
  const std::int64_t* data = a.data();
  for (py::ssize_t f = 0; f < a.shape(0); ++f) {
    for (py::ssize_t c = 0; c < a.shape(1); ++c) {
      const std::int64_t index = data[f * a.shape(1) + c];
      if (index < std::numeric_limits<int>::min() || index > std::numeric_limits<int>::max())
        throw Error(caller + ": face " + std::to_string(f) + " refers to vertex " +
                    std::to_string(index) + ", which is out of range (indices are 0-based)");
      faces(f, c) = static_cast<int>(index);
    }
  }
  return faces;
}

Eigen::Vector2d uv_point(const py::handle& obj, const std::string& what) {
  const py::array raw = as_array(obj, what, "(2,)");
  if (raw.size() != 2 || raw.ndim() != 1)
    throw Error(what + " must be a pair (u, v), got shape " + shape_of(raw));
  const char kind = raw.dtype().kind();
  if (kind != 'f' && kind != 'i' && kind != 'u')
    throw Error(what + " must hold two real numbers, got dtype " +
                std::string(py::str(raw.dtype())));
  const DoubleArray a = DoubleArray::ensure(raw);
  if (!a) throw Error(what + " must hold two real numbers");
  return {a.data()[0], a.data()[1]};
}

// ---------------------------------------------------------------------------------------------
// numpy.asarray-based conversions (the building blocks' arguments).

py::array numpy_array(const py::handle& obj, const std::string& what) {
  try {
    return py::module_::import("numpy").attr("asarray")(obj);
  } catch (py::error_already_set& e) {
    throw Error(what + " must be array-like: " + e.what());
  }
}

void check_kind(const py::array& a, const std::string& what, bool integer, bool boolean) {
  if (a.size() == 0) return;
  const char kind = a.dtype().kind();
  const bool ok = boolean   ? kind == 'b'
                  : integer ? (kind == 'i' || kind == 'u')
                            : (kind == 'f' || kind == 'i' || kind == 'u');
  if (!ok)
    throw Error(what + " must hold " +
                (boolean   ? "booleans"
                 : integer ? "integers"
                           : "real numbers") +
                ", got dtype " + std::string(py::str(a.dtype())));
}

// (n, cols) real array -> Eigen (copy). None -> (0, cols) when allowed.
Eigen::MatrixXd real_matrix(const py::handle& obj, const std::string& what, py::ssize_t cols,
                            bool allow_none) {
  if (obj.is_none()) {
    if (allow_none) return Eigen::MatrixXd(0, cols);
    throw Error(what + " is required (an array of shape (n, " + std::to_string(cols) + "))");
  }
  const py::array raw = numpy_array(obj, what);
  if (raw.size() == 0 && allow_none) return Eigen::MatrixXd(0, cols);
  if (raw.ndim() != 2 || raw.shape(1) != cols)
    throw Error(what + " must have shape (n, " + std::to_string(cols) + "), got " + shape_of(raw));
  check_kind(raw, what, false);
  using DoubleArray = py::array_t<double, py::array::c_style | py::array::forcecast>;
  const DoubleArray a = DoubleArray::ensure(raw);
  if (!a) throw Error(what + " could not be converted to float64");
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  return Eigen::Map<const RowMajor>(a.data(), a.shape(0), cols);
}

Eigen::MatrixX3d points3(const py::handle& obj, const std::string& what, bool allow_none) {
  return real_matrix(obj, what, 3, allow_none);
}

Eigen::Vector3d vector3(const py::handle& obj, const std::string& what) {
  const py::array raw = numpy_array(obj, what);
  if (raw.ndim() != 1 || raw.shape(0) != 3)
    throw Error(what + " must have shape (3,), got " + shape_of(raw));
  check_kind(raw, what, false);
  const auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(raw);
  return Eigen::Vector3d(a.at(0), a.at(1), a.at(2));
}

Eigen::Matrix3d matrix3(const py::handle& obj, const std::string& what) {
  const py::array raw = numpy_array(obj, what);
  if (raw.ndim() != 2 || raw.shape(0) != 3 || raw.shape(1) != 3)
    throw Error(what + " must have shape (3, 3), got " + shape_of(raw));
  return real_matrix(raw, what, 3);
}

Eigen::MatrixXi int_matrix(const py::handle& obj, const std::string& what, py::ssize_t cols,
                           bool allow_none) {
  if (obj.is_none()) {
    if (allow_none) return Eigen::MatrixXi(0, cols);
    throw Error(what + " is required (an integer array of shape (n, " + std::to_string(cols) +
                "))");
  }
  const py::array raw = numpy_array(obj, what);
  if (raw.size() == 0) return Eigen::MatrixXi(0, cols);
  if (raw.ndim() != 2 || raw.shape(1) != cols)
    throw Error(what + " must have shape (n, " + std::to_string(cols) + "), got " + shape_of(raw));
  check_kind(raw, what, true);
  const auto a = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>::ensure(raw);
  if (!a) throw Error(what + " could not be converted to int64");
  Eigen::MatrixXi out(a.shape(0), cols);
  const std::int64_t* data = a.data();
  for (py::ssize_t r = 0; r < a.shape(0); ++r) {
    for (py::ssize_t c = 0; c < cols; ++c) {
      const std::int64_t v = data[r * cols + c];
      if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max())
        throw Error(what + " holds " + std::to_string(v) + ", outside the 32-bit index range");
      out(r, c) = static_cast<int>(v);
    }
  }
  return out;
}

Eigen::VectorXi int_vector(const py::handle& obj, const std::string& what) {
  if (obj.is_none()) return Eigen::VectorXi(0);
  const py::array raw = numpy_array(obj, what);
  if (raw.size() == 0) return Eigen::VectorXi(0);
  if (raw.ndim() != 1) throw Error(what + " must be 1-D, got shape " + shape_of(raw));
  return int_matrix(raw.attr("reshape")(-1, 1), what, 1).col(0);
}

Eigen::VectorXd real_vector(const py::handle& obj, const std::string& what) {
  if (obj.is_none()) return Eigen::VectorXd(0);
  const py::array raw = numpy_array(obj, what);
  if (raw.size() == 0) return Eigen::VectorXd(0);
  if (raw.ndim() != 1) throw Error(what + " must be 1-D, got shape " + shape_of(raw));
  return real_matrix(raw.attr("reshape")(-1, 1), what, 1).col(0);
}

BoolVector bool_vector(const py::handle& obj, const std::string& what) {
  if (obj.is_none()) return BoolVector(0);
  const py::array raw = numpy_array(obj, what);
  if (raw.size() == 0) return BoolVector(0);
  if (raw.ndim() != 1) throw Error(what + " must be 1-D, got shape " + shape_of(raw));
  check_kind(raw, what, false, true);
  const auto a = py::array_t<bool, py::array::c_style | py::array::forcecast>::ensure(raw);
  BoolVector out(a.shape(0));
  for (py::ssize_t i = 0; i < a.shape(0); ++i) out[i] = a.at(i);
  return out;
}

std::string fields_repr(const py::object& self, std::initializer_list<const char*> names) {
  std::string out = "<" + std::string(py::str(self.get_type().attr("__name__")));
  for (const char* name : names)
    out += std::string(" ") + name + "=" + std::string(py::repr(self.attr(name)));
  return out + ">";
}

registration::Similarity make_similarity(double scale, const py::object& rotation,
                                         const py::object& translation) {
  registration::Similarity s;
  s.scale = scale;
  if (!rotation.is_none()) s.rotation = matrix3(rotation, "rotation");
  if (!translation.is_none()) s.translation = vector3(translation, "translation");
  registration::validate_similarity(s, "Similarity");
  return s;
}

// ---------------------------------------------------------------------------------------------
// Mesh and landmark arrays (None or empty -> empty).

// np.asarray(value) with a ValueError naming the argument when it is not array-like, and a check
// of shape (n, columns); None and empty arrays become an empty (0, columns) array.
py::array as_checked_array(const py::handle& value, py::ssize_t columns, const char* what,
                           bool integer) {
  py::array array;
  try {
    array = py::module_::import("numpy").attr("asarray")(value);
  } catch (py::error_already_set& e) {
    throw py::value_error(std::string(what) + " must be an array-like of numbers: " + e.what());
  }
  if (array.size() == 0) return array;
  if (array.ndim() != 2 || array.shape(1) != columns) {
    throw py::value_error(std::string(what) + " must have shape (n, " + std::to_string(columns) +
                          "), got " + shape_of(array));
  }
  const char kind = array.dtype().kind();
  const bool ok =
      integer ? (kind == 'i' || kind == 'u') : (kind == 'f' || kind == 'i' || kind == 'u');
  if (!ok) {
    throw py::value_error(std::string(what) + " must hold " +
                          (integer ? "integers" : "real numbers") + ", got dtype " +
                          std::string(py::str(array.dtype())));
  }
  return array;
}

Eigen::MatrixX2d as_points(const Eigen::MatrixXd& a, const char* what) {
  if (a.cols() != 2)
    throw Error(std::string(what) + " must be an array of shape (m, 2), got (" +
                std::to_string(a.rows()) + ", " + std::to_string(a.cols()) + ")");
  return a;
}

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

py::array_t<float> texel_image_array(const texture::TexelImage& image) {
  py::array_t<float> out({py::ssize_t(image.height), py::ssize_t(image.width), py::ssize_t(3)});
  std::copy(image.rgb.begin(), image.rgb.end(), out.mutable_data());
  return out;
}

io::RgbImage rgb_image(const py::handle& obj, const std::string& what) {
  const py::array a = numpy_array(obj, what);
  if (a.ndim() != 3 || a.shape(2) != 3 || a.shape(0) < 1 || a.shape(1) < 1)
    throw Error(what + " must be an (H, W, 3) image, got " + shape_of(a));
  io::RgbImage image(static_cast<int>(a.shape(1)), static_cast<int>(a.shape(0)));
  if (py::isinstance<py::array_t<uint8_t>>(a)) {
    const auto pixels = py::array_t<uint8_t, py::array::c_style | py::array::forcecast>::ensure(a);
    std::copy(pixels.data(), pixels.data() + pixels.size(), image.pixels.begin());
  } else {
    const auto pixels = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(a);
    if (!pixels) throw Error(what + " must hold numbers");
    for (py::ssize_t i = 0; i < pixels.size(); ++i)
      image.pixels[i] =
          static_cast<uint8_t>(std::lround(std::clamp(pixels.data()[i], 0.0, 1.0) * 255));
  }
  return image;
}

}  // namespace tsplinemm::python
