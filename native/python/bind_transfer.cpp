// Bindings of the key transfer (transfer/bind_surface.h, transfer/transfer_keys.h,
// transfer/opening_sides.h, batch/key_transfer.h).
#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include "bindings.h"
#include "convert.h"
#include "tsplinemm/batch/key_transfer.h"
#include "tsplinemm/transfer/transfer_keys.h"

namespace tsplinemm::python {

void bind_transfer(py::module_& m) {
  const transfer::BindOptions bind_defaults;
  m.def(
      "transfer_keys",
      [](const py::handle& surface_vertices, const py::handle& surface_faces,
         const py::handle& key_deltas, const py::handle& target_vertices,
         const py::handle& target_faces, const py::handle& surface_sides, double full_distance,
         double zero_distance, double max_normal_angle, int candidates, int side_passes,
         double side_slack) {
        const Eigen::MatrixX3d sv = points3(surface_vertices, "transfer_keys: surface_vertices");
        const Eigen::MatrixXi sf = int_matrix(surface_faces, "transfer_keys: surface_faces", 3);
        std::vector<Eigen::MatrixX3d> deltas;
        for (const py::handle& d : key_deltas)
          deltas.push_back(points3(d, "transfer_keys: key_deltas"));
        const Eigen::MatrixX3d tv = points3(target_vertices, "transfer_keys: target_vertices");
        const Eigen::MatrixXi tf =
            int_matrix(target_faces, "transfer_keys: target_faces", 3, /*allow_none=*/true);
        const Eigen::VectorXi sides = int_vector(surface_sides, "transfer_keys: surface_sides");
        transfer::BindOptions options;
        options.full_distance = full_distance;
        options.zero_distance = zero_distance;
        options.max_normal_angle = max_normal_angle;
        options.candidates = candidates;
        options.side_passes = side_passes;
        options.side_slack = side_slack;
        transfer::BindResult bound;
        std::vector<Eigen::MatrixX3d> out;
        {
          py::gil_scoped_release release;
          bound = transfer::bind_to_surface(sv, sf, sides, tv, tf, options);
          out = transfer::transfer_deltas(sv, sf, bound.binding, deltas);
        }
        const transfer::SurfaceBinding& b = bound.binding;
        py::dict result;
        result["deltas"] = out;
        result["triangle"] = b.triangle;
        result["barycentric"] = b.barycentric;
        result["offset"] = b.offset;
        result["distance"] = b.distance;
        result["weight"] = b.weight;
        result["side"] = b.side;
        result["report"] = to_python(batch::bind_report_json(bound.report));
        return result;
      },
      py::arg("surface_vertices"), py::arg("surface_faces"), py::arg("key_deltas"),
      py::arg("target_vertices"), py::arg("target_faces") = py::none(), py::kw_only(),
      py::arg("surface_sides") = py::none(), py::arg("full_distance") = bind_defaults.full_distance,
      py::arg("zero_distance") = bind_defaults.zero_distance,
      py::arg("max_normal_angle") = bind_defaults.max_normal_angle,
      py::arg("candidates") = bind_defaults.candidates,
      py::arg("side_passes") = bind_defaults.side_passes,
      py::arg("side_slack") = bind_defaults.side_slack,
      "Writes a surface's keys on any target mesh (docs/key_transfer.md). surface_vertices "
      "(S, 3), surface_faces (F, 3), key_deltas: per key (S, 3); target_vertices (V, 3) in the "
      "surface's frame, target_faces (T, 3) or None (a point cloud: no normal test, no side "
      "vote). surface_sides: (S,) labels of the mouth and eye openings (opening_sides; None: "
      "none). full_distance / zero_distance: full motion up to, none from (surface units; 0: "
      "5 % / 15 % of the surface's bounding-box diagonal); max_normal_angle: degrees between "
      "the target's and a candidate triangle's normal; candidates: nearest surface vertices "
      "whose triangles are tried (8-256); side_passes, side_slack: the vote that keeps each "
      "opening's rims apart. Returns a dict: deltas (per key (V, 3)), the binding (triangle, "
      "barycentric, offset, distance, weight, side per target vertex) and report (bound, "
      "bound_fraction, max_distance, mean_distance, normal_fallbacks, side_changes, "
      "reversed_normals, full_distance, zero_distance, bind_ms). ValueError for bad shapes, "
      "indices or options.");

  m.def(
      "opening_sides",
      [](const py::handle& surface_vertices, const py::handle& surface_faces,
         const py::handle& face_faces, const py::handle& landmark_vertices, double reach) {
        const Eigen::MatrixX3d v = points3(surface_vertices, "opening_sides: surface_vertices");
        const Eigen::MatrixXi f = int_matrix(surface_faces, "opening_sides: surface_faces", 3);
        const Eigen::MatrixXi face = int_matrix(face_faces, "opening_sides: face_faces", 3);
        const Eigen::VectorXi marks =
            int_vector(landmark_vertices, "opening_sides: landmark_vertices");
        transfer::OpeningOptions options;
        options.reach = reach;
        py::gil_scoped_release release;
        return transfer::opening_sides(v, f, face, marks, options);
      },
      py::arg("surface_vertices"), py::arg("surface_faces"), py::arg("face_faces"),
      py::arg("landmark_vertices"), py::kw_only(),
      py::arg("reach") = transfer::OpeningOptions().reach,
      "(S,) side labels of the mouth and eye openings: 1 upper lip, 2 lower lip, 3 / 4 the "
      "right eye's upper / lower lid, 5 / 6 the left eye's, 0 none. The openings are holes of "
      "face_faces (F, 3) at the iBUG-68 landmarks (landmark_vertices: 68 surface vertices, e.g. "
      "Model.landmark_vertices); labels spread over surface_faces within reach x the "
      "opening's width. ValueError when a rim is not found.");

  m.def(
      "key_surface",
      [](const model::Model& model, const fit::HeadRig& rig, const fit::HeadMesh& head,
         const py::handle& posed_head, const std::string& names,
         const std::vector<std::string>& parts) {
        const Eigen::MatrixX3d posed = points3(posed_head, "key_surface: posed_head", true);
        batch::KeyTransferOptions options;
        options.parts = parts;
        const model::NameStyle style = model::name_style_from_name(names);
        batch::KeySurface s;
        {
          py::gil_scoped_release release;
          s = batch::key_surface(model, rig, head, posed, style, options);
        }
        py::dict out;
        out["vertices"] = s.vertices;
        out["faces"] = s.faces;
        out["sides"] = s.sides;
        out["names"] = s.keys.names;
        out["deltas"] = s.keys.deltas;
        out["eye_distance"] = s.eye_distance;
        return out;
      },
      py::arg("model"), py::arg("rig"), py::arg("head"), py::kw_only(),
      py::arg("posed_head") = py::none(), py::arg("names") = "arkit",
      py::arg("parts") = batch::KeyTransferOptions().parts,
      "The fitted whole head as the surface a target mesh binds to: dict of vertices (V, 3; "
      "posed_head, the head as the target lies over it, e.g. HeadRig.pose_head of the fitted "
      "expression; None: head.vertices), faces (F, 3) of `parts`, sides (opening_sides), names "
      "and deltas (per key (V, 3), in the naming style `names`: arkit, ict, capitalised) and "
      "eye_distance (outer eye corners). transfer_keys(s['vertices'], s['faces'], s['deltas'], "
      "target_vertices, target_faces, surface_sides=s['sides'], full_distance=0.2 * "
      "s['eye_distance'], zero_distance=0.6 * s['eye_distance']) is what transfer-keys does.");
}

}  // namespace tsplinemm::python
