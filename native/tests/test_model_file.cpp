// Model-file safety (model/model_file.h): a .tsmm file is data, and a lying one is refused with
// one clean tsplinemm::Error before anything is allocated for it. Each hostile file below keeps a
// valid checksum, so the checks behind it are what is tested.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include "../fuzz/model_checksum.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/model/model_file.h"
#include "tsplinemm/spline/tmesh.h"

namespace tsplinemm::model {
namespace {

// A valid 16-control-point model (one bicubic cell), one identity and one expression mode.
Model tiny_model() {
  Model m;
  m.tmesh = spline::regular_tmesh({0, 0, 1, 1}, 1, 1);
  const int n = m.tmesh.control_points();
  m.mean.resize(n, 3);
  m.mean << m.tmesh.knots, Eigen::VectorXd::LinSpaced(n, 0, 1);
  m.identity_basis = Eigen::MatrixXd::Constant(3 * n, 1, 0.01);
  m.expression_basis = Eigen::MatrixXd::Constant(3 * n, 1, -0.02);
  m.identity_names = {"identity000"};
  m.expression_names = {"jawOpen"};
  m.shape_unit = Eigen::VectorXi::Zero(n);
  m.template_faces.resize(1, 4);
  m.template_faces << 0, 1, 2, -1;
  m.template_params.resize(3, 2);
  m.template_params << 0.2, 0.2, 0.8, 0.2, 0.5, 0.8;
  m.template_vertex_ids = Eigen::VectorXi::LinSpaced(3, 0, 2);
  m.landmark_vertices = Eigen::VectorXi::Constant(68, -1);
  m.landmark_vertices[30] = 2;
  m.landmark_params = Eigen::MatrixX2d::Constant(68, 2, 0.5);
  m.metadata_json = R"({"source":"test_model_file"})";
  return m;
}

// The file's pieces: header JSON and the bytes around it (prefix, data + checksum).
struct Parts {
  nlohmann::json header;
  std::string data;  // array data, without the 8-byte checksum
};

Parts split(const std::string& file) {
  uint64_t header_size;
  std::memcpy(&header_size, file.data() + 12, 8);
  Parts p;
  p.header = nlohmann::json::parse(file.substr(20, header_size));
  p.data = file.substr(20 + header_size, file.size() - 20 - header_size - 8);
  return p;
}

// Reassembles a file with a (possibly edited) header and a correct checksum.
std::string join(const Parts& p, uint32_t version = kModelFileVersion) {
  std::string text = p.header.dump();
  text.append((8 - (20 + text.size()) % 8) % 8, ' ');  // as serialise_model pads it
  std::string out("TSMMODEL", 8);
  out.append(reinterpret_cast<const char*>(&version), 4);
  const uint64_t size = text.size();
  out.append(reinterpret_cast<const char*>(&size), 8);
  out += text + p.data + std::string(8, '\0');
  return fuzz::with_model_checksum(out);
}

nlohmann::json& array_entry(Parts& p, const std::string& name) {
  for (auto& e : p.header["arrays"])
    if (e["name"] == name) return e;
  throw std::runtime_error("no array " + name);
}

// parse_model(bytes) must throw tsplinemm::Error whose message contains `expected`.
void expect_refused(const std::string& bytes, const std::string& expected) {
  try {
    parse_model(bytes, "hostile.tsmm");
    ADD_FAILURE() << "accepted; expected an error containing: " << expected;
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find(expected), std::string::npos) << message;
    EXPECT_NE(message.find("hostile.tsmm"), std::string::npos) << message;
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
  }
}

TEST(ModelFile, RoundTripIsBitExactAndTheSplitterReassemblesIt) {
  const std::string bytes = serialise_model(tiny_model());
  const Model back = parse_model(bytes);
  EXPECT_EQ(back.control_points(), 16);
  EXPECT_EQ(back.template_vertices(), 3);
  EXPECT_EQ(serialise_model(back), bytes);
  EXPECT_EQ(join(split(bytes)), bytes);  // the helpers below edit exactly what they change
}

// Operators read in place (LoadOptions::map_operators) are views into the file, which stays
// mapped while any copy of the model holds them: the same values, written back as they were.
TEST(ModelFile, OperatorsReadInPlaceStayValidWithTheModel) {
  Model m = tiny_model();
  m.operators = StoredOperators{"test key", {}, {}, {}};
  m.operators->arrays["gram"] = Eigen::VectorXd::LinSpaced(37, -1.0, 2.0);
  m.operators->arrays["stamp"] = Eigen::VectorXd::Constant(3, 0.25);
  const std::string path = ::testing::TempDir() + "in_place.tsmm";
  save_model(m, path);
  const std::string bytes = serialise_model(m);
  uint64_t header_size;
  std::memcpy(&header_size, bytes.data() + 12, 8);
  EXPECT_EQ((20 + header_size) % 8, 0u);  // the data region starts 8-byte aligned
  std::optional<Model> copy;
  {
    const Model mapped = load_model(path, {true, true});
    ASSERT_TRUE(mapped.operators.has_value());
    EXPECT_TRUE(mapped.operators->arrays.empty());
    EXPECT_EQ(mapped.operators->views.size(), 2u);
    copy = mapped;
  }
  std::remove(path.c_str());  // (the mapping outlives the name)
  const auto gram = copy->operators->find("gram");
  ASSERT_TRUE(gram.has_value());
  EXPECT_EQ(Eigen::MatrixXd(*gram), m.operators->arrays["gram"]);
  EXPECT_FALSE(copy->operators->find("none").has_value());
  EXPECT_EQ(serialise_model(*copy), bytes);
  // Loaded as copies (the default), the same arrays own their values.
  save_model(m, path);
  const Model copied = load_model(path);
  std::remove(path.c_str());
  EXPECT_TRUE(copied.operators->views.empty());
  EXPECT_EQ(copied.operators->arrays.at("gram"), m.operators->arrays["gram"]);
}

// Version 2's checksum is XXH64 with seed 0: the reference library's values (libxxhash 0.8.1)
// for inputs that take each of its paths (no stripe; stripes with 8-, 4- and 1-byte tails).
TEST(ModelFile, ChecksumIsTheReferenceXxh64) {
  std::string bytes;
  for (int k = 0; k < 3; ++k)
    for (int c = 0; c < 256; ++c) bytes.push_back(static_cast<char>(c));
  bytes += "abcde";
  EXPECT_EQ(model_file_checksum("", 2), 0xef46db3751d8e999ull);
  EXPECT_EQ(model_file_checksum("a", 2), 0xd24ec4f1a98c6e5bull);
  EXPECT_EQ(model_file_checksum("abc", 2), 0x44bc2cf5ad770999ull);
  EXPECT_EQ(model_file_checksum(std::string(31, 'x'), 2), 0x60dd0d01083b99f0ull);
  EXPECT_EQ(model_file_checksum(std::string(32, 'y'), 2), 0x64da1f1d3495ce66ull);
  EXPECT_EQ(model_file_checksum(bytes, 2), 0x4d8cb6558d58cd89ull);
  EXPECT_EQ(model_file_checksum("a", 1), (1469598103934665603ull ^ 'a') * 1099511628211ull);
}

// A file of format version 1 (FNV-1a checksum, as earlier builds wrote them) still loads, and
// its checksum is checked by its own version's rule.
TEST(ModelFile, VersionOneFilesLoad) {
  const Parts p = split(serialise_model(tiny_model()));
  const std::string old = join(p, 1);
  uint64_t stored;
  std::memcpy(&stored, old.data() + old.size() - 8, 8);
  EXPECT_EQ(stored, model_file_checksum(std::string_view(old).substr(0, old.size() - 8), 1));
  const Model back = parse_model(old);
  EXPECT_EQ(back.control_points(), 16);
  EXPECT_EQ(serialise_model(back), serialise_model(tiny_model()));  // rewritten as version 2
  // Version 2 bytes ending in their FNV-1a sum are refused.
  std::string mixed = join(p, 2);
  const uint64_t fnv = model_file_checksum(std::string_view(mixed).substr(0, mixed.size() - 8), 1);
  std::memcpy(&mixed[mixed.size() - 8], &fnv, 8);
  expect_refused(mixed, "checksum mismatch");
}

TEST(ModelFile, FutureVersionSaysSoEvenWhenTheRestIsUnreadable) {
  std::string bytes = serialise_model(tiny_model());
  const uint32_t future = kModelFileVersion + 6;
  std::memcpy(&bytes[8], &future, 4);
  bytes.replace(20, 50, std::string(50, '\xff'));  // a newer layout need not look like ours
  expect_refused(bytes, "written by a newer tsplinemm (format version " + std::to_string(future) +
                            "); this build reads version " + std::to_string(kModelFileVersion) +
                            ": upgrade tsplinemm");
}

// Claims of 17 GB to 64 PB in a 6 KB file. Had the loader allocated before checking, this would
// end in std::bad_alloc, an ASan report or a read past the buffer, not in tsplinemm::Error.
TEST(ModelFile, HugeArraysInATinyFileAreRefusedBeforeAllocating) {
  const Parts original = split(serialise_model(tiny_model()));
  const uint64_t most = (uint64_t{1} << 31) - 1;  // the largest dimension the reader takes
  for (const auto& [name, rows, cols, size] :
       std::vector<std::tuple<std::string, uint64_t, uint64_t, int>>{
           {"mean", most, 3, 8},
           {"identity_basis", most, 1 << 22, 8},
           {"tmesh_knot_s", most, 5, 8},
           {"template_faces", most, 4, 4}}) {
    SCOPED_TRACE(name);
    Parts p = original;
    auto& e = array_entry(p, name);
    e["shape"] = {rows, cols};
    e["nbytes"] = rows * cols * size;
    expect_refused(join(p), "array '" + name + "' does not fit in the file");
  }
  Parts p = original;
  array_entry(p, "mean")["offset"] = ~uint64_t{0} - 7;  // offset + nbytes wraps past 2^64
  expect_refused(join(p), "array 'mean' does not fit in the file");
  std::string bytes = serialise_model(tiny_model());
  const uint64_t header = uint64_t{1} << 62;
  std::memcpy(&bytes[12], &header, 8);
  expect_refused(fuzz::with_model_checksum(bytes), "its header runs past the end of the file");
}

TEST(ModelFile, OverflowingSizeProductsAreCaught) {
  Parts p = split(serialise_model(tiny_model()));
  // 1824726041 x 1263665316 doubles are 2^64 + 32 bytes: a wrapping product would say 32.
  auto& e = array_entry(p, "identity_basis");
  e["shape"] = {1824726041ull, 1263665316ull};
  e["nbytes"] = 32;
  expect_refused(join(p), "array 'identity_basis': its shape and byte count disagree");
  e["shape"] = {uint64_t{1} << 31, uint64_t{1} << 31};  // 2^65 bytes wraps to 0
  e["nbytes"] = 0;
  expect_refused(join(p), "more than this reader supports");
}

TEST(ModelFile, NegativeAbsurdAndMistypedCountsAreRefused) {
  const Parts original = split(serialise_model(tiny_model()));
  const auto with = [&](const std::string& key, const nlohmann::json& value) {
    Parts p = original;
    array_entry(p, "mean")[key] = value;
    return join(p);
  };
  const std::string shape_error = "does not have a 2-D shape of non-negative whole numbers";
  expect_refused(with("shape", {-1, 3}), shape_error);
  expect_refused(with("shape", {16.0, 3}), shape_error);
  expect_refused(with("shape", {1e300, 3}), shape_error);
  expect_refused(with("shape", {"16", 3}), shape_error);
  expect_refused(with("shape", {48}), shape_error);
  expect_refused(with("shape", {16, 3, 1}), shape_error);
  expect_refused(with("shape", nullptr), shape_error);
  expect_refused(with("shape", {uint64_t{1} << 40, 3}), "more than this reader supports");
  expect_refused(with("shape", {16, 2}), "has 2 columns, expected 3");
  expect_refused(with("offset", -8), "'offset' is not a non-negative whole number");
  expect_refused(with("nbytes", 383.5), "'nbytes' is not a non-negative whole number");
  expect_refused(with("dtype", "f4"), "does not have type f8");
  Parts p = original;
  p.header["arrays"].erase(p.header["arrays"].begin());
  expect_refused(join(p), "has no array 'tmesh_domain'");
  p = original;
  p.header["arrays"] = "everything";
  expect_refused(join(p), "has no array table");
}

TEST(ModelFile, IndicesThatWouldBeUsedOutOfRangeAreRefused) {
  Model m = tiny_model();
  m.template_faces << 0, -1, 2, -1;  // -1 only means "triangle" in the 4th column
  expect_refused(serialise_model(m), "inconsistent: template face indices");
  m = tiny_model();
  m.landmark_vertices[30] = 3;  // there are 3 template vertices
  expect_refused(serialise_model(m), "inconsistent: landmark vertices");
  m = tiny_model();
  m.tmesh.copy_of[0] = -2;
  expect_refused(serialise_model(m), "inconsistent: boundary copies");
  m = tiny_model();
  m.template_params(0, 0) = std::nan("");
  expect_refused(serialise_model(m), "inconsistent: non-finite values");
}

TEST(ModelFile, InteriorVerticesRoundTripAndAreOptional) {
  Model m = tiny_model();
  m.interior_vertices = Eigen::VectorXi::LinSpaced(2, 1, 2);
  const Model back = parse_model(serialise_model(m));
  EXPECT_EQ(back.interior_vertices, m.interior_vertices);
  // A file without the array (written before it existed) loads with none.
  EXPECT_EQ(parse_model(serialise_model(tiny_model())).interior_vertices.size(), 0);
  m.interior_vertices[1] = 3;  // there are 3 template vertices
  expect_refused(serialise_model(m), "inconsistent: interior vertices");
}

TEST(ModelFile, LipSeamVerticesRoundTripAndAreOptional) {
  Model m = tiny_model();
  m.lip_seam_vertices = Eigen::VectorXi::LinSpaced(2, 0, 1);
  const Model back = parse_model(serialise_model(m));
  EXPECT_EQ(back.lip_seam_vertices, m.lip_seam_vertices);
  EXPECT_EQ(back.interior_vertices.size(), 0);
  EXPECT_EQ(parse_model(serialise_model(tiny_model())).lip_seam_vertices.size(), 0);
  m.lip_seam_vertices[0] = -1;
  expect_refused(serialise_model(m), "inconsistent: lip seam vertices");
}

TEST(ModelFile, DeeplyNestedHeadersAreRefused) {
  Parts p = split(serialise_model(tiny_model()));
  nlohmann::json nested = 0;
  for (int i = 0; i < 1000; ++i) {
    nlohmann::json outer = nlohmann::json::array();
    outer.push_back(std::move(nested));
    nested = std::move(outer);
  }
  p.header["metadata"] = nested;
  expect_refused(join(p), "nested deeper than");
}

}  // namespace
}  // namespace tsplinemm::model
