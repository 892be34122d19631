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
  // Both sides together, then each alone (a one-sided smile is a smile too).
  std::vector<int> smile_modes;
  for (const char* name : {"mouthSmile_L", "mouthSmile_R"}) {
    const auto it = std::find(names.begin(), names.end(), name);
    if (it != names.end()) smile_modes.push_back(static_cast<int>(it - names.begin()));
  }
  std::vector<std::vector<int>> smile_sides;
  if (!smile_modes.empty()) smile_sides.push_back(smile_modes);
  if (smile_modes.size() == 2)
    smile_sides.insert(smile_sides.end(), {{smile_modes[0]}, {smile_modes[1]}});
  const JawStart js =
      choose_jaw_start(problem, jaw_mode, smile_sides, *prepared.index, prepared.points,
                       prepared.normals, prepared.boundary, alignment.pose, options.alignment.icp,
                       options.targets.first_round.nicp, options.jaw);
  start.pose = js.pose;
  start.control_points += js.weight * model::basis_mode(model.expression_basis, jaw_mode);
  if (js.smile_side >= 0) {
    for (int k : smile_sides[js.smile_side]) {
      start.control_points += js.smile * model::basis_mode(model.expression_basis, k);
      start.smile_expressions.push_back(names[k]);
    }
  }
  start.jaw_open = js.weight;
  start.smile = js.smile;
  start.jaw_scores = js.scores;
  start.elapsed_ms = ms_since(t0);
  return start;
}

}  // namespace tsplinemm::fit
