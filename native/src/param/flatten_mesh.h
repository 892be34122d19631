#pragma once
// Internal (not installed): input checks and per-triangle geometry shared by the mesh
// parameterisations in this folder (lscm.cpp, arap.cpp), so every flattening accepts and rejects
// exactly the same meshes with the same messages.
#include <Eigen/Core>
#include <string>
#include <vector>

namespace tsplinemm::param::detail {

// A triangle counts as degenerate when twice its area is below this fraction of its longest edge
// squared: scale free, and far below any triangle a scanner or modeller produces on purpose.
constexpr double kDegenerateRelativeArea = 1e-12;

// A triangle laid into its own plane: p1 = (0, 0), p2 = (x2, 0), p3 = (x3, y3), y3 > 0, so the
// vertex order is counter-clockwise seen from the side the right-hand normal points to.
struct LocalTriangle {
  double x2 = 0, x3 = 0, y3 = 0;
  double double_area = 0;
  bool degenerate = true;
};

LocalTriangle flatten_triangle(const Eigen::Vector3d& p1, const Eigen::Vector3d& p2,
                               const Eigen::Vector3d& p3);

std::string format_uv(const Eigen::Vector2d& uv);

// Shapes, finiteness and index range; `caller` prefixes every message ("lscm").
void validate_mesh(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
                   const std::string& caller);

// Pins in range and different (after validate_mesh), at least 3 vertices.
void validate_pins(Eigen::Index vertex_count, int pin_a, int pin_b, const std::string& caller);

// Pin positions finite and different.
void validate_pin_positions(const Eigen::Vector2d& uv_a, const Eigen::Vector2d& uv_b,
                            const std::string& caller);

// Triangles as given; quads (q0 q1 q2 q3) split along the shorter diagonal (q0-q2 on a tie),
// face f giving rows 2f and 2f + 1.
Eigen::MatrixXi split_into_triangles(const Eigen::MatrixX3d& vertices,
                                     const Eigen::MatrixXi& faces);

// Rejects meshes whose flattening would be singular or meaningless: unused vertices, several
// components, vertices or pieces held only by zero-area triangles, non-manifold edges,
// inconsistent orientation, and closed surfaces. `method` names the method in the advice
// ("LSCM").
void check_connectivity(Eigen::Index vertex_count, const Eigen::MatrixXi& faces,
                        const Eigen::MatrixXi& triangles, const std::vector<LocalTriangle>& local,
                        const std::string& caller, const std::string& method);

// The triangles of a validated mesh with their local frames.
struct FlatteningInput {
  Eigen::MatrixXi triangles;
  std::vector<LocalTriangle> local;
  Eigen::Index area_triangles = 0;  // non-degenerate ones
};

// split_into_triangles + flatten_triangle + the zero-area and connectivity checks, after
// validate_mesh (and the pin checks) have passed.
FlatteningInput prepare_flattening(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
                                   const std::string& caller, const std::string& method);

}  // namespace tsplinemm::param::detail
