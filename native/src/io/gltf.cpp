#include "tsplinemm/io/gltf.h"

#include <tiny_gltf.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <map>
#include <ostream>
#include <streambuf>
#include <utility>

#include "tsplinemm/core/error.h"
#include "tsplinemm/io/files.h"

namespace tsplinemm::io {
namespace {

constexpr double kStill = 1e-6;
// Bytes per stored row of a morph target: dense (3 floats), sparse (an index and 3 floats).
constexpr size_t kDenseRowBytes = 12, kSparseRowBytes = 16;

// Appends raw values to the one buffer, 4-byte aligned, and returns the buffer view.
int add_view(tinygltf::Model& model, const void* data, size_t bytes, int target) {
  std::vector<unsigned char>& buffer = model.buffers[0].data;
  while (buffer.size() % 4) buffer.push_back(0);
  tinygltf::BufferView view;
  view.buffer = 0;
  view.byteOffset = buffer.size();
  view.byteLength = bytes;
  if (target) view.target = target;
  const auto* first = static_cast<const unsigned char*>(data);
  buffer.insert(buffer.end(), first, first + bytes);
  model.bufferViews.push_back(view);
  return static_cast<int>(model.bufferViews.size() - 1);
}

// Per column c of `values` (rows of `columns` floats), its least and largest value.
void add_bounds(tinygltf::Accessor& a, const std::vector<float>& values, int columns) {
  a.minValues.assign(columns, 0.0);
  a.maxValues.assign(columns, 0.0);
  for (int c = 0; c < columns; ++c) {
    float lo = values.empty() ? 0.f : values[c], hi = lo;
    for (size_t i = c; i < values.size(); i += columns) {
      lo = std::min(lo, values[i]);
      hi = std::max(hi, values[i]);
    }
    a.minValues[c] = lo;
    a.maxValues[c] = hi;
  }
}

// A float VEC2/VEC3 accessor over rows of `values` (with min and max, which glTF asks of
// positions and morph targets).
int add_floats(tinygltf::Model& model, const std::vector<float>& values, int columns) {
  const int view =
      add_view(model, values.data(), values.size() * sizeof(float), TINYGLTF_TARGET_ARRAY_BUFFER);
  tinygltf::Accessor a;
  a.bufferView = view;
  a.componentType = TINYGLTF_COMPONENT_TYPE_FLOAT;
  a.count = values.size() / columns;
  a.type = columns == 2 ? TINYGLTF_TYPE_VEC2 : TINYGLTF_TYPE_VEC3;
  add_bounds(a, values, columns);
  model.accessors.push_back(a);
  return static_cast<int>(model.accessors.size() - 1);
}

// A sparse VEC3 float accessor (glTF 2.0 Sec. 3.6.2.3): `values` (rows of 3) is zero but at the
// rows `moved` (ascending), and only those rows are stored, after their indices; no buffer view
// of its own, so every other row reads as zero.
int add_sparse_vec3(tinygltf::Model& model, const std::vector<float>& values,
                    const std::vector<uint32_t>& moved) {
  tinygltf::Accessor a;
  a.componentType = TINYGLTF_COMPONENT_TYPE_FLOAT;
  a.count = values.size() / 3;
  a.type = TINYGLTF_TYPE_VEC3;
  add_bounds(a, values, 3);
  a.sparse.isSparse = true;
  a.sparse.count = static_cast<int>(moved.size());
  if (a.count <= 65536) {
    const std::vector<uint16_t> small(moved.begin(), moved.end());
    a.sparse.indices.bufferView = add_view(model, small.data(), small.size() * 2, 0);
    a.sparse.indices.componentType = TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT;
  } else {
    a.sparse.indices.bufferView = add_view(model, moved.data(), moved.size() * 4, 0);
    a.sparse.indices.componentType = TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT;
  }
  a.sparse.indices.byteOffset = 0;
  std::vector<float> rows;
  rows.reserve(moved.size() * 3);
  for (const uint32_t i : moved) rows.insert(rows.end(), &values[3 * i], &values[3 * i + 3]);
  a.sparse.values.bufferView = add_view(model, rows.data(), rows.size() * sizeof(float), 0);
  a.sparse.values.byteOffset = 0;
  model.accessors.push_back(a);
  return static_cast<int>(model.accessors.size() - 1);
}

// Base colour and alpha of a part's default material, by the part's name.
struct Look {
  const char* key;
  float rgba[4];
};
constexpr Look kLooks[] = {
    {"teeth", {0.92f, 0.9f, 0.82f, 1.f}},      {"gums", {0.7f, 0.3f, 0.3f, 1.f}},
    {"eyeball", {0.9f, 0.9f, 0.88f, 1.f}},     {"lacrimal", {0.8f, 0.8f, 0.85f, 0.15f}},
    {"eye_blend", {0.6f, 0.45f, 0.4f, 0.3f}},  {"occlusion", {0.1f, 0.08f, 0.08f, 0.35f}},
    {"eyelashes", {0.05f, 0.04f, 0.03f, 1.f}}, {"socket", {0.45f, 0.2f, 0.2f, 1.f}},
};

}  // namespace

std::array<float, 4> part_base_color(const std::string& part) {
  std::array<float, 4> rgba = {0.62f, 0.4f, 0.31f, 1.f};  // skin (linear)
  for (const Look& look : kLooks)
    if (part.find(look.key) != std::string::npos) std::copy(look.rgba, look.rgba + 4, rgba.begin());
  return rgba;
}

namespace {

tinygltf::Material material_for(const std::string& part) {
  tinygltf::Material m;
  m.name = part;
  const std::array<float, 4> color = part_base_color(part);
  const std::vector<double> rgba(color.begin(), color.end());
  m.pbrMetallicRoughness.baseColorFactor = rgba;
  m.pbrMetallicRoughness.metallicFactor = 0.0;
  m.pbrMetallicRoughness.roughnessFactor = 0.6;
  if (rgba[3] < 1.0) m.alphaMode = "BLEND";
  m.doubleSided = rgba[3] < 1.0 || part.find("eyelashes") != std::string::npos;
  return m;
}

void check(const PartMesh& mesh) {
  const auto v = mesh.vertices.rows();
  auto require = [](bool ok, const std::string& what) {
    if (!ok) throw Error("cannot write glTF: " + what);
  };
  require(v > 0 && mesh.vertices.allFinite(), "the mesh needs finite vertices");
  require(mesh.faces.rows() == mesh.face_uvs.rows(), "one UV index row per face");
  require(mesh.faces.rows() == 0 ||
              ((mesh.faces.leftCols<3>().array() >= 0).all() && mesh.faces.maxCoeff() < v),
          "face indices out of range");
  require(mesh.face_uvs.rows() == 0 || mesh.face_uvs.maxCoeff() < mesh.uvs.rows(),
          "UV indices out of range");
  require(mesh.part_face_begin.size() == static_cast<Eigen::Index>(mesh.part_names.size()) + 1 &&
              mesh.part_face_begin[0] == 0 &&
              mesh.part_face_begin[mesh.part_names.size()] == mesh.faces.rows(),
          "part ranges must cover the faces");
  require(mesh.target_names.size() == mesh.target_deltas.size(), "one name per morph target");
  for (const Eigen::MatrixX3d& d : mesh.target_deltas)
    require(d.rows() == v && d.allFinite(), "morph targets need finite deltas per vertex");
}

// A stream into one string: the .glb's bytes written once, where they are returned from.
class StringSink : public std::streambuf {
 public:
  explicit StringSink(size_t expected) { bytes_.reserve(expected); }
  std::string take() { return std::move(bytes_); }

 protected:
  std::streamsize xsputn(const char* data, std::streamsize n) override {
    bytes_.append(data, static_cast<size_t>(n));
    return n;
  }
  int_type overflow(int_type c) override {
    if (!traits_type::eq_int_type(c, traits_type::eof())) bytes_.push_back(static_cast<char>(c));
    return traits_type::not_eof(c);
  }

 private:
  std::string bytes_;
};

}  // namespace

std::string gltf_binary(const PartMesh& mesh) {
  check(mesh);
  tinygltf::Model model;
  model.asset.version = "2.0";
  model.asset.generator = "tsplinemm";
  model.buffers.emplace_back();
  // At most: per face corner a position, a UV and every target dense, 6 indices per face.
  model.buffers[0].data.reserve(
      mesh.base_colour_png.size() + 4096 * (mesh.target_deltas.size() + 4) +
      mesh.faces.size() * (20 + 12 * mesh.target_deltas.size()) + mesh.faces.rows() * 24);
  tinygltf::Node root;
  root.name = mesh.root_name;
  // The baked texture: the PNG's bytes in the buffer, one image, sampler and texture.
  if (!mesh.base_colour_png.empty()) {
    tinygltf::Image image;
    image.name = "base_colour";
    image.mimeType = "image/png";
    image.bufferView = add_view(model, mesh.base_colour_png.data(), mesh.base_colour_png.size(), 0);
    model.images.push_back(image);
    tinygltf::Sampler sampler;
    sampler.magFilter = TINYGLTF_TEXTURE_FILTER_LINEAR;
    sampler.minFilter = TINYGLTF_TEXTURE_FILTER_LINEAR_MIPMAP_LINEAR;
    // The bake pads its islands, not across the image's edges.
    sampler.wrapS = sampler.wrapT = TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE;
    model.samplers.push_back(sampler);
    tinygltf::Texture texture;
    texture.source = 0;
    texture.sampler = 0;
    model.textures.push_back(texture);
  }
  // Deltas below this (1e-6 of the mesh's size) leave a part still.
  const double still =
      kStill * (mesh.vertices.colwise().maxCoeff() - mesh.vertices.colwise().minCoeff()).norm();

  for (size_t part = 0; part < mesh.part_names.size(); ++part) {
    const int f0 = mesh.part_face_begin[part], f1 = mesh.part_face_begin[part + 1];
    // The part's glTF vertices: one per (vertex, texture coordinate) its faces use.
    std::map<std::pair<int, int>, uint32_t> wedge;
    std::vector<int> source, uv_of;
    std::vector<uint32_t> indices;
    for (int f = f0; f < f1; ++f) {
      const int corners = mesh.faces(f, 3) < 0 ? 3 : 4;
      uint32_t ids[4];
      for (int c = 0; c < corners; ++c) {
        const std::pair<int, int> key(mesh.faces(f, c), mesh.face_uvs(f, c));
        const auto [it, added] = wedge.emplace(key, static_cast<uint32_t>(source.size()));
        if (added) {
          source.push_back(key.first);
          uv_of.push_back(key.second);
        }
        ids[c] = it->second;
      }
      indices.insert(indices.end(), {ids[0], ids[1], ids[2]});
      if (corners == 4) indices.insert(indices.end(), {ids[0], ids[2], ids[3]});
    }
    if (indices.empty()) continue;
    std::vector<float> positions, uvs;
    for (size_t i = 0; i < source.size(); ++i) {
      for (int c = 0; c < 3; ++c)
        positions.push_back(static_cast<float>(mesh.vertices(source[i], c)));
      const bool has_uv = uv_of[i] >= 0;
      uvs.push_back(has_uv ? static_cast<float>(mesh.uvs(uv_of[i], 0)) : 0.f);
      // glTF's v runs down the texture, OBJ's up.
      uvs.push_back(has_uv ? 1.f - static_cast<float>(mesh.uvs(uv_of[i], 1)) : 0.f);
    }
    tinygltf::Primitive primitive;
    primitive.mode = TINYGLTF_MODE_TRIANGLES;
    primitive.attributes["POSITION"] = add_floats(model, positions, 3);
    if (mesh.uvs.rows() > 0) primitive.attributes["TEXCOORD_0"] = add_floats(model, uvs, 2);
    {
      const int view = add_view(model, indices.data(), indices.size() * sizeof(uint32_t),
                                TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER);
      tinygltf::Accessor a;
      a.bufferView = view;
      a.componentType = TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT;
      a.count = indices.size();
      a.type = TINYGLTF_TYPE_SCALAR;
      model.accessors.push_back(a);
      primitive.indices = static_cast<int>(model.accessors.size() - 1);
    }
    // A part keeps the targets that move it (the eyeballs the eyeLook keys, the teeth the jaw's),
    // each as a sparse accessor of the vertices it moves when that is smaller than all of them.
    std::vector<tinygltf::Value> names;
    std::vector<float> values(source.size() * 3);
    std::vector<uint32_t> moved;
    for (size_t t = 0; t < mesh.target_deltas.size(); ++t) {
      const Eigen::MatrixX3d& delta = mesh.target_deltas[t];
      moved.clear();
      for (size_t i = 0; i < source.size(); ++i) {
        double largest = 0;
        for (int c = 0; c < 3; ++c) {
          values[3 * i + c] = static_cast<float>(delta(source[i], c));
          largest = std::max(largest, std::abs(delta(source[i], c)));
        }
        if (largest > still) moved.push_back(static_cast<uint32_t>(i));
      }
      if (moved.empty() && !mesh.keep_still_targets) continue;
      int accessor;
      if (!moved.empty() && moved.size() * kSparseRowBytes < source.size() * kDenseRowBytes) {
        // The still rows read as zero: they are zero in the bounds too.
        for (size_t i = 0, next = 0; i < source.size(); ++i) {
          if (next < moved.size() && moved[next] == i) {
            ++next;
            continue;
          }
          std::fill_n(&values[3 * i], 3, 0.f);
        }
        accessor = add_sparse_vec3(model, values, moved);
      } else {
        accessor = add_floats(model, values, 3);
      }
      primitive.targets.push_back({{"POSITION", accessor}});
      names.emplace_back(mesh.target_names[t]);
    }
    model.materials.push_back(material_for(mesh.part_names[part]));
    const auto& textured = mesh.textured_parts;
    if (!mesh.base_colour_png.empty() &&
        std::find(textured.begin(), textured.end(), mesh.part_names[part]) != textured.end()) {
      model.materials.back().pbrMetallicRoughness.baseColorTexture.index = 0;
      model.materials.back().pbrMetallicRoughness.baseColorFactor = {1.0, 1.0, 1.0, 1.0};
    }
    primitive.material = static_cast<int>(model.materials.size() - 1);
    tinygltf::Mesh gltf_mesh;
    gltf_mesh.name = mesh.part_names[part];
    gltf_mesh.primitives.push_back(std::move(primitive));
    if (!names.empty()) {
      gltf_mesh.weights.assign(names.size(), 0.0);
      gltf_mesh.extras =
          tinygltf::Value(tinygltf::Value::Object{{"targetNames", tinygltf::Value(names)}});
    }
    model.meshes.push_back(std::move(gltf_mesh));
    tinygltf::Node node;
    node.name = mesh.part_names[part];
    node.mesh = static_cast<int>(model.meshes.size() - 1);
    model.nodes.push_back(node);
    root.children.push_back(static_cast<int>(model.nodes.size() - 1));
  }
  model.nodes.push_back(root);
  tinygltf::Scene scene;
  scene.name = mesh.root_name;
  scene.nodes.push_back(static_cast<int>(model.nodes.size() - 1));
  model.scenes.push_back(scene);
  model.defaultScene = 0;
  StringSink sink(model.buffers[0].data.size() + (1 << 20));
  std::ostream out(&sink);
  tinygltf::TinyGLTF writer;
  if (!writer.WriteGltfSceneToStream(&model, out, /*prettyPrint=*/false, /*writeBinary=*/true))
    throw Error("cannot write glTF: the writer failed");
  return sink.take();
}

bool is_glb_path(const std::string& path) {
  if (path.size() < 4) return false;
  std::string extension = path.substr(path.size() - 4);
  for (char& c : extension) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return extension == ".glb";
}

void write_glb(const std::string& path, const PartMesh& mesh) {
  write_file_atomically(path, gltf_binary(mesh));
}

}  // namespace tsplinemm::io
