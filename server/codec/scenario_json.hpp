#pragma once
// JSON of the simulator's files: scenarios and simulated truth (wikaf_codec_sim).
#include <optional>
#include <string>

#include "server/codec/json_codec.hpp"
#include "sim/simulator.hpp"

namespace wikaf::app {

/// Parses a scenario file's text (the form of shared/data/vienna-tg2/scenario.json).
std::optional<DecodeError> decode_scenario(const std::string& text, engine::Scenario& out);

/// One simulated truth as a JSON object (the "truth" of `wikaf simulate`'s lines).
std::string encode_truth(const engine::SimTruth& t);

}  // namespace wikaf::app
