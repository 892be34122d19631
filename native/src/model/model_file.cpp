#include "tsplinemm/model/model_file.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <future>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <string_view>
#include <vector>

#define XXH_INLINE_ALL
#include <xxhash.h>

#include "tsplinemm/core/error.h"
#include "tsplinemm/io/files.h"
#include "tsplinemm/io/mapped_file.h"

namespace tsplinemm::model {
namespace {

constexpr char kMagic[8] = {'T', 'S', 'M', 'M', 'O', 'D', 'E', 'L'};
constexpr size_t kPrefix = 8 + 4 + 8;
constexpr uint64_t kMaxHeader = 64ull << 20;

// Format version 1's checksum: FNV-1a, byte by byte (some 1.3 ns a byte: 70 ms for a 53 MB file).
uint64_t fnv1a(std::string_view data) {
  uint64_t h = 1469598103934665603ull;
  for (const char c : data) {
    h ^= static_cast<unsigned char>(c);
    h *= 1099511628211ull;
  }
  return h;
}

// Version 2's: XXH64 with seed 0 (Debian's libxxhash-dev, inlined from its header: no library
// to link), four independent lanes over 32-byte stripes: some 0.1 ns a byte.
uint64_t xxh64(std::string_view data) {
  return XXH64(data.data(), data.size(), 0);
}

template <class T>
void put(std::string& out, T value) {
  char bytes[sizeof(T)];
  std::memcpy(bytes, &value, sizeof(T));  // the formats' hosts are little endian (x86, ARM)
  out.append(bytes, sizeof(T));
}

template <class T>
T get(std::string_view in, size_t at) {
  T value;
  std::memcpy(&value, in.data() + at, sizeof(T));
  return value;
}

template <class Scalar>
const char* dtype_name() {
  return std::is_same_v<Scalar, double> ? "f8" : std::is_same_v<Scalar, float> ? "f4" : "i4";
}

// Collects arrays as (name, dtype, shape, row-major bytes).
struct Writer {
  nlohmann::json table = nlohmann::json::array();
  std::string data;

  template <class Derived>
  void add(const std::string& name, const Eigen::DenseBase<Derived>& a) {
    using Scalar = typename Derived::Scalar;
    static_assert(std::is_same_v<Scalar, double> || std::is_same_v<Scalar, float> ||
                  std::is_same_v<Scalar, int>);
    const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm = a;
    while (data.size() % 8) data.push_back('\0');
    const size_t nbytes = sizeof(Scalar) * rm.size();
    table.push_back({{"name", name},
                     {"dtype", dtype_name<Scalar>()},
                     {"shape", {rm.rows(), rm.cols()}},
                     {"offset", data.size()},
                     {"nbytes", nbytes}});
    data.append(reinterpret_cast<const char*>(rm.data()), nbytes);
  }
};

// Every array the loader reads: its dtype and column count (0: any). The whole table is checked
// against the file before the first array is allocated, so a lying header costs nothing.
struct ArraySpec {
  const char* name;
  const char* dtype;  // "f8", "f4" or "i4"
  int64_t cols;
};
constexpr ArraySpec kArrays[] = {
    {"tmesh_domain", "f8", 4},      {"tmesh_cells", "f8", 4},      {"tmesh_cell_depth", "i4", 1},
    {"tmesh_knots", "f8", 2},       {"tmesh_knot_s", "f8", 5},     {"tmesh_knot_t", "f8", 5},
    {"tmesh_copy_of", "i4", 1},     {"tmesh_edges", "i4", 2},      {"mean", "f8", 3},
    {"identity_basis", "f8", 0},    {"expression_basis", "f8", 0}, {"shape_unit", "i4", 1},
    {"template_faces", "i4", 4},    {"template_params", "f8", 2},  {"template_vertex_ids", "i4", 1},
    {"landmark_vertices", "i4", 1}, {"landmark_params", "f8", 2}};
// Optional arrays of the model itself, read when the table has them (older files do not).
constexpr ArraySpec kOptionalArrays[] = {{"interior_vertices", "i4", 1},
                                         {"lip_seam_vertices", "i4", 1}};
// The optional "head" block (head_parts.h), read when the header has "head": float32 positions
// and modes keep it to a few MB.
constexpr ArraySpec kHeadArrays[] = {{"head_vertex_begin", "i4", 1},
                                     {"head_face_begin", "i4", 1},
                                     {"head_neutral", "f4", 3},
                                     {"head_faces", "i4", 4},
                                     {"head_uvs", "f4", 2},
                                     {"head_face_uvs", "i4", 4},
                                     {"head_rigid_ranges", "i4", 2},
                                     {"head_identity_modes", "f4", 0},
                                     {"head_expression_deltas", "f4", 0}};
// Eigen sizes become int counts in the model's accessors.
constexpr int64_t kMaxDimension = std::numeric_limits<int>::max();
// Nesting beyond this is no model header; the limit keeps dump() and friends off deep recursion.
constexpr int kMaxHeaderDepth = 32;

struct ArrayEntry {
  int64_t rows = 0, cols = 0;
  uint64_t offset = 0, nbytes = 0;
};

// A JSON integer, refusing floats (1e300 would overflow the cast), strings and negatives.
uint64_t header_count(const nlohmann::json& entry, const char* key, const std::string& where) {
  const auto it = entry.find(key);
  if (it == entry.end() || !it->is_number_unsigned())
    throw Error(where + ": '" + key + "' is not a non-negative whole number");
  return it->get<uint64_t>();
}

// Checks one table entry against the spec and the data region [0, span) without allocating.
ArrayEntry check_entry(const nlohmann::json& entry, const ArraySpec& spec, uint64_t span,
                       const std::string& what) {
  const std::string where = what + ": array '" + spec.name + "'";
  if (!entry.is_object()) throw Error(where + " has a malformed table entry");
  const auto dtype = entry.find("dtype");
  const std::string wanted = spec.dtype;
  if (dtype == entry.end() || !dtype->is_string() || dtype->get<std::string>() != wanted)
    throw Error(where + " does not have type " + wanted);
  const auto shape = entry.find("shape");
  if (shape == entry.end() || !shape->is_array() || shape->size() != 2 ||
      !(*shape)[0].is_number_unsigned() || !(*shape)[1].is_number_unsigned())
    throw Error(where + " does not have a 2-D shape of non-negative whole numbers");
  ArrayEntry e;
  const uint64_t rows = (*shape)[0].get<uint64_t>(), cols = (*shape)[1].get<uint64_t>();
  if (rows > kMaxDimension || cols > kMaxDimension)
    throw Error(where + " claims " + std::to_string(rows) + " x " + std::to_string(cols) +
                " values, more than this reader supports");
  e.rows = static_cast<int64_t>(rows);
  e.cols = static_cast<int64_t>(cols);
  if (spec.cols != 0 && e.cols != spec.cols)
    throw Error(where + " has " + std::to_string(e.cols) + " columns, expected " +
                std::to_string(spec.cols));
  e.offset = header_count(entry, "offset", where);
  e.nbytes = header_count(entry, "nbytes", where);
  uint64_t expected = 0;
  if (__builtin_mul_overflow(rows, cols, &expected) ||
      __builtin_mul_overflow(expected, wanted == "f8" ? 8u : 4u, &expected) || expected != e.nbytes)
    throw Error(where + ": its shape and byte count disagree (corrupt file)");
  if (e.offset > span || e.nbytes > span - e.offset)
    throw Error(where + " does not fit in the file (truncated or corrupt)");
  return e;
}

struct Reader {
  std::string_view bytes;
  size_t data_begin;
  std::map<std::string, ArrayEntry> entries;

  template <class Scalar>
  Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> get_array(const std::string& name) const {
    const ArrayEntry& e = entries.at(name);  // present: check_table looked every name up
    Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm(e.rows, e.cols);
    if (e.nbytes) std::memcpy(rm.data(), bytes.data() + data_begin + e.offset, e.nbytes);
    return rm;
  }
};

// The array table: every array the loader needs (and the head block's when `with_head`), each
// checked to fit, before any is read.
std::map<std::string, ArrayEntry> check_table(const nlohmann::json& header, uint64_t span,
                                              const std::string& what, bool with_head) {
  const auto arrays = header.find("arrays");
  if (arrays == header.end() || !arrays->is_array())
    throw Error(what + " has no array table: is it a tsplinemm model?");
  std::map<std::string, const nlohmann::json*> by_name;
  for (const auto& entry : *arrays) {
    if (!entry.is_object() || !entry.contains("name") || !entry["name"].is_string())
      throw Error(what + " has an array table entry without a name");
    by_name[entry["name"].get<std::string>()] = &entry;
  }
  std::map<std::string, ArrayEntry> checked;
  const auto check = [&](const ArraySpec& spec) {
    const auto it = by_name.find(spec.name);
    if (it == by_name.end())
      throw Error(what + " has no array '" + spec.name + "': is it a tsplinemm model?");
    checked[spec.name] = check_entry(*it->second, spec, span, what);
  };
  for (const ArraySpec& spec : kArrays) check(spec);
  for (const ArraySpec& spec : kOptionalArrays)
    if (by_name.count(spec.name)) check(spec);
  if (with_head)
    for (const ArraySpec& spec : kHeadArrays) check(spec);
  return checked;
}

std::vector<std::string> header_names(const nlohmann::json& header, const char* key,
                                      const std::string& what) {
  const auto it = header.find(key);
  if (it == header.end() || !it->is_array()) throw Error(what + " has no '" + key + "' list");
  std::vector<std::string> names;
  for (const auto& name : *it) {
    if (!name.is_string()) throw Error(what + ": '" + key + "' holds a non-string");
    names.push_back(name.get<std::string>());
  }
  return names;
}

}  // namespace

void add_head(Writer& w, const HeadParts& h) {
  w.add("head_vertex_begin", h.vertex_begin);
  w.add("head_face_begin", h.face_begin);
  w.add("head_neutral", h.neutral.cast<float>());
  w.add("head_faces", h.faces);
  w.add("head_uvs", h.uvs.cast<float>());
  w.add("head_face_uvs", h.face_uvs);
  w.add("head_rigid_ranges", h.rigid_ranges);
  w.add("head_identity_modes", h.identity_modes);
  w.add("head_expression_deltas", h.expression_deltas);
}

// The head block (its arrays checked to fit by check_table); a newer block version is refused.
HeadParts read_head(const Reader& r, const nlohmann::json& block, const std::string& what) {
  if (!block.is_object() || !block.contains("version") || !block["version"].is_number_unsigned())
    throw Error(what + " has a malformed head block");
  const uint64_t version = block["version"].get<uint64_t>();
  if (version > static_cast<uint64_t>(kHeadPartsVersion))
    throw Error(what + " has a head block of version " + std::to_string(version) +
                "; this build reads version " + std::to_string(kHeadPartsVersion) +
                ": upgrade tsplinemm");
  HeadParts h;
  h.names = header_names(block, "names", what + "'s head block");
  h.vertex_begin = r.get_array<int>("head_vertex_begin");
  h.face_begin = r.get_array<int>("head_face_begin");
  h.neutral = r.get_array<float>("head_neutral").cast<double>();
  h.faces = r.get_array<int>("head_faces");
  h.uvs = r.get_array<float>("head_uvs").cast<double>();
  h.face_uvs = r.get_array<int>("head_face_uvs");
  h.rigid_ranges = r.get_array<int>("head_rigid_ranges");
  h.identity_modes = r.get_array<float>("head_identity_modes");
  h.expression_deltas = r.get_array<float>("head_expression_deltas");
  return h;
}

// The optional "operators" block: {"key", "names"} and an f8 array operators_<name> per name.
constexpr const char* kOperatorPrefix = "operators_";

std::vector<std::string> operator_names(const nlohmann::json& block, const std::string& what) {
  if (!block.is_object() || !block.contains("key") || !block["key"].is_string())
    throw Error(what + " has a malformed operators block");
  return header_names(block, "names", what + "'s operators block");
}

// `file` (not null: LoadOptions::map_operators) holds the bytes: the arrays are views into it.
StoredOperators read_operators(const nlohmann::json& header, const nlohmann::json& block,
                               uint64_t span, const Reader& r, const std::string& what,
                               const std::shared_ptr<const void>& file) {
  StoredOperators o;
  o.key = block["key"].get<std::string>();
  const auto& arrays = header["arrays"];
  for (const std::string& name : operator_names(block, what)) {
    const std::string full = kOperatorPrefix + name;
    const auto entry = std::find_if(arrays.begin(), arrays.end(),
                                    [&](const nlohmann::json& e) { return e["name"] == full; });
    if (entry == arrays.end()) throw Error(what + " has no array '" + full + "'");
    const ArraySpec spec{full.c_str(), "f8", 0};
    const ArrayEntry e = check_entry(*entry, spec, span, what);
    const char* at = r.bytes.data() + r.data_begin + e.offset;
    // (Read in place only as one column: a row-major array of several is another layout.)
    if (file && e.cols == 1 && reinterpret_cast<uintptr_t>(at) % alignof(double) == 0) {
      const auto view = o.views.emplace(
          name, Eigen::Map<const Eigen::MatrixXd>(reinterpret_cast<const double*>(at), e.rows, 1));
      if (!view.first->second.allFinite())
        throw Error(what + " is inconsistent: non-finite operators");
      continue;
    }
    Reader one{r.bytes, r.data_begin, {{full, e}}};
    o.arrays[name] = one.get_array<double>(full);
    if (!o.arrays[name].allFinite()) throw Error(what + " is inconsistent: non-finite operators");
  }
  if (!o.views.empty()) o.file = file;
  return o;
}

std::string serialise_model(const Model& m) {
  const auto& t = m.tmesh;
  Writer w;
  Eigen::MatrixXd domain(1, 4);
  domain << t.domain.s0, t.domain.t0, t.domain.s1, t.domain.t1;
  Eigen::MatrixXd cells(t.cells.size(), 4);
  for (size_t i = 0; i < t.cells.size(); ++i)
    cells.row(i) << t.cells[i].s0, t.cells[i].t0, t.cells[i].s1, t.cells[i].t1;
  Eigen::VectorXi depth =
      Eigen::Map<const Eigen::VectorXi>(t.cell_depth.data(), t.cell_depth.size());
  w.add("tmesh_domain", domain);
  w.add("tmesh_cells", cells);
  w.add("tmesh_cell_depth", depth);
  w.add("tmesh_knots", t.knots);
  w.add("tmesh_knot_s", t.knot_s);
  w.add("tmesh_knot_t", t.knot_t);
  w.add("tmesh_copy_of", t.copy_of);
  w.add("tmesh_edges", t.edges);
  w.add("mean", m.mean);
  w.add("identity_basis", m.identity_basis);
  w.add("expression_basis", m.expression_basis);
  w.add("shape_unit", m.shape_unit);
  w.add("template_faces", m.template_faces);
  w.add("template_params", m.template_params);
  w.add("template_vertex_ids", m.template_vertex_ids);
  w.add("landmark_vertices", m.landmark_vertices);
  w.add("landmark_params", m.landmark_params);
  if (m.interior_vertices.size()) w.add("interior_vertices", m.interior_vertices);
  if (m.lip_seam_vertices.size()) w.add("lip_seam_vertices", m.lip_seam_vertices);
  if (m.head) add_head(w, *m.head);
  if (m.operators) {
    for (const auto& [name, array] : m.operators->arrays) w.add(kOperatorPrefix + name, array);
    for (const auto& [name, array] : m.operators->views) w.add(kOperatorPrefix + name, array);
  }

  nlohmann::json header;
  header["arrays"] = w.table;
  header["identity_names"] = m.identity_names;
  header["expression_names"] = m.expression_names;
  header["shape_unit_names"] = shape_unit_names();
  if (m.head) header["head"] = {{"version", kHeadPartsVersion}, {"names", m.head->names}};
  if (m.operators) {
    std::vector<std::string> names;
    for (const auto& entry : m.operators->arrays) names.push_back(entry.first);
    for (const auto& entry : m.operators->views) names.push_back(entry.first);
    header["operators"] = {{"key", m.operators->key}, {"names", names}};
  }
  header["metadata"] =
      m.metadata_json.empty() ? nlohmann::json::object() : nlohmann::json::parse(m.metadata_json);
  // Spaces after the header put the data region on an 8-byte boundary: its f8 arrays can be
  // read in place (LoadOptions::map_operators).
  std::string text = header.dump();
  text.append((8 - (kPrefix + text.size()) % 8) % 8, ' ');
  std::string out(kMagic, 8);
  put<uint32_t>(out, kModelFileVersion);
  put<uint64_t>(out, text.size());
  out += text;
  out += w.data;
  put<uint64_t>(out, model_file_checksum(out, kModelFileVersion));
  return out;
}

void save_model(const Model& model, const std::string& path) {
  io::write_file_atomically(path, serialise_model(model));
}

uint64_t model_file_checksum(std::string_view body, unsigned version) {
  return version <= 1 ? fnv1a(body) : xxh64(body);
}

namespace {

Model parse_model_body(std::string_view bytes, uint64_t header_size, const std::string& what,
                       const LoadOptions& options, const std::shared_ptr<const void>& file) {
  nlohmann::json header;
  try {
    const auto limit_depth = [&](int depth, nlohmann::json::parse_event_t, nlohmann::json&) {
      if (depth > kMaxHeaderDepth)
        throw Error("nested deeper than " + std::to_string(kMaxHeaderDepth));
      return true;
    };
    header = nlohmann::json::parse(bytes.begin() + kPrefix, bytes.begin() + kPrefix + header_size,
                                   limit_depth);
  } catch (const std::exception& e) {
    throw Error(what + " has an unreadable header: " + e.what());
  }
  if (!header.is_object()) throw Error(what + " has a header that is not a JSON object");
  const size_t data_begin = kPrefix + header_size, data_end = bytes.size() - 8;
  const auto head_block = header.find("head");
  const bool with_head = options.head && head_block != header.end();
  const Reader r{bytes, data_begin, check_table(header, data_end - data_begin, what, with_head)};
  // The operators block (24 MB for the default model) is copied on a thread of its own while the
  // model's arrays are read and checked; its errors still come after theirs.
  const auto block = header.find("operators");
  std::future<StoredOperators> operators;
  if (block != header.end())
    operators = std::async(std::launch::async, [&] {
      return read_operators(header, *block, data_end - data_begin, r, what, file);
    });

  Model m;
  const Eigen::MatrixXd domain = r.get_array<double>("tmesh_domain");
  if (domain.rows() != 1) throw Error(what + ": bad T-mesh domain");
  auto& t = m.tmesh;
  t.domain = {domain(0), domain(1), domain(2), domain(3)};
  const Eigen::MatrixXd cells = r.get_array<double>("tmesh_cells");
  if (cells.rows() == 0) throw Error(what + ": bad T-mesh cells");
  for (int i = 0; i < cells.rows(); ++i)
    t.cells.push_back({cells(i, 0), cells(i, 1), cells(i, 2), cells(i, 3)});
  const Eigen::MatrixXi depth = r.get_array<int>("tmesh_cell_depth");
  t.cell_depth.assign(depth.data(), depth.data() + depth.size());
  t.knots = r.get_array<double>("tmesh_knots");
  t.knot_s = r.get_array<double>("tmesh_knot_s");
  t.knot_t = r.get_array<double>("tmesh_knot_t");
  t.copy_of = r.get_array<int>("tmesh_copy_of");
  t.edges = r.get_array<int>("tmesh_edges");
  m.mean = r.get_array<double>("mean");
  m.identity_basis = r.get_array<double>("identity_basis");
  m.expression_basis = r.get_array<double>("expression_basis");
  m.shape_unit = r.get_array<int>("shape_unit");
  m.template_faces = r.get_array<int>("template_faces");
  m.template_params = r.get_array<double>("template_params");
  m.template_vertex_ids = r.get_array<int>("template_vertex_ids");
  m.landmark_vertices = r.get_array<int>("landmark_vertices");
  m.landmark_params = r.get_array<double>("landmark_params");
  if (r.entries.count("interior_vertices"))
    m.interior_vertices = r.get_array<int>("interior_vertices");
  if (r.entries.count("lip_seam_vertices"))
    m.lip_seam_vertices = r.get_array<int>("lip_seam_vertices");
  m.identity_names = header_names(header, "identity_names", what);
  m.expression_names = header_names(header, "expression_names", what);
  const auto metadata = header.find("metadata");
  m.metadata_json = metadata == header.end() ? "{}" : metadata->dump();

  // Consistency: shapes and indices must agree before anyone indexes with them.
  const int64_t n = m.tmesh.knots.rows();
  const int64_t v = m.template_params.rows();
  auto require = [&](bool ok, const char* msg) {
    if (!ok) throw Error(what + " is inconsistent: " + msg);
  };
  require(n > 0, "T-mesh knots");
  require(m.tmesh.knot_s.rows() == n && m.tmesh.knot_t.rows() == n, "knot vectors");
  require(m.tmesh.copy_of.size() == n && m.shape_unit.size() == n, "per-control-point arrays");
  require(m.mean.rows() == n, "mean control points");
  require(m.identity_basis.rows() == 3 * n || m.identity_basis.cols() == 0, "identity basis");
  require(m.expression_basis.rows() == 3 * n || m.expression_basis.cols() == 0, "expression basis");
  require(static_cast<int64_t>(m.identity_names.size()) == m.identity_basis.cols(),
          "identity names");
  require(static_cast<int64_t>(m.expression_names.size()) == m.expression_basis.cols(),
          "expression names");
  require(m.template_vertex_ids.size() == v, "template");
  require(m.landmark_vertices.size() == 68 && m.landmark_params.rows() == 68, "landmarks");
  require((m.shape_unit.array() >= 0).all() && (m.shape_unit.array() < kShapeUnitCount).all(),
          "shape-unit labels");
  // Corners 0..2 are vertices; corner 3 is a vertex or -1 (a triangle).
  require(m.template_faces.rows() == 0 ||
              ((m.template_faces.leftCols<3>().array() >= 0).all() &&
               (m.template_faces.col(3).array() >= -1).all() && m.template_faces.maxCoeff() < v),
          "template face indices");
  require(m.tmesh.edges.size() == 0 ||
              ((m.tmesh.edges.array() >= 0).all() && m.tmesh.edges.maxCoeff() < n),
          "T-mesh edges");
  require((m.tmesh.copy_of.array() >= -1).all() && m.tmesh.copy_of.maxCoeff() < n,
          "boundary copies");
  require((m.landmark_vertices.array() >= -1).all() && (m.landmark_vertices.array() < v).all(),
          "landmark vertices");
  require(m.interior_vertices.size() == 0 ||
              ((m.interior_vertices.array() >= 0).all() && (m.interior_vertices.array() < v).all()),
          "interior vertices");
  require(m.lip_seam_vertices.size() == 0 ||
              ((m.lip_seam_vertices.array() >= 0).all() && (m.lip_seam_vertices.array() < v).all()),
          "lip seam vertices");
  const auto finite_cells = [&] {
    for (const auto& c : t.cells)
      if (!std::isfinite(c.s0) || !std::isfinite(c.t0) || !std::isfinite(c.s1) ||
          !std::isfinite(c.t1))
        return false;
    return domain.allFinite();
  };
  require(m.tmesh.knots.allFinite() && m.tmesh.knot_s.allFinite() && m.tmesh.knot_t.allFinite() &&
              m.mean.allFinite() && finite_cells() && m.identity_basis.allFinite() &&
              m.expression_basis.allFinite() && m.template_params.allFinite() &&
              m.landmark_params.allFinite(),
          "non-finite values");
  if (operators.valid()) m.operators = operators.get();
  if (with_head) {
    m.head = read_head(r, *head_block, what);
    validate_head_parts(*m.head, static_cast<int>(v), m.identity_modes(), m.expression_modes(),
                        what);
  }
  return m;
}

// `file` holds `bytes` when the operators may be views into them (LoadOptions::map_operators).
Model parse_model_bytes(std::string_view bytes, const std::string& what, const LoadOptions& options,
                        const std::shared_ptr<const void>& file) {
  if (bytes.size() < kPrefix + 8 || std::memcmp(bytes.data(), kMagic, 8) != 0)
    throw Error(what +
                " is not a tsplinemm model (no TSMMODEL header); build one with "
                "`tsplinemm build-model`");
  // The version comes first: a newer layout may change everything after it.
  const uint32_t version = get<uint32_t>(bytes, 8);
  if (version > kModelFileVersion)
    throw Error(what + " was written by a newer tsplinemm (format version " +
                std::to_string(version) + "); this build reads version " +
                std::to_string(kModelFileVersion) + ": upgrade tsplinemm");
  if (version == 0) throw Error(what + " has an invalid format version 0");
  const uint64_t header_size = get<uint64_t>(bytes, 12);
  if (header_size > kMaxHeader || header_size > bytes.size() - kPrefix - 8)
    throw Error(what + " is truncated (its header runs past the end of the file)");
  // The checksum of a large file is computed on a thread of its own while its body is parsed
  // (the parser checks every size and index itself: the fuzzers feed it files with valid
  // checksums). A mismatch is the error either way, also when the parse fails.
  const uint64_t stored = get<uint64_t>(bytes, bytes.size() - 8);
  const std::string_view body = bytes.substr(0, bytes.size() - 8);
  constexpr size_t kAsyncChecksumBytes = 4u << 20;
  std::future<uint64_t> sum =
      std::async(body.size() >= kAsyncChecksumBytes ? std::launch::async : std::launch::deferred,
                 [body, version] { return model_file_checksum(body, version); });
  const auto check_sum = [&] {
    if (sum.get() != stored) throw Error(what + " is corrupt or truncated (checksum mismatch)");
  };
  Model m;
  try {
    m = parse_model_body(bytes, header_size, what, options, file);
  } catch (...) {
    check_sum();
    throw;
  }
  check_sum();
  return m;
}

}  // namespace

Model parse_model(std::string_view bytes, const std::string& what, const LoadOptions& options) {
  return parse_model_bytes(bytes, what, options, nullptr);
}

Model load_model(const std::string& path, const LoadOptions& options) {
  const auto file = std::make_shared<const io::MappedFile>(path);
  return parse_model_bytes(file->bytes(), "'" + path + "'", options,
                           options.map_operators ? file : nullptr);
}

}  // namespace tsplinemm::model
