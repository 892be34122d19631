#include "tsplinemm/fit/make_head_parts.h"

#include <Eigen/Geometry>
#include <Eigen/QR>
#include <algorithm>
#include <string>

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

// The centre of the sphere that best fits the points (linear least squares on |x|² = 2 c·x + k).
Eigen::RowVector3d sphere_centre(const Eigen::MatrixX3d& points) {
  Eigen::MatrixX4d a(points.rows(), 4);
  a << 2 * points, Eigen::VectorXd::Ones(points.rows());
  const Eigen::VectorXd b = points.rowwise().squaredNorm();
  return a.colPivHouseholderQr().solve(b).head<3>().transpose();
}

// The eyeball turn of an ICT eyeLook expression: the eyeball's vertex range and the rotation
// (ICT's frame: the eyes look along +z, +x is the face's left, +y up), or an empty range.
struct EyeTurn {
  int begin = 0, end = 0;
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
};

EyeTurn eye_turn(const std::string& expression, const HeadOptions& options) {
  const bool left = expression.size() > 2 && expression.compare(expression.size() - 2, 2, "_L") == 0;
  const bool right = expression.size() > 2 && expression.compare(expression.size() - 2, 2, "_R") == 0;
  if (expression.rfind("eyeLook", 0) != 0 || !(left || right)) return {};
  const std::string look = expression.substr(0, expression.size() - 2);
  constexpr double kDegree = 3.14159265358979323846 / 180.0;
  // Out turns the eye away from the nose: toward +x for the left eye (about +y, positive).
  double yaw = 0, pitch = 0;
  if (look == "eyeLookOut") yaw = (left ? 1 : -1) * options.eye_look_sideways_degrees;
  else if (look == "eyeLookIn") yaw = (left ? -1 : 1) * options.eye_look_sideways_degrees;
  else if (look == "eyeLookUp") pitch = -options.eye_look_up_degrees;  // about +x, +z to -y is down
  else if (look == "eyeLookDown") pitch = options.eye_look_down_degrees;
  else return {};
  EyeTurn turn;
  const IctPart& ball = kIctParts[left ? 7 : 8];
  turn.begin = ball.first_vertex;
  turn.end = kIctParts[left ? 8 : 9].first_vertex;
  turn.rotation = (Eigen::AngleAxisd(yaw * kDegree, Eigen::Vector3d::UnitY()) *
                   Eigen::AngleAxisd(pitch * kDegree, Eigen::Vector3d::UnitX()))
                      .toRotationMatrix();
  return turn;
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
    Eigen::MatrixX3d delta =
        follow_face(rig, ict.bottomRows(np), ict.topRows(vf), rig.face_expression[e], rest);
    // eyeLook* turn the eyeball about its centre (ICT's shapes leave it still).
    const EyeTurn turn = eye_turn(model.expression_names[e], options);
    if (turn.end > turn.begin) {  // turned where the key puts it: the motions compose rigidly
      const Eigen::Index first = turn.begin - vf, count = turn.end - turn.begin;
      const Eigen::MatrixX3d moved = rest.middleRows(first, count) + delta.middleRows(first, count);
      const Eigen::RowVector3d centre = sphere_centre(moved);
      delta.middleRows(first, count) =
          ((moved.rowwise() - centre) * turn.rotation.transpose()).rowwise() + centre -
          rest.middleRows(first, count);
    }
    p.expression_deltas.col(e) = flat(delta).cast<float>();
  }
  return p;
}

}  // namespace tsplinemm::fit
