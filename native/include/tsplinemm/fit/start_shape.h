#pragma once
// Where the rounds of Algorithm 1 start: the mean face, or without landmarks the mean face with
// the jaw opening and smile that best meet the scan (jaw_start.h).
#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "tsplinemm/fit/align_scan.h"
#include "tsplinemm/fit/fit_options.h"
#include "tsplinemm/fit/fit_problem.h"
#include "tsplinemm/fit/prepare_scan.h"

namespace tsplinemm::fit {

struct StartShape {
  Eigen::MatrixX3d control_points;             ///< control points of the start surface
  registration::Similarity pose;               ///< its pose (the alignment's, or the jaw start's)
  std::optional<double> jaw_open, smile;       ///< the jaw start's choice, when it ran
  std::vector<std::string> smile_expressions;  ///< the model expressions of that smile
  std::vector<double> jaw_scores;
  std::optional<double> elapsed_ms;  ///< the jaw start's time, when it ran
};

/// The start surface: the jaw start runs for landmark-free expression fits of models with a
/// "jawOpen" expression when options.jaw_start is on.
StartShape choose_start(const FitProblem& problem, const PreparedScan& prepared,
                        const ScanAlignment& alignment, const FitOptions& options);

}  // namespace tsplinemm::fit
