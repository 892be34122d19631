#pragma once
// The conversions between Python values and the core's types, shared by every binding: numpy
// arrays checked for shape and dtype (a wrong one is a ValueError naming the argument, never a
// crash), Similarity, the keyword construction of options classes, and JSON objects (the
// core's serialised results and options) as Python objects.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <Eigen/Core>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>

#include "tsplinemm/core/error.h"
#include "tsplinemm/io/png_image.h"
#include "tsplinemm/registration/similarity.h"
#include "tsplinemm/texture/fill_texels.h"

namespace tsplinemm::python {
namespace py = pybind11;

using BoolVector = Eigen::Matrix<bool, Eigen::Dynamic, 1>;

/// "(n, 3)"-style text of an array's shape.
std::string shape_of(const py::array& a);

// --- py::array::ensure-based, with messages that name the function and argument ("lscm:
// vertices"), like the core's messages.

/// obj as a numpy array, or Error naming the expected shape.
py::array as_array(const py::handle& obj, const std::string& what, const std::string& expected);
/// (rows, cols) real array -> column-major Eigen matrix.
Eigen::MatrixXd float_matrix(const py::handle& obj, const std::string& what, py::ssize_t cols);
/// (F, 3) or (F, 4) integer array of 0-based vertex indices.
Eigen::MatrixXi face_matrix(const py::handle& obj, const std::string& caller);
/// An already converted matrix that must be (m, 2) points.
Eigen::MatrixX2d as_points(const Eigen::MatrixXd& a, const char* what);
/// A pair (u, v).
Eigen::Vector2d uv_point(const py::handle& obj, const std::string& what);

// --- numpy.asarray-based (anything array-like), for the building blocks' arguments.

/// numpy.asarray(obj), or Error "<what> must be array-like: ...".
py::array numpy_array(const py::handle& obj, const std::string& what);
/// Error unless a non-empty `a` holds booleans, integers, or real numbers (integers included).
void check_kind(const py::array& a, const std::string& what, bool integer, bool boolean = false);
/// (n, cols) real array -> Eigen (copy). None -> (0, cols) when allowed.
Eigen::MatrixXd real_matrix(const py::handle& obj, const std::string& what, py::ssize_t cols,
                            bool allow_none = false);
/// (n, 3) real array.
Eigen::MatrixX3d points3(const py::handle& obj, const std::string& what, bool allow_none = false);
/// (3,) real array.
Eigen::Vector3d vector3(const py::handle& obj, const std::string& what);
/// (3, 3) real array.
Eigen::Matrix3d matrix3(const py::handle& obj, const std::string& what);
/// (n, cols) integer array within the 32-bit range. None -> (0, cols) when allowed.
Eigen::MatrixXi int_matrix(const py::handle& obj, const std::string& what, py::ssize_t cols,
                           bool allow_none = false);
/// 1-D integer array; None or empty -> empty.
Eigen::VectorXi int_vector(const py::handle& obj, const std::string& what);
/// 1-D real array; None or empty -> empty.
Eigen::VectorXd real_vector(const py::handle& obj, const std::string& what);
/// 1-D boolean array; None or empty -> empty.
BoolVector bool_vector(const py::handle& obj, const std::string& what);

/// Similarity(scale, rotation, translation), validated; None keeps the identity's part.
registration::Similarity make_similarity(double scale, const py::object& rotation,
                                         const py::object& translation);

/// "<Type field=value ...>" of an options object's fields.
std::string fields_repr(const py::object& self, std::initializer_list<const char*> names);

// Options classes: keyword construction (unknown keywords are errors) and a readable repr.
template <class T>
T options_from_kwargs(const py::kwargs& kwargs) {
  py::object instance = py::cast(T());
  for (const auto& item : kwargs) {
    const std::string key = py::str(item.first);
    if (!py::hasattr(instance, key.c_str()) || key.rfind("_", 0) == 0)
      throw Error("unknown option '" + key + "' for " +
                  std::string(py::str(instance.get_type().attr("__name__"))));
    instance.attr(key.c_str()) = item.second;
  }
  return instance.cast<T>();
}

template <class T>
const T& options_or_default(const py::object& obj, const T& fallback) {
  if (obj.is_none()) return fallback;
  if (!py::isinstance<T>(obj))
    throw Error("options must be a " + std::string(py::str(py::type::of<T>().attr("__name__"))) +
                " (or None for the defaults), got " +
                std::string(py::str(obj.get_type().attr("__name__"))));
  return obj.cast<const T&>();
}

// --- Mesh and landmark arrays: None and empty arrays become empty (0, columns) matrices.

// np.asarray(value) with a ValueError naming the argument when it is not array-like, and a check
// of shape (n, columns); None and empty arrays become an empty (0, columns) array.
py::array as_checked_array(const py::handle& value, py::ssize_t columns, const char* what,
                           bool integer);

template <int Columns>
Eigen::Matrix<double, Eigen::Dynamic, Columns> to_double_matrix(const py::handle& value,
                                                                const char* what) {
  Eigen::Matrix<double, Eigen::Dynamic, Columns> out(0, Columns);
  if (value.is_none()) return out;
  const py::array array = as_checked_array(value, Columns, what, /*integer=*/false);
  if (array.size() == 0) return out;
  const auto values = py::array_t<double, py::array::forcecast>::ensure(array);
  if (!values) throw py::value_error(std::string(what) + " cannot be read as float64");
  const auto view = values.template unchecked<2>();
  out.resize(view.shape(0), Columns);
  for (py::ssize_t i = 0; i < view.shape(0); ++i) {
    for (int k = 0; k < Columns; ++k) out(i, k) = view(i, k);
  }
  return out;
}

template <int Columns>
Eigen::Matrix<int, Eigen::Dynamic, Columns> to_int_matrix(const py::handle& value,
                                                          const char* what) {
  Eigen::Matrix<int, Eigen::Dynamic, Columns> out(0, Columns);
  if (value.is_none()) return out;
  const py::array array = as_checked_array(value, Columns, what, /*integer=*/true);
  if (array.size() == 0) return out;
  const auto values = py::array_t<int64_t, py::array::forcecast>::ensure(array);
  if (!values) throw py::value_error(std::string(what) + " cannot be read as integers");
  const auto view = values.template unchecked<2>();
  out.resize(view.shape(0), Columns);
  for (py::ssize_t i = 0; i < view.shape(0); ++i) {
    for (int k = 0; k < Columns; ++k) {
      const int64_t v = view(i, k);
      if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max()) {
        throw py::value_error(std::string(what) + " holds " + std::to_string(v) +
                              ", outside the 32-bit index range");
      }
      out(i, k) = static_cast<int>(v);
    }
  }
  return out;
}

// --- JSON objects

/// A JSON value as dict / list / str / bool / int / float / None.
py::object to_python(const nlohmann::json& value);

/// A baked texture as a (H, W, 3) float32 array (row 0 at the top, colours 0-1).
py::array_t<float> texel_image_array(const texture::TexelImage& image);

/// An (H, W, 3) uint8 array (or float 0-1) as an 8-bit RGB image.
io::RgbImage rgb_image(const py::handle& obj, const std::string& what);
/// Dicts, lists, tuples, numpy arrays and scalars as JSON; Error naming `what` for anything
/// else.
nlohmann::json from_python(const py::handle& value, const std::string& what);

}  // namespace tsplinemm::python
