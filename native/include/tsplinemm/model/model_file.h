#pragma once
// The versioned model file (.tsmm). Layout, all little endian:
//   bytes 0..7   magic "TSMMODEL"
//   bytes 8..11  uint32 format version (kModelFileVersion)
//   bytes 12..19 uint64 length H of the JSON header
//   H bytes      JSON header (padded with spaces so the data after it starts 8-byte aligned):
//   {"arrays": [{"name", "dtype" ("f8" | "f4" | "i4"), "shape",
//                "offset", "nbytes"}], "identity_names", "expression_names", "metadata", and
//                optionally "head": {"version", "names"} with the head_* arrays (head_parts.h;
//                readers without it ignore the block, files without it load with no head),
//                and optionally "operators": {"key", "names"} with an f8 array operators_<name>
//                per name (Model::operators, fit::store_operators; ignored likewise)}
//   ...          raw array data; offsets are relative to the first byte after the header
//   last 8 bytes uint64 checksum of every byte before it: XXH64 with seed 0 (version 2), FNV-1a
//                (version 1, which this build still reads; model_file_checksum)
// A model file is data, never code: every size is checked against the file length before any
// allocation, and the checksum before any array is read.
#include <cstdint>
#include <string>
#include <string_view>

#include "tsplinemm/model/morphable_model.h"

namespace tsplinemm::model {

constexpr unsigned kModelFileVersion = 2;

/// What a load reads of the optional blocks.
struct LoadOptions {
  bool head = true;  ///< the head block (false: the model comes without its head parts)
  /// The operators block's arrays as views into the file (StoredOperators::views), which stays
  /// mapped while the model holds them, instead of copies: a one-shot fit reads them once, with
  /// no memory of its own. (A file whose data region is not 8-byte aligned is copied.)
  bool map_operators = false;
};

/// The checksum a file of format `version` ends in, of the bytes before it.
/// @param body    every byte of the file but its last 8
/// @param version the format version the file states (1: FNV-1a, 2: XXH64)
uint64_t model_file_checksum(std::string_view body, unsigned version);

/// Writes the model atomically (temporary file + rename).
/// @param model the model to write
/// @param path  destination, conventionally *.tsmm
void save_model(const Model& model, const std::string& path);

/// Serialises the model to bytes (the file's exact contents).
std::string serialise_model(const Model& model);

/// Reads a model file (memory-mapped); throws tsplinemm::Error for a missing, truncated, corrupt
/// or wrong-version file, saying which.
Model load_model(const std::string& path, const LoadOptions& options = {});

/// Parses the bytes of a model file (what load_model does after reading the file).
/// @param bytes the file contents
/// @param what  how to name the source in error messages
/// @param options which optional blocks to read
Model parse_model(std::string_view bytes, const std::string& what = "model file",
                  const LoadOptions& options = {});

}  // namespace tsplinemm::model
