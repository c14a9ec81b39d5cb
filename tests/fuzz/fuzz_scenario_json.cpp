// Fuzz target: scenario files (wikaf simulate/eval --scenario). A decoded scenario is simulated
// for a bounded time.
#include <cstdint>
#include <string>

#include "sim/simulator.hpp"
#include "server/codec/json_codec.hpp"
#include "server/codec/scenario_json.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  wikaf::engine::Scenario s;
  if (wikaf::app::decode_scenario(text, s)) return 0;
  if (wikaf::engine::route_length_m(s) / s.speed_mps * s.epoch_rate_hz > 2000) return 0;  // keep runs short
  (void)wikaf::engine::simulate(s, {});
  return 0;
}
