// Bindings of the fitting layer's building blocks (fit/kdtree.h, similarity.h, align.h,
// landmark_align.h, laplacian_edit.h, nonrigid_icp.h, correspond.h, past_scan_edge.h, normals.h,
// mesh_edges.h).
// Arrays going in are shape-checked here so a wrong shape or dtype is a ValueError, never a
// crash; options are plain classes whose constructors take the fields as keywords.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <limits>
#include <sstream>
#include <string>
#include <utility>

#include "bindings.h"
#include "convert.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/geometry/kdtree.h"
#include "tsplinemm/geometry/mesh_distance.h"
#include "tsplinemm/geometry/mesh_edges.h"
#include "tsplinemm/geometry/normals.h"
#include "tsplinemm/registration/align.h"
#include "tsplinemm/registration/correspond.h"
#include "tsplinemm/registration/landmark_align.h"
#include "tsplinemm/registration/laplacian_edit.h"
#include "tsplinemm/registration/nonrigid_icp.h"
#include "tsplinemm/registration/past_scan_edge.h"
#include "tsplinemm/registration/similarity.h"

namespace tsplinemm::python {
namespace {

void bind_similarity(py::module_& m) {
  py::class_<registration::Similarity>(
      m, "Similarity",
      "Similarity transform x -> scale * rotation @ x + translation (scale > 0, "
      "rotation a proper rotation).")
      .def(py::init(&make_similarity), py::arg("scale") = 1.0, py::arg("rotation") = py::none(),
           py::arg("translation") = py::none(),
           "Similarity(scale=1, rotation=(3, 3) identity, translation=(3,) zero); raises "
           "ValueError for a non-positive scale or a non-rotation.")
      .def_property(
          "scale", [](const registration::Similarity& s) { return s.scale; },
          [](registration::Similarity& s, double v) {
            registration::Similarity c = s;
            c.scale = v;
            registration::validate_similarity(c, "Similarity.scale");
            s = c;
          },
          "scale factor (> 0)")
      .def_property(
          "rotation", [](const registration::Similarity& s) { return s.rotation; },
          [](registration::Similarity& s, const py::object& v) {
            registration::Similarity c = s;
            c.rotation = matrix3(v, "rotation");
            registration::validate_similarity(c, "Similarity.rotation");
            s = c;
          },
          "(3, 3) rotation matrix")
      .def_property(
          "translation", [](const registration::Similarity& s) { return s.translation; },
          [](registration::Similarity& s, const py::object& v) {
            s.translation = vector3(v, "translation");
          },
          "(3,) translation")
      .def(
          "apply",
          [](const registration::Similarity& s, const py::object& points) -> py::object {
            const py::array raw = numpy_array(points, "points");
            if (raw.ndim() == 1) return py::cast(Eigen::Vector3d(s.apply(vector3(raw, "points"))));
            return py::cast(s.apply(points3(raw, "points")));
          },
          py::arg("points"), "Transforms (n, 3) points (or one (3,) point).")
      .def(
          "apply_to_directions",
          [](const registration::Similarity& s, const py::object& d) {
            return s.apply_to_directions(points3(d, "directions"));
          },
          py::arg("directions"), "Rotates (n, 3) directions (normals); no scale or translation.")
      .def("inverse", &registration::Similarity::inverse, "The inverse transform.")
      .def("compose", &registration::Similarity::compose, py::arg("inner"),
           "self o inner: x -> self(inner(x)).")
      .def("__matmul__", &registration::Similarity::compose, py::arg("inner"),
           "self @ inner == self.compose(inner)")
      .def("matrix", &registration::Similarity::matrix,
           "(4, 4) homogeneous matrix [s R, t; 0 0 0 1].")
      .def("__repr__", [](const registration::Similarity& s) {
        std::ostringstream out;
        out << "<Similarity scale=" << s.scale << " translation=(" << s.translation.x() << ", "
            << s.translation.y() << ", " << s.translation.z() << ")>";
        return out.str();
      });

  py::class_<registration::UmeyamaReport>(m, "UmeyamaReport",
                                          "What umeyama found besides the transform.")
      .def_readonly("rms", &registration::UmeyamaReport::rms, "weighted RMS residual after the fit")
      .def_readonly("reflection_corrected", &registration::UmeyamaReport::reflection_corrected,
                    "the best orthogonal map was a reflection (non-coplanar points): likely "
                    "mirrored correspondences")
      .def_readonly("used", &registration::UmeyamaReport::used,
                    "correspondences with positive weight");

  m.def(
      "umeyama",
      [](const py::object& source, const py::object& target, bool with_scale,
         const py::object& weights, bool return_report) -> py::object {
        const Eigen::MatrixX3d s = points3(source, "source"), t = points3(target, "target");
        const Eigen::VectorXd w = real_vector(weights, "weights");
        if (!weights.is_none() && w.size() != s.rows())
          throw Error("weights has " + std::to_string(w.size()) + " entries for " +
                      std::to_string(s.rows()) + " points");
        registration::UmeyamaReport report;
        const registration::Similarity result =
            registration::umeyama(s, t, with_scale, weights.is_none() ? nullptr : &w, &report);
        if (return_report) return py::make_tuple(result, report);
        return py::cast(result);
      },
      py::arg("source"), py::arg("target"), py::arg("with_scale") = true,
      py::arg("weights") = py::none(), py::arg("return_report") = false,
      "Least-squares similarity (Umeyama 1991) with T(source_i) ~ target_i; (n, 3) arrays, "
      "optional (n,) non-negative weights. Always a proper rotation. Returns a Similarity, or "
      "(Similarity, UmeyamaReport) with return_report=True. ValueError for < 3 points or "
      "collinear points.");
}

void bind_mesh_distance(py::module_& m) {
  py::class_<geometry::MeshDistance>(
      m, "MeshDistance", "A triangle mesh prepared for exact point-to-surface distances.")
      .def(py::init([](const py::object& vertices, const py::object& faces) {
             const Eigen::MatrixX3d v = points3(vertices, "vertices");
             const Eigen::MatrixXi f = int_matrix(faces, "faces", 3);
             py::gil_scoped_release release;
             return std::make_unique<geometry::MeshDistance>(v, f);
           }),
           py::arg("vertices"), py::arg("faces"),
           "MeshDistance(vertices (V, 3), faces (F, 3)); both are copied.")
      .def(
          "distances",
          [](const geometry::MeshDistance& mesh, const py::object& queries) {
            const Eigen::MatrixX3d q = points3(queries, "queries");
            py::gil_scoped_release release;
            return mesh.distances(q);
          },
          py::arg("queries"), "Exact distance of each (m, 3) query point to the surface, (m,).");
}

void bind_index(py::module_& m) {
  py::class_<geometry::PointCloudIndex>(
      m, "PointCloudIndex",
      "KD-tree (nanoflann) over (n, 3) points for closest-point queries; "
      "batch queries run in parallel.")
      .def(py::init([](const py::object& points, int leaf_size) {
             const Eigen::MatrixX3d p = points3(points, "points");
             py::gil_scoped_release release;
             return geometry::PointCloudIndex(p, leaf_size);
           }),
           py::arg("points"), py::arg("leaf_size") = 10,
           "PointCloudIndex(points (n, 3), leaf_size=10); the points are copied.")
      .def("__len__", &geometry::PointCloudIndex::size)
      .def_property_readonly(
          "points", [](const geometry::PointCloudIndex& i) { return Eigen::MatrixX3d(i.points()); },
          "(n, 3) copy of the indexed points")
      .def(
          "nearest",
          [](const geometry::PointCloudIndex& index, const py::object& queries) {
            const Eigen::MatrixX3d q = points3(queries, "queries");
            geometry::NearestNeighbors r;
            {
              py::gil_scoped_release release;
              r = index.nearest(q);
            }
            return py::make_tuple(r.indices, r.squared_distances);
          },
          py::arg("queries"),
          "Nearest indexed point of each (m, 3) query: (indices (m,), squared_distances (m,)).")
      .def(
          "k_nearest",
          [](const geometry::PointCloudIndex& index, const py::object& queries, int k) {
            const Eigen::MatrixX3d q = points3(queries, "queries");
            geometry::KNearestNeighbors r;
            {
              py::gil_scoped_release release;
              r = index.k_nearest(q, k);
            }
            return py::make_tuple(r.indices, r.squared_distances);
          },
          py::arg("queries"), py::arg("k"),
          "k nearest points, nearest first: (indices (m, k), squared_distances (m, k)); k is "
          "capped at the number of indexed points.")
      .def(
          "within_radius",
          [](const geometry::PointCloudIndex& index, const py::object& center, double radius) {
            const auto found = index.within_radius(vector3(center, "center"), radius);
            Eigen::VectorXi ids(found.size());
            Eigen::VectorXd d2(found.size());
            for (size_t i = 0; i < found.size(); ++i) {
              ids[static_cast<Eigen::Index>(i)] = found[i].first;
              d2[static_cast<Eigen::Index>(i)] = found[i].second;
            }
            return py::make_tuple(ids, d2);
          },
          py::arg("center"), py::arg("radius"),
          "Points within radius of center, nearest first: (indices, squared_distances).")
      .def("__repr__", [](const geometry::PointCloudIndex& i) {
        return "<PointCloudIndex " + std::to_string(i.size()) + " points>";
      });

  m.def(
      "vertex_normals",
      [](const py::object& vertices, const py::object& faces) {
        return geometry::vertex_normals(points3(vertices, "vertices"),
                                        int_matrix(faces, "faces", 3));
      },
      py::arg("vertices"), py::arg("faces"),
      "Area-weighted unit vertex normals (n, 3) of a triangle mesh; zero rows for unused "
      "vertices.");
  m.def(
      "point_cloud_normals",
      [](const geometry::PointCloudIndex& index, int k, const py::object& orientation) {
        const Eigen::Vector3d o =
            orientation.is_none() ? Eigen::Vector3d::Zero() : vector3(orientation, "orientation");
        py::gil_scoped_release release;
        return geometry::point_cloud_normals(index, k, o);
      },
      py::arg("index"), py::arg("k") = 12, py::arg("orientation") = py::none(),
      "PCA normals from k nearest neighbours, turned toward `orientation` (3,) when given.");
  m.def(
      "mesh_edges",
      [](const py::object& faces, Eigen::Index vertex_count) {
        return geometry::mesh_edges(int_matrix(faces, "faces", 3), vertex_count);
      },
      py::arg("faces"), py::arg("vertex_count"), "Unique edges (e, 2), a < b, sorted.");
  m.def(
      "boundary_vertex_mask",
      [](const py::object& faces, Eigen::Index vertex_count) {
        return geometry::boundary_vertex_mask(int_matrix(faces, "faces", 3), vertex_count);
      },
      py::arg("faces"), py::arg("vertex_count"),
      "(n,) bool: vertices on an edge used by exactly one triangle.");
}

void bind_icp(py::module_& m) {
  py::enum_<registration::IcpMetric>(m, "IcpMetric", "Error minimised by an ICP step.")
      .value("automatic", registration::IcpMetric::automatic,
             "point_to_plane when normals are given")
      .value("point_to_point", registration::IcpMetric::point_to_point)
      .value("point_to_plane", registration::IcpMetric::point_to_plane);

  py::class_<registration::IcpOptions>(m, "IcpOptions",
                                       "Options of icp_similarity (keywords: field names).")
      .def(py::init(&options_from_kwargs<registration::IcpOptions>))
      .def_readwrite("max_iterations", &registration::IcpOptions::max_iterations,
                     "most iterations (100)")
      .def_readwrite("tolerance", &registration::IcpOptions::tolerance,
                     "stop when a step moves the points by less than this fraction of the "
                     "source radius (1e-5)")
      .def_readwrite("with_scale", &registration::IcpOptions::with_scale,
                     "estimate the scale (True)")
      .def_readwrite("metric", &registration::IcpOptions::metric,
                     "automatic (default: point_to_plane when normals are given), point_to_point, "
                     "point_to_plane")
      .def_readwrite("trim_factor", &registration::IcpOptions::trim_factor,
                     "reject pairs farther than this x the median distance (2.5)")
      .def_readwrite("max_distance", &registration::IcpOptions::max_distance,
                     "reject pairs farther than this, target units (0: no limit)")
      .def_readwrite("max_normal_angle_degrees",
                     &registration::IcpOptions::max_normal_angle_degrees,
                     "reject pairs whose normals differ more (60)")
      .def_readwrite("auto_flip_normals", &registration::IcpOptions::auto_flip_normals,
                     "flip target normals when most close pairs disagree (True)")
      .def_readwrite("max_source_points", &registration::IcpOptions::max_source_points,
                     "source subset size (4000, 0: all)")
      .def_readwrite("max_scale_change", &registration::IcpOptions::max_scale_change,
                     "bound on the scale change factor (0: free)")
      .def_readwrite("parallel", &registration::IcpOptions::parallel, "parallel queries (True)")
      .def("__repr__", [](const py::object& self) {
        return fields_repr(self, {"max_iterations", "tolerance", "with_scale", "metric",
                                  "trim_factor", "max_distance", "max_source_points"});
      });

  py::class_<registration::IcpReport>(m, "IcpReport", "What icp_similarity did.")
      .def_readonly("iterations", &registration::IcpReport::iterations)
      .def_readonly("converged", &registration::IcpReport::converged)
      .def_readonly("rms", &registration::IcpReport::rms,
                    "RMS inlier distance at the result, target units")
      .def_readonly("median_distance", &registration::IcpReport::median_distance)
      .def_readonly("inlier_fraction", &registration::IcpReport::inlier_fraction)
      .def_readonly("source_points_used", &registration::IcpReport::source_points_used)
      .def_readonly("target_normals_flipped", &registration::IcpReport::target_normals_flipped)
      .def_readonly("elapsed_ms", &registration::IcpReport::elapsed_ms)
      .def("__repr__", [](const py::object& self) {
        return fields_repr(self,
                           {"iterations", "converged", "rms", "inlier_fraction", "elapsed_ms"});
      });

  m.def(
      "icp_similarity",
      [](const py::object& source, const geometry::PointCloudIndex& target,
         const py::object& source_normals, const py::object& target_normals,
         const py::object& initial, const py::object& options) {
        const Eigen::MatrixX3d s = points3(source, "source");
        const Eigen::MatrixX3d sn = points3(source_normals, "source_normals", true);
        const Eigen::MatrixX3d tn = points3(target_normals, "target_normals", true);
        if (!initial.is_none() && !py::isinstance<registration::Similarity>(initial))
          throw Error("initial must be a Similarity (or None for the identity)");
        const registration::Similarity init = initial.is_none()
                                                  ? registration::Similarity()
                                                  : initial.cast<registration::Similarity>();
        const registration::IcpOptions defaults;
        const registration::IcpOptions& o = options_or_default(options, defaults);
        const Eigen::MatrixX3d tp = target.points();
        registration::IcpReport report;
        registration::Similarity result;
        {
          py::gil_scoped_release release;
          result = registration::icp_similarity(s, sn, target, tp, tn, init, o, &report);
        }
        return py::make_tuple(result, report);
      },
      py::arg("source"), py::arg("target"), py::arg("source_normals") = py::none(),
      py::arg("target_normals") = py::none(), py::arg("initial") = py::none(),
      py::arg("options") = py::none(),
      "Robust similarity ICP of (n, 3) source points onto the PointCloudIndex `target`, from "
      "`initial` (identity by default). Normals (n, 3) / (m, 3) are optional (needed for "
      "point_to_plane). Returns (Similarity source->target, IcpReport).");

  py::class_<registration::AutoAlignOptions>(
      m, "AutoAlignOptions", "Options of auto_initial_alignment (keywords: field names).")
      .def(py::init(&options_from_kwargs<registration::AutoAlignOptions>))
      .def_readwrite("model_units_per_meter",
                     &registration::AutoAlignOptions::model_units_per_meter,
                     "100 for a model in cm (ICT)")
      .def_readwrite("scan_units_per_meter", &registration::AutoAlignOptions::scan_units_per_meter,
                     "candidate scan units per metre ([1000, 100, 39.37, 1]: mm, cm, inches, m)")
      .def_readwrite("min_extent_ratio", &registration::AutoAlignOptions::min_extent_ratio)
      .def_readwrite("max_extent_ratio", &registration::AutoAlignOptions::max_extent_ratio)
      .def_readwrite("scale_factors", &registration::AutoAlignOptions::scale_factors)
      .def_readwrite("yaw_degrees", &registration::AutoAlignOptions::yaw_degrees)
      .def_readwrite("pitch_degrees", &registration::AutoAlignOptions::pitch_degrees)
      .def_readwrite("search_yaw_degrees", &registration::AutoAlignOptions::search_yaw_degrees,
                     "head turns of the depth-map face search (-50 ... 50)")
      .def_readwrite("search_pitch_degrees", &registration::AutoAlignOptions::search_pitch_degrees,
                     "head tilts of the depth-map face search (-30 ... 30)")
      .def_readwrite("max_anchors", &registration::AutoAlignOptions::max_anchors)
      .def_readwrite("face_crop_extent_ratio",
                     &registration::AutoAlignOptions::face_crop_extent_ratio,
                     "a scan at most this many model widths wide also gets a start with the "
                     "model centred on it (1.5; 0: never)")
      .def_readwrite("anchor_support_radius",
                     &registration::AutoAlignOptions::anchor_support_radius)
      .def_readwrite("anchor_support_points",
                     &registration::AutoAlignOptions::anchor_support_points)
      .def_readwrite("coarse_points", &registration::AutoAlignOptions::coarse_points)
      .def_readwrite("coarse_iterations", &registration::AutoAlignOptions::coarse_iterations)
      .def_readwrite("refine_candidates", &registration::AutoAlignOptions::refine_candidates)
      .def_readwrite("refine_score_ratio", &registration::AutoAlignOptions::refine_score_ratio)
      .def_readwrite("refine_points", &registration::AutoAlignOptions::refine_points)
      .def_readwrite("icp", &registration::AutoAlignOptions::icp)
      .def_readwrite("refine_point_to_plane",
                     &registration::AutoAlignOptions::refine_point_to_plane,
                     "refine with point-to-plane steps on PCA model normals (True)")
      .def_readwrite("max_scan_points", &registration::AutoAlignOptions::max_scan_points,
                     "larger scans are aligned on a fixed subset of this size (60000)")
      .def_readwrite("neighbourhood", &registration::AutoAlignOptions::neighbourhood)
      .def_readwrite("score_fraction", &registration::AutoAlignOptions::score_fraction)
      .def_readwrite("min_inlier_fraction", &registration::AutoAlignOptions::min_inlier_fraction);

  py::class_<registration::AutoAlignReport>(m, "AutoAlignReport",
                                            "What auto_initial_alignment did.")
      .def_readonly("converged", &registration::AutoAlignReport::converged)
      .def_readonly("inlier_fraction", &registration::AutoAlignReport::inlier_fraction)
      .def_readonly("rms", &registration::AutoAlignReport::rms, "scan units")
      .def_readonly("score", &registration::AutoAlignReport::score, "trimmed RMS, model units")
      .def_readonly("scan_units_per_meter", &registration::AutoAlignReport::scan_units_per_meter)
      .def_readonly("starts", &registration::AutoAlignReport::starts)
      .def_readonly("refined", &registration::AutoAlignReport::refined)
      .def_readonly("units_tried", &registration::AutoAlignReport::units_tried)
      .def_readonly("icp", &registration::AutoAlignReport::icp)
      .def_readonly("elapsed_ms", &registration::AutoAlignReport::elapsed_ms)
      .def("__repr__", [](const py::object& self) {
        return fields_repr(self, {"converged", "inlier_fraction", "rms", "score",
                                  "scan_units_per_meter", "starts", "elapsed_ms"});
      });

  m.def(
      "auto_initial_alignment",
      [](const py::object& model_points, const py::object& scan, const py::object& scan_up,
         const py::object& scan_forward, const py::object& options) {
        const Eigen::MatrixX3d model = points3(model_points, "model_points");
        const Eigen::Vector3d up = vector3(scan_up, "scan_up");
        const Eigen::Vector3d forward = vector3(scan_forward, "scan_forward");
        const registration::AutoAlignOptions defaults;
        const registration::AutoAlignOptions& o = options_or_default(options, defaults);
        registration::AutoAlignReport report;
        registration::Similarity result;
        if (py::isinstance<geometry::PointCloudIndex>(scan)) {
          const geometry::PointCloudIndex& index = scan.cast<const geometry::PointCloudIndex&>();
          py::gil_scoped_release release;
          result = registration::auto_initial_alignment(model, index, up, forward, o, &report);
        } else {
          const Eigen::MatrixX3d points = points3(scan, "scan");
          py::gil_scoped_release release;
          result = registration::auto_initial_alignment(model, points, up, forward, o, &report);
        }
        return py::make_tuple(result, report);
      },
      py::arg("model_points"), py::arg("scan"), py::arg("scan_up") = Eigen::Vector3d(0, 1, 0),
      py::arg("scan_forward") = Eigen::Vector3d(0, 0, 1), py::arg("options") = py::none(),
      "Landmark-free pose of a face model ((n, 3), Y up, face toward +Z) on a roughly "
      "front-facing scan ((m, 3) points or a PointCloudIndex) in mm, cm, inches or m. Returns "
      "(Similarity model->scan, AutoAlignReport).");
}

void bind_landmarks(py::module_& m) {
  py::enum_<registration::MirrorPolicy>(m, "MirrorPolicy",
                                        "What landmark_similarity does with a mirrored set.")
      .value("report", registration::MirrorPolicy::report)
      .value("fail", registration::MirrorPolicy::fail)
      .value("swap", registration::MirrorPolicy::swap);

  py::class_<registration::LandmarkAlignOptions>(
      m, "LandmarkAlignOptions", "Options of landmark_similarity (keywords: field names).")
      .def(py::init(&options_from_kwargs<registration::LandmarkAlignOptions>))
      .def_readwrite("with_scale", &registration::LandmarkAlignOptions::with_scale)
      .def_readwrite("weights", &registration::LandmarkAlignOptions::weights,
                     "(l,) weights or empty")
      .def_readwrite("mirror_rows", &registration::LandmarkAlignOptions::mirror_rows,
                     "(l,) row of each landmark's left-right counterpart (-1: absent)")
      .def_readwrite("mirror_ratio", &registration::LandmarkAlignOptions::mirror_ratio)
      .def_readwrite("planarity_tolerance",
                     &registration::LandmarkAlignOptions::planarity_tolerance)
      .def_readwrite("on_mirrored", &registration::LandmarkAlignOptions::on_mirrored);

  py::class_<registration::LandmarkAlignReport>(m, "LandmarkAlignReport",
                                                "What landmark_similarity found.")
      .def_readonly("count", &registration::LandmarkAlignReport::count)
      .def_readonly("rms", &registration::LandmarkAlignReport::rms)
      .def_readonly("residuals", &registration::LandmarkAlignReport::residuals)
      .def_readonly("direct_rms", &registration::LandmarkAlignReport::direct_rms)
      .def_readonly("reflected_rms", &registration::LandmarkAlignReport::reflected_rms)
      .def_readonly("swapped_rms", &registration::LandmarkAlignReport::swapped_rms)
      .def_readonly("reflection_test", &registration::LandmarkAlignReport::reflection_test)
      .def_readonly("swap_test", &registration::LandmarkAlignReport::swap_test)
      .def_readonly("mirrored", &registration::LandmarkAlignReport::mirrored)
      .def_readonly("swapped", &registration::LandmarkAlignReport::swapped)
      .def("__repr__", [](const py::object& self) {
        return fields_repr(self, {"count", "rms", "direct_rms", "reflected_rms", "swapped_rms",
                                  "mirrored", "swapped"});
      });

  m.def(
      "landmark_similarity",
      [](const py::object& model_landmarks, const py::object& scan_landmarks,
         const py::object& options) {
        const registration::LandmarkAlignOptions defaults;
        registration::LandmarkAlignReport report;
        const registration::Similarity result = registration::landmark_similarity(
            points3(model_landmarks, "model_landmarks"), points3(scan_landmarks, "scan_landmarks"),
            options_or_default(options, defaults), &report);
        return py::make_tuple(result, report);
      },
      py::arg("model_landmarks"), py::arg("scan_landmarks"), py::arg("options") = py::none(),
      "Similarity model->scan from (l, 3) landmark pairs (l >= 3) with mirror tests. Returns "
      "(Similarity, LandmarkAlignReport).");
  m.def(
      "ibug68_mirror_rows",
      [](const py::object& indices) {
        return registration::ibug68_mirror_rows(int_vector(indices, "indices"));
      },
      py::arg("indices"),
      "mirror_rows for a subset of iBUG-68 indices: row of each landmark's counterpart, -1 when "
      "absent.");
}

void bind_correspond(py::module_& m) {
  py::enum_<registration::LaplacianWeighting>(m, "LaplacianWeighting", "Laplacian edge weights.")
      .value("uniform", registration::LaplacianWeighting::uniform)
      .value("cotangent", registration::LaplacianWeighting::cotangent);

  py::class_<registration::LaplacianEditOptions>(
      m, "LaplacianEditOptions", "Options of laplacian_edit (keywords: field names).")
      .def(py::init(&options_from_kwargs<registration::LaplacianEditOptions>))
      .def_readwrite("weighting", &registration::LaplacianEditOptions::weighting,
                     "cotangent (default) or uniform")
      .def_readwrite("handle_weight", &registration::LaplacianEditOptions::handle_weight,
                     "soft handle weight relative to a Laplacian row (10)")
      .def_readwrite("boundary_weight", &registration::LaplacianEditOptions::boundary_weight,
                     "soft pull of the mesh boundary to rest (0: free)")
      .def_readwrite("rotation_iterations",
                     &registration::LaplacianEditOptions::rotation_iterations,
                     "re-orientation solves of the differential coordinates (2)");

  py::class_<registration::LaplacianEditReport>(m, "LaplacianEditReport",
                                                "What laplacian_edit did.")
      .def_readonly("handle_rms", &registration::LaplacianEditReport::handle_rms)
      .def_readonly("handle_max", &registration::LaplacianEditReport::handle_max)
      .def_readonly("factorize_ms", &registration::LaplacianEditReport::factorize_ms)
      .def_readonly("elapsed_ms", &registration::LaplacianEditReport::elapsed_ms)
      .def_readonly("solves", &registration::LaplacianEditReport::solves)
      .def("__repr__", [](const py::object& self) {
        return fields_repr(self, {"handle_rms", "handle_max", "elapsed_ms", "solves"});
      });

  m.def(
      "laplacian_edit",
      [](const py::object& vertices, const py::object& faces, const py::object& handles,
         const py::object& targets, const py::object& options) {
        const Eigen::MatrixX3d v = points3(vertices, "vertices");
        const Eigen::MatrixXi f = int_matrix(faces, "faces", 3);
        const Eigen::VectorXi h = int_vector(handles, "handles");
        const Eigen::MatrixX3d t = points3(targets, "targets");
        const registration::LaplacianEditOptions defaults;
        const registration::LaplacianEditOptions& o = options_or_default(options, defaults);
        registration::LaplacianEditReport report;
        Eigen::MatrixX3d result;
        {
          py::gil_scoped_release release;
          result = registration::laplacian_edit(v, f, h, t, o, &report);
        }
        return py::make_tuple(result, report);
      },
      py::arg("vertices"), py::arg("faces"), py::arg("handles"), py::arg("targets"),
      py::arg("options") = py::none(),
      "Laplacian surface editing (Sorkine et al. 2004) of a triangle mesh with soft handle "
      "constraints: handles (k,) vertex indices, targets (k, 3). Returns (vertices (n, 3), "
      "LaplacianEditReport).");

  py::class_<registration::LaplacianEditor>(
      m, "LaplacianEditor",
      "Laplacian editor for one triangulation: the sparsity pattern is "
      "analysed once, each edit refactorises numerically.")
      .def(py::init([](const py::object& faces, int vertex_count, const py::object& options) {
             const registration::LaplacianEditOptions defaults;
             return registration::LaplacianEditor(int_matrix(faces, "faces", 3), vertex_count,
                                                  options_or_default(options, defaults));
           }),
           py::arg("faces"), py::arg("vertex_count"), py::arg("options") = py::none())
      .def(
          "edit",
          [](registration::LaplacianEditor& editor, const py::object& vertices,
             const py::object& handles, const py::object& targets) {
            const Eigen::MatrixX3d v = points3(vertices, "vertices");
            const Eigen::VectorXi h = int_vector(handles, "handles");
            const Eigen::MatrixX3d t = points3(targets, "targets");
            registration::LaplacianEditReport report;
            Eigen::MatrixX3d result;
            {
              py::gil_scoped_release release;
              result = editor.edit(v, h, t, &report);
            }
            return py::make_tuple(result, report);
          },
          py::arg("vertices"), py::arg("handles"), py::arg("targets"),
          "Returns (vertices (n, 3), LaplacianEditReport).")
      .def_property_readonly("vertex_count", &registration::LaplacianEditor::vertex_count);

  py::class_<registration::NicpOptions>(m, "NicpOptions",
                                        "Options of nonrigid_icp (keywords: field names).")
      .def(py::init(&options_from_kwargs<registration::NicpOptions>))
      .def_readwrite("stiffness", &registration::NicpOptions::stiffness,
                     "decreasing alpha schedule")
      .def_readwrite("max_inner_iterations", &registration::NicpOptions::max_inner_iterations)
      .def_readwrite("inner_tolerance", &registration::NicpOptions::inner_tolerance)
      .def_readwrite("gamma", &registration::NicpOptions::gamma)
      .def_readwrite("landmark_weight", &registration::NicpOptions::landmark_weight)
      .def_readwrite("fade_landmarks", &registration::NicpOptions::fade_landmarks)
      .def_readwrite("max_distance", &registration::NicpOptions::max_distance,
                     "epsilon in target units (0: max_distance_relative)")
      .def_readwrite("max_distance_relative", &registration::NicpOptions::max_distance_relative,
                     "epsilon as a fraction of the template bounding-box diagonal (0.05)")
      .def_readwrite("max_normal_angle_degrees",
                     &registration::NicpOptions::max_normal_angle_degrees)
      .def_readwrite("compatible_neighbors", &registration::NicpOptions::compatible_neighbors,
                     "closest points searched for a compatible one when the closest fails the "
                     "normal test (0: none)")
      .def_readwrite("compatible_boundary_rings",
                     &registration::NicpOptions::compatible_boundary_rings,
                     "edge rings from the template's outer boundary within which vertices search "
                     "for a compatible point (< 0: all)")
      .def_readwrite("edge_normal_angle_degrees",
                     &registration::NicpOptions::edge_normal_angle_degrees,
                     "the normal test's angle within edge_normal_rings of the template's outer "
                     "boundary (0: max_normal_angle_degrees)")
      .def_readwrite("edge_normal_rings", &registration::NicpOptions::edge_normal_rings,
                     "edge rings of the template's outer boundary that edge_normal_angle_degrees "
                     "holds for (2)")
      .def_readwrite("auto_flip_normals", &registration::NicpOptions::auto_flip_normals)
      .def_readwrite("project_to_tangent_plane",
                     &registration::NicpOptions::project_to_tangent_plane)
      .def_readwrite("reweight_every_iteration",
                     &registration::NicpOptions::reweight_every_iteration,
                     "refactorise whenever w changes (False: once per stiffness step)")
      .def_readwrite("max_nodes", &registration::NicpOptions::max_nodes,
                     "deformation graph nodes (>= V: per-vertex transforms)")
      .def_readwrite("node_neighbors", &registration::NicpOptions::node_neighbors)
      .def_readwrite("parallel", &registration::NicpOptions::parallel);

  py::class_<registration::NicpReport>(m, "NicpReport", "What nonrigid_icp did.")
      .def_readonly("iterations", &registration::NicpReport::iterations,
                    "inner iterations per stiffness step")
      .def_readonly("nodes", &registration::NicpReport::nodes)
      .def_readonly("factorizations", &registration::NicpReport::factorizations)
      .def_readonly("max_distance", &registration::NicpReport::max_distance)
      .def_readonly("rms", &registration::NicpReport::rms)
      .def_readonly("inlier_fraction", &registration::NicpReport::inlier_fraction)
      .def_readonly("target_normals_flipped", &registration::NicpReport::target_normals_flipped)
      .def_readonly("graph_ms", &registration::NicpReport::graph_ms)
      .def_readonly("correspond_ms", &registration::NicpReport::correspond_ms)
      .def_readonly("assemble_ms", &registration::NicpReport::assemble_ms)
      .def_readonly("factorize_ms", &registration::NicpReport::factorize_ms)
      .def_readonly("solve_ms", &registration::NicpReport::solve_ms)
      .def_readonly("total_ms", &registration::NicpReport::total_ms)
      .def("__repr__", [](const py::object& self) {
        return fields_repr(
            self, {"iterations", "nodes", "factorizations", "rms", "inlier_fraction", "total_ms"});
      });

  py::class_<registration::Correspondences>(
      m, "Correspondences", "Per template vertex: deformed position, T(u_j), w(u_j).")
      .def_readonly("deformed", &registration::Correspondences::deformed,
                    "(n, 3) deformed template")
      .def_readonly("points", &registration::Correspondences::points,
                    "(n, 3) correspondences T(u_j)")
      .def_readonly("weights", &registration::Correspondences::weights,
                    "(n,) w(u_j): 1 valid, 0 missing")
      .def_readonly("target_indices", &registration::Correspondences::target_indices,
                    "(n,) closest target point")
      .def_readonly("distances", &registration::Correspondences::distances,
                    "(n,) |deformed - points|");

  py::class_<registration::CorrespondOptions>(
      m, "CorrespondOptions", "Options of find_correspondences (keywords: field names).")
      .def(py::init(&options_from_kwargs<registration::CorrespondOptions>))
      .def_readwrite("laplacian_edit", &registration::CorrespondOptions::laplacian_edit)
      .def_readwrite("laplacian", &registration::CorrespondOptions::laplacian)
      .def_readwrite("nonrigid", &registration::CorrespondOptions::nonrigid)
      .def_readwrite("nicp", &registration::CorrespondOptions::nicp);

  py::class_<registration::CorrespondReport>(m, "CorrespondReport",
                                             "What find_correspondences did.")
      .def_readonly("laplacian_used", &registration::CorrespondReport::laplacian_used)
      .def_readonly("laplacian", &registration::CorrespondReport::laplacian)
      .def_readonly("nicp", &registration::CorrespondReport::nicp)
      .def_readonly("total_ms", &registration::CorrespondReport::total_ms);

  // Shared argument handling of nonrigid_icp and find_correspondences.
  struct Inputs {
    Eigen::MatrixX3d vertices, target_points, target_normals, landmark_targets;
    Eigen::MatrixXi faces;
    BoolVector boundary;
    Eigen::VectorXi landmark_vertices;
    Eigen::VectorXd weights;
  };
  auto read_inputs = [](const py::object& vertices, const py::object& faces,
                        const geometry::PointCloudIndex& target, const py::object& target_normals,
                        const py::object& target_boundary, const py::object& landmark_vertices,
                        const py::object& landmark_targets, const py::object& vertex_weights) {
    Inputs in;
    in.vertices = points3(vertices, "template_vertices");
    in.faces = int_matrix(faces, "template_faces", 3);
    in.target_points = target.points();
    in.target_normals = points3(target_normals, "target_normals", true);
    in.boundary = bool_vector(target_boundary, "target_boundary");
    in.landmark_vertices = int_vector(landmark_vertices, "landmark_vertices");
    in.landmark_targets = points3(landmark_targets, "landmark_targets", true);
    in.weights = real_vector(vertex_weights, "vertex_weights");
    return in;
  };

  m.def(
      "nonrigid_icp",
      [read_inputs](const py::object& vertices, const py::object& faces,
                    const geometry::PointCloudIndex& target, const py::object& target_normals,
                    const py::object& target_boundary, const py::object& landmark_vertices,
                    const py::object& landmark_targets, const py::object& vertex_weights,
                    const py::object& options) {
        const Inputs in = read_inputs(vertices, faces, target, target_normals, target_boundary,
                                      landmark_vertices, landmark_targets, vertex_weights);
        const registration::NicpOptions defaults;
        const registration::NicpOptions& o = options_or_default(options, defaults);
        registration::NicpReport report;
        registration::Correspondences result;
        {
          py::gil_scoped_release release;
          result = registration::nonrigid_icp(in.vertices, in.faces, target, in.target_points,
                                              in.target_normals, in.boundary, in.landmark_vertices,
                                              in.landmark_targets, in.weights, o, &report);
        }
        return py::make_tuple(result, report);
      },
      py::arg("template_vertices"), py::arg("template_faces"), py::arg("target"),
      py::arg("target_normals") = py::none(), py::arg("target_boundary") = py::none(),
      py::arg("landmark_vertices") = py::none(), py::arg("landmark_targets") = py::none(),
      py::arg("vertex_weights") = py::none(), py::arg("options") = py::none(),
      "Optimal-step nonrigid ICP (Amberg et al. 2007) of a template (n, 3) + (f, 3) onto the "
      "PointCloudIndex `target`; optional target normals (m, 3), boundary flags (m,), landmarks "
      "(l,) + (l, 3), prior weights (n,). Returns (Correspondences, NicpReport).");

  m.def(
      "closest_correspondences",
      [read_inputs](const py::object& vertices, const py::object& faces,
                    const geometry::PointCloudIndex& target, const py::object& target_normals,
                    const py::object& target_boundary, const py::object& vertex_weights,
                    const py::object& options) {
        const Inputs in = read_inputs(vertices, faces, target, target_normals, target_boundary,
                                      py::none(), py::none(), vertex_weights);
        const registration::NicpOptions defaults;
        const registration::NicpOptions& o = options_or_default(options, defaults);
        py::gil_scoped_release release;
        return registration::closest_correspondences(in.vertices, in.faces, target,
                                                     in.target_points, in.target_normals,
                                                     in.boundary, in.weights, o);
      },
      py::arg("vertices"), py::arg("faces"), py::arg("target"),
      py::arg("target_normals") = py::none(), py::arg("target_boundary") = py::none(),
      py::arg("vertex_weights") = py::none(), py::arg("options") = py::none(),
      "T(u_j), w(u_j) of a surface as it is (Peng et al. Sec. 3.3.3): closest target points with "
      "the epsilon / boundary / normal rules of NicpOptions. Returns Correspondences.");

  m.def(
      "past_scan_edge",
      [](const py::object& points, const py::object& scan_vertices, const py::object& scan_faces) {
        const Eigen::MatrixX3d p = points3(points, "points");
        const Eigen::MatrixX3d v = points3(scan_vertices, "scan_vertices");
        const Eigen::MatrixXi f = int_matrix(scan_faces, "scan_faces", 3);
        if (!p.allFinite()) throw Error("past_scan_edge: non-finite points");
        py::gil_scoped_release release;
        const geometry::MeshDistance surface(v, f);
        return registration::past_scan_edge(surface.closest_points(p), v, f);
      },
      py::arg("points"), py::arg("scan_vertices"), py::arg("scan_faces"),
      "(n,) bool: points whose closest point on the scan's surface lies on its boundary (past\n"
      "the scan's own edge: no data there, so their distance is not fit error).");

  m.def(
      "find_correspondences",
      [read_inputs](const py::object& vertices, const py::object& faces,
                    const geometry::PointCloudIndex& target, const py::object& target_normals,
                    const py::object& target_boundary, const py::object& landmark_vertices,
                    const py::object& landmark_targets, const py::object& vertex_weights,
                    const py::object& options) {
        const Inputs in = read_inputs(vertices, faces, target, target_normals, target_boundary,
                                      landmark_vertices, landmark_targets, vertex_weights);
        const registration::CorrespondOptions defaults;
        const registration::CorrespondOptions& o = options_or_default(options, defaults);
        registration::CorrespondReport report;
        registration::Correspondences result;
        {
          py::gil_scoped_release release;
          result = registration::find_correspondences(
              in.vertices, in.faces, target, in.target_points, in.target_normals, in.boundary,
              in.landmark_vertices, in.landmark_targets, in.weights, o, &report);
        }
        return py::make_tuple(result, report);
      },
      py::arg("template_vertices"), py::arg("template_faces"), py::arg("target"),
      py::arg("target_normals") = py::none(), py::arg("target_boundary") = py::none(),
      py::arg("landmark_vertices") = py::none(), py::arg("landmark_targets") = py::none(),
      py::arg("vertex_weights") = py::none(), py::arg("options") = py::none(),
      "Peng et al. 2017 Sec. 3.3.3: Laplacian editing with the landmarks, nonrigid ICP, then "
      "T(u_j) and w(u_j). Returns (Correspondences, CorrespondReport).");
}

}  // namespace

void bind_fit_blocks(py::module_& m) {
  bind_similarity(m);
  bind_index(m);
  bind_mesh_distance(m);
  bind_icp(m);
  bind_landmarks(m);
  bind_correspond(m);
}

}  // namespace tsplinemm::python
