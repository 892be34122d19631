// libFuzzer target: any bytes as a Wavefront OBJ (our check pass over the text, tinyobjloader,
// then our face checks). The only acceptable outcomes are a validated mesh or tsplinemm::Error;
// anything else (a crash, a sanitizer report, another exception, a huge allocation) is a finding.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "tsplinemm/core/error.h"
#include "tsplinemm/io/mesh_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  try {
    tsplinemm::io::parse_mesh(bytes, tsplinemm::io::MeshFormat::kObj, "fuzz.obj");
  } catch (const tsplinemm::Error&) {
  }
  return 0;
}
