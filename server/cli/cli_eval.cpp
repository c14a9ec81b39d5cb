// wikaf eval: the engine on simulated scenarios (many seeds, both motion models) beside the
// paper's Table 2; recorded logs are evaluated by cli_eval_logs.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>

#include "sim/evaluation.hpp"
#include "server/cli/cli_eval.hpp"
#include "server/cli/cli_parse.hpp"
#include "server/cli/files.hpp"
#include "server/codec/json_codec.hpp"
#include "server/app/prefilters.hpp"

namespace wikaf::app {

namespace {

void print_table(const engine::Scenario& sc, const std::vector<engine::ScenarioEvaluation>& evs) {
  std::printf("%-24s %-10s %7s %7s %7s", "section", "GNSS", "paper", "raw A", "ideal");
  for (const auto& e : evs)
    std::printf("  %11s %9s", (std::string(engine::to_string(e.model)) + " live").c_str(), "smoothed");
  std::printf("\n");
  for (size_t s = 0; s < sc.sections.size(); ++s) {
    std::printf("%-24s %-10s %5.2f m", sc.sections[s].name.c_str(), sc.sections[s].paper_gnss.c_str(),
                sc.sections[s].paper_rms_m);
    for (const double v : {evs.empty() ? NAN : evs.front().sections[s].raw_gnss_a_rms_m,
                           evs.empty() ? NAN : evs.front().sections[s].ideal_rms_m}) {
      if (std::isfinite(v))
        std::printf(" %5.2f m", v);
      else
        std::printf(" %7s", "-");
    }
    for (const auto& e : evs) std::printf("  %9.2f m %7.2f m", e.sections[s].rms_m, e.sections[s].smoothed_rms_m);
    std::printf("\n");
  }
  std::printf("%-24s %-10s %7s %7s %7s", "whole walk", "", "", "", "");
  for (const auto& e : evs) std::printf("  %9.2f m %7.2f m", e.walk_rms_m, e.walk_smoothed_rms_m);
  std::printf("\n\n");
  for (const auto& e : evs) {
    std::printf(
        "%-8s prefilter %-12s NEES avg %.2f (95 %% band %.2f..%.2f, %.0f %% of epochs inside); mean 1-sigma %.2f m; "
        "resets %d\n",
        engine::to_string(e.model), e.prefilter.c_str(), e.anees, e.nees_band_low, e.nees_band_high,
        100.0 * e.fraction_epochs_in_band, e.mean_sigma_m, e.resets);
    std::printf("%-8s corners: max cross-track error within 20 m after each turn: mean %.2f m, worst %.2f m\n",
                engine::to_string(e.model), e.corner_cross_track_mean_m, e.corner_cross_track_max_m);
    auto pct = [](long a, long b) { return b ? 100.0 * a / b : NAN; };
    std::printf(
        "%-8s GNSS jumps >= 15 m caught %ld/%ld (%.1f %%), clean fixes rejected %ld/%ld (%.2f %%), "
        "down-weighted %.2f %%; compass disturbances >= 15 gon caught %ld/%ld (%.1f %%), clean readings "
        "rejected %.2f %%, down-weighted %.2f %%\n",
        engine::to_string(e.model), e.gnss.outliers_caught, e.gnss.outliers,
        pct(e.gnss.outliers_caught, e.gnss.outliers), e.gnss.clean_rejected, e.gnss.clean,
        pct(e.gnss.clean_rejected, e.gnss.clean), pct(e.gnss.clean_downweighted, e.gnss.clean),
        e.compass.outliers_caught, e.compass.outliers, pct(e.compass.outliers_caught, e.compass.outliers),
        pct(e.compass.clean_rejected, e.compass.clean), pct(e.compass.clean_downweighted, e.compass.clean));
  }
}

/// A prefilter for the scenario runs: the service's ones, or the truth oracle.
std::shared_ptr<const engine::Prefilter> make_eval_prefilter(const std::string& name, const std::string& rules_dir,
                                                             const engine::ScenarioEvalOptions& o, std::string& error) {
  if (name == "oracle")
    return std::make_shared<engine::OraclePrefilter>(o.gnss_jump_threshold_m, o.compass_disturbance_threshold_rad);
  auto p = make_prefilter(name, rules_dir, error);
  if (!p && error.rfind("unknown prefilter", 0) == 0)
    error = "unknown prefilter '" + name + "' (pass-through, clips or, for simulated walks, oracle)";
  return p;
}

double mean_section_rms_m(const engine::ScenarioEvaluation& e) {
  double sum = 0.0;
  for (const auto& s : e.sections) sum += s.rms_m;
  return e.sections.empty() ? NAN : sum / static_cast<double>(e.sections.size());
}

/// The live r.m.s. per section with the prefilter and with the one it is compared to.
void print_comparison(const engine::Scenario& sc, const std::vector<engine::ScenarioEvaluation>& evs,
                      const std::vector<engine::ScenarioEvaluation>& base) {
  std::printf("\nprefilter %s against %s (live r.m.s. per section; change = %s / %s - 1)\n\n",
              evs.front().prefilter.c_str(), base.front().prefilter.c_str(), evs.front().prefilter.c_str(),
              base.front().prefilter.c_str());
  for (size_t m = 0; m < evs.size(); ++m) {
    const engine::ScenarioEvaluation& a = evs[m];
    const engine::ScenarioEvaluation& b = base[m];
    // Columns as wide as the names (a rule base's name carries its version).
    const int wa = static_cast<int>(std::max<std::size_t>(a.prefilter.size(), 12));
    const int wb = static_cast<int>(std::max<std::size_t>(b.prefilter.size(), 12));
    std::printf("%-24s %7s %*s %*s %9s\n", (std::string(engine::to_string(a.model)) + " model").c_str(), "paper", wa,
                a.prefilter.c_str(), wb, b.prefilter.c_str(), "change");
    int worse = 0;
    for (size_t s = 0; s < sc.sections.size(); ++s) {
      const double ra = a.sections[s].rms_m, rb = b.sections[s].rms_m;
      if (ra > rb) ++worse;
      std::printf("%-24s %5.2f m %*.2f m %*.2f m %+7.1f %%\n", sc.sections[s].name.c_str(), sc.sections[s].paper_rms_m,
                  wa - 2, ra, wb - 2, rb, 100.0 * (ra / rb - 1.0));
    }
    const double ma = mean_section_rms_m(a), mb = mean_section_rms_m(b);
    std::printf("%-24s %7s %*.2f m %*.2f m %+7.1f %%\n", "mean of the sections", "", wa - 2, ma, wb - 2, mb,
                100.0 * (ma / mb - 1.0));
    std::printf("sections worse than with %s: %d of %zu\n\n", b.prefilter.c_str(), worse, sc.sections.size());
  }
}

}  // namespace

namespace {

const char* kEvalDescription =
    "Runs the scenario over N seeds and prints per report section the r.m.s. of the filtered track beside the\n"
    "paper's value and the r.m.s. of GNSS receiver A's fixes as delivered (raw A) and of the ideal causal\n"
    "filter (ideal: it knows the simulator's GNSS error model and the walked path but for a step-scale and a\n"
    "heading error it has to learn, with the session's a priori sigmas), for each motion model; the filter's\n"
    "consistency (average NEES, 2 dof, with its 95 % band); the overshoot after turns (max cross-track error\n"
    "within 20 m after each turn); and how injected outliers were judged.\n"
    "With LOG... it runs recorded GetSensorData logs instead (see --help-logs).\n"
    "Prefilter NAME: clips (the knowledge base in --rules DIR, default the built-in rules), pass-through\n"
    "(innovation gating alone) or oracle (knows the simulator's truth and rejects exactly the readings it\n"
    "disturbed by the outlier thresholds or more, GNSS jumps of 15 m and compass disturbances of 15 gon:\n"
    "what perfect detection by rejection gives). --compare-prefilter NAME runs the walks with both and\n"
    "prints per section the two live r.m.s. values, the change, and the mean of the sections (simulated\n"
    "walks only).\n"
    "Exit status 0 when every section is at or below the paper's value for the better model and the average\n"
    "NEES lies inside its band (for --prefilter; the compared one does not count); 3 otherwise.";

/// Parses wikaf eval's arguments; an exit status when done (help or a usage error).
std::optional<int> parse_eval_arguments(int argc, char** argv, EvalArguments& a) {
  CLI::App app{kEvalDescription, "wikaf eval"};
  configure_parser(app);
  a.scenario = default_scenario_path();
  a.prefilter = default_prefilter_name();
  app.add_option("LOG", a.logs, "recorded GetSensorData logs (instead of the simulated scenario)")->default_str("");
  CLI::Option* scenario =
      app.add_option("--scenario", a.scenario, "scenario file ($WIKAF_SCENARIO or the shared vienna-tg2)");
  CLI::Option* seeds = app.add_option("--seeds", a.seeds, "number of seeds, 1..100000")->transform(kDecimalInteger);
  CLI::Option* first_seed = app.add_option("--first-seed", a.first_seed, "the first seed")->transform(kDecimalInteger);
  app.add_option("--model", a.model, "motion model: both, causal or circular (LOGs: causal or circular)")
      ->default_str("both; causal for LOGs");
  app.add_option("--prefilter", a.prefilter, "prefilter NAME: clips, pass-through or oracle (simulated walks)");
  app.add_option("--rules", a.rules, "knowledge base directory for clips (default: the built-in rules)");
  app.add_option("--compare-prefilter", a.compare_prefilter, "a second prefilter to compare with (simulated walks)");
  CLI::Option* no_outliers = app.add_flag("--no-outliers", a.no_outliers, "no GNSS outliers (simulated walks)");
  CLI::Option* no_disturbances =
      app.add_flag("--no-disturbances", a.no_disturbances, "no magnetic disturbances (simulated walks)");
  app.add_flag("--help-logs", a.help_logs, "describe the evaluation of recorded logs");
  app.add_option("--out-dir", a.out_dir, "where the CSV files and the report go (LOGs)");
  app.add_option("--rate-hz", a.rate_hz, "epoch rate, 2..100 Hz (LOGs)")->default_str("2");
  app.add_option("--report", a.report, "the HTML report (LOGs)")->default_str("<out-dir>/eval-report.html");
  app.add_option("--profile", a.profile, "device profile: phone or paper-table1 (LOGs; or $WIKAF_DEVICE_PROFILE)")
      ->default_str("phone");
  app.add_flag("--drop-satless", a.drop_satless, "drop GNSS fixes with no satellites in use (LOGs)");
  if (const auto status = parse_arguments(app, argc, argv)) return status;
  a.compare_given = app.count("--compare-prefilter") > 0;
  for (const CLI::Option* o : {scenario, seeds, first_seed, no_outliers, no_disturbances})
    if (o->count() > 0) a.simulation_only.push_back(o->get_name().substr(2));
  a.help = app.help();
  return std::nullopt;
}

}  // namespace

int cmd_eval(int argc, char** argv) {
  EvalArguments a;
  if (const auto status = parse_eval_arguments(argc, argv, a)) return *status;
  if (!a.logs.empty() || a.help_logs) {
    if (a.compare_given) {
      std::fprintf(stderr, "wikaf eval: --compare-prefilter is for simulated walks, not for logs\n");
      return 2;
    }
    return cmd_eval_logs(a);
  }
  const long long seeds = a.seeds, first_seed = a.first_seed;
  if (seeds < 1 || seeds > 100000) {
    std::fprintf(stderr, "wikaf eval: --seeds must be 1..100000\n");
    return 2;
  }
  engine::Scenario scenario;
  if (!load_scenario(a.scenario, "wikaf eval", scenario)) return 1;
  std::string error;
  const engine::ScenarioEvalOptions defaults;
  auto prefilter = make_eval_prefilter(a.prefilter, a.rules, defaults, error);
  if (!prefilter) {
    std::fprintf(stderr, "wikaf eval: %s\n", error.c_str());
    return 1;
  }
  std::shared_ptr<const engine::Prefilter> compare;
  if (a.compare_given) {
    compare = make_eval_prefilter(a.compare_prefilter, a.rules, defaults, error);
    if (!compare) {
      std::fprintf(stderr, "wikaf eval: %s\n", error.c_str());
      return 1;
    }
  }
  std::vector<engine::MotionModelKind> models;
  const std::string m = a.model.empty() ? "both" : a.model;
  if (m == "both")
    models = {engine::MotionModelKind::circular, engine::MotionModelKind::causal};
  else {
    engine::MotionModelKind k;
    if (!parse_motion_model(m, k, error)) {
      std::fprintf(stderr, "wikaf eval: %s\n", error.c_str());
      return 2;
    }
    models = {k};
  }
  std::vector<engine::ScenarioEvaluation> evs, base;
  for (engine::MotionModelKind k : models) {
    engine::ScenarioEvalOptions o;
    o.seeds = static_cast<int>(seeds);
    o.first_seed = static_cast<std::uint64_t>(first_seed);
    o.session.motion_model = k;
    o.simulation.gnss_outliers = !a.no_outliers;
    o.simulation.magnetic_disturbances = !a.no_disturbances;
    o.reference_columns = evs.empty();  // printed from the first evaluation
    evs.push_back(engine::evaluate_scenario(scenario, *prefilter, o));
    o.reference_columns = false;
    if (compare) base.push_back(engine::evaluate_scenario(scenario, *compare, o));
  }
  std::printf("%s: %lld seeds from %lld, %.0f m walk; horizontal r.m.s. of the track per report section\n\n",
              scenario.name.c_str(), seeds, first_seed, engine::route_length_m(scenario));
  print_table(scenario, evs);

  // Verdict: every section at or below the paper for the better model (lower walk r.m.s.), NEES in band.
  size_t best = 0;
  for (size_t i = 1; i < evs.size(); ++i)
    if (evs[i].walk_rms_m < evs[best].walk_rms_m) best = i;
  bool sections_ok = true;
  for (const auto& s : evs[best].sections) sections_ok = sections_ok && s.rms_m <= s.paper_rms_m;
  const bool nees_ok = evs[best].anees >= evs[best].nees_band_low && evs[best].anees <= evs[best].nees_band_high;
  std::printf("\nbetter model: %s; every section at or below the paper: %s; average NEES inside its band: %s\n",
              engine::to_string(evs[best].model), sections_ok ? "yes" : "NO", nees_ok ? "yes" : "NO");
  if (evs.size() == 2) {
    std::printf("corner overshoot, causal vs circular: %.2f m vs %.2f m (mean of the max cross-track error)\n",
                evs[1].corner_cross_track_mean_m, evs[0].corner_cross_track_mean_m);
  }
  if (compare) print_comparison(scenario, evs, base);
  return sections_ok && nees_ok ? 0 : 3;
}

}  // namespace wikaf::app
