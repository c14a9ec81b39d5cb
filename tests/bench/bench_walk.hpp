#pragma once
// The benchmarks' walk and their table rows ("| area | what | result | target |").
#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

#include <sys/resource.h>
#include <unistd.h>

#include <filesystem>

#include "server/codec/json_codec.hpp"
#include "sim/simulator.hpp"
#include "engine/units.hpp"

namespace wikaf::bench {

/// One hour of walking (1 Hz) around a 200 m x 150 m block, good GNSS on both receivers, with
/// magnetic disturbances, weather drift and missed steps: full epochs (2 GNSS fixes, 2 compasses,
/// 2 barometers, steps).
inline engine::Scenario hour_walk() {
  using namespace engine;
  Scenario s;
  s.name = "block-hour";
  s.origin = {48.2, 16.37, 180.0};
  const double corners[4][2] = {{200, 0}, {200, 150}, {0, 150}, {0, 0}};
  for (int lap = 0; lap < 7; ++lap)
    for (const auto& c : corners) s.route.push_back({"leg", c[0], c[1], {{1e9, GnssClass::good}}});
  for (int c = 0; c < 4; ++c) {
    s.gnss[c][0] = {2.5, 40, 1.0, 0.02, 15.0, 0.3};
    s.gnss[c][1] = {7.0, 20, 1.0, 0.05, 25.0, 1.0};
  }
  s.compass[0] = {gon_to_rad(4.0), 0.0, gon_to_rad(1.5)};
  s.compass[1] = {gon_to_rad(2.8), 2.0, gon_to_rad(-2.0)};
  s.disturbance_rate_per_100m = 1.0;
  s.disturbance_bias_min_rad = gon_to_rad(15), s.disturbance_bias_max_rad = gon_to_rad(60);
  s.weather_drift_hpa_per_h = 0.5;
  s.step_miss_rate = 0.02, s.step_extra_rate = 0.01;
  return s;
}

/// Linear-interpolated percentile (p in [0, 1]); 0 for an empty sample.
/// Raises the open-file limit to the hard limit (each connection of both sides is a file here);
/// returns the limit now in force.
inline unsigned long long raise_open_file_limit() {
  rlimit lim{};
  if (getrlimit(RLIMIT_NOFILE, &lim) != 0) return 0;
  lim.rlim_cur = lim.rlim_max;
  setrlimit(RLIMIT_NOFILE, &lim);
  getrlimit(RLIMIT_NOFILE, &lim);
  return static_cast<unsigned long long>(lim.rlim_cur);
}

/// A new directory under the temp directory, named prefix-XXXXXX; "" if it cannot be made.
inline std::string make_temp_dir(const std::string& prefix) {
  std::string templ = (std::filesystem::temp_directory_path() / (prefix + "-XXXXXX")).string();
  return ::mkdtemp(templ.data()) ? templ : std::string();
}

/// hour_walk() simulated (seed 42), each epoch as its wire text with seq = its index.
inline std::vector<std::string> hour_walk_epoch_texts() {
  engine::SimulationOptions so;
  so.seed = 42;
  std::vector<std::string> epochs;
  std::int64_t seq = 0;
  for (auto& se : engine::simulate(hour_walk(), so)) {
    se.epoch.seq = seq++;
    epochs.push_back(app::encode_epoch(se.epoch));
  }
  return epochs;
}

inline double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double h = static_cast<double>(v.size() - 1) * p;
  const std::size_t i = static_cast<std::size_t>(h);
  return i + 1 < v.size() ? v[i] + (h - static_cast<double>(i)) * (v[i + 1] - v[i]) : v[i];
}

inline void row(const std::string& area, const std::string& what, const std::string& result,
                const std::string& target) {
  std::printf("| %s | %s | %s | %s |\n", area.c_str(), what.c_str(), result.c_str(), target.c_str());
  std::fflush(stdout);
}

template <typename... A>
std::string fmt(const char* f, A... a) {
  char buf[512];
  std::snprintf(buf, sizeof buf, f, a...);
  return buf;
}

/// "met" or "missed" after a target's text.
inline std::string verdict(const std::string& target, bool met) { return target + (met ? ": met" : ": missed"); }

}  // namespace wikaf::bench
