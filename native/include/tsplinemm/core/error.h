#pragma once
// One exception type for every user-facing failure: its message says what was wrong and, where
// possible, what to do about it. Bindings turn it into ValueError; the CLI prints it on one line.
#include <stdexcept>
#include <string>

namespace tsplinemm {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

}  // namespace tsplinemm
