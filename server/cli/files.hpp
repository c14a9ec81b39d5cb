#pragma once
// Small file helpers for the command line (the engine does no I/O).
#include <fstream>
#include <optional>
#include <sstream>
#include <string>

namespace wikaf::app {

inline std::optional<std::string> read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// The scenario to use: the --scenario value, else $WIKAF_SCENARIO, else the shared vienna-tg2.
std::string default_scenario_path();

}  // namespace wikaf::app

namespace wikaf::engine {
struct Scenario;
}

namespace wikaf::app {

/// Reads and decodes a scenario file; on failure prints "<command>: <why>" to stderr and returns false.
bool load_scenario(const std::string& path, const char* command, engine::Scenario& out);

}  // namespace wikaf::app
