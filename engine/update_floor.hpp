#pragma once
// Floor updater: the barometers' height and floor, through the session's FloorTracker (a filter of
// its own: height and floor are not in x).
//   reads:  the epoch's pressure readings, the prefilter's pressure decisions and standstill, an
//           anchor's known floor
//   writes: the floor tracker; the estimate's height_m, floor and floor_probability; flag
//           FLOOR_CHANGE with its reason for a change detected from pressure (not one set by an
//           anchor); the knowledge's reference pressure (barometer 0) for the next epoch
//   answers: the tracker's estimate for this epoch
#include "engine/epoch.hpp"
#include "engine/estimate.hpp"
#include "engine/floor_tracker.hpp"
#include "engine/prefilter.hpp"

namespace wikaf::engine {

FloorEstimate update_floor(FloorTracker& tracker, const Epoch& epoch, const PrefilterOutput& verdicts,
                           SessionKnowledge& know, Estimate& est);

}  // namespace wikaf::engine
