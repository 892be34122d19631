#pragma once
// Shared by the model fuzz target and the corpus replay test: a model file ends in a checksum
// (model_file.h), so random mutations almost never get past it. Recomputing it lets the fuzzer
// reach the header and array checks behind it.
#include <cstdint>
#include <cstring>
#include <string>

#include "tsplinemm/model/model_file.h"

namespace tsplinemm::fuzz {

/// `bytes` with its last 8 bytes replaced by the checksum of everything before them as
/// serialise_model writes it for the format version the bytes state (model_file_checksum;
/// inputs too short to state one get the current version's); inputs shorter than 8 bytes come
/// back unchanged.
inline std::string with_model_checksum(std::string bytes) {
  if (bytes.size() < 8) return bytes;
  uint32_t version = model::kModelFileVersion;
  if (bytes.size() >= 12) std::memcpy(&version, bytes.data() + 8, 4);
  const uint64_t h =
      model::model_file_checksum(std::string_view(bytes).substr(0, bytes.size() - 8), version);
  std::memcpy(&bytes[bytes.size() - 8], &h, 8);  // little endian, as the format
  return bytes;
}

}  // namespace tsplinemm::fuzz
