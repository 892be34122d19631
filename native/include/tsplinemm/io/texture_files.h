#pragma once
// A textured scan's images: the OBJ's material libraries (MTL) name each material's diffuse
// image (`map_Kd`), read here as 8-bit RGB with stb_image (PNG and JPEG).
#include <string>
#include <vector>

#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/io/png_image.h"

namespace tsplinemm::io {

/// Per material of `mesh` (mesh.material_names), the image its `map_Kd` names, resolved against
/// the MTL file's folder (empty when the material has none or no library defines it). The
/// libraries (mesh.material_libraries) are read relative to the OBJ's folder; `map_Kd` options
/// (-o, -s, -bm, ...) are skipped.
/// @param mesh     a mesh read by read_mesh.
/// @param obj_path the file it was read from.
/// @throws tsplinemm::Error naming a material library that cannot be read.
std::vector<std::string> texture_files(const Mesh& mesh, const std::string& obj_path);

/// The images of a scan's materials, per material (texture_files; read once per file), a 0 x 0
/// image for a material without one. Empty for a mesh without materials.
/// @throws tsplinemm::Error naming the image, its material and the OBJ when one cannot be read.
std::vector<RgbImage> read_textures(const Mesh& mesh, const std::string& obj_path);

/// Reads a PNG or JPEG image (stb_image: any bit depth, grey, palette or alpha) as 8-bit RGB,
/// row 0 at the top.
/// @throws tsplinemm::Error naming the file when it is missing or not a readable image.
RgbImage read_image(const std::string& path);

}  // namespace tsplinemm::io
