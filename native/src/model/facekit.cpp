#include "tsplinemm/model/facekit.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>
#include <string_view>

#include "tsplinemm/core/error.h"
#include "tsplinemm/core/ibug.h"
#include "tsplinemm/io/files.h"

namespace tsplinemm::model {

// ICT-FaceKit README, "Facial Landmarks": "Multi-PIE 68 point facial landmarks indices" (0-based).
const int kIctLandmarks68[68] = {
    1225, 1888, 1052, 367,  1719, 1722, 2199, 1447, 966,  3661, 4390, 3927, 3924, 2608,
    3272, 4088, 3443, 268,  493,  1914, 2044, 1401, 3615, 4240, 4114, 2734, 2509, 978,
    4527, 4942, 4857, 1140, 2075, 1147, 4269, 3360, 1507, 1542, 1537, 1528, 1518, 1511,
    3742, 3751, 3756, 3721, 3725, 3732, 5708, 5695, 2081, 0,    4275, 6200, 6213, 6346,
    6461, 5518, 5957, 5841, 5702, 5711, 5533, 6216, 6207, 6470, 5517, 5966};

namespace {

namespace fs = std::filesystem;

constexpr const char* kNeutralStem = "generic_neutral_mesh";
constexpr const char* kIndicesJson = "vertex_indices.json";
constexpr Eigen::Index kIctVertexCount = 26719;  // the ICT Face Model Light topology

// The parts of an OBJ the FaceKit needs; mode files only fill `positions`.
struct ObjData {
  std::vector<double> positions;   // x y z per vertex
  std::vector<double> uvs;         // u v per texture coordinate
  std::vector<int> face_vertices;  // 4 per face, -1 padding for triangles
  std::vector<int> face_uvs;       // 4 per face, -1 where a corner has no vt
};

// A dedicated parser for the few OBJ statements FaceKit files use: std::from_chars (fast_float in
// GCC 12) over the whole file in memory is several times faster than a general OBJ loader, which
// matters for ~115 MB of mode files. Other statements (comments, vn, usemtl, g, ...) are skipped.
class ObjParser {
 public:
  ObjParser(const std::string& text, const std::string& name)
      : cursor_(text.data()), end_(text.data() + text.size()), name_(name) {}

  void parse(bool with_faces, ObjData* out) {
    while (cursor_ < end_) {
      skip_blanks();
      const char* line_start = cursor_;
      if (cursor_ + 1 < end_ && (cursor_[1] == ' ' || cursor_[1] == '\t')) {
        if (*cursor_ == 'v') {
          cursor_ += 2;
          for (int k = 0; k < 3; ++k) out->positions.push_back(number("'v' needs x y z"));
        } else if (*cursor_ == 'f' && with_faces) {
          cursor_ += 2;
          face(out);
        }
      } else if (with_faces && end_ - cursor_ > 2 && line_start[0] == 'v' && line_start[1] == 't' &&
                 (line_start[2] == ' ' || line_start[2] == '\t')) {
        cursor_ += 3;
        for (int k = 0; k < 2; ++k) out->uvs.push_back(number("'vt' needs u v"));
      }
      next_line();
    }
  }

 private:
  void skip_blanks() {
    while (cursor_ < end_ && (*cursor_ == ' ' || *cursor_ == '\t')) ++cursor_;
  }

  void next_line() {
    const void* newline = std::memchr(cursor_, '\n', static_cast<size_t>(end_ - cursor_));
    cursor_ = newline ? static_cast<const char*>(newline) + 1 : end_;
    ++line_;
  }

  [[noreturn]] void fail(const std::string& what) const {
    throw Error("'" + name_ + "' line " + std::to_string(line_) + ": " + what);
  }

  double number(const char* what) {
    skip_blanks();
    if (cursor_ < end_ && *cursor_ == '+') ++cursor_;  // from_chars rejects a leading '+'
    double value = 0;
    const auto [stop, error] = std::from_chars(cursor_, end_, value);
    if (error != std::errc()) fail(what);
    cursor_ = stop;
    return value;
  }

  int integer(const char* what) {
    int value = 0;
    const auto [stop, error] = std::from_chars(cursor_, end_, value);
    if (error != std::errc()) fail(what);
    cursor_ = stop;
    return value;
  }

  // OBJ indices are 1-based, or negative to count back from the latest element.
  int resolve(int index, size_t count, const char* kind) {
    const int64_t resolved = index > 0 ? int64_t{index} - 1 : static_cast<int64_t>(count) + index;
    if (index == 0 || resolved < 0)
      fail(std::string("invalid ") + kind + " index " + std::to_string(index));
    return static_cast<int>(resolved);
  }

  void face(ObjData* out) {
    int vertices[4] = {-1, -1, -1, -1}, uvs[4] = {-1, -1, -1, -1};
    int corners = 0;
    for (;;) {
      skip_blanks();
      if (cursor_ == end_ || *cursor_ == '\n' || *cursor_ == '\r' || *cursor_ == '#') break;
      if (corners == 4)
        fail("face with more than 4 corners (FaceKit faces are quads and triangles)");
      vertices[corners] = resolve(integer("bad face corner"), out->positions.size() / 3, "vertex");
      if (cursor_ < end_ && *cursor_ == '/') {
        ++cursor_;
        if (cursor_ < end_ && *cursor_ != '/') {
          uvs[corners] = resolve(integer("bad face texture index"), out->uvs.size() / 2, "uv");
        }
        if (cursor_ < end_ && *cursor_ == '/') {
          ++cursor_;
          while (cursor_ < end_ && (*cursor_ == '-' || (*cursor_ >= '0' && *cursor_ <= '9'))) {
            ++cursor_;  // the normal index: FaceKit has no normals we need
          }
        }
      }
      ++corners;
    }
    if (corners < 3) fail("face with " + std::to_string(corners) + " corners");
    out->face_vertices.insert(out->face_vertices.end(), vertices, vertices + 4);
    out->face_uvs.insert(out->face_uvs.end(), uvs, uvs + 4);
  }

  const char* cursor_;
  const char* end_;
  const std::string& name_;
  int line_ = 1;
};

using RowMajorX3d = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

Eigen::MatrixX3d positions_matrix(const std::vector<double>& positions) {
  return Eigen::Map<const RowMajorX3d>(positions.data(),
                                       static_cast<Eigen::Index>(positions.size() / 3), 3);
}

// One identity or expression OBJ (full or v-lines only) minus the neutral.
Eigen::MatrixX3d read_mode(const fs::path& path, const Eigen::MatrixX3d& neutral) {
  const std::string name = path.filename().string();
  // Per-thread buffers reused across files: fresh ~1 MB buffers per file would pay a page fault
  // per 4 KB each time, a large share of the folder's read time.
  thread_local std::string text;
  thread_local ObjData data;
  io::read_file_bytes(path.string(), &text);
  data.positions.clear();
  data.positions.reserve(static_cast<size_t>(neutral.rows()) * 3);
  ObjParser(text, name).parse(/*with_faces=*/false, &data);
  const size_t count = data.positions.size() / 3;
  if (count != static_cast<size_t>(neutral.rows())) {
    throw Error("'" + path.string() + "' has " + std::to_string(count) + " vertices but " +
                std::string(kNeutralStem) + ".obj has " + std::to_string(neutral.rows()) +
                ": every mode OBJ must list the neutral's vertices in the same order");
  }
  Eigen::MatrixX3d mode = positions_matrix(data.positions) - neutral;
  if (!mode.allFinite()) throw Error("'" + path.string() + "' has non-finite coordinates");
  return mode;
}

std::string lowercase(std::string text) {
  for (char& c : text) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return text;
}

// "identity042" -> 42; -1 when the stem is not identity followed by digits only.
int identity_number(const std::string& stem) {
  constexpr std::string_view kPrefix = "identity";
  if (stem.size() <= kPrefix.size() || stem.compare(0, kPrefix.size(), kPrefix) != 0) return -1;
  int number = 0;
  const char* first = stem.data() + kPrefix.size();
  const char* last = stem.data() + stem.size();
  const auto [stop, error] = std::from_chars(first, last, number);
  return error == std::errc() && stop == last && *first != '-' && *first != '+' ? number : -1;
}

struct FolderListing {
  fs::path folder;
  fs::path neutral;
  std::vector<std::pair<int, fs::path>> identities;  // by number
  std::map<std::string, fs::path> expressions;       // by name (sorted)
};

fs::path resolve_folder(const std::string& folder) {
  const fs::path given(folder);
  std::error_code ec;
  const std::string neutral_file = std::string(kNeutralStem) + ".obj";
  if (fs::is_regular_file(given / neutral_file, ec)) return given;
  // The repository root as cloned from ICT-VGL/ICT-FaceKit holds the model in FaceXModel/.
  if (fs::is_regular_file(given / "FaceXModel" / neutral_file, ec)) return given / "FaceXModel";
  if (!fs::is_directory(given, ec)) {
    throw Error("ICT-FaceKit folder '" + folder + "' does not exist");
  }
  throw Error("'" + folder + "' is not an ICT-FaceKit FaceXModel folder: " + neutral_file +
              " is missing (get ICT-VGL/ICT-FaceKit and point at its FaceXModel folder)");
}

FolderListing list_folder(const std::string& folder) {
  FolderListing listing;
  listing.folder = resolve_folder(folder);
  std::error_code ec;
  for (const fs::directory_entry& entry : fs::directory_iterator(listing.folder, ec)) {
    if (!entry.is_regular_file(ec) || lowercase(entry.path().extension().string()) != ".obj") {
      continue;
    }
    const std::string stem = entry.path().stem().string();
    if (stem == kNeutralStem) {
      listing.neutral = entry.path();
    } else if (const int number = identity_number(stem); number >= 0) {
      listing.identities.emplace_back(number, entry.path());
    } else {
      listing.expressions.emplace(stem, entry.path());
    }
  }
  if (ec) throw Error("cannot list '" + listing.folder.string() + "': " + ec.message());
  std::sort(listing.identities.begin(), listing.identities.end());
  return listing;
}

std::string join(const std::vector<std::string>& names) {
  std::string text;
  for (const std::string& name : names) text += (text.empty() ? "" : ", ") + name;
  return text;
}

// vertex_indices.json: integer lists become vertex_sets; "expressions" is the model's own set.
void read_indices_json(const fs::path& path, FaceKit* kit,
                       std::optional<std::vector<std::string>>* json_expressions) {
  nlohmann::json json;
  try {
    json = nlohmann::json::parse(io::read_file_bytes(path.string()));
  } catch (const nlohmann::json::exception& e) {
    throw Error("'" + path.string() + "' is not valid JSON: " + e.what());
  }
  if (!json.is_object()) throw Error("'" + path.string() + "' should hold a JSON object");
  const int vertex_count = static_cast<int>(kit->neutral.rows());
  for (const auto& [key, value] : json.items()) {
    if (!value.is_array()) continue;
    if (key == "expressions") {
      std::vector<std::string> names;
      for (const auto& name : value) {
        if (!name.is_string())
          throw Error("'" + path.string() + "': \"expressions\" must be names");
        names.push_back(name.get<std::string>());
      }
      *json_expressions = std::move(names);
      continue;
    }
    if (value.empty() || !std::all_of(value.begin(), value.end(),
                                      [](const auto& v) { return v.is_number_integer(); })) {
      continue;  // other lists (e.g. "incompatibilities") carry no vertex indices
    }
    // idx_to_rigid_landmark_idx points into the 68 landmarks; the other lists hold vertices.
    const bool is_landmark_list = key == "idx_to_rigid_landmark_idx";
    const int64_t limit = is_landmark_list ? 68 : vertex_count;
    Eigen::VectorXi indices(static_cast<Eigen::Index>(value.size()));
    for (size_t i = 0; i < value.size(); ++i) {
      const int64_t index = value[i].get<int64_t>();
      if (index < 0 || index >= limit) {
        throw Error("'" + path.string() + "': \"" + key + "\" holds " + std::to_string(index) +
                    ", outside 0.." + std::to_string(limit - 1));
      }
      indices[static_cast<Eigen::Index>(i)] = static_cast<int>(index);
    }
    kit->vertex_sets[key] = std::move(indices);
  }
}

std::vector<std::string> choose_expressions(
    const FolderListing& listing, const FaceKitOptions& options,
    const std::optional<std::vector<std::string>>& json_expressions) {
  std::vector<std::string> available;
  for (const auto& [name, path] : listing.expressions) available.push_back(name);
  std::vector<std::string> chosen;
  if (options.expressions) {
    chosen = *options.expressions;
    std::set<std::string> seen;
    for (const std::string& name : chosen) {
      if (!listing.expressions.count(name)) {
        throw Error("unknown expression '" + name + "' in '" + listing.folder.string() +
                    "'; available: " + join(available));
      }
      if (!seen.insert(name).second) throw Error("expression '" + name + "' is asked for twice");
    }
  } else if (json_expressions) {
    chosen = *json_expressions;
    for (const std::string& name : chosen) {
      if (!listing.expressions.count(name)) {
        throw Error(std::string(kIndicesJson) + " in '" + listing.folder.string() +
                    "' lists expression '" + name + "' but " + name + ".obj is missing");
      }
    }
    std::sort(chosen.begin(), chosen.end());
    chosen.erase(std::unique(chosen.begin(), chosen.end()), chosen.end());
  } else {
    chosen = available;
  }
  return chosen;
}

}  // namespace

std::vector<std::string> list_facekit_expressions(const std::string& folder) {
  std::vector<std::string> names;
  for (const auto& [name, path] : list_folder(folder).expressions) names.push_back(name);
  return names;
}

FaceKit read_facekit(const std::string& folder, const FaceKitOptions& options) {
  const FolderListing listing = list_folder(folder);
  FaceKit kit;
  kit.folder = listing.folder.string();

  // The neutral: positions, UVs and faces.
  {
    const std::string text = io::read_file_bytes(listing.neutral.string());
    ObjData data;
    ObjParser(text, listing.neutral.filename().string()).parse(/*with_faces=*/true, &data);
    kit.neutral = positions_matrix(data.positions);
    const Eigen::Index face_count = static_cast<Eigen::Index>(data.face_vertices.size() / 4);
    if (kit.neutral.rows() == 0 || face_count == 0) {
      throw Error("'" + listing.neutral.string() +
                  "' needs vertices and faces: the neutral must be the full OBJ");
    }
    if (!kit.neutral.allFinite()) {
      throw Error("'" + listing.neutral.string() + "' has non-finite coordinates");
    }
    using RowMajorX4i = Eigen::Matrix<int, Eigen::Dynamic, 4, Eigen::RowMajor>;
    using RowMajorX2d = Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>;
    kit.faces = Eigen::Map<const RowMajorX4i>(data.face_vertices.data(), face_count, 4);
    kit.face_uvs = Eigen::Map<const RowMajorX4i>(data.face_uvs.data(), face_count, 4);
    kit.uvs = Eigen::Map<const RowMajorX2d>(data.uvs.data(),
                                            static_cast<Eigen::Index>(data.uvs.size() / 2), 2);
    if (kit.faces.maxCoeff() >= kit.neutral.rows()) {
      throw Error("'" + listing.neutral.string() + "': a face refers to vertex " +
                  std::to_string(kit.faces.maxCoeff() + 1) + " but there are " +
                  std::to_string(kit.neutral.rows()) + " vertices");
    }
    if (kit.face_uvs.maxCoeff() >= kit.uvs.rows()) {
      throw Error("'" + listing.neutral.string() + "': a face refers to texture coordinate " +
                  std::to_string(kit.face_uvs.maxCoeff() + 1) + " but there are " +
                  std::to_string(kit.uvs.rows()));
    }
  }

  std::optional<std::vector<std::string>> json_expressions;
  const fs::path json_path = listing.folder / kIndicesJson;
  std::error_code ec;
  if (fs::is_regular_file(json_path, ec)) read_indices_json(json_path, &kit, &json_expressions);
  const auto json_landmarks = kit.vertex_sets.find("idx_to_landmark_verts");
  const bool json_has_landmarks = json_landmarks != kit.vertex_sets.end();
  if (kit.neutral.rows() == kIctVertexCount) {
    kit.landmarks68 = Eigen::Map<const Eigen::VectorXi>(kIctLandmarks68, 68);
    if (json_has_landmarks && json_landmarks->second != kit.landmarks68) {
      throw Error("'" + json_path.string() +
                  "': idx_to_landmark_verts disagrees with the ICT-FaceKit README's 68 landmarks");
    }
    kit.landmarks68(ibug::kNoseTip) = kIctPronasale;
  } else if (json_has_landmarks && json_landmarks->second.size() == 68) {
    kit.landmarks68 = json_landmarks->second;  // another topology that defines its own landmarks
  }

  // Identity modes: identity000 .. identity{K-1}, contiguous so the PCA order is unambiguous.
  const int found = static_cast<int>(listing.identities.size());
  for (int i = 0; i < found; ++i) {
    if (listing.identities[i].first != i) {
      char missing[32];
      std::snprintf(missing, sizeof missing, "identity%03d.obj", i);
      throw Error("identity modes in '" + kit.folder +
                  "' are not numbered from 0 without gaps: " + missing + " is missing before " +
                  listing.identities[i].second.filename().string());
    }
  }
  if (options.identity_mode_count < -1) {
    throw Error("identity mode count must be -1 (all) or at least 0, got " +
                std::to_string(options.identity_mode_count));
  }
  if (options.identity_mode_count > found) {
    throw Error("asked for " + std::to_string(options.identity_mode_count) +
                " identity modes but '" + kit.folder + "' holds " + std::to_string(found));
  }
  const int identity_count = options.identity_mode_count < 0 ? found : options.identity_mode_count;
  kit.expression_names = choose_expressions(listing, options, json_expressions);

  std::vector<fs::path> mode_files;
  for (int i = 0; i < identity_count; ++i) {
    mode_files.push_back(listing.identities[i].second);
    kit.identity_names.push_back(listing.identities[i].second.stem().string());
  }
  for (const std::string& name : kit.expression_names) {
    mode_files.push_back(listing.expressions.at(name));
  }

  // Parse the mode files in parallel; exceptions may not leave an OpenMP region, so each file
  // keeps its message and the first one (in file order) is thrown afterwards.
  const int file_count = static_cast<int>(mode_files.size());
  std::vector<Eigen::MatrixX3d> modes(mode_files.size());
  std::vector<std::string> errors(mode_files.size());
#pragma omp parallel for schedule(dynamic, 1)
  for (int i = 0; i < file_count; ++i) {
    try {
      modes[i] = read_mode(mode_files[i], kit.neutral);
    } catch (const std::exception& e) {
      errors[i] = e.what();
    }
  }
  for (const std::string& error : errors) {
    if (!error.empty()) throw Error(error);
  }
  kit.identity_modes.assign(std::make_move_iterator(modes.begin()),
                            std::make_move_iterator(modes.begin() + identity_count));
  kit.expression_modes.assign(std::make_move_iterator(modes.begin() + identity_count),
                              std::make_move_iterator(modes.end()));
  return kit;
}

}  // namespace tsplinemm::model
