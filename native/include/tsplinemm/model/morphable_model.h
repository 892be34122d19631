#pragma once
// The T-spline morphable model (paper Sec. 3.2, Eqs. 2-3): a fixed T-mesh, mean control points
// P̄, identity and expression control-point bases P_id(i), P_ex(i), and the shape unit of every
// control point (Sec. 3.1.2). Built by reverse computation from a vertex 3DMM (ICT-FaceKit).
#include <Eigen/Core>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "tsplinemm/model/head_parts.h"
#include "tsplinemm/spline/tmesh.h"

namespace tsplinemm::model {

/// The nine FACS-based shape units of the paper's Table 1 / Fig. 2.
enum ShapeUnit : int { kA = 0, kB1, kB2, kC, kD1, kD2, kE, kF, kG, kShapeUnitCount };

/// Names "A", "B1", "B2", "C", "D1", "D2", "E", "F", "G" (B1/D1 on the subject's right).
const std::vector<std::string>& shape_unit_names();

/// Arrays a fit's set-up would compute from the model (fit::store_operators), with the key of
/// what they were computed from: a set-up that finds its own key reads them instead.
struct StoredOperators {
  std::string key;  ///< the operators' version, the options and a fingerprint of the model
  std::map<std::string, Eigen::MatrixXd> arrays;  ///< by name
  /// Arrays read in place (LoadOptions::map_operators): views into the model file, which `file`
  /// keeps mapped. A name is in `arrays` or here.
  std::map<std::string, Eigen::Map<const Eigen::MatrixXd>> views;
  std::shared_ptr<const void> file;

  /// The array of that name, owned or viewed; nullopt when there is none.
  std::optional<Eigen::Map<const Eigen::MatrixXd>> find(const std::string& name) const {
    if (const auto it = arrays.find(name); it != arrays.end())
      return Eigen::Map<const Eigen::MatrixXd>(it->second.data(), it->second.rows(),
                                               it->second.cols());
    if (const auto it = views.find(name); it != views.end()) return it->second;
    return std::nullopt;
  }
};

/// Control-point bases are stored flattened: column i of a basis is the (3n) vector
/// [x_0, y_0, z_0, x_1, ...] of control-point displacements for mode i.
struct Model {
  spline::TMesh tmesh;
  /// Mean control points P̄ (n x 3), in the source model's units (ICT: cm).
  Eigen::MatrixX3d mean;
  std::vector<std::string> identity_names;
  /// 3n x N_id identity bases P_id(i).
  Eigen::MatrixXd identity_basis;
  std::vector<std::string> expression_names;
  /// 3n x N_ex expression bases P_ex(i).
  Eigen::MatrixXd expression_basis;
  /// Shape unit (0..8, see ShapeUnit) of each control point.
  Eigen::VectorXi shape_unit;
  /// Template mesh: faces over the template vertices (F x 4, -1 in column 3 for triangles), in
  /// the source model's vertex order, and each template vertex's parameter point (V x 2).
  Eigen::MatrixX4i template_faces;
  Eigen::MatrixX2d template_params;
  /// Source vertex index of each template vertex (ICT order: the identity for 0..V-1).
  Eigen::VectorXi template_vertex_ids;
  /// iBUG-68 landmarks: template vertex index (-1 if outside the region) and parameter point.
  Eigen::VectorXi landmark_vertices;
  Eigen::MatrixX2d landmark_params;
  /// Template vertices inside the nose (the nasal passage: outside the FaceKit's fitting set,
  /// nearer to a nostril landmark, iBUG 31-35, than to any eye or mouth landmark): surfaces no
  /// scan sees, ascending. Empty in models built without a fitting set and in older files.
  Eigen::VectorXi interior_vertices;
  /// Template vertices along the closed lips' seam (in the FaceKit's fitting set, nearest to an
  /// inner-lip landmark, iBUG 60-67), ascending; empty as interior_vertices is.
  Eigen::VectorXi lip_seam_vertices;
  /// Free-form metadata: source attribution and licence, build options, build statistics.
  std::string metadata_json;
  /// The other ICT-FaceKit parts of the whole head (none in models built without them, e.g.
  /// narrow-region models and files written before the block existed).
  std::optional<HeadParts> head;
  /// Operators the fit computes from the model, stored with it (fit/fit_problem.h stores and
  /// checks them; none in files saved without them).
  std::optional<StoredOperators> operators;

  int control_points() const { return tmesh.control_points(); }
  int template_vertices() const { return static_cast<int>(template_params.rows()); }
  int identity_modes() const { return static_cast<int>(identity_basis.cols()); }
  int expression_modes() const { return static_cast<int>(expression_basis.cols()); }

  /// Control points P = P̄ + Σ α_i P_id(i) + Σ β_i P_ex(i) (Eq. 2); shorter coefficient vectors
  /// leave the remaining modes at zero.
  Eigen::MatrixX3d control_points_for(const Eigen::VectorXd& identity,
                                      const Eigen::VectorXd& expression) const;
  /// Per-SU coefficients (Eq. 3): identity is N_id x 9, expression N_ex x 9 (column j = SU j).
  Eigen::MatrixX3d control_points_for_units(const Eigen::MatrixXd& identity,
                                            const Eigen::MatrixXd& expression) const;
};

/// (n x 3) view of column `mode` of a flattened basis.
Eigen::MatrixX3d basis_mode(const Eigen::MatrixXd& basis, int mode);

}  // namespace tsplinemm::model
