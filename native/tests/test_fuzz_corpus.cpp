// Replays the fuzzers' corpus (tests/fuzz_corpus/<target>/, native/fuzz/): every file must parse
// or raise tsplinemm::Error with a one-line message (any other exception fails the test, a crash
// fails ctest), and the seeds listed in expected.txt must give exactly the result written there.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "../fuzz/model_checksum.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/io/landmarks.h"
#include "tsplinemm/io/mesh_io.h"
#include "tsplinemm/model/model_file.h"
#include "tsplinemm/spline/basis.h"

namespace tsplinemm {
namespace {

namespace fs = std::filesystem;

const fs::path kCorpus = fs::path(TSPLINEMM_SOURCE_DIR) / "tests" / "fuzz_corpus";
const std::vector<std::string> kTargets = {"obj", "ply", "stl", "landmarks", "model"};

// What a reader made of one input: counts on success (see make_seeds.py), the message otherwise.
struct Outcome {
  bool ok = false;
  long a = 0, b = 0;
  std::string message;
};

std::string read_bytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// The same calls as the fuzz target of `target` (native/fuzz/fuzz_<target>.cpp).
Outcome run(const std::string& target, const std::string& bytes, const std::string& name) {
  Outcome out;
  try {
    if (target == "landmarks") {
      const io::Landmarks landmarks = io::parse_landmarks(bytes, name);
      io::validate_landmarks(landmarks, name);
      return {true, static_cast<long>(landmarks.indices.size()), landmarks.indices[0], ""};
    }
    if (target == "model") {
      const model::Model model = model::parse_model(bytes, name);
      // Used as the add-on uses it: a model that loads must also evaluate.
      const spline::Basis basis(model.tmesh);
      const Eigen::MatrixX3d points =
          model.control_points_for(Eigen::VectorXd::Ones(model.identity_modes()),
                                   Eigen::VectorXd::Ones(model.expression_modes()));
      const Eigen::MatrixX3d surface =
          spline::evaluate(basis.matrix(model.template_params), points);
      EXPECT_TRUE(surface.allFinite()) << name;
      return {true, model.control_points(), model.template_vertices(), ""};
    }
    const io::MeshFormat format = target == "obj"   ? io::MeshFormat::kObj
                                  : target == "ply" ? io::MeshFormat::kPly
                                                    : io::MeshFormat::kStl;
    const io::Mesh mesh = io::parse_mesh(bytes, format, name);
    return {true, static_cast<long>(mesh.vertices.rows()), static_cast<long>(mesh.faces.rows()),
            ""};
  } catch (const Error& e) {
    out.message = e.what();
  }
  EXPECT_EQ(out.message.find('\n'), std::string::npos) << name << ": " << out.message;
  EXPECT_FALSE(out.message.empty()) << name;
  return out;
}

struct Expectation {
  std::string file;  // <target>/<seed>
  std::string kind;  // "ok" or "error"
  long a = 0, b = 0;
  std::string message;
};

std::vector<Expectation> read_expectations() {
  std::vector<Expectation> out;
  std::ifstream in(kCorpus / "expected.txt");
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream fields(line);
    Expectation e;
    fields >> e.file >> e.kind;
    if (e.kind == "ok") {
      fields >> e.a >> e.b;
    } else {
      std::getline(fields >> std::ws, e.message);
    }
    out.push_back(e);
  }
  return out;
}

TEST(FuzzCorpus, SeedsGiveTheExpectedResult) {
  const std::vector<Expectation> expectations = read_expectations();
  ASSERT_GE(expectations.size(), 50u) << "expected.txt missing or short in " << kCorpus;
  std::map<std::string, std::set<std::string>> kinds;  // target -> {"ok", "error"} seen
  for (const Expectation& e : expectations) {
    SCOPED_TRACE(e.file);
    const fs::path path = kCorpus / e.file;
    ASSERT_TRUE(fs::is_regular_file(path));
    const std::string target = e.file.substr(0, e.file.find('/'));
    const Outcome got = run(target, read_bytes(path), e.file);
    kinds[target].insert(e.kind);
    if (e.kind == "ok") {
      EXPECT_TRUE(got.ok) << got.message;
      EXPECT_EQ(got.a, e.a);
      EXPECT_EQ(got.b, e.b);
    } else {
      EXPECT_FALSE(got.ok) << "parsed, but should fail with: " << e.message;
      EXPECT_NE(got.message.find(e.message), std::string::npos)
          << "message: " << got.message << "\nexpected to contain: " << e.message;
      EXPECT_NE(got.message.find(e.file), std::string::npos) << "does not name the source";
    }
  }
  for (const std::string& target : kTargets) {
    EXPECT_EQ(kinds[target], (std::set<std::string>{"error", "ok"}))
        << target << " needs valid and invalid seeds";
  }
}

TEST(FuzzCorpus, EveryFileParsesOrRaisesTheLibraryError) {
  size_t files = 0;
  for (const std::string& target : kTargets) {
    ASSERT_TRUE(fs::is_directory(kCorpus / target)) << target;
    for (const auto& entry : fs::directory_iterator(kCorpus / target)) {
      const std::string name = target + "/" + entry.path().filename().string();
      SCOPED_TRACE(name);
      const std::string bytes = read_bytes(entry.path());
      run(target, bytes, name);
      // The model fuzzer also feeds every input with its checksum recomputed.
      if (target == "model") run(target, fuzz::with_model_checksum(bytes), name);
      ++files;
    }
  }
  EXPECT_GE(files, read_expectations().size());
}

}  // namespace
}  // namespace tsplinemm
