#pragma once
// Keys of a surface written on a bound mesh. A target vertex p = x(u) + r bound at surface
// point u (bind_surface.h) moves, in key k, to x(u) + Δ_k(u) + R_k(u) r: the key's displacement
// interpolated at u (barycentric), and the offset carried along by the minimal rotation R_k(u)
// that turns the surface's normal n(u) into the keyed surface's n_k(u) (both interpolated
// vertex normals). Its delta, w (Δ_k(u) + R_k(u) r - r), fades with the binding's weight w; the
// target's own vertices, order and UVs are untouched.
#include <Eigen/Core>
#include <vector>

#include "tsplinemm/transfer/bind_surface.h"

namespace tsplinemm::transfer {

/// Per key, the target's V_t x 3 deltas.
/// @param surface_vertices S x 3, the surface the binding was made on
/// @param surface_faces    F x 3 triangles
/// @param binding          bind_to_surface's
/// @param key_deltas       per key, S x 3 surface deltas (an all-zero key gives zeros)
/// @throws tsplinemm::Error for bad sizes or non-finite deltas.
std::vector<Eigen::MatrixX3d> transfer_deltas(const Eigen::MatrixX3d& surface_vertices,
                                              const Eigen::MatrixXi& surface_faces,
                                              const SurfaceBinding& binding,
                                              const std::vector<Eigen::MatrixX3d>& key_deltas);

/// The minimal rotation taking unit vector n to unit vector m, applied to r (Rodrigues);
/// r itself when n = -m (no unique rotation) or either is zero.
Eigen::Vector3d rotate_between(const Eigen::Vector3d& n, const Eigen::Vector3d& m,
                               const Eigen::Vector3d& r);

}  // namespace tsplinemm::transfer
