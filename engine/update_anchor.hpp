#pragma once
// Anchor updater: a known point (a landmark the walker confirms, a check-in) pulls the position.
//   reads:  the epoch's anchor (lat/lon, sigma_m: horizontal 1-sigma radius, m), the local frame
//   writes: x and P through Ekf::update (AnchorMeasurement, R = sigma_m^2 / 2 per axis, no gate)
//   answers: the "anchor" reading outcome
#include <optional>

#include "engine/ekf.hpp"
#include "engine/epoch.hpp"
#include "engine/estimate.hpp"
#include "engine/local_frame.hpp"
#include "engine/state.hpp"

namespace wikaf::engine {

/// Updates the filter with an anchor. An anchor without a positive sigma is not used (nullopt,
/// x and P unchanged). The filter must be initialised.
std::optional<ReadingOutcome> update_anchor(Ekf& ekf, const StateLayout& layout, const LocalFrame& frame,
                                            const Anchor& anchor);

}  // namespace wikaf::engine
