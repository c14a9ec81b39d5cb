#pragma once
// What engine::Session remembers after an epoch, for tests and benchmarks that drive a prefilter
// without a session: last fixes (accepted or not), rejections in a row, last compass and pressure
// readings, the step count and times (as Session::process does).
#include <cstdint>
#include <optional>
#include <vector>

#include "engine/prefilter.hpp"

namespace wikaf::clips::testing {

inline void remember_epoch(engine::SessionKnowledge& cx, const engine::Epoch& ep,
                           const std::vector<engine::LocalFix>& local, const engine::PrefilterOutput& out, double t_s,
                           std::optional<std::int64_t> steps) {
  for (const auto& f : local) {
    cx.last_fix[f.receiver] = {true, t_s, f.y_east_m, f.x_north_m};
    if (out.gnss[f.receiver].verdict == engine::Verdict::reject) {
      ++cx.consecutive_gnss_rejections[f.receiver];
    } else {
      cx.consecutive_gnss_rejections[f.receiver] = 0;
      cx.last_accepted_fix[f.receiver] = cx.last_fix[f.receiver];
    }
  }
  for (const auto& c : ep.compass) cx.last_compass_rad[c.sensor] = c.azimuth_rad;
  for (const auto& p : ep.pressure) cx.last_pressure_hpa[p.sensor] = p.pressure_hpa;
  if (steps) {  // an epoch without a count leaves the last one in place, as the session does
    if (steps != cx.last_step_count) cx.last_step_t_s = t_s;
    cx.last_step_count = steps;
    cx.last_step_count_t_s = t_s;
  }
  cx.last_epoch_t_s = t_s;
  ++cx.epochs_seen;
}

}  // namespace wikaf::clips::testing
