// Bindings of the spline layer: T-mesh construction, basis evaluation, sparse basis matrices.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <map>

#include "bindings.h"
#include "convert.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/spline/basis.h"
#include "tsplinemm/spline/tmesh.h"

namespace tsplinemm::python {
namespace {

using spline::BasisQuantity;

BasisQuantity quantity_from_name(const std::string& name) {
  static const std::map<std::string, BasisQuantity> names{{"value", BasisQuantity::value},
                                                          {"d_s", BasisQuantity::d_s},
                                                          {"d_t", BasisQuantity::d_t},
                                                          {"d_ss", BasisQuantity::d_ss},
                                                          {"d_tt", BasisQuantity::d_tt},
                                                          {"d_st", BasisQuantity::d_st},
                                                          {"laplacian", BasisQuantity::laplacian},
                                                          {"raw_value", BasisQuantity::raw_value}};
  const auto it = names.find(name);
  if (it == names.end())
    throw Error("unknown basis quantity '" + name +
                "' (use value, d_s, d_t, d_ss, d_tt, d_st, laplacian or raw_value)");
  return it->second;
}

spline::Rect as_rect(const std::array<double, 4>& r) {
  return {r[0], r[1], r[2], r[3]};
}

py::dict sparse_to_dict(const spline::SparseMatrixR& m) {
  py::dict d;
  const auto nnz = static_cast<py::ssize_t>(m.nonZeros());
  d["indptr"] = py::array_t<int>(m.rows() + 1, m.outerIndexPtr());
  d["indices"] = py::array_t<int>(nnz, m.innerIndexPtr());
  d["data"] = py::array_t<double>(nnz, m.valuePtr());
  d["shape"] = py::make_tuple(m.rows(), m.cols());
  return d;
}

}  // namespace

void bind_spline(py::module_& m) {
  using spline::TMesh;
  py::class_<TMesh>(m, "TMesh", "T-mesh: cells, knots (one per control point) and knot vectors.")
      .def_property_readonly(
          "domain",
          [](const TMesh& t) {
            return py::make_tuple(t.domain.s0, t.domain.t0, t.domain.s1, t.domain.t1);
          },
          "(s0, t0, s1, t1) of the parameter rectangle")
      .def_property_readonly(
          "cells",
          [](const TMesh& t) {
            Eigen::MatrixX4d c(t.cells.size(), 4);
            for (size_t i = 0; i < t.cells.size(); ++i)
              c.row(i) << t.cells[i].s0, t.cells[i].t0, t.cells[i].s1, t.cells[i].t1;
            return c;
          },
          "cells as rows (s0, t0, s1, t1)")
      .def_readonly("knots", &TMesh::knots, "(n, 2) parameter position of each control point")
      .def_readonly("knot_s", &TMesh::knot_s, "(n, 5) local s knot vectors")
      .def_readonly("knot_t", &TMesh::knot_t, "(n, 5) local t knot vectors")
      .def_readonly("copy_of", &TMesh::copy_of,
                    "for boundary copies the knot they copy, -1 for mesh knots")
      .def_readonly("edges", &TMesh::edges, "(e, 2) control-point pairs joined by T-mesh edges")
      .def_readonly("cell_depth", &TMesh::cell_depth, "quad-tree depth of each cell")
      .def_property_readonly("control_points", &TMesh::control_points);

  m.def(
      "build_tmesh",
      [](const Eigen::MatrixXd& points, int max_points_per_cell, int max_depth, bool balance,
         double margin) {
        spline::TMeshOptions o;
        o.max_points_per_cell = max_points_per_cell;
        o.max_depth = max_depth;
        o.balance = balance;
        o.margin = margin;
        return spline::build_tmesh(as_points(points, "points"), o);
      },
      py::arg("points"), py::arg("max_points_per_cell") = 8, py::arg("max_depth") = 14,
      py::arg("balance") = true, py::arg("margin") = 0.02,
      "Quad-tree T-mesh over (m, 2) parameter points (paper Sec. 3.1.1): cells split while they\n"
      "hold more than max_points_per_cell points; balance enforces 2:1 neighbour sizes.");
  m.def(
      "tmesh_from_cells",
      [](const std::array<double, 4>& domain, const Eigen::MatrixXd& cells) {
        if (cells.cols() != 4) throw Error("cells must be an array of shape (c, 4)");
        std::vector<spline::Rect> rects;
        for (int i = 0; i < cells.rows(); ++i)
          rects.push_back({cells(i, 0), cells(i, 1), cells(i, 2), cells(i, 3)});
        return spline::tmesh_from_cells(as_rect(domain), rects);
      },
      py::arg("domain"), py::arg("cells"),
      "T-mesh from a hand-made tiling: domain (s0, t0, s1, t1) and cells rows (s0, t0, s1, t1).");
  m.def(
      "regular_tmesh",
      [](const std::array<double, 4>& domain, int cells_s, int cells_t) {
        return spline::regular_tmesh(as_rect(domain), cells_s, cells_t);
      },
      py::arg("domain"), py::arg("cells_s"), py::arg("cells_t"),
      "Regular grid T-mesh (no T-junctions): a clamped bicubic B-spline.");

  m.def(
      "cubic_bspline",
      [](const std::array<double, 5>& knots, double x, bool right_end) {
        for (int i = 0; i < 4; ++i)
          if (!(knots[i] <= knots[i + 1])) throw Error("knots must be non-decreasing");
        const auto v = spline::cubic_bspline(knots, x, right_end, 2);
        return py::make_tuple(v.value, v.d1, v.d2);
      },
      py::arg("knots"), py::arg("x"), py::arg("right_end") = false,
      "Cubic B-spline N[knots](x) of a 5-knot local vector: (value, d/dx, d2/dx2).");

  py::class_<spline::Basis>(m, "Basis", "Rational PB-spline basis of a T-mesh (paper Eq. 1).")
      .def(py::init<const TMesh&>(), py::arg("tmesh"))
      .def_property_readonly("tmesh", &spline::Basis::tmesh)
      .def(
          "matrix",
          [](const spline::Basis& b, const Eigen::MatrixXd& params, const std::string& quantity) {
            return sparse_to_dict(
                b.matrix(as_points(params, "params"), quantity_from_name(quantity)));
          },
          py::arg("params"), py::arg("quantity") = "value",
          "Sparse basis matrix as a CSR dict {indptr, indices, data, shape}. quantity is one of\n"
          "value, d_s, d_t, d_ss, d_tt, d_st, laplacian, raw_value.")
      .def(
          "dense",
          [](const spline::Basis& b, const Eigen::MatrixXd& params, const std::string& quantity) {
            return Eigen::MatrixXd(
                b.matrix(as_points(params, "params"), quantity_from_name(quantity)));
          },
          py::arg("params"), py::arg("quantity") = "value",
          "The same matrix as a dense (m, n) array (for small batches).")
      .def(
          "evaluate",
          [](const spline::Basis& b, const Eigen::MatrixXd& params,
             const Eigen::MatrixXd& control_points, const std::string& quantity) {
            if (control_points.cols() != 3) throw Error("control_points must have shape (n, 3)");
            return spline::evaluate(
                b.matrix(as_points(params, "params"), quantity_from_name(quantity)),
                control_points);
          },
          py::arg("params"), py::arg("control_points"), py::arg("quantity") = "value",
          "S(u; P) = b(u)^T P (or the chosen derivative) at (m, 2) params for (n, 3) control "
          "points.")
      .def("locate", &spline::Basis::locate, py::arg("s"), py::arg("t"),
           "Index of the cell holding (s, t), -1 outside the domain.");
}

}  // namespace tsplinemm::python
