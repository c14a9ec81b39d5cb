// Engine benchmark: per-epoch cost of engine::Session::process on realistic full epochs (two GNSS
// fixes, two compasses, two barometers, steps) for both motion models, and the RTS smoother over
// a one-hour walk. Prints a table; run a Release build: scripts/bench.sh.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "engine/session.hpp"
#include "engine/simulator.hpp"
#include "engine/smoother.hpp"
#include "engine/units.hpp"

using namespace wikaf::engine;
using Clock = std::chrono::steady_clock;

namespace {

// One hour of walking around a 200 m x 150 m block, good GNSS on both receivers.
Scenario hour_walk() {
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

double percentile(std::vector<double> v, double p) {
  std::sort(v.begin(), v.end());
  const double h = (v.size() - 1) * p;
  const size_t i = static_cast<size_t>(h);
  return i + 1 < v.size() ? v[i] + (h - i) * (v[i + 1] - v[i]) : v[i];
}

}  // namespace

int main() {
  const Scenario sc = hour_walk();
  SimulationOptions so;
  so.seed = 42;
  const std::vector<SimEpoch> walk = simulate(sc, so);
  std::string cpu = "unknown";
  {
    std::ifstream in("/proc/cpuinfo");
    for (std::string line; std::getline(in, line);)
      if (line.rfind("model name", 0) == 0) {
        cpu = line.substr(line.find(':') + 2);
        break;
      }
  }
  std::printf("engine benchmark: %zu full epochs (1 Hz, %.0f s walk), one thread, CPU %s\n\n", walk.size(),
              walk.back().epoch.t_s, cpu.c_str());
  std::printf("%-28s %12s %10s %10s\n", "configuration", "epochs/s", "median us", "p99 us");
  const PassThroughPrefilter pf;
  std::vector<FilterStep> history;
  StateLayout layout;
  for (MotionModelKind k : {MotionModelKind::causal, MotionModelKind::circular}) {
    for (bool floor : {true, false}) {
      SessionOptions o;
      o.motion_model = k;
      o.origin = sc.origin;
      o.track_floor = floor;
      o.keep_history = k == MotionModelKind::causal && floor;
      std::vector<double> us;
      us.reserve(walk.size());
      double total_s = 0;
      for (int rep = 0; rep < 3; ++rep) {
        Session s(o, pf);
        us.clear();
        const auto t0 = Clock::now();
        for (const SimEpoch& se : walk) {
          const auto a = Clock::now();
          const Estimate e = s.process(se.epoch);
          const auto b = Clock::now();
          if (!e.valid && se.epoch.t_s > 5) std::fprintf(stderr, "invalid estimate at %.0f\n", se.epoch.t_s);
          us.push_back(std::chrono::duration<double, std::micro>(b - a).count());
        }
        total_s = std::chrono::duration<double>(Clock::now() - t0).count();
        if (o.keep_history && rep == 2) history = s.history(), layout = s.layout();
      }
      const std::string name = std::string(to_string(k)) + (floor ? " + floor" : "") + ", pass-through";
      std::printf("%-28s %12.0f %10.2f %10.2f\n", name.c_str(), walk.size() / total_s, percentile(us, 0.5),
                  percentile(us, 0.99));
    }
  }
  // RTS smoother over the one-hour walk.
  std::vector<double> ms;
  for (int rep = 0; rep < 5; ++rep) {
    const auto t0 = Clock::now();
    const auto sm = rts_smooth(history, layout);
    ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
    if (sm.size() != history.size()) return 1;
  }
  std::printf("\nRTS smoother, %zu steps (%.0f min): median %.2f ms over 5 runs\n", history.size(),
              history.back().t_s / 60.0, percentile(ms, 0.5));
  return 0;
}
