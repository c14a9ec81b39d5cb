// wikaf simulate: a scenario through the simulator; epochs with truth as JSON lines, or (with
// --estimate) the engine's estimates and a summary.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>

#include "sim/evaluation.hpp"
#include "engine/session.hpp"
#include "sim/simulator.hpp"
#include "server/cli/cli_args.hpp"
#include "server/cli/files.hpp"
#include "server/codec/json_codec.hpp"
#include "server/codec/scenario_json.hpp"
#include "server/app/prefilters.hpp"

namespace wikaf::app {

static const char* kSimulateHelp =
    "usage: wikaf simulate [--scenario FILE] [--seed N] [--out FILE] [--no-outliers] [--no-disturbances]\n"
    "                      [--estimate [--model causal|circular] [--prefilter NAME] [--explain]]\n"
    "Simulates a walk of the scenario (default: $WIKAF_SCENARIO or the shared vienna-tg2 scenario).\n"
    "Without --estimate: writes one JSON line per epoch, {\"epoch\": {...}, \"truth\": {...}}, to --out or stdout.\n"
    "With --estimate: runs the engine on the walk and prints one line per estimate and a summary.\n";

int cmd_simulate(int argc, char** argv) {
  Args args(argc, argv, {"scenario", "seed", "out", "model", "prefilter", "rules"},
            {"no-outliers", "no-disturbances", "estimate", "explain", "help"});
  long long seed = 1;
  if (args.flag("help")) {
    std::fputs(kSimulateHelp, stdout);
    return 0;
  }
  if (args.error() || !args.integer("seed", seed)) {
    std::fprintf(stderr, "wikaf simulate: %s\n%s", args.error()->c_str(), kSimulateHelp);
    return 2;
  }
  engine::Scenario scenario;
  if (!load_scenario(args.value_or("scenario", default_scenario_path()), "wikaf simulate", scenario)) return 1;
  engine::SimulationOptions so;
  so.seed = static_cast<std::uint64_t>(seed);
  so.gnss_outliers = !args.flag("no-outliers");
  so.magnetic_disturbances = !args.flag("no-disturbances");
  const auto walk = engine::simulate(scenario, so);

  std::ofstream file;
  std::ostream* out = &std::cout;
  if (auto o = args.value("out")) {
    file.open(*o);
    if (!file) {
      std::fprintf(stderr, "wikaf simulate: cannot write '%s'\n", o->c_str());
      return 1;
    }
    out = &file;
  }
  if (!args.flag("estimate")) {
    for (const auto& se : walk) *out << "{\"epoch\":" << encode_epoch(se.epoch) << ",\"truth\":" << encode_truth(se.truth) << "}\n";
    std::fprintf(stderr, "wikaf simulate: %s seed %lld: %zu epochs, %.0f m\n", scenario.name.c_str(), seed, walk.size(),
                 engine::route_length_m(scenario));
    return 0;
  }
  engine::SessionOptions sopt;
  std::string error;
  if (!parse_motion_model(args.value_or("model", "causal"), sopt.motion_model, error)) {
    std::fprintf(stderr, "wikaf simulate: %s\n", error.c_str());
    return 2;
  }
  auto prefilter = make_prefilter(args.value_or("prefilter", default_prefilter_name()), args.value_or("rules", ""), error);
  if (!prefilter) {
    std::fprintf(stderr, "wikaf simulate: %s\n", error.c_str());
    return 1;
  }
  sopt.origin = scenario.origin;
  engine::Session session(sopt, *prefilter);
  double sum2 = 0;
  int n = 0, dr = 0;
  char line[512];
  for (const auto& se : walk) {
    const engine::Estimate e = session.process(se.epoch);
    if (args.flag("explain")) {
      *out << encode_estimate(e, true) << "\n";
    } else {
      const double err = e.valid ? engine::horizontal_error_m(e, se.truth) : NAN;
      std::snprintf(line, sizeof line, "t=%6.1f s  lat=%.7f lon=%.7f  sigma=%5.2f m  error=%5.2f m  %-14s %s\n", e.t_s,
                    e.lat_deg, e.lon_deg, e.sigma_m, err, engine::to_string(e.mode),
                    engine::to_string(e.situation.gnss_class));
      *out << line;
    }
    if (e.valid) {
      const double err = engine::horizontal_error_m(e, se.truth);
      sum2 += err * err;
      ++n;
      dr += e.mode == engine::EstimateMode::dead_reckoning;
    }
  }
  std::fprintf(stderr,
               "summary: %s seed %lld, model %s, prefilter %s: %zu epochs, %d estimates, r.m.s. error %.2f m, "
               "%d epochs dead reckoning, %d filter resets\n",
               scenario.name.c_str(), seed, engine::to_string(sopt.motion_model), prefilter->name().c_str(), walk.size(),
               n, n ? std::sqrt(sum2 / n) : NAN, dr, session.resets());
  return 0;
}

}  // namespace wikaf::app
