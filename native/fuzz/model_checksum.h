#pragma once
// Shared by the model fuzz target and the corpus replay test: a model file ends in an FNV-1a
// checksum, so random mutations almost never get past it. Recomputing it lets the fuzzer reach
// the header and array checks behind it.
#include <cstdint>
#include <cstring>
#include <string>

namespace tsplinemm::fuzz {

/// `bytes` with its last 8 bytes replaced by the FNV-1a hash of everything before them (as
/// serialise_model writes it); inputs shorter than 8 bytes come back unchanged.
inline std::string with_model_checksum(std::string bytes) {
  if (bytes.size() < 8) return bytes;
  uint64_t h = 1469598103934665603ull;
  for (size_t i = 0; i + 8 < bytes.size(); ++i) {
    h ^= static_cast<unsigned char>(bytes[i]);
    h *= 1099511628211ull;
  }
  std::memcpy(&bytes[bytes.size() - 8], &h, 8);  // little endian, as the format
  return bytes;
}

}  // namespace tsplinemm::fuzz
