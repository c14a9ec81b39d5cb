#include "engine/update_floor.hpp"

#include <string>

namespace wikaf::engine {

FloorEstimate update_floor(FloorTracker& tracker, const Epoch& epoch, const PrefilterOutput& verdicts,
                           SessionKnowledge& know, Estimate& est) {
  FloorTrackerInput in;
  in.t_s = epoch.t_s;
  in.pressure = epoch.pressure;
  in.decisions = verdicts.pressure;
  in.standstill = verdicts.situation.standstill;
  if (epoch.anchor && epoch.anchor->floor) in.known_floor = *epoch.anchor->floor;
  const FloorEstimate fe = tracker.update(in);
  if (fe.valid) {
    est.height_m = fe.height_m;
    est.floor = fe.floor;
    est.floor_probability = fe.floor ? fe.probability : 0.0;
  }
  if (fe.transition && !fe.transition->by_anchor) {
    add_flag(est, "FLOOR_CHANGE");
    est.reasons.push_back({"FLOOR_CHANGE", "floor_tracker.transition", "pressure",
                           "the barometric height crossed to floor " + std::to_string(fe.transition->to_floor)});
  }
  know.reference_pressure_hpa = tracker.reference_pressure_hpa(0);
  know.vertical_speed_mps = fe.vertical_speed_average_mps;
  return fe;
}

}  // namespace wikaf::engine
