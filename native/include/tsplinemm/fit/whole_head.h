#pragma once
// The whole head around a fitted face: ICT-FaceKit's other parts following the face's identity
// and every expression. Identity: the ICT identity coefficients γ that best explain the neutral
// face (ridge least squares over the face vertices), applied to the parts, plus the seam
// residual (face minus that prediction) diffused into the parts (a screened harmonic extension
// over the head's mesh), so whatever shares or touches face vertices meets the face exactly.
// Rigid parts (eyeballs, upper and lower teeth) take the similarity that best fits their
// predicted vertices: moved and scaled, never sheared. Expressions: the model's part deltas
// (model/head_parts.h), with the same correction where the face's keys differ from the model's.
#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/SparseCholesky>
#include <memory>
#include <optional>
#include <vector>

#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/model/morphable_model.h"
#include "tsplinemm/registration/similarity.h"

namespace tsplinemm::fit {

/// How the parts follow the face.
struct HeadOptions {
  /// Ridge weight λ of min mean_v |face_v - prediction_v(γ)|² + λ |γ|² (cm² per unit of the
  /// ICT modes, whose weights are ~N(0, 1)): larger keeps γ nearer the mean head.
  double identity_prior = 1e-3;
  /// Screening μ of the seam diffusion (L + μ I): the correction fades over ~1/√μ mesh edges
  /// away from the seam, and parts not joined to the face still get a defined one.
  double screening = 1e-3;
  /// Identity modes of the parts make_head_parts stores (at most the model's).
  int identity_modes = 20;
  /// How far eyeLookIn / eyeLookOut at 1 turn the eyeball, in degrees (ICT's eyeLook shapes move
  /// only the lids; ARKit's gaze keys at 1 are "maximum movement", rigs use 25-35°).
  double eye_look_sideways_degrees = 30.0;
  /// How far eyeLookUp / eyeLookDown at 1 turn the eyeball, in degrees.
  double eye_look_up_degrees = 25.0;
  double eye_look_down_degrees = 30.0;
};

/// What the parts need per model, prepared once (like FitProblem): the face's modes at the
/// template vertices, the ridge system and the factorised seam diffusion.
struct HeadRig {
  model::HeadParts parts;
  HeadOptions options;
  /// Template-vertex surface of the mean, of each stored identity mode and of each expression
  /// mode (model frame: S = B P).
  Eigen::MatrixX3d face_mean;
  std::vector<Eigen::MatrixX3d> face_identity, face_expression;
  /// Factor of (AᵀA / V_face + λ I) for γ.
  Eigen::LLT<Eigen::MatrixXd> ridge;
  /// Per part vertex: the face vertex it coincides with in ICT's neutral, else -1.
  Eigen::VectorXi attached;
  /// Part vertices the diffusion solves for (neither face nor attached), their index in the
  /// system per part vertex (-1 for the others), and the coupling of the system to the known
  /// vertices (free x all).
  Eigen::VectorXi free_index;
  Eigen::SparseMatrix<double> coupling;
  std::shared_ptr<const Eigen::SimplicialLLT<Eigen::SparseMatrix<double>>> diffusion;
};

/// Prepares the rig of a model with a head block.
/// @throws tsplinemm::Error when the model has none ("rebuild it with build-model").
HeadRig make_head_rig(const model::Model& model, const HeadOptions& options = {});
/// The same for a fit problem's model, with the problem's basis at the template vertices (not
/// computed again).
HeadRig make_head_rig(const FitProblem& problem, const HeadOptions& options = {});
/// The same for a head block not (yet) in a model (make_head_parts builds one); `basis`: the
/// model's basis at its template vertices if at hand (FitProblem::basis), else computed.
HeadRig make_head_rig(const model::Model& model, model::HeadParts parts, const HeadOptions& options,
                      const spline::SparseMatrixR* basis = nullptr);

/// The whole head: ICT's vertices, faces and UVs (rig.parts) with the fitted face.
struct HeadMesh {
  /// V x 3 vertices in the face's frame; rows [0, V_face) are the given face.
  Eigen::MatrixX3d vertices;
  /// Per expression, V x 3 deltas from `vertices` (rows [0, V_face): the given face deltas).
  std::vector<Eigen::MatrixX3d> expression_deltas;
  /// The ICT identity coefficients γ found for the face (K).
  Eigen::VectorXd identity;
  /// Model frame -> the face's frame (given, or estimated from the face).
  registration::Similarity model_to_face;
  /// Per rigid range (HeadParts::rigid_ranges): the linear part of its identity similarity,
  /// which turns and scales the range's expression deltas.
  std::vector<Eigen::Matrix3d> rigid_linear;
};

/// The whole head for a neutral face.
/// @param rig               make_head_rig's
/// @param neutral_face      V_face x 3 neutral face at the template vertices (any frame)
/// @param model_to_face     the face's frame (e.g. FitResult::model_to_scan); unset: estimated
///                          from the face by a similarity fit of the mean face
/// @param expression_deltas per model expression, V_face x 3 face deltas in the face's frame;
///                          empty: the model's own keys (the expression modes in that frame)
/// @param with_expressions  false: leave HeadMesh::expression_deltas empty (the neutral head
///                          alone, e.g. while a live edit changes only the identity)
/// @throws tsplinemm::Error for wrong shapes or non-finite values.
HeadMesh whole_head(const HeadRig& rig, const Eigen::MatrixX3d& neutral_face,
                    const std::optional<registration::Similarity>& model_to_face = std::nullopt,
                    const std::vector<Eigen::MatrixX3d>& expression_deltas = {},
                    bool with_expressions = true);

/// One expression's delta of the whole head (V x 3, the face's frame), the model's own key on
/// the face: what whole_head stores in expression_deltas[expression] when given no face deltas.
Eigen::MatrixX3d expression_delta(const HeadRig& rig, const HeadMesh& head, int expression);

/// The head of a posed face (the fitted expression): `head`'s parts moved by the expression
/// deltas weighted by `weights` (one per expression), then made to meet `posed_face` (V_face x 3,
/// the face's frame) exactly at the seam; V x 3 vertices, rows [0, V_face) the posed face. A head
/// made without its deltas gets those of the weighted expressions from expression_delta.
Eigen::MatrixX3d pose_head(const HeadRig& rig, const HeadMesh& head,
                           const Eigen::MatrixX3d& posed_face, const Eigen::VectorXd& weights);
/// The same for a neutral head's vertices (V x 3) and per-expression deltas given apart (e.g.
/// those of an earlier HeadMesh of nearly the same identity).
Eigen::MatrixX3d pose_head(const HeadRig& rig, const Eigen::MatrixX3d& head_vertices,
                           const std::vector<Eigen::MatrixX3d>& expression_deltas,
                           const Eigen::MatrixX3d& posed_face, const Eigen::VectorXd& weights);

/// Part deltas (P x 3, model frame) that follow `face_delta` (V_face x 3) where `part_delta`
/// followed `face_reference`: attached vertices copy the face, the difference is diffused into
/// the free ones, and each rigid range takes the rigid motion (about `rigid_rest`, P x 3 part
/// positions) that best fits its result (a similarity when `rigid_scale`).
Eigen::MatrixX3d follow_face(const HeadRig& rig, const Eigen::MatrixX3d& part_delta,
                             const Eigen::MatrixX3d& face_reference,
                             const Eigen::MatrixX3d& face_delta, const Eigen::MatrixX3d& rigid_rest,
                             bool rigid_scale = false);

}  // namespace tsplinemm::fit
