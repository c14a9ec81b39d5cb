#include "engine/estimate.hpp"

#include <algorithm>

namespace wikaf::engine {

const char* to_string(EstimateMode m) {
  switch (m) {
    case EstimateMode::uninitialised: return "uninitialised";
    case EstimateMode::fused: return "fused";
    case EstimateMode::dead_reckoning: return "dead_reckoning";
    case EstimateMode::standstill: return "standstill";
  }
  return "?";
}

void add_flag(Estimate& est, const char* code) {
  if (std::find(est.flags.begin(), est.flags.end(), code) == est.flags.end()) est.flags.emplace_back(code);
}

std::string slot_name(const char* kind, int slot) { return std::string(kind) + "[" + std::to_string(slot) + "]"; }

}  // namespace wikaf::engine
