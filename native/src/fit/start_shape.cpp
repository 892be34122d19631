#include "tsplinemm/fit/start_shape.h"

#include <algorithm>
#include <string>
#include <vector>

#include "tsplinemm/core/timing.h"
#include "tsplinemm/fit/jaw_start.h"

namespace tsplinemm::fit {

StartShape choose_start(const FitProblem& problem, const PreparedScan& prepared,
                        const ScanAlignment& alignment, const FitOptions& options) {
  const model::Model& model = *problem.model;
  StartShape start;
  start.control_points = model.mean;
  start.pose = alignment.pose;
  const auto& names = model.expression_names;
  const auto jaw = std::find(names.begin(), names.end(), "jawOpen");
  if (alignment.with_landmarks || !options.jaw_start || !options.expressions || jaw == names.end())
    return start;
  const auto t0 = Clock::now();
  const int jaw_mode = static_cast<int>(jaw - names.begin());
  std::vector<int> smile_modes;
  for (const char* name : {"mouthSmile_L", "mouthSmile_R"}) {
    const auto it = std::find(names.begin(), names.end(), name);
    if (it != names.end()) smile_modes.push_back(static_cast<int>(it - names.begin()));
  }
  const JawStart js =
      choose_jaw_start(problem, jaw_mode, smile_modes, *prepared.index, prepared.points,
                       prepared.normals, prepared.boundary, alignment.pose, options.alignment.icp,
                       options.targets.first_round.nicp, options.jaw);
  if (js.weight != 0 || js.smile != 0) {
    start.pose = js.pose;
    start.control_points += js.weight * model::basis_mode(model.expression_basis, jaw_mode);
    for (int k : smile_modes)
      start.control_points += js.smile * model::basis_mode(model.expression_basis, k);
  }
  start.jaw_open = js.weight;
  start.smile = js.smile;
  start.jaw_scores = js.scores;
  start.elapsed_ms = ms_since(t0);
  return start;
}

}  // namespace tsplinemm::fit
