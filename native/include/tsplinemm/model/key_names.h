#pragma once
// The names the outputs give the model's expression keys (glTF morph targets, shape keys): the
// one place where they are chosen.
#include <string>
#include <vector>

#include "tsplinemm/model/morphable_model.h"

namespace tsplinemm::model {

/// One name per model expression, in the model's order: the model's expression names.
inline std::vector<std::string> key_names(const Model& model) {
  return model.expression_names;
}

}  // namespace tsplinemm::model
