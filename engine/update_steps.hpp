#pragma once
// Steps updater: the step counter measures the step speed, or, standing still, holds the walker.
//   reads:  the step count difference and the time it spans, the step length (the device's own
//           estimate, else the profile's), the prefilter's decision (verdict, sigma of the speed
//           in m/s) and its standstill situation
//   writes: x and P through Ekf::update: StepSpeedMeasurement (z = steps x length / span, gated)
//           while walking, WalkedSpeedMeasurement (z = steps x the stair's going / span, gated) on
//           stairs, StandstillMeasurement (v = 0 and, in model (a), a_r = 0, no gate) while
//           standing still
//   answers: the "steps" reading outcome
#include <cstdint>
#include <optional>

#include "engine/ekf.hpp"
#include "engine/estimate.hpp"
#include "engine/prefilter.hpp"
#include "engine/state.hpp"

namespace wikaf::engine {

struct StepsReading {
  std::int64_t steps = 0;               ///< count difference since the last epoch that carried a count
  double span_s = 0.0;                  ///< the time that difference spans, s (> 0)
  std::optional<double> step_length_m;  ///< the device's step length, m (used when positive)
};

struct StepsUpdateOptions {
  double default_step_length_m = 0.72;  ///< without the device's own, m (StepProfile::step_length_m)
  double standstill_speed_sigma_mps = 0.02;
  double gate_probability = 0.999;    ///< <= 0: no gate
  double stair_going_m = 0.28;        ///< StepProfile::stair_going_m
  double stair_going_sigma_m = 0.03;  ///< StepProfile::stair_going_sigma_m
};

/// Updates the filter with a step count (the filter must be initialised). A rejected count is
/// not offered; a walking count without a positive sigma neither.
ReadingOutcome update_steps(Ekf& ekf, const StateLayout& layout, const StepsReading& reading,
                            const ReadingDecision& decision, const Situation& situation,
                            const StepsUpdateOptions& options);

}  // namespace wikaf::engine
