#include "tsplinemm/batch/key_transfer.h"

#include <algorithm>
#include <cstdio>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/ibug.h"
#include "tsplinemm/transfer/transfer_keys.h"

namespace tsplinemm::batch {
namespace {

// Triangles of some rows of F x 4 faces (-1 in column 3 for a triangle).
Eigen::MatrixXi triangles_of(const Eigen::MatrixX4i& faces, int begin, int end) {
  return io::triangulate_polygons(faces.middleRows(begin, end - begin));
}

}  // namespace

namespace {

// The keys of `deltas` (per expression), each delta of a one-expression key moved out of it when
// `movable` is `deltas` itself (ARKit's combined halves and empty keys are made anew).
NamedKeys named_keys(const model::Model& m, const std::vector<Eigen::MatrixX3d>& deltas,
                     Eigen::Index vertices, model::NameStyle names,
                     std::vector<Eigen::MatrixX3d>* movable) {
  NamedKeys keys;
  const std::vector<model::BlendShapeKey> all = model::blendshape_keys(m.expression_names, names);
  std::vector<int> uses(deltas.size(), 0);
  for (const model::BlendShapeKey& key : all)
    for (int e : key.expressions) ++uses[e];
  for (const model::BlendShapeKey& key : all) {
    keys.names.push_back(key.name);
    if (movable && key.expressions.size() == 1 && uses[key.expressions[0]] == 1) {
      keys.deltas.push_back(std::move((*movable)[key.expressions[0]]));
      continue;
    }
    Eigen::MatrixX3d delta = Eigen::MatrixX3d::Zero(vertices, 3);
    for (int e : key.expressions) delta += deltas[e];
    keys.deltas.push_back(std::move(delta));
  }
  return keys;
}

}  // namespace

NamedKeys head_keys(const model::Model& m, const fit::HeadMesh& head, model::NameStyle names) {
  return named_keys(m, head.expression_deltas, head.vertices.rows(), names, nullptr);
}

NamedKeys head_keys(const model::Model& m, fit::HeadMesh&& head, model::NameStyle names) {
  NamedKeys keys =
      named_keys(m, head.expression_deltas, head.vertices.rows(), names, &head.expression_deltas);
  head.expression_deltas.clear();
  return keys;
}

Eigen::MatrixX3d fitted_head(const model::Model& m, const fit::HeadRig& rig,
                             const fit::HeadMesh& head, const fit::FitResult& result) {
  const Eigen::VectorXd weights = result.expression.rows() == m.expression_modes()
                                      ? Eigen::VectorXd(result.expression.rowwise().mean())
                                      : Eigen::VectorXd::Zero(m.expression_modes());
  return fit::pose_head(rig, head, result.fitted, weights);
}

KeySurface key_surface(const model::Model& m, const fit::HeadRig& rig, const fit::HeadMesh& head,
                       const Eigen::MatrixX3d& posed_head, model::NameStyle names,
                       const KeyTransferOptions& options) {
  const model::HeadParts& parts = rig.parts;
  if (posed_head.rows() != 0 && posed_head.rows() != head.vertices.rows())
    throw Error("key surface: the posed head has " + std::to_string(posed_head.rows()) +
                " vertices, the head " + std::to_string(head.vertices.rows()));
  KeySurface s;
  s.vertices = posed_head.rows() ? posed_head : head.vertices;
  std::vector<Eigen::MatrixXi> chosen;
  Eigen::Index rows = 0;
  for (const std::string& name : options.parts) {
    const auto it = std::find(parts.names.begin(), parts.names.end(), name);
    if (it == parts.names.end()) {
      std::string known;
      for (const std::string& n : parts.names) known += (known.empty() ? "" : ", ") + n;
      throw Error("key surface: no head part '" + name + "' (parts: " + known + ")");
    }
    const int k = static_cast<int>(it - parts.names.begin());
    chosen.push_back(triangles_of(parts.faces, parts.face_begin[k], parts.face_begin[k + 1]));
    rows += chosen.back().rows();
  }
  s.faces.resize(rows, 3);
  rows = 0;
  for (const Eigen::MatrixXi& f : chosen) s.faces.middleRows(rows, f.rows()) = f, rows += f.rows();
  // The openings are holes of the face's own triangles (the template's); the labels spread over
  // the chosen parts.
  const Eigen::MatrixXi face = io::triangulate_polygons(m.template_faces);
  s.sides =
      transfer::opening_sides(s.vertices, s.faces, face, m.landmark_vertices, options.openings);
  s.eye_distance = (s.vertices.row(m.landmark_vertices[ibug::kRightEyeOuter]) -
                    s.vertices.row(m.landmark_vertices[ibug::kLeftEyeOuter]))
                       .norm();
  s.keys = head_keys(m, head, names);
  return s;
}

TargetKeys transfer_head_keys(const KeySurface& surface, const io::Mesh& target,
                              const KeyTransferOptions& options, const std::string& what) {
  transfer::BindOptions bind = options.bind;
  bind.full_distance = options.full_distance * surface.eye_distance;
  bind.zero_distance = options.zero_distance * surface.eye_distance;
  TargetKeys out;
  out.bind = transfer::bind_to_surface(surface.vertices, surface.faces, surface.sides,
                                       target.vertices, target.faces, bind);
  const transfer::BindReport& r = out.bind.report;
  if (r.bound_fraction < options.min_bound_fraction) {
    char line[400];
    std::snprintf(line, sizeof(line),
                  "%s: the target does not lie over the fitted face (%.1f %% of its vertices "
                  "within %.3g of the head, at least %.0f %% needed): place it over the scan, "
                  "in the scan's frame and units",
                  what.c_str(), 100 * r.bound_fraction, r.zero_distance,
                  100 * options.min_bound_fraction);
    throw Error(line);
  }
  out.keys.names = surface.keys.names;
  out.keys.deltas = transfer::transfer_deltas(surface.vertices, surface.faces, out.bind.binding,
                                              surface.keys.deltas);
  return out;
}

io::PartMesh target_part_mesh(const io::Mesh& target, const NamedKeys& keys,
                              const std::string& name) {
  io::PartMesh mesh;
  mesh.vertices = target.vertices;
  const bool uvs =
      target.texcoords.rows() > 0 && target.face_texcoords.rows() == target.faces.rows();
  if (!uvs && target.polygons.rows() > 0) {
    mesh.faces = target.polygons;
  } else {
    mesh.faces = Eigen::MatrixX4i::Constant(target.faces.rows(), 4, -1);
    mesh.faces.leftCols<3>() = target.faces;
  }
  mesh.face_uvs = Eigen::MatrixX4i::Constant(mesh.faces.rows(), 4, -1);
  if (uvs) {
    mesh.uvs = target.texcoords;
    mesh.face_uvs.leftCols<3>() = target.face_texcoords;
  }
  mesh.part_names = {name};
  mesh.part_face_begin.resize(2);
  mesh.part_face_begin << 0, static_cast<int>(mesh.faces.rows());
  mesh.target_names = keys.names;
  mesh.target_deltas = keys.deltas;
  mesh.keep_still_targets = true;
  mesh.root_name = name;
  return mesh;
}

nlohmann::json bind_report_json(const transfer::BindReport& r) {
  return {{"target_vertices", r.target_vertices},
          {"bound", r.bound},
          {"full", r.full},
          {"bound_fraction", r.bound_fraction},
          {"max_distance", r.max_distance},
          {"mean_distance", r.mean_distance},
          {"normal_fallbacks", r.normal_fallbacks},
          {"side_changes", r.side_changes},
          {"reversed_normals", r.reversed_normals},
          {"full_distance", r.full_distance},
          {"zero_distance", r.zero_distance},
          {"bind_ms", r.ms}};
}

}  // namespace tsplinemm::batch
