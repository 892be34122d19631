#include "tsplinemm/transfer/transfer_keys.h"

#include <Eigen/Geometry>
#include <string>

#include "tsplinemm/core/error.h"
#include "tsplinemm/geometry/normals.h"

namespace tsplinemm::transfer {
namespace {

// Unit interpolated vertex normal at a bound point (zero where the normals cancel).
Eigen::Vector3d normal_at(const Eigen::MatrixX3d& normals, const Eigen::Vector3i& corners,
                          const Eigen::Vector3d& barycentric) {
  Eigen::Vector3d n = Eigen::Vector3d::Zero();
  for (int c = 0; c < 3; ++c) n += barycentric[c] * normals.row(corners[c]).transpose();
  const double length = n.norm();
  return length > 0 ? Eigen::Vector3d(n / length) : Eigen::Vector3d::Zero();
}

}  // namespace

Eigen::Vector3d rotate_between(const Eigen::Vector3d& n, const Eigen::Vector3d& m,
                               const Eigen::Vector3d& r) {
  const double c = n.dot(m);
  if (n.squaredNorm() == 0 || m.squaredNorm() == 0 || c <= -1 + 1e-12) return r;
  const Eigen::Vector3d v = n.cross(m);
  // R r = c r + v x r + v (v . r) / (1 + c)
  return c * r + v.cross(r) + v * (v.dot(r) / (1 + c));
}

std::vector<Eigen::MatrixX3d> transfer_deltas(const Eigen::MatrixX3d& surface_vertices,
                                              const Eigen::MatrixXi& surface_faces,
                                              const SurfaceBinding& binding,
                                              const std::vector<Eigen::MatrixX3d>& key_deltas) {
  const Eigen::Index n = binding.triangle.size();
  if (binding.barycentric.rows() != n || binding.offset.rows() != n || binding.weight.size() != n)
    throw Error("key transfer: the binding's arrays differ in length");
  if (n > 0 &&
      (binding.triangle.minCoeff() < 0 || binding.triangle.maxCoeff() >= surface_faces.rows()))
    throw Error("key transfer: the binding names a triangle the surface does not have");
  for (size_t k = 0; k < key_deltas.size(); ++k)
    if (key_deltas[k].rows() != surface_vertices.rows() || !key_deltas[k].allFinite())
      throw Error("key transfer: key " + std::to_string(k) + " needs finite deltas (" +
                  std::to_string(surface_vertices.rows()) + " x 3) for the surface's vertices");
  const Eigen::MatrixX3d rest = geometry::vertex_normals(surface_vertices, surface_faces);
  std::vector<Eigen::MatrixX3d> out(key_deltas.size());
#pragma omp parallel for schedule(dynamic, 1)
  for (int k = 0; k < static_cast<int>(key_deltas.size()); ++k) {
    const Eigen::MatrixX3d& delta = key_deltas[k];
    Eigen::MatrixX3d& target = out[k];
    target = Eigen::MatrixX3d::Zero(n, 3);
    if (delta.cwiseAbs().maxCoeff() == 0) continue;
    const Eigen::MatrixX3d keyed =
        geometry::vertex_normals(surface_vertices + delta, surface_faces);
    for (Eigen::Index i = 0; i < n; ++i) {
      const double w = binding.weight[i];
      if (w == 0) continue;
      const Eigen::Vector3i corners = surface_faces.row(binding.triangle[i]).transpose();
      const Eigen::Vector3d b = binding.barycentric.row(i).transpose();
      Eigen::Vector3d d = Eigen::Vector3d::Zero();
      for (int c = 0; c < 3; ++c) d += b[c] * delta.row(corners[c]).transpose();
      const Eigen::Vector3d r = binding.offset.row(i).transpose();
      if (r.squaredNorm() > 0)
        d += rotate_between(normal_at(rest, corners, b), normal_at(keyed, corners, b), r) - r;
      target.row(i) = w * d.transpose();
    }
  }
  return out;
}

}  // namespace tsplinemm::transfer
