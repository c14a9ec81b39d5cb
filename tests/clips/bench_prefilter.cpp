// Benchmark of the CLIPS prefilter on full epochs (two GNSS fixes, two compasses, two barometers,
// steps, a valid prediction): median and p99 microseconds per epoch on one core.
// Not a test. Usage: wikaf_bench_prefilter [RULES_DIR] [EPOCHS]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "engine/clips/clips_prefilter.hpp"
#include "engine/units.hpp"
#include "session_bookkeeping.hpp"

using namespace wikaf;

int main(int argc, char** argv) {
  const std::string dir = argc > 1 ? argv[1] : WIKAF_SOURCE_RULES_DIR;
  const int epochs = argc > 2 ? std::atoi(argv[2]) : 200000;
  clips::LoadResult loaded = clips::ClipsPrefilter::load(dir);
  if (!loaded.ok()) {
    std::fprintf(stderr, "%s\n", loaded.error_text().c_str());
    return 1;
  }
  const clips::ClipsPrefilter& pf = *loaded.prefilter;
  const engine::StochasticModel model = engine::paper_table1_model();
  std::mt19937_64 rng(42);
  std::normal_distribution<double> n01(0.0, 1.0);

  // A walk east at 1.3 m/s, one epoch per second.
  engine::SessionKnowledge cx;
  engine::Prediction pr;
  pr.valid = true;
  pr.cov_yy_m2 = pr.cov_xx_m2 = 2.0;
  pr.heading_sigma_rad = engine::gon_to_rad(3.0);
  pr.speed_mps = 1.3;
  pr.speed_sigma_mps = 0.2;
  pr.compass_offset_sigma_rad = {engine::gon_to_rad(1.0), engine::gon_to_rad(1.0)};
  std::vector<double> us;
  us.reserve(static_cast<std::size_t>(epochs));
  std::int64_t steps = 0;
  std::size_t flagged = 0;
  for (int k = 0; k < epochs + 1000; ++k) {
    const double t = k;
    const double y = 1.3 * t;
    engine::Epoch ep;
    ep.t_s = t;
    ep.seq = k;
    for (int r = 0; r < 2; ++r) {
      engine::GnssFix f;
      f.receiver = r;
      f.accuracy_m = r == 0 ? 2.5 : 6.0;
      f.satellites = 8;
      f.hdop = 1.2;
      f.speed_mps = 1.3;
      f.course_rad = engine::kPi / 2;
      ep.gnss.push_back(f);
    }
    std::vector<engine::LocalFix> local = {{0, y + 0.3 * n01(rng), 0.3 * n01(rng), 2.5},
                                           {1, y + 1.0 * n01(rng), 1.0 * n01(rng), 6.0}};
    ep.compass = {{0, engine::kPi / 2 + 0.05 * n01(rng), 48.0}, {1, engine::kPi / 2 + 0.03 * n01(rng), 47.0}};
    ep.pressure = {{0, 980.0 + 0.02 * n01(rng), 15.0}, {1, 980.5 + 0.1 * n01(rng), 15.0}};
    steps += 2;
    ep.steps = engine::StepReading{steps, 0.68};
    pr.y_east_m = y;
    pr.x_north_m = 0.0;
    pr.heading_rad = engine::kPi / 2;
    const double dt = k == 0 ? 0.0 : 1.0;
    const engine::PrefilterInput in{ep, local, pr, cx, model, dt};
    const auto t0 = std::chrono::steady_clock::now();
    const engine::PrefilterOutput out = pf.assess(in);
    const auto t1 = std::chrono::steady_clock::now();
    if (k >= 1000) us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
    if (!out.flags.empty()) ++flagged;
    clips::testing::remember_epoch(cx, ep, local, out, t, steps);
  }
  // The median of each fifth of the run as well: on a shared machine the best fifth is the figure
  // least disturbed by other processes.
  double best_fifth_median = INFINITY;
  for (int part = 0; part < 5; ++part) {
    std::vector<double> fifth(us.begin() + static_cast<std::ptrdiff_t>(part * us.size() / 5),
                              us.begin() + static_cast<std::ptrdiff_t>((part + 1) * us.size() / 5));
    std::sort(fifth.begin(), fifth.end());
    if (!fifth.empty()) best_fifth_median = std::min(best_fifth_median, fifth[fifth.size() / 2]);
  }
  std::sort(us.begin(), us.end());
  const auto q = [&](double p) { return us[static_cast<std::size_t>(p * static_cast<double>(us.size() - 1))]; };
  std::printf("wikaf_bench_prefilter: rule base %s, %zu epochs (full: 2 GNSS, 2 compasses, 2 barometers, steps)\n",
              pf.version().c_str(), us.size());
  std::printf("  median %.2f us   p90 %.2f us   p99 %.2f us   max %.1f us   (epochs with flags: %.1f %%)\n", q(0.5),
              q(0.9), q(0.99), us.back(), 100.0 * static_cast<double>(flagged) / static_cast<double>(epochs + 1000));
  std::printf("  best fifth's median %.2f us\n", best_fifth_median);
  std::printf("  runtime errors: %llu, environments: %llu\n", static_cast<unsigned long long>(pf.runtime_error_count()),
              static_cast<unsigned long long>(pf.environments_created()));
  return 0;
}
