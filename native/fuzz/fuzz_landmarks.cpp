// libFuzzer target: any bytes as a landmark file (`INDEX X Y Z` lines). The only acceptable
// outcomes are landmarks that pass validate_landmarks or tsplinemm::Error.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "tsplinemm/core/error.h"
#include "tsplinemm/io/landmarks.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    const auto landmarks = tsplinemm::io::parse_landmarks(text, "fuzz.txt");
    // What the reader returns must be what the rest of the library accepts.
    tsplinemm::io::validate_landmarks(landmarks, "parsed landmarks");
  } catch (const tsplinemm::Error&) {
  }
  return 0;
}
