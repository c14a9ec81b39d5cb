#pragma once
// Shared helpers of the CLIPS prefilter tests: the rule base, and simulated sessions (a walk with
// injected GNSS jumps and magnetic disturbances, with the bookkeeping a session does).
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "engine/clips/clips_prefilter.hpp"
#include "engine/units.hpp"
#include "server/app/rules_check.hpp"
#include "session_bookkeeping.hpp"

namespace wikaf::clips::testing {

inline std::filesystem::path rules_dir() { return WIKAF_SOURCE_RULES_DIR; }

/// A fresh copy of the source rule base's files in `dir` (emptied first), for tests that change it.
inline void copy_source_rules(const std::filesystem::path& dir) {
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  for (const char* f : {"templates.clp", "gnss.clp", "compass.clp", "steps.clp", "barometer.clp", "situation.clp",
                        "sigmas.clp", "load-order.txt"})
    std::filesystem::copy_file(rules_dir() / f, dir / f);
}

/// An epoch at t with one fix of receiver A (2.5 m reported, 8 satellites).
inline engine::Epoch epoch_with_fix_a(double t_s) {
  engine::Epoch ep;
  ep.t_s = t_s;
  engine::GnssFix f;
  f.receiver = 0;
  f.accuracy_m = 2.5;
  f.satellites = 8;
  ep.gnss.push_back(f);
  return ep;
}

/// The source rule base, loaded once for the whole test program.
inline const ClipsPrefilter& source_prefilter() {
  static const std::shared_ptr<const ClipsPrefilter> pf = [] {
    LoadResult r = ClipsPrefilter::load(rules_dir());
    if (!r.ok()) throw std::runtime_error(r.error_text());
    return r.prefilter;
  }();
  return *pf;
}

/// One epoch's output reduced to what must be identical between runs.
inline std::string fingerprint(const engine::PrefilterOutput& o) {
  std::string s;
  char buf[64];
  const auto dec = [&](const engine::ReadingDecision& d) {
    std::snprintf(buf, sizeof buf, "%s:%a;", engine::to_string(d.verdict), d.sigma);
    s += buf;
  };
  for (const auto& d : o.gnss) dec(d);
  for (const auto& d : o.compass) dec(d);
  for (const auto& d : o.pressure) dec(d);
  dec(o.steps);
  s += engine::to_string(o.situation.gnss_class);
  s += o.situation.magnetic_disturbance ? "M" : "m";
  s += o.situation.standstill ? "S" : "s";
  s += engine::to_string(o.situation.gait);
  for (const auto& f : o.flags) s += "|" + f;
  for (const auto& r : o.reasons) s += "#" + r.code + "/" + r.rule + "/" + r.reading + "/" + r.text;
  return s;
}

/// A simulated session: walks east-north-east at 1.3 m/s, 1 Hz, with multipath jumps of receiver
/// A and magnetic disturbances of compass A injected at random. run() feeds the prefilter epoch by
/// epoch and keeps the session's knowledge the way engine::Session does (last fixes, counters).
class SimulatedSession {
 public:
  explicit SimulatedSession(std::uint64_t seed, int epochs = 120) : rng_(seed), epochs_(epochs) {}

  /// Runs the whole session; returns one fingerprint per epoch.
  std::vector<std::string> run(const engine::Prefilter& pf) {
    std::vector<std::string> out;
    std::normal_distribution<double> n01(0.0, 1.0);
    std::uniform_real_distribution<double> u01(0.0, 1.0);
    const engine::StochasticModel model = engine::paper_table1_model();
    engine::SessionKnowledge cx;
    engine::Prediction pr;
    const double heading = 1.1;
    std::int64_t steps = 0;
    double bias_a_y = 1.0, bias_a_x = -0.5;
    int jump_left = 0, disturb_left = 0;
    for (int k = 0; k < epochs_; ++k) {
      const double t = 1000.0 + k;
      const double dist = 1.3 * k;
      const double y = dist * std::sin(heading), x = dist * std::cos(heading);
      if (jump_left == 0 && u01(rng_) < 0.04) jump_left = 3;
      if (disturb_left == 0 && u01(rng_) < 0.04) disturb_left = 4;
      const double jump = jump_left > 0 ? 20.0 : 0.0;
      const double disturb = disturb_left > 0 ? engine::gon_to_rad(30.0) : 0.0;
      bias_a_y = 0.97 * bias_a_y + 0.2 * n01(rng_);
      bias_a_x = 0.97 * bias_a_x + 0.2 * n01(rng_);
      engine::Epoch ep;
      ep.t_s = t;
      ep.seq = k;
      std::vector<engine::LocalFix> local;
      engine::GnssFix fa;
      fa.receiver = 0;
      fa.accuracy_m = 2.5;
      fa.satellites = 8;
      fa.hdop = 1.2;
      ep.gnss.push_back(fa);
      local.push_back({0, y + bias_a_y + 0.3 * n01(rng_) + jump, x + bias_a_x + 0.3 * n01(rng_), 2.5});
      if (k % 3 != 2) {  // receiver B has poorer availability
        engine::GnssFix fb;
        fb.receiver = 1;
        fb.accuracy_m = 6.0;
        fb.satellites = 6;
        ep.gnss.push_back(fb);
        local.push_back({1, y + 2.0 * n01(rng_), x + 2.0 * n01(rng_), 6.0});
      }
      ep.compass = {{0, heading + 0.06 * n01(rng_) + disturb, 48.0 + n01(rng_)},
                    {1, heading + 0.04 * n01(rng_) + 0.2 * disturb, std::nullopt}};
      ep.pressure = {{0, 980.0 + 0.02 * n01(rng_), std::nullopt}, {1, 980.4 + 0.1 * n01(rng_), std::nullopt}};
      steps += 2;
      ep.steps = engine::StepReading{steps, 0.65};
      // A crude filter: the prediction follows the walk with a covariance that grows without GNSS.
      pr.valid = k > 0;
      pr.y_east_m = y;
      pr.x_north_m = x;
      pr.cov_yy_m2 = pr.cov_xx_m2 = 3.0;
      pr.heading_rad = heading;
      pr.heading_sigma_rad = engine::gon_to_rad(3.0);
      pr.speed_mps = 1.3;
      pr.speed_sigma_mps = 0.2;
      pr.compass_offset_sigma_rad = {engine::gon_to_rad(1.0), engine::gon_to_rad(1.0)};
      const double dt = k == 0 ? 0.0 : t - cx.last_epoch_t_s;
      const engine::PrefilterOutput o = pf.assess({ep, local, pr, cx, model, dt});
      out.push_back(fingerprint(o));
      remember_epoch(cx, ep, local, o, t, steps);
      if (jump_left > 0) --jump_left;
      if (disturb_left > 0) --disturb_left;
    }
    return out;
  }

 private:
  std::mt19937_64 rng_;
  int epochs_;
};

}  // namespace wikaf::clips::testing
