// Engine benchmark: per-epoch cost of engine::Session::process on realistic full epochs (two GNSS
// fixes, two compasses, two barometers, steps) for both motion models, with the knowledge base
// (CLIPS) and with the pass-through prefilter, and the RTS smoother over a one-hour walk.
// One thread. Prints rows of the table of scripts/bench.sh ("| area | what | result | target |").
// Usage: wikaf_bench_engine [RULES_DIR [EPOCHS]] (EPOCHS: the walk's first EPOCHS epochs only, default all
// 3,600; a small count for callgrind)
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "engine/session.hpp"
#include "sim/simulator.hpp"
#include "engine/smoother.hpp"
#include "engine/units.hpp"
#include "bench_walk.hpp"
#ifdef WIKAF_HAVE_CLIPS
#include "engine/clips/clips_prefilter.hpp"
#endif

using namespace wikaf::engine;
using Clock = std::chrono::steady_clock;

namespace {
/// This thread's CPU time, s: on a shared machine it leaves out the time other processes ran.
double thread_cpu_s() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}
}  // namespace

using wikaf::bench::fmt;
using wikaf::bench::percentile;
using wikaf::bench::row;

int main(int argc, char** argv) {
  const Scenario sc = wikaf::bench::hour_walk();
  SimulationOptions so;
  so.seed = 42;
  std::vector<SimEpoch> walk = simulate(sc, so);
  if (argc > 2) {
    const long epochs = std::atol(argv[2]);
    if (epochs < 2) {
      std::fprintf(stderr, "EPOCHS must be at least 2\n");
      return 2;
    }
    if (static_cast<std::size_t>(epochs) < walk.size()) walk.resize(static_cast<std::size_t>(epochs));
  }
  std::fprintf(stderr, "engine benchmark: %zu full epochs (1 Hz, %.0f s walk), one thread\n", walk.size(),
               walk.back().epoch.t_s);
  const PassThroughPrefilter pass;
  std::vector<std::pair<std::string, const Prefilter*>> prefilters = {{"pass-through", &pass}};
#ifdef WIKAF_HAVE_CLIPS
  const std::string rules = argc > 1 ? argv[1] : WIKAF_SOURCE_RULES_DIR;
  // The sandbox's deadlines (0.05 s an epoch, 2 s to load) raised, so that a run under callgrind
  // (some 50 times slower) is not stopped by the watch, which then reads the clock all the same.
  wikaf::clips::ClipsOptions clips_options;
  clips_options.epoch_deadline_s = 10.0;
  clips_options.load_deadline_s = 120.0;
  wikaf::clips::LoadResult loaded = wikaf::clips::ClipsPrefilter::load(rules, clips_options);
  if (!loaded.ok()) {
    std::fprintf(stderr, "%s\n", loaded.error_text().c_str());
    return 1;
  }
  prefilters.insert(prefilters.begin(), {"knowledge base (clips)", loaded.prefilter.get()});
#else
  (void)argc, (void)argv;
#endif
  std::vector<FilterStep> history;
  std::vector<StateBound> bounds;
  StateLayout layout;
  for (const auto& [pf_name, pf] : prefilters) {
    for (MotionModelKind k : {MotionModelKind::causal, MotionModelKind::circular}) {
      SessionOptions o;
      o.motion_model = k;
      o.origin = sc.origin;
      o.track_floor = true;
      o.keep_history = false;  // as in the service's live sessions
      std::vector<double> us, best_us;
      double best_total_s = 1e99, best_cpu_s = 1e99;
      // Three runs over the hour; the fastest run's figures (the least disturbed on a shared machine).
      for (int rep = 0; rep < 3; ++rep) {
        Session s(o, *pf);
        us.clear();
        us.reserve(walk.size());
        const auto t0 = Clock::now();
        const double c0 = thread_cpu_s();
        for (const SimEpoch& se : walk) {
          const auto a = Clock::now();
          const Estimate e = s.process(se.epoch);
          const auto b = Clock::now();
          if (!e.valid && se.epoch.t_s > 5) std::fprintf(stderr, "invalid estimate at %.0f\n", se.epoch.t_s);
          us.push_back(std::chrono::duration<double, std::micro>(b - a).count());
        }
        const double total_s = std::chrono::duration<double>(Clock::now() - t0).count();
        best_cpu_s = std::min(best_cpu_s, thread_cpu_s() - c0);
        if (total_s < best_total_s) best_total_s = total_s, best_us = us;
      }
      const double per_s = static_cast<double>(walk.size()) / best_total_s;
      const bool kb = pf != &pass;
      row("engine, 1 core", std::string(to_string(k)) + ", " + pf_name,
          fmt("%.0f epochs/s (%.0f per CPU-second); median %.1f us, p99 %.1f us", per_s,
              static_cast<double>(walk.size()) / best_cpu_s, percentile(best_us, 0.5), percentile(best_us, 0.99)),
          kb ? wikaf::bench::verdict("≥100,000/s", per_s >= 100000) : "-");
    }
  }
#ifdef WIKAF_HAVE_CLIPS
  if (const std::uint64_t n = loaded.prefilter->runtime_error_count())
    std::fprintf(stderr, "the knowledge base failed on %llu epochs (RULE_ERROR)\n", static_cast<unsigned long long>(n));
#endif
  // RTS smoother over the one-hour walk (causal, pass-through, history kept as for ?smoothed=true).
  {
    SessionOptions o;
    o.origin = sc.origin;
    o.keep_history = true;
    Session s(o, pass);
    for (const SimEpoch& se : walk) s.process(se.epoch);
    history = s.history(), layout = s.layout(), bounds = s.state_bounds();
  }
  std::vector<double> ms, cpu_ms;
  for (int rep = 0; rep < 9; ++rep) {
    const auto t0 = Clock::now();
    const double c0 = thread_cpu_s();
    const auto sm = rts_smooth(history, layout, bounds);
    cpu_ms.push_back(1e3 * (thread_cpu_s() - c0));
    ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
    if (sm.size() != history.size()) return 1;
  }
  const double med = percentile(ms, 0.5);
  row("RTS smoother", fmt("one-hour walk, %zu steps, %d states", history.size(), layout.size),
      fmt("%.2f ms (median of 9; best %.2f ms; %.2f ms of CPU time)", med, *std::min_element(ms.begin(), ms.end()),
          percentile(cpu_ms, 0.5)),
      med < 10 ? "<10 ms: met" : "<10 ms: missed");
  return 0;
}
