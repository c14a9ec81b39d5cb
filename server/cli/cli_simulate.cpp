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
#include "server/cli/cli_parse.hpp"
#include "server/cli/files.hpp"
#include "server/codec/json_codec.hpp"
#include "server/codec/scenario_json.hpp"
#include "server/app/prefilters.hpp"

namespace wikaf::app {

int cmd_simulate(int argc, char** argv) {
  CLI::App app{
      "Simulates a walk of the scenario. Without --estimate: writes one JSON line per epoch,\n"
      "{\"epoch\": {...}, \"truth\": {...}}, to --out or stdout. With --estimate: runs the engine on\n"
      "the walk and prints one line per estimate and a summary.",
      "wikaf simulate"};
  configure_parser(app);
  std::string scenario_path = default_scenario_path(), out_path, model = "causal",
              prefilter_name = default_prefilter_name(), rules_dir;
  long long seed = 1;
  bool no_outliers = false, no_disturbances = false, estimate = false, explain = false;
  app.add_option("--scenario", scenario_path, "scenario file ($WIKAF_SCENARIO or the shared vienna-tg2)");
  app.add_option("--seed", seed, "the simulator's seed")->transform(kDecimalInteger);
  app.add_option("--out", out_path, "output file (default: stdout)");
  app.add_flag("--no-outliers", no_outliers, "no GNSS outliers");
  app.add_flag("--no-disturbances", no_disturbances, "no magnetic disturbances");
  app.add_flag("--estimate", estimate, "run the engine on the walk");
  app.add_option("--model", model, "motion model, causal or circular (with --estimate)");
  app.add_option("--prefilter", prefilter_name, "prefilter: clips or pass-through (with --estimate)");
  app.add_option("--rules", rules_dir, "knowledge base directory for clips (default: the built-in rules)");
  app.add_flag("--explain", explain, "print each estimate as JSON with its explanation (with --estimate)");
  if (const auto status = parse_arguments(app, argc, argv)) return *status;
  engine::Scenario scenario;
  if (!load_scenario(scenario_path, "wikaf simulate", scenario)) return 1;
  engine::SimulationOptions so;
  so.seed = static_cast<std::uint64_t>(seed);
  so.gnss_outliers = !no_outliers;
  so.magnetic_disturbances = !no_disturbances;
  const auto walk = engine::simulate(scenario, so);

  std::ofstream file;
  std::ostream* out = &std::cout;
  if (!out_path.empty()) {
    file.open(out_path);
    if (!file) {
      std::fprintf(stderr, "wikaf simulate: cannot write '%s'\n", out_path.c_str());
      return 1;
    }
    out = &file;
  }
  if (!estimate) {
    for (const auto& se : walk)
      *out << "{\"epoch\":" << encode_epoch(se.epoch) << ",\"truth\":" << encode_truth(se.truth) << "}\n";
    std::fprintf(stderr, "wikaf simulate: %s seed %lld: %zu epochs, %.0f m\n", scenario.name.c_str(), seed, walk.size(),
                 engine::route_length_m(scenario));
    return 0;
  }
  engine::SessionOptions sopt;
  std::string error;
  if (!parse_motion_model(model, sopt.motion_model, error)) {
    std::fprintf(stderr, "wikaf simulate: %s\n", error.c_str());
    return 2;
  }
  auto prefilter = make_prefilter(prefilter_name, rules_dir, error);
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
    if (explain) {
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
               scenario.name.c_str(), seed, engine::to_string(sopt.motion_model), prefilter->name().c_str(),
               walk.size(), n, n ? std::sqrt(sum2 / n) : NAN, dr, session.resets());
  return 0;
}

}  // namespace wikaf::app
