#include "tsplinemm/io/texture_files.h"

#include <algorithm>
#include <filesystem>
#include <sstream>

#include "text_fields.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/io/files.h"

// stb_image's decoder compiled into this file only (static functions), for the two formats
// scans ship their textures in.
#define STB_IMAGE_STATIC
#define STB_IMAGE_IMPLEMENTATION
#define STBI_ONLY_PNG
#define STBI_ONLY_JPEG
#define STBI_NO_STDIO
#define STBI_FAILURE_USERMSG
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-function"
#pragma GCC diagnostic ignored "-Wmissing-field-initializers"
#endif
#include <stb/stb_image.h>
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif

namespace tsplinemm::io {
namespace {

namespace fs = std::filesystem;

// The file name of a map_Kd line after its options (each with its number of arguments).
std::string map_file(std::istringstream& line) {
  static const std::pair<const char*, int> kOptions[] = {
      {"-blendu", 1}, {"-blendv", 1},  {"-bm", 1},  {"-boost", 1}, {"-cc", 1},
      {"-clamp", 1},  {"-imfchan", 1}, {"-mm", 2},  {"-o", 3},     {"-s", 3},
      {"-t", 3},      {"-texres", 1},  {"-type", 1}};
  std::string token;
  while (line >> token) {
    const auto option = std::find_if(std::begin(kOptions), std::end(kOptions),
                                     [&](const auto& o) { return token == o.first; });
    if (option == std::end(kOptions)) break;
    // -o, -s and -t take 1 to 3 numbers: skip the numbers there are.
    for (int k = 0; k < option->second; ++k) {
      const std::streampos at = line.tellg();
      std::string argument;
      if (!(line >> argument)) break;
      double number;
      if (option->second == 3 && k > 0 && !parse_whole(argument, &number)) {
        line.seekg(at);
        break;
      }
    }
    token.clear();
  }
  std::string rest;
  std::getline(line, rest);
  token += rest;
  while (!token.empty() && (token.back() == '\r' || token.back() == ' ' || token.back() == '\t'))
    token.pop_back();
  std::replace(token.begin(), token.end(), '\\', '/');  // files written on Windows
  return token;
}

}  // namespace

std::vector<std::string> texture_files(const Mesh& mesh, const std::string& obj_path) {
  std::vector<std::string> files(mesh.material_names.size());
  const fs::path folder = fs::path(obj_path).parent_path();
  for (const std::string& library : mesh.material_libraries) {
    const fs::path mtl = folder / library;
    std::string bytes;
    try {
      bytes = read_file_bytes(mtl.string());
    } catch (const Error&) {
      throw Error("cannot read '" + mtl.string() + "', the material library of '" + obj_path + "'");
    }
    std::istringstream text{std::string(strip_utf8_bom(bytes))};
    int material = -1;
    for (std::string line; std::getline(text, line);) {
      std::istringstream fields(line);
      std::string keyword;
      fields >> keyword;
      if (keyword == "newmtl") {
        std::string name;
        std::getline(fields >> std::ws, name);
        while (!name.empty() && (name.back() == '\r' || name.back() == ' ')) name.pop_back();
        const auto it = std::find(mesh.material_names.begin(), mesh.material_names.end(), name);
        material = it == mesh.material_names.end()
                       ? -1
                       : static_cast<int>(it - mesh.material_names.begin());
      } else if (keyword == "map_Kd" && material >= 0 && files[material].empty()) {
        const std::string file = map_file(fields);
        if (!file.empty()) files[material] = (mtl.parent_path() / file).string();
      }
    }
  }
  return files;
}

std::vector<RgbImage> read_textures(const Mesh& mesh, const std::string& obj_path) {
  const std::vector<std::string> files = texture_files(mesh, obj_path);
  std::vector<RgbImage> images(files.size(), RgbImage(0, 0));
  for (size_t m = 0; m < files.size(); ++m) {
    if (files[m].empty()) continue;
    const auto same = std::find(files.begin(), files.begin() + m, files[m]);
    if (same != files.begin() + m) {
      images[m] = images[same - files.begin()];
      continue;
    }
    try {
      images[m] = read_image(files[m]);
    } catch (const Error& e) {
      throw Error(std::string(e.what()) + " (the texture of material '" + mesh.material_names[m] +
                  "' of '" + obj_path + "')");
    }
  }
  return images;
}

RgbImage read_image(const std::string& path) {
  const std::string bytes = read_file_bytes(path);
  int width = 0, height = 0, channels = 0;
  stbi_uc* pixels =
      stbi_load_from_memory(reinterpret_cast<const stbi_uc*>(bytes.data()),
                            static_cast<int>(bytes.size()), &width, &height, &channels, 3);
  if (!pixels) {
    throw Error("cannot read the image '" + path + "': " + stbi_failure_reason() +
                " (PNG or JPEG expected)");
  }
  RgbImage image(width, height);
  std::copy(pixels, pixels + 3 * static_cast<size_t>(width) * height, image.pixels.begin());
  stbi_image_free(pixels);
  return image;
}

}  // namespace tsplinemm::io
