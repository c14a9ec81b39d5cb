// Not a test: prints the prefilter's fingerprint (verdicts, sigmas in hex, situation, flags and
// every reason in order) of each epoch of simulated sessions, so that two rule bases or two builds
// of the bridge can be compared byte for byte (`cmp`). Usage:
//   wikaf_dump_fingerprints RULES_DIR [SEEDS] [EPOCHS]
// Runs each seed under the profiles paper-table1, noisy-compass and phone: the simulated session of the
// tests and a rough one in which many rules fire at once.
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "clips_test_support.hpp"

using namespace wikaf;

namespace {

/// A rough session: every reading is disturbed at random, often several at once (jumps, stale
/// and repeated fixes, poor accuracy, few satellites, high HDOP, fast GNSS speeds, compass turns
/// and field anomalies, barometer spikes, counter resets, no steps, gaps), so that many rules fire
/// in the same epoch and the order of their answers is seen.
std::vector<std::string> rough_session(const engine::Prefilter& pf, std::uint64_t seed, int epochs) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const auto p = [&](double q) { return u01(rng) < q; };
  const engine::StochasticModel model = engine::paper_table1_model();
  engine::SessionKnowledge cx;
  engine::Prediction pr;
  std::vector<std::string> out;
  double t = 500.0, y = 0.0, heading = 0.7;
  std::int64_t steps = 0;
  for (int k = 0; k < epochs; ++k) {
    const double dt = k == 0 ? 0.0 : (p(0.05) ? 20.0 + 30.0 * u01(rng) : 1.0);
    t += dt;
    const double v = p(0.1) ? 3.5 : p(0.1) ? 0.0 : 1.3;
    y += v * dt;
    if (p(0.1)) heading += 0.5 * n01(rng);
    engine::Epoch ep;
    ep.t_s = t;
    ep.seq = k;
    std::vector<engine::LocalFix> local;
    for (int r = 0; r < 2; ++r) {
      if (p(0.15)) continue;
      engine::GnssFix f;
      f.receiver = r;
      f.accuracy_m = p(0.1) ? 40.0 : p(0.3) ? 1.5 : r == 0 ? 2.5 : 6.0;
      if (!p(0.1)) f.satellites = p(0.1) ? static_cast<int>(4.0 * u01(rng)) : 8;
      if (p(0.7)) f.hdop = p(0.1) ? 7.0 : 1.2;
      if (p(0.8)) f.speed_mps = (v == 0.0 && p(0.5) ? 1.3 : v) + 0.2 * n01(rng);
      if (p(0.8)) f.course_rad = heading + 0.2 * n01(rng);
      ep.gnss.push_back(f);
      double fy = y + (r == 0 ? 0.5 : 2.0) * n01(rng) + (p(0.08) ? 25.0 : 0.0), fx = (r == 0 ? 0.5 : 2.0) * n01(rng);
      if (p(0.05) && cx.last_fix[r].valid) fy = cx.last_fix[r].y_east_m, fx = cx.last_fix[r].x_north_m;
      local.push_back({r, fy, fx, *f.accuracy_m});
    }
    for (int s = 0; s < 2; ++s) {
      if (p(0.1)) continue;
      const double disturb = p(0.15) ? 0.6 * n01(rng) : 0.0;
      std::optional<double> field;
      if (p(0.7)) field = p(0.1) ? 80.0 : 48.0 + n01(rng);
      ep.compass.push_back({s, heading + (s == 0 ? 0.06 : 0.04) * n01(rng) + disturb, field});
    }
    for (int b = 0; b < 2; ++b) {
      if (p(0.1)) continue;
      ep.pressure.push_back(
          {b, p(0.02) ? 50.0 : 980.0 + 0.4 * b + (p(0.08) ? 2.0 * n01(rng) : 0.05 * n01(rng)), std::nullopt});
    }
    if (!p(0.1)) {
      if (p(0.03))
        steps = 0;
      else if (v > 0.0 || p(0.2))
        steps += p(0.05) ? 40 : static_cast<std::int64_t>(std::lround(v * dt / 0.68));
      ep.steps = engine::StepReading{steps, p(0.5) ? std::optional<double>(0.68) : std::nullopt};
    }
    pr.valid = k > 0 && !p(0.1);
    pr.y_east_m = y + n01(rng);
    pr.x_north_m = n01(rng);
    pr.cov_yy_m2 = pr.cov_xx_m2 = p(0.2) ? 0.5 : 3.0;
    pr.cov_yx_m2 = 0.1;
    pr.heading_rad = heading + 0.05 * n01(rng);
    pr.heading_sigma_rad = engine::gon_to_rad(3.0);
    pr.speed_mps = v;
    pr.speed_sigma_mps = 0.2;
    pr.compass_offset_sigma_rad = {engine::gon_to_rad(1.0), engine::gon_to_rad(1.0)};
    pr.compass_predicted_rad = {heading, heading};
    pr.compass_predicted_sigma_rad = {p(0.5) ? 0.05 : 0.0, 0.05};
    cx.compass_lag_error_rad = {0.0, p(0.2) ? 0.1 : 0.0};
    if (p(0.3)) cx.reference_pressure_hpa = 980.0;
    const engine::PrefilterOutput o = pf.assess({ep, local, pr, cx, model, dt});
    out.push_back(clips::testing::fingerprint(o));
    clips::testing::remember_epoch(cx, ep, local, o, t, steps);
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: wikaf_dump_fingerprints RULES_DIR [SEEDS] [EPOCHS]\n");
    return 2;
  }
  const int seeds = argc > 2 ? std::atoi(argv[2]) : 20;
  const int epochs = argc > 3 ? std::atoi(argv[3]) : 300;
  for (const char* profile : {"paper-table1", "noisy-compass", "phone"}) {
    clips::ClipsOptions options;
    options.profile = profile;
    // The verdicts, not the machine's speed: on a loaded machine (or under valgrind) an epoch can
    // pass the service's 0.05 s deadline and print RULE_ERROR, so the deadlines are raised here.
    options.epoch_deadline_s = 10.0;
    options.load_deadline_s = 120.0;
    clips::LoadResult loaded = clips::ClipsPrefilter::load(argv[1], options);
    if (!loaded.ok()) {
      std::fprintf(stderr, "%s\n", loaded.error_text().c_str());
      return 1;
    }
    for (int seed = 1; seed <= seeds; ++seed) {
      clips::testing::SimulatedSession session(static_cast<std::uint64_t>(seed), epochs);
      int k = 0;
      for (const std::string& f : session.run(*loaded.prefilter))
        std::printf("%s %d %d %s\n", profile, seed, k++, f.c_str());
      k = 0;
      for (const std::string& f : rough_session(*loaded.prefilter, static_cast<std::uint64_t>(seed), epochs))
        std::printf("%s rough %d %d %s\n", profile, seed, k++, f.c_str());
    }
    std::fprintf(stderr, "%s: runtime errors %llu\n", profile,
                 static_cast<unsigned long long>(loaded.prefilter->runtime_error_count()));
  }
  return 0;
}
