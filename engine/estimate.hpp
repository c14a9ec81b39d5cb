#pragma once
// What a session answers for one epoch: the estimate, each reading's outcome, the flags and the
// reasons. The session and its updaters (update_*.hpp) fill it; nothing here changes x or P.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "engine/ekf.hpp"
#include "engine/prefilter.hpp"

namespace wikaf::engine {

enum class EstimateMode { uninitialised, fused, dead_reckoning, standstill };
const char* to_string(EstimateMode m);

/// What happened to one reading: the prefilter's verdict, then the filter's gate.
struct ReadingOutcome {
  std::string reading;  ///< "gnss[0]", "compass[1]", "steps", "anchor"
  Verdict verdict = Verdict::accept;
  double sigma = 0.0;
  bool used = false;                   ///< entered the filter (as update or control)
  std::optional<UpdateStatus> update;  ///< the filter's answer, if an update was tried
  double test_statistic = 0.0;
};

struct Estimate {
  double t_s = 0.0;
  std::int64_t seq = -1;
  bool valid = false;  ///< false until the filter has a position
  double lat_deg = 0.0, lon_deg = 0.0;
  double y_east_m = 0.0, x_north_m = 0.0;
  double cov_yy_m2 = 0.0, cov_yx_m2 = 0.0, cov_xx_m2 = 0.0;
  double sigma_m = 0.0;  ///< 1-sigma horizontal radius (DRMS), m
  double heading_rad = 0.0, heading_sigma_rad = 0.0;
  double speed_mps = 0.0, speed_sigma_mps = 0.0;
  std::optional<double> height_m;  ///< relative height from the barometers, m
  std::optional<int> floor;
  double floor_probability = 0.0;
  EstimateMode mode = EstimateMode::uninitialised;
  Situation situation{};
  std::vector<std::string> flags;  ///< stable quality codes
  std::vector<ReadingOutcome> readings;
  std::vector<Reason> reasons;  ///< the explanation
};

/// Adds a stable quality code to the estimate's flags, once.
void add_flag(Estimate& est, const char* code);

/// A reading's name in ReadingOutcome::reading: "gnss[0]", "compass[1]".
std::string slot_name(const char* kind, int slot);

}  // namespace wikaf::engine
