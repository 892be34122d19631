#pragma once
// Laplacian surface editing (Sorkine, Cohen-Or, Lipman, Alexa, Roessl, Seidel, "Laplacian surface
// editing", SGP 2004): moves a triangle mesh so that landmark (handle) vertices reach target
// positions while the differential coordinates delta = L V keep the surface detail. Peng et al.
// 2017, Sec. 3.3.3, apply it to the model surface S with the scan's landmarks before nonrigid ICP
// so the deformed S carries the scan's expression.
//
// Solved as sparse least squares min |L V' - delta'|^2 + h^2 sum_k |v'_k - c_k|^2 (soft
// handles, in displacement form), normal equations factorised by supernodes
// (geometry/supernodal_cholesky.h; pattern analysed once per editor), the three coordinates
// solved together. Instead of Sorkine et al.'s linearised per-vertex similarity,
// rotations are handled by re-orienting delta with per-vertex rotations fitted to each deformed
// 1-ring (Kabsch) and solving again with the same factorisation (rotation_iterations), which stays
// exact for large rotations.
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <memory>
#include <vector>

namespace tsplinemm::registration {

/// Edge weights of the Laplacian L = I - D^-1 W (rows sum to zero, dimensionless).
enum class LaplacianWeighting {
  uniform,    ///< w_ij = 1 for every mesh edge
  cotangent,  ///< w_ij = (cot a_ij + cot b_ij) / 2 clamped at 0 (uniform in a row without any)
};

/// Options of laplacian_edit.
struct LaplacianEditOptions {
  /// Laplacian weights; cotangent by default.
  LaplacianWeighting weighting = LaplacianWeighting::cotangent;
  /// Weight h of each handle constraint relative to one Laplacian row (soft constraints; larger
  /// pulls handles closer to their targets at the cost of detail); 10 by default.
  double handle_weight = 10.0;
  /// Weight of a soft pull of the mesh boundary vertices (those not handles) to their rest
  /// positions, relative to one Laplacian row; 0 (default) leaves the boundary free. Anchoring
  /// keeps regions far from the handles in place (the region-of-interest boundary of Sorkine et
  /// al.), instead of the bi-Laplacian extrapolating the handles' motion.
  double boundary_weight = 0.0;
  /// Extra solves re-orienting delta by fitted per-vertex rotations (0: plain Laplacian editing
  /// with fixed delta); 2 by default.
  int rotation_iterations = 2;
};

/// What laplacian_edit did.
struct LaplacianEditReport {
  double handle_rms = 0;    ///< RMS |v'_k - c_k| over the handles
  double handle_max = 0;    ///< largest |v'_k - c_k|
  double factorize_ms = 0;  ///< numeric factorisation time (0 when the last one was reused)
  bool reused_factorisation = false;  ///< same handles and Laplacian as the editor's last edit
  double elapsed_ms = 0;              ///< wall time of the edit
  int solves = 0;                     ///< linear solves (1 + rotation_iterations)
};

/// Laplacian editor for one triangulation: analyses the sparsity pattern once, then each edit()
/// only refactorises numerically, and not at all when the handles and the Laplacian are those of
/// the last edit (a scan fit edits the model's mean surface, posed, with the scan's landmarks:
/// fits of many scans with the same landmark set share one factorisation). edit() may be called
/// from several threads (they take turns).
class LaplacianEditor {
 public:
  /// @param faces        F x 3 triangles, 0-based, F >= 1.
  /// @param vertex_count number of vertices V the faces index.
  /// @param options      see LaplacianEditOptions.
  /// @throws tsplinemm::Error for bad faces or options.
  LaplacianEditor(const Eigen::MatrixXi& faces, int vertex_count,
                  const LaplacianEditOptions& options = {});
  ~LaplacianEditor();
  LaplacianEditor(LaplacianEditor&& other) noexcept;
  LaplacianEditor& operator=(LaplacianEditor&& other) noexcept;

  /// Deforms `vertices` so the handles approach their targets (Sorkine et al. 2004, least
  /// squares with soft constraints).
  /// @param vertices V x 3 rest positions (give delta and the cotangent weights).
  /// @param handles  K >= 1 distinct vertex indices.
  /// @param targets  K x 3 target positions, row k for handles[k].
  /// @param report   receives residuals and timings when not null.
  /// @return V x 3 deformed positions.
  /// @throws tsplinemm::Error for mismatched sizes, bad or repeated handles, non-finite input.
  Eigen::MatrixX3d edit(const Eigen::MatrixX3d& vertices, const Eigen::VectorXi& handles,
                        const Eigen::MatrixX3d& targets, LaplacianEditReport* report = nullptr);

  /// Factorises the normal matrix of edits of this rest shape (up to a similarity) with these
  /// handles ahead of them, so an edit() that finds it reuses it (a fit calls this on another
  /// thread while it aligns the scan). Does nothing for vertices of the wrong size or not finite.
  /// @throws tsplinemm::Error for bad or repeated handles, or a failed factorisation.
  void prepare(const Eigen::MatrixX3d& vertices, const Eigen::VectorXi& handles);

  /// What prepare() (or the last edit) factorised, as one array to store with a model; empty
  /// before any.
  Eigen::VectorXd prepared_factor() const;
  /// Takes over an editor's prepared_factor(), so an edit() of the same rest shape and handles
  /// does not factorise (any other edit factorises its own, as always).
  /// @return false (and nothing changes) when it is from an editor of another size or options
  /// @throws tsplinemm::Error for an array prepared_factor() did not make.
  bool adopt_prepared_factor(const Eigen::Ref<const Eigen::VectorXd>& stored);

  /// Number of vertices V of the triangulation.
  int vertex_count() const;
  /// The triangles and options it was made with.
  const Eigen::MatrixXi& faces() const;
  const LaplacianEditOptions& options() const;

 private:
  struct State;
  Eigen::SparseMatrix<double> laplacian(const Eigen::MatrixX3d& vertices,
                                        std::vector<std::vector<double>>& weights) const;
  bool factorise(const Eigen::SparseMatrix<double>& laplacian, const Eigen::VectorXi& handles,
                 double& factorize_ms);
  std::unique_ptr<State> state_;
};

/// One-shot Laplacian surface editing (builds a LaplacianEditor and edits once).
/// @param vertices V x 3 rest positions.
/// @param faces    F x 3 triangles, 0-based.
/// @param handles  K >= 1 distinct vertex indices.
/// @param targets  K x 3 target positions.
/// @param options  see LaplacianEditOptions.
/// @param report   receives residuals and timings when not null.
/// @return V x 3 deformed positions.
Eigen::MatrixX3d laplacian_edit(const Eigen::MatrixX3d& vertices, const Eigen::MatrixXi& faces,
                                const Eigen::VectorXi& handles, const Eigen::MatrixX3d& targets,
                                const LaplacianEditOptions& options = {},
                                LaplacianEditReport* report = nullptr);

}  // namespace tsplinemm::registration
