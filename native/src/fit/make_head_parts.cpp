#include "tsplinemm/fit/make_head_parts.h"

#include <algorithm>

#include "tsplinemm/core/error.h"

namespace tsplinemm::fit {
namespace {

// ICT-FaceKit README, "Face Model Topology": the 17 parts' first vertex and first polygon.
struct IctPart {
  const char* name;
  int first_vertex, first_face;
};
constexpr IctPart kIctParts[] = {
    {"face", 0, 0},
    {"head_and_neck", 9409, 9230},
    {"mouth_socket", 11248, 11144},
    {"eye_socket_left", 13294, 13226},
    {"eye_socket_right", 13678, 13630},
    {"gums_and_tongue", 14062, 14034},
    {"teeth", 17039, 17006},
    {"eyeball_left", 21451, 21496},
    {"eyeball_right", 23021, 23094},
    {"lacrimal_fluid_left", 24591, 24692},
    {"lacrimal_fluid_right", 24795, 24855},
    {"eye_blend_left", 24999, 25018},
    {"eye_blend_right", 25023, 25033},
    {"eye_occlusion_left", 25047, 25048},
    {"eye_occlusion_right", 25199, 25176},
    {"eyelashes_left", 25351, 25304},
    {"eyelashes_right", 26035, 25844},
};
constexpr int kIctVertices = 26719, kIctFaces = 26384;
// Moved rigidly: the eyeballs, the upper teeth (README teeth #0-#15), the lower teeth (#16-#31).
constexpr int kRigidRanges[][2] = {{21451, 23021}, {23021, 24591}, {17039, 19247}, {19247, 21451}};

Eigen::VectorXd flat(const Eigen::MatrixX3d& points) {
  const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> rows = points;
  return Eigen::Map<const Eigen::VectorXd>(rows.data(), rows.size());
}

int index_of(const std::vector<std::string>& names, const std::string& name) {
  const auto it = std::find(names.begin(), names.end(), name);
  return it == names.end() ? -1 : static_cast<int>(it - names.begin());
}

}  // namespace

model::HeadParts make_head_parts(const model::FaceKit& facekit, const model::Model& model,
                                 const HeadOptions& options) {
  if (facekit.neutral.rows() != kIctVertices || facekit.faces.rows() != kIctFaces)
    throw Error("the head parts need ICT-FaceKit's topology (26719 vertices, 26384 faces); '" +
                facekit.folder + "' has " + std::to_string(facekit.neutral.rows()) + " vertices");
  const int vf = kIctParts[1].first_vertex;
  if (model.template_vertices() != vf ||
      (model.template_vertex_ids.array() != Eigen::VectorXi::LinSpaced(vf, 0, vf - 1).array())
          .any())
    throw Error("the head parts need a model of the full face region (ICT vertices 0..9408)");
  model::HeadParts p;
  const int part_count = static_cast<int>(std::size(kIctParts));
  p.vertex_begin.resize(part_count + 1);
  p.face_begin.resize(part_count + 1);
  for (int i = 0; i < part_count; ++i) {
    p.names.push_back(kIctParts[i].name);
    p.vertex_begin[i] = kIctParts[i].first_vertex;
    p.face_begin[i] = kIctParts[i].first_face;
  }
  p.vertex_begin[part_count] = kIctVertices;
  p.face_begin[part_count] = kIctFaces;
  p.neutral = facekit.neutral;
  p.faces = facekit.faces;
  p.uvs = facekit.uvs;
  p.face_uvs = facekit.face_uvs;
  p.rigid_ranges.resize(static_cast<Eigen::Index>(std::size(kRigidRanges)), 2);
  for (Eigen::Index r = 0; r < p.rigid_ranges.rows(); ++r)
    p.rigid_ranges.row(r) << kRigidRanges[r][0], kRigidRanges[r][1];

  const int np = kIctVertices - vf;
  const int k = std::min({options.identity_modes, model.identity_modes(),
                          static_cast<int>(facekit.identity_modes.size())});
  p.identity_modes.resize(3 * np, k);
  for (int i = 0; i < k; ++i) {
    if (facekit.identity_names[i] != model.identity_names[i])
      throw Error("the FaceKit's identity mode " + std::to_string(i) + " is '" +
                  facekit.identity_names[i] + "', the model's '" + model.identity_names[i] + "'");
    p.identity_modes.col(i) = flat(facekit.identity_modes[i].bottomRows(np)).cast<float>();
  }
  p.expression_deltas.setZero(3 * np, model.expression_modes());
  const HeadRig rig = make_head_rig(model, p, options);
  const Eigen::MatrixX3d rest = facekit.neutral.bottomRows(np);
  for (int e = 0; e < model.expression_modes(); ++e) {
    const int source = index_of(facekit.expression_names, model.expression_names[e]);
    if (source < 0)
      throw Error("the FaceKit has no expression '" + model.expression_names[e] + "' of the model");
    const Eigen::MatrixX3d& ict = facekit.expression_modes[source];
    p.expression_deltas.col(e) =
        flat(follow_face(rig, ict.bottomRows(np), ict.topRows(vf), rig.face_expression[e], rest))
            .cast<float>();
  }
  return p;
}

}  // namespace tsplinemm::fit
