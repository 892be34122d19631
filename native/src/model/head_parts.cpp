#include "tsplinemm/model/head_parts.h"

#include "tsplinemm/core/error.h"

namespace tsplinemm::model {

Eigen::MatrixX2d vertex_uvs(const HeadParts& parts) {
  Eigen::MatrixX2d out = Eigen::MatrixX2d::Zero(parts.vertices(), 2);
  Eigen::VectorXi seen = Eigen::VectorXi::Zero(parts.vertices());
  for (Eigen::Index f = 0; f < parts.faces.rows(); ++f)
    for (int c = 0; c < 4; ++c) {
      const int v = parts.faces(f, c), t = parts.face_uvs(f, c);
      if (v < 0 || t < 0 || seen[v]) continue;
      out.row(v) = parts.uvs.row(t);
      seen[v] = 1;
    }
  return out;
}

void validate_head_parts(const HeadParts& p, int template_vertices, int identity_modes,
                         int expressions, const std::string& what) {
  auto require = [&](bool ok, const char* msg) {
    if (!ok) throw Error(what + ": the head block is inconsistent: " + msg);
  };
  const int k = p.parts();
  require(k >= 1 && p.vertex_begin.size() == k + 1 && p.face_begin.size() == k + 1, "part ranges");
  require(p.vertex_begin[0] == 0 && p.face_begin[0] == 0 && p.vertex_begin[k] == p.vertices() &&
              p.face_begin[k] == p.faces.rows(),
          "part ranges");
  for (int i = 0; i < k; ++i)
    require(p.vertex_begin[i] <= p.vertex_begin[i + 1] && p.face_begin[i] <= p.face_begin[i + 1],
            "part ranges");
  require(p.face_vertices() == template_vertices, "its face is not the model's template");
  const int v = p.vertices();
  require(p.faces.rows() == p.face_uvs.rows(), "face UVs");
  require(p.faces.rows() == 0 || ((p.faces.leftCols<3>().array() >= 0).all() &&
                                  (p.faces.col(3).array() >= -1).all() && p.faces.maxCoeff() < v),
          "face indices");
  require(p.face_uvs.rows() == 0 ||
              ((p.face_uvs.array() >= -1).all() && p.face_uvs.maxCoeff() < p.uvs.rows()),
          "UV indices");
  require((p.rigid_ranges.array() >= p.face_vertices()).all() &&
              (p.rigid_ranges.array() <= v).all() &&
              (p.rigid_ranges.col(0).array() < p.rigid_ranges.col(1).array()).all(),
          "rigid ranges");
  const int rows = 3 * p.part_vertices();
  require(p.identity_modes.rows() == rows && p.identity_modes.cols() <= identity_modes,
          "identity modes");
  require(p.expression_deltas.rows() == rows && p.expression_deltas.cols() == expressions,
          "expressions");
  require(p.neutral.allFinite() && p.uvs.allFinite() && p.identity_modes.allFinite() &&
              p.expression_deltas.allFinite(),
          "non-finite values");
}

}  // namespace tsplinemm::model
