#include "array_args.h"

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

}  // namespace tsplinemm::python
