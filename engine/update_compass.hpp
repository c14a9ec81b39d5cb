#pragma once
// Compass updater: one absolute heading reading (a magnetic compass) pulls the heading, the
// compass's offset and, where modelled, its low-pass state and the magnetic disturbance.
//   reads:  the reading (azimuth_rad), the prefilter's decision (verdict, sigma in rad), the gate
//           probability
//   writes: x and P through Ekf::update (CompassMeasurement, innovation wrapped); flag
//           COMPASS_GATED
//   answers: the "compass[c]" reading outcome
// Which compasses are observed is the session's choice: not model (b)'s control compass (its turn
// is the control input), not a gyroscope (only its turns mean something), not the compass that
// gave the initial heading in the same epoch.
#include "engine/ekf.hpp"
#include "engine/epoch.hpp"
#include "engine/estimate.hpp"
#include "engine/prefilter.hpp"
#include "engine/state.hpp"

namespace wikaf::engine {

/// Updates the filter with one compass reading (the filter must be initialised). A reading the
/// prefilter rejected, or one without a positive sigma, is not offered. gate_probability <= 0:
/// no gate.
ReadingOutcome update_compass(Ekf& ekf, const StateLayout& layout, const CompassReading& reading,
                              const ReadingDecision& decision, double gate_probability, Estimate& est);

}  // namespace wikaf::engine
