#include "server/cli/files.hpp"

#include <cstdio>
#include <cstdlib>

#include "server/codec/json_codec.hpp"
#include "server/codec/scenario_json.hpp"
#include "sim/simulator.hpp"

namespace wikaf::app {

std::string default_scenario_path() {
  if (const char* env = std::getenv("WIKAF_SCENARIO"); env && *env) return env;
  return WIKAF_DEFAULT_SCENARIO;
}

bool load_scenario(const std::string& path, const char* command, engine::Scenario& out) {
  const auto text = read_file(path);
  if (!text) {
    std::fprintf(stderr, "%s: cannot read scenario '%s'\n", command, path.c_str());
    return false;
  }
  if (auto err = decode_scenario(*text, out)) {
    std::fprintf(stderr, "%s: %s: %s\n", command, path.c_str(), err->text().c_str());
    return false;
  }
  return true;
}

}  // namespace wikaf::app
