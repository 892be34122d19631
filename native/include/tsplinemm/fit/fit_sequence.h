#pragma once
// A sequence of one person (the frames of a 4-D capture, the paper's Space-time faces): every
// frame fitted alone (fit_scan, one call per frame, so the frames can be mapped over any pool),
// then one identity for all of them — shared α per shape unit and ξ_id — with per-frame pose,
// expression weights β and expression detail ξ_ex, the weights smoothed in time.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "tsplinemm/fit/fit_options.h"
#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/fit_scan.h"

namespace tsplinemm::fit {

/// The sequence's own settings (each frame's fit takes FitOptions).
struct SequenceOptions {
  /// s of the temporal term s Σ_f |β_f - β_{f-1}|² (every shape unit's β, consecutive frames of
  /// one shot), relative to the separation's mean diagonal as its priors are (0: the frames
  /// share the identity only).
  double smoothness = 0.1;
  /// The prior on β in the sequence's separation (SeparationOptions::expression_prior, relative
  /// to its mean diagonal): the identity shared by every frame leaves less to explain by β than
  /// one frame's, which needs a stronger prior to keep expression out of α.
  double expression_prior = 0.003;
  /// Alternations of the shared identity and the per-frame expressions.
  int rounds = 6;
};

/// One frame of a joined sequence (its fit, pose and per-vertex figures stay its FitResult's).
struct SequenceFrame {
  /// π⁻¹ of the sequence's model frame (the frames' own moved onto each other) to this scan.
  registration::Similarity model_to_scan;
  Eigen::MatrixX3d control_points;     ///< the frame's fit P_f in that model frame
  Eigen::MatrixXd expression;          ///< β per shape unit (N_ex x 9)
  Eigen::VectorXd weights;             ///< one weight per model expression (expression_weights.h)
  Eigen::MatrixX3d expression_detail;  ///< ξ_ex of this frame (control points, model frame)
  /// The shared neutral face at the template vertices, in this frame's scan frame.
  Eigen::MatrixX3d neutral;
};

struct SequenceFit {
  Eigen::MatrixXd identity;                  ///< shared α per shape unit (N_id x 9)
  Eigen::MatrixX3d identity_control_points;  ///< the neutral face P̄ + Σ α P_id + ξ_id (model frame)
  Eigen::MatrixX3d identity_detail;          ///< shared ξ_id
  std::vector<SequenceFrame> frames;
  /// Per round: the largest change of any frame's expression weight.
  std::vector<double> weight_change;
  double join_ms = 0;  ///< join_sequence's time
};

/// Joins frames fitted alone into one identity; each frame's fitted surface stays what it was:
/// 0. one model frame: each frame's fit moved by the similarity that brings its own neutral
///    face onto the others' (robustly: iteratively reweighted), π_f with it;
/// 1. the identity separation's normal equations A x = b_f of every frame
///    (separate_identity.h: the targets the frame's fitted surface; x = per unit α, β);
/// 2. `rounds` times: α from Σ_f (A_αα α + A_αβ β_f) = Σ_f b_αf (the identity's normal equations
///    summed over the frames, their β fixed), then one Gauss–Seidel sweep over the frames:
///    (A_ββ + d_f s) β_f = b_βf - A_βα α + s Σ_n β_n over the d_f neighbours n of frame f in its
///    shot (none across a cut), β held >= 0 as the separation holds it;
/// 3. the neutral face: per control point i the weighted median over the frames of
///    P_f - Σ β_f P_ex - ξ_ex,f, frame f weighted 1 / (0.3 + Σ_e w_f,e u_e(i)), u_e(i) how far
///    mode e moves point i of the most it moves any (robust to an expression the model lacks in
///    fewer than half of the frames; frames nearer neutral where their expressions move the face
///    count more);
/// 4. once more from 1 with every frame re-posed: π_f from its fit onto the neutral + its
///    expression (robustly);
/// then ξ_id = the neutral - the identity part, and frame f's ξ_ex = P_f - Σ β_f P_ex - the
/// neutral.
/// @param frames  fit_scan's results of the frames, in time order (a T-spline method fitted with
///                expressions and the separation on)
/// @param cuts    per frame, whether a cut comes before it (empty: none)
/// @throws Error for an empty sequence, frames of another kind, or bad options
SequenceFit join_sequence(const FitProblem& problem, const FitOptions& options,
                          const std::vector<FitResult>& frames, const std::vector<bool>& cuts = {},
                          const SequenceOptions& sequence = {});

/// Fits the frames alone, `jobs` at a time (each with its share of the cores; 0: one per core,
/// as many as memory allows, core/concurrent_jobs.h), with `options`;
/// options.progress hears the sequence's stage and fraction (returning false cancels: Cancelled).
/// @param names  how to name each frame in an error ("frame 3 ('scan.obj'): ..."; empty: by number)
/// @throws Error naming the first frame that cannot be fitted, Cancelled when asked to stop
std::vector<FitResult> fit_frames(const FitProblem& problem, const std::vector<io::Mesh>& scans,
                                  const std::vector<const io::Landmarks*>& landmarks,
                                  const FitOptions& options, int jobs = 0,
                                  const std::vector<std::string>& names = {});

}  // namespace tsplinemm::fit
