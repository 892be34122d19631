#pragma once
// What every fitting round needs from the model, computed once per model (paper Sec. 3.3):
// the basis at the sampling points u_j, the Laplacian operators of the smoothness term E_s
// (Eq. 5) and the contour operator of E_c (Eq. 8).
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <functional>
#include <future>
#include <memory>
#include <string>

#include "tsplinemm/fit/masked_modes.h"
#include "tsplinemm/fit/packed_lower.h"
#include "tsplinemm/model/morphable_model.h"
#include "tsplinemm/registration/laplacian_edit.h"
#include "tsplinemm/spline/basis.h"

namespace tsplinemm::fit {

struct DetailOperators;  // refine_details.h
struct SeparatorSlot;    // separate_identity.h

/// Options of the smoothness and contour operators.
struct FitProblemOptions {
  /// Samples per side of the uniform grid over the domain where ΔS is evaluated (Eq. 5).
  int smoothness_grid = 48;
  /// ζ, the weight of Δ²S relative to ΔS in E_s (Eq. 5).
  double zeta = 0.05;
  /// Samples per landmark segment along the eye and mouth contours (E_c, Fig. 3).
  int contour_samples_per_segment = 6;
  /// Keep Algorithm 1's data rows B (mask ⊙ Y) of every sample (data_modes.values, ~60 MB for
  /// the default model) for the problem's fits; without, each fit computes the few it needs (the
  /// samples the scan misses, those whose weight changes), bit for bit the same: a one-shot fit
  /// touches that much less fresh memory, and repeated fits take a little longer.
  bool keep_data_rows = true;
  /// Read the identity separation's factor stored with the model (15 MB unpacked for the
  /// default model). A one-shot fit whose outputs do not need the neutral face (FitOptions'
  /// separation disabled) leaves it; a separation on a problem without it factorises its own.
  bool stored_separator = true;
};

/// Precomputed operators. Sampling points u_j are the template vertices' parameter points, so
/// the fitted surface comes out at the template vertices in the model's vertex order.
struct FitProblem {
  const model::Model* model = nullptr;
  spline::SparseMatrixR basis;       ///< B: samples x control points
  Eigen::MatrixXi sample_faces;      ///< triangles over the samples (the template's faces)
  Eigen::VectorXi landmark_samples;  ///< sample index of each iBUG-68 landmark (-1: none)
  /// 1 for a sample on the face itself (ICT-FaceKit's narrow face area), 0 for one around it
  /// (ears, neck, scalp); 1 everywhere when the template's vertex ids are not ICT's.
  Eigen::VectorXd sample_in_face;
  /// Q_s = RᵀR: the quadratic form of E_s on control points (ΔS on a uniform grid and at every
  /// cell centre, ζ Δ²S by a 5-point stencil of ΔS sized to each cell), area-weighted.
  Eigen::SparseMatrix<double> smoothness;
  /// R with Q_s = RᵀR: the rows of E_s (grid ΔS, cell-centre ΔS, ζ-weighted Δ²S).
  spline::SparseMatrixR smoothness_rows;
  /// Q_c = (D₂ B_C)ᵀ(D₂ B_C): second differences along the eye and mouth contour lines.
  Eigen::SparseMatrix<double> contour;
  /// Q_g = GᵀG, G the differences S(u_a) - S(u_b) of facing landmarks of those contours (upper
  /// and lower inner lip, upper and lower eyelids): how far the mouth and eyes are open.
  Eigen::SparseMatrix<double> contour_gaps;
  /// How much the model's expressions move each control point, in [0, 1] (RMS over the
  /// expression modes relative to its 90th percentile; 0 everywhere for a model without
  /// expressions). Algorithm 2 lets expression detail ξ_ex grow only where this is high.
  Eigen::VectorXd expression_activity;
  /// Each sample's mirror sample across the mean face's sagittal plane (the plane x = its
  /// centroid's x; mirror_targets.h; -1: none).
  Eigen::VectorXi sample_mirror;
  /// Control points of each shape unit.
  std::vector<std::vector<int>> unit_rows;

  // Algorithm 1's per-unit subspace through the operators, computed once per model
  // (masked_modes.h): all modes, identity then expression.
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> modes;  ///< 3n x modes
  std::vector<std::vector<int>> unit_groups;  ///< the non-empty units' control points
  std::vector<int> group_unit;                ///< the shape unit of each group
  MaskedModeRows data_modes;  ///< B (mask_g ⊙ Y) (FitProblemOptions::keep_data_rows)
  /// Σ_c (R mask ⊙ Y_c)ᵀ(R mask ⊙ Y_c), its lower triangle packed (packed_lower.h; read in
  /// place from a mapped model file's stored operators).
  PackedLower smoothness_gram;
  /// Σ_c (B mask ⊙ Y_c)ᵀ(B mask ⊙ Y_c) over every sample (w = 1), packed likewise: a scan that
  /// covers most of the face gets its data Gram matrix as this minus the few missing samples'
  /// part.
  PackedLower data_gram;
  /// Laplacian editor of the samples' triangulation (default options), shared by the fits of
  /// this model: fits with the same landmark set reuse its factorisation.
  std::shared_ptr<registration::LaplacianEditor> laplacian_editor;
  /// The editor's factorisations stored with the model for the landmark sets fits are most often
  /// given (store_operators: the five with the inner or the outer eye corners), read in place:
  /// per set its sorted landmark samples and the editor's prepared_factor(), kept alive by
  /// `keep` (the mapped model file, or a copy).
  struct StoredLaplacianFactor {
    Eigen::VectorXi handles;
    const double* data = nullptr;
    Eigen::Index size = 0;
    std::shared_ptr<const void> keep;
  };
  std::vector<StoredLaplacianFactor> stored_laplacian_factors;
  /// The identity separation's factorised normal matrix as stored with the model
  /// (separate_identity.h: separator_stamp; empty: none stored, the separator factorises); the
  /// separator shares the factor, not a copy.
  std::shared_ptr<const Eigen::MatrixXd> separator_factor;
  Eigen::MatrixXd separator_held_inverse;
  Eigen::VectorXd separator_stamp;  ///< the options it was made for, then its mean diagonal
  /// Algorithm 2's sparsity pattern and term positions (refine_details.h), made on a thread of
  /// their own that wait_complete does not wait for: only Algorithm 2 reads them.
  std::shared_future<std::shared_ptr<const DetailOperators>> detail_operators_ready;
  /// The identity separator of this model's fits (separate_identity.h), made at first use.
  std::shared_ptr<SeparatorSlot> separator_slot;
  /// Valid while start_fit_problem's thread makes the members from `smoothness` on (all but the
  /// basis, sample_faces, landmark_samples, sample_mirror and laplacian_editor). Last, so a
  /// problem destroyed early waits for that thread first.
  std::shared_future<void> completion;

  /// Returns once every member is made (at once for make_fit_problem's); rethrows the set-up's
  /// error.
  void wait_complete() const {
    if (completion.valid()) completion.get();
  }
  /// Algorithm 2's operators once they are made (after wait_complete; null when none are made);
  /// rethrows their set-up's error.
  std::shared_ptr<const DetailOperators> detail_operators() const {
    return detail_operators_ready.valid() ? detail_operators_ready.get() : nullptr;
  }
};

/// Builds the operators for a model. Those the model holds under this build's key for the model
/// and `options` (store_operators: Algorithm 1's Gram matrices) are read, not computed.
FitProblem make_fit_problem(const model::Model& model, const FitProblemOptions& options = {});

/// make_fit_problem in two parts, for a one-shot fit: the members the scan's preparation,
/// alignment and first correspondences read (the basis, sample_faces, landmark_samples,
/// sample_mirror, laplacian_editor) are made here, the rest on a thread of its own meanwhile:
/// fit_scan waits for them (FitProblem::wait_complete) before Algorithm 1, and for Algorithm 2's
/// (FitProblem::detail_operators) before Algorithm 2. The same operators, bit
/// for bit, as make_fit_problem's. `done` (if any) runs on that thread after it, e.g. to free the
/// model's stored operators (which nothing else may touch meanwhile). The problem stays where it is
/// (hence the pointer) and is not copied (a copy would not wait for the threads that read it);
/// `model` must outlive it.
std::unique_ptr<FitProblem> start_fit_problem(const model::Model& model,
                                              const FitProblemOptions& options = {},
                                              std::function<void()> done = {});

/// The key stored operators must carry for make_fit_problem to read them: the operators'
/// version (kept in step with their computation), `options`, and a fingerprint of the model's
/// arrays they are computed from.
std::string operators_key(const model::Model& model, const FitProblemOptions& options = {});

/// Stores the costliest of `problem`'s per-model operators in `model` (the lower triangles of
/// smoothness_gram and data_gram, and of the identity separation's factor and held inverse for
/// the default options: ~24 MB for the default model), under operators_key, so a one-shot fit of
/// the saved model file skips computing them. `problem` must be the model's.
void store_operators(model::Model& model, const FitProblem& problem,
                     const FitProblemOptions& options = {});

}  // namespace tsplinemm::fit
