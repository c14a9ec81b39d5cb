// wikaf rules check [DIR]: loads a rule base (parse errors with file and line) and runs its
// scenario tests (DIR/tests/*.json). Exit 0 only when it loads and every scenario passes. With
// --against CURRENT it also replays walks with both rule bases side by side (rules_compare).
#include <cstdio>

#include "sim/simulator.hpp"
#include "server/cli/files.hpp"
#include "server/codec/json_codec.hpp"
#include "sim/rules_compare.hpp"

#include "server/cli/cli_args.hpp"
#include "server/app/prefilters.hpp"
#ifdef WIKAF_HAVE_CLIPS
#include "server/app/rules_check.hpp"
#endif

namespace wikaf::app {

static const char* kRulesHelp =
    "usage: wikaf rules check [DIR] [--verbose]\n"
    "       wikaf rules check DIR --against CURRENT [--scenario FILE] [--seeds N] [--walk EPOCHS.jsonl]\n"
    "                         [--model causal|circular] [--list N]\n"
    "Loads the knowledge base in DIR (default: $WIKAF_RULES_DIR or the built-in rules), reports parse\n"
    "errors with file and line, and runs its scenario tests (DIR/tests/*.json: epochs in, expected\n"
    "verdicts out). Exit status 0 when it loads and every scenario passes, 1 otherwise.\n"
    "With --against CURRENT (a rule base directory, or 'builtin'), DIR is the candidate: both judge the\n"
    "same walks side by side, N seeds of the scenario (default 5 of $WIKAF_SCENARIO or vienna-tg2) or a\n"
    "stored walk (epochs as JSON lines, e.g. from 'wikaf simulate'), and the epochs whose verdicts\n"
    "changed are listed (the first N, default 30) with the accuracy of both tracks.\n";

#ifdef WIKAF_HAVE_CLIPS
namespace {

int compare_with(const std::string& candidate_dir, const std::string& against, Args& args) {
  std::string error;
  const auto current = make_prefilter("clips", against == "builtin" ? default_rules_dir() : against, error);
  const auto candidate = current ? make_prefilter("clips", candidate_dir, error) : nullptr;
  if (!candidate) {
    std::fprintf(stderr, "wikaf rules: %s\n", error.c_str());
    return 1;
  }
  long long seeds = 5, list = 30;
  if (!args.integer("seeds", seeds) || !args.integer("list", list) || seeds < 0 || seeds > 1000 || list < 0) {
    std::fprintf(stderr, "wikaf rules: --seeds must be 0..1000 and --list at least 0\n");
    return 1;
  }
  engine::SessionOptions options;
  if (!parse_motion_model(args.value_or("model", "causal"), options.motion_model, error)) {
    std::fprintf(stderr, "wikaf rules: %s\n", error.c_str());
    return 1;
  }
  std::vector<ReplayWalk> walks;
  if (auto file = args.value("walk")) {
    const auto text = read_file(*file);
    ReplayWalk w;
    w.name = *file;
    if (!text || decode_epochs(*text, w.epochs)) {
      std::fprintf(stderr, "wikaf rules: %s: %s\n", file->c_str(), text ? "does not decode as epochs" : "cannot read");
      return 1;
    }
    walks.push_back(std::move(w));
    if (!args.value("seeds")) seeds = 0;
  }
  if (seeds > 0) {
    engine::Scenario scenario;
    if (!load_scenario(args.value_or("scenario", default_scenario_path()), "wikaf rules", scenario)) return 1;
    options.origin = scenario.origin;
    for (long long seed = 1; seed <= seeds; ++seed) {
      engine::SimulationOptions so;
      so.seed = static_cast<std::uint64_t>(seed);
      ReplayWalk w;
      w.name = scenario.name + " seed " + std::to_string(seed);
      for (auto& se : engine::simulate(scenario, so)) {
        w.epochs.push_back(std::move(se.epoch));
        w.truth.push_back(se.truth);
      }
      walks.push_back(std::move(w));
    }
  }
  std::printf("\nside by side: current %s, candidate %s (%s model)\n", current->name().c_str(),
              candidate->name().c_str(), engine::to_string(options.motion_model));
  std::fputs(comparison_text(compare_rule_bases(*current, *candidate, walks, options, static_cast<std::size_t>(list))).c_str(),
             stdout);
  return 0;
}

}  // namespace
#endif

int cmd_rules(int argc, char** argv) {
  Args args(argc, argv, {"against", "scenario", "seeds", "walk", "model", "list"}, {"verbose", "help"});
  if (args.flag("help")) {
    std::fputs(kRulesHelp, stdout);
    return 0;
  }
  if (args.error() || args.positional().empty() || args.positional()[0] != "check" || args.positional().size() > 2) {
    std::fprintf(stderr, "wikaf rules: %s\n%s", args.error() ? args.error()->c_str() : "expected 'check [DIR]'",
                 kRulesHelp);
    return 2;
  }
#ifdef WIKAF_HAVE_CLIPS
  const std::string dir = args.positional().size() == 2 ? args.positional()[1] : default_rules_dir();
  const RuleCheckReport report = check_rule_base(dir);
  std::fputs(report.to_text(args.flag("verbose")).c_str(), stdout);
  if (auto against = args.value("against")) {
    if (!report.loaded) return 1;
    if (compare_with(dir, *against, args) != 0) return 2;
  }
  return report.ok() ? 0 : 1;
#else
  std::fprintf(stderr, "wikaf rules: the CLIPS knowledge base is not part of this build\n");
  return 1;
#endif
}

}  // namespace wikaf::app
