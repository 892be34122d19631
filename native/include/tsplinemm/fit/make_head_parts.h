#pragma once
// The model file's head block (model/head_parts.h) from ICT-FaceKit: its parts, topology and
// UVs, the model's first identity modes on the parts, and each model expression's ICT delta on
// the parts made to follow the T-spline face's own key at the seam (fit/whole_head.h).
#include "tsplinemm/fit/whole_head.h"
#include "tsplinemm/model/facekit.h"

namespace tsplinemm::fit {

/// Builds the head block of `model` (built from `facekit` over the full face region).
/// @throws tsplinemm::Error for a FaceKit that is not ICT's 26,719-vertex topology, a model of
///         the narrow region, or modes the FaceKit lacks.
model::HeadParts make_head_parts(const model::FaceKit& facekit, const model::Model& model,
                                 const HeadOptions& options = {});

}  // namespace tsplinemm::fit
