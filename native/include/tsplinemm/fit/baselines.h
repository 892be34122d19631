#pragma once
// The vertex-space baselines of Sec. 4: 3DMM_Glb (one global set of coefficients) and 3DMM_Segs
// (Blanz & Vetter's segments, 1999 Sec. 3, blended at their borders), fitted on the model's
// mean and modes evaluated at the samples, so they see the same data as the T-spline methods.
#include <Eigen/Core>

#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/surface_state.h"

namespace tsplinemm::fit {

class VertexBaseline {
 public:
  enum class Segments {
    none,          ///< 3DMM_Glb
    blanz_vetter,  ///< 3DMM_Segs: eyes, nose, mouth, the rest
    shape_units,   ///< 3DMM_Segs on the nine shape units
  };
  VertexBaseline(const FitProblem& problem, Segments segments, bool expressions);

  /// Weighted least squares of the segments' coefficients to the targets (samples x 3, model
  /// frame), with a Tikhonov prior relative to each system's mean diagonal.
  SurfaceState solve(const Eigen::MatrixX3d& targets, const Eigen::VectorXd& weights,
                     double prior) const;

 private:
  void smooth_blend(int iterations);

  const FitProblem& problem_;
  Eigen::MatrixX3d mean_;
  Eigen::MatrixXd modes_, blend_;
  int n_id_ = 0, n_ex_ = 0;
};

}  // namespace tsplinemm::fit
