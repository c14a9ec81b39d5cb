// Every #include of the tree against the layer table of docs/architecture.md.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "layer_rules.hpp"

namespace fs = std::filesystem;
using namespace wikaf::layers;

namespace {

std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

const char* kTable = R"(# Architecture
## Layers
| folder | target | may include | third-party |
|---|---|---|---|
| `engine/` | `wikaf_engine` | - | Eigen, GeographicLib |
| `engine/clips/` | `wikaf_clips` | `engine/` | CLIPS |
| `server/store/` | `wikaf_store` | `server/obs/` | SQLite |
| `server/obs/` | `wikaf_obs` | - | nlohmann_json |
| `server/api/` | `wikaf_api` | `server/obs/`, `engine/` | Boost |

Text after the table.
| `server/cli/` | `wikaf_cli` | - | - |
)";

std::vector<Layer> table() { return parse_layer_table(kTable, "## Layers"); }

}  // namespace

TEST(LayerTable, ParsesTheRowsOfItsSection) {
  const auto t = table();
  ASSERT_EQ(t.size(), 5u);
  EXPECT_EQ(t[1].folder, "engine/clips/");
  EXPECT_EQ(t[1].may_include, std::vector<std::string>{"engine/"});
  EXPECT_EQ(t[4].may_include, (std::vector<std::string>{"server/obs/", "engine/"}));
  EXPECT_EQ(t[2].third_party, std::vector<std::string>{"SQLite"});
  EXPECT_TRUE(t[3].may_include.empty());
  EXPECT_TRUE(parse_layer_table(kTable, "## Other").empty());
}

TEST(LayerCheck, RefusesAnIncludeAgainstTheDirection) {
  const auto t = table();
  // The engine including a server header, the store a sibling it may not use.
  auto v = check_file(t, "engine/session.cpp", "#include \"engine/ekf.hpp\"\n#include \"server/api/service.hpp\"\n");
  ASSERT_EQ(v.size(), 1u);
  EXPECT_EQ(v[0].line, 2);
  EXPECT_EQ(v[0].include, "server/api/service.hpp");
  EXPECT_TRUE(check_file(t, "server/store/storage.cpp", "#include \"server/api/rest_api.hpp\"").size() == 1);
  // engine/clips/ is its own layer, longer than engine/: the engine may not include it.
  EXPECT_EQ(check_file(t, "engine/prefilter.cpp", "  #include \"engine/clips/clips_prefilter.hpp\"").size(), 1u);
  EXPECT_TRUE(check_file(t, "engine/clips/clips_prefilter.cpp", "#include \"engine/prefilter.hpp\"").empty());
  EXPECT_TRUE(
      check_file(t, "server/api/ws.cpp", "#include \"server/obs/log.hpp\"\n#include \"engine/epoch.hpp\"").empty());
  // A header no layer holds.
  EXPECT_EQ(check_file(t, "server/api/ws.cpp", "#include \"nowhere/x.hpp\"").size(), 1u);
}

TEST(LayerCheck, RefusesAThirdPartyLibraryOutsideItsRoom) {
  const auto t = table();
  EXPECT_EQ(check_file(t, "engine/ekf.cpp", "#include <sqlite3.h>").size(), 1u);
  EXPECT_EQ(check_file(t, "engine/ekf.cpp", "#include <nlohmann/json.hpp>").size(), 1u);
  EXPECT_TRUE(check_file(t, "engine/ekf.cpp", "#include <Eigen/Dense>\n#include <vector>").empty());
  EXPECT_TRUE(check_file(t, "server/store/storage.cpp", "#include <sqlite3.h>").empty());
  EXPECT_EQ(check_file(t, "server/api/ws.cpp", "#include <httplib.h>").size(), 1u);
  EXPECT_TRUE(check_file(t, "tests/x.cpp", "#include \"server/api/service.hpp\"").empty());  // not a layer
}

TEST(Layers, EveryIncludeOfTheTreeIsAllowedByTheArchitectureTable) {
  const fs::path root = WIKAF_SOURCE_DIR;
  const auto t = parse_layer_table(read_text(root / "docs" / "architecture.md"), "## Layers");
  ASSERT_GE(t.size(), 10u) << "docs/architecture.md has no layer table under '## Layers'";
  std::size_t files = 0;
  std::ostringstream report;
  for (const char* top : {"engine", "sim", "tools", "clients", "server"}) {
    for (const auto& e : fs::recursive_directory_iterator(root / top)) {
      const auto ext = e.path().extension();
      if (!e.is_regular_file() || (ext != ".cpp" && ext != ".hpp")) continue;
      if (e.path().string().find("node_modules") != std::string::npos) continue;
      const std::string rel = fs::relative(e.path(), root).generic_string();
      ++files;
      for (const Violation& v : check_file(t, rel, read_text(e.path())))
        report << v.file << ":" << v.line << ": " << v.include << ": " << v.why << "\n";
    }
  }
  EXPECT_GT(files, 100u);
  EXPECT_EQ(report.str(), "");
}
