#pragma once
// wikaf eval's arguments, parsed once by cmd_eval (cli_eval.cpp) for both of its forms: simulated
// scenarios, and recorded logs (cmd_eval_logs, cli_eval_logs.cpp).
#include <string>
#include <vector>

namespace wikaf::app {

struct EvalArguments {
  std::vector<std::string> logs;  ///< LOG...; empty = simulated scenarios
  std::string scenario, model, prefilter, compare_prefilter, rules, out_dir = ".", rate_hz, report, profile;
  long long seeds = 20, first_seed = 1;
  bool help_logs = false, no_outliers = false, no_disturbances = false, drop_satless = false;
  bool compare_given = false;                ///< --compare-prefilter was given
  std::vector<std::string> simulation_only;  ///< the options given that are for simulated walks, e.g. "seeds"
  std::string help;                          ///< the options with their defaults, as --help prints them
};

/// wikaf eval LOG...: 0, 1 when a log cannot be read, has no landmarks, an output cannot be written
/// or an option is wrong for logs, 2 for a bad --profile.
int cmd_eval_logs(const EvalArguments& args);

}  // namespace wikaf::app
