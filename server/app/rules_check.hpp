#pragma once
// `wikaf rules check DIR`: loads a rule base (parse errors with file and line) and runs its
// scenario tests, DIR/tests/*.json: epochs (with context and prediction) in, expected verdicts,
// codes, situation and flags out. The format is described in rules/tests/README.md.
#include <cstddef>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/epoch.hpp"
#include "engine/prefilter.hpp"
#include "engine/stochastic_model.hpp"

namespace wikaf::app {

/// One scenario's inputs, as a session would hand them to the prefilter.
struct ScenarioInput {
  engine::Epoch epoch;
  std::vector<engine::LocalFix> gnss_local;
  engine::Prediction prediction;
  engine::SessionKnowledge context;
  engine::StochasticModel model = engine::paper_table1_model();
  double dt_s = 0.0;
  std::string profile = "paper-table1";  ///< device profile the scenario runs under

  engine::PrefilterInput input() const { return {epoch, gnss_local, prediction, context, model, dt_s}; }
};

/// Parses one scenario's "epoch", "context", "prediction" and "profile" (after the file's "base"
/// has been merged in). Throws std::runtime_error naming the offending field.
ScenarioInput parse_scenario_input(const nlohmann::json& scenario);

/// Compares a prefilter's output with a scenario's "expect"; returns the failures (empty: passed).
std::vector<std::string> check_expectations(const nlohmann::json& expect, const engine::PrefilterOutput& out);

struct ScenarioResult {
  std::string file;  ///< the scenario file
  std::string name;  ///< the scenario's name
  bool passed = false;
  std::vector<std::string> failures;
  std::vector<std::string> explanation;  ///< the prefilter's flags and reasons, one per line
};

/// Gives the prefilter to use for a device profile.
using PrefilterForProfile = std::function<const engine::Prefilter&(const std::string& profile)>;

/// Runs every scenario of one file. A file that cannot be read or parsed gives one failed result.
std::vector<ScenarioResult> run_scenario_file(const std::filesystem::path& file,
                                              const PrefilterForProfile& prefilter_for);

struct RuleCheckReport {
  std::filesystem::path dir;
  bool loaded = false;
  std::string version;                   ///< content hash of the rule base
  std::vector<std::string> files;        ///< .clp files in load order
  std::vector<std::string> load_errors;  ///< "file:line: message"
  std::vector<ScenarioResult> scenarios;
  std::vector<std::string> untested_files;  ///< .clp files no scenario file names in "rule_file"
  /// Not errors (ok() ignores them): e.g. a slot of an input template that the bridge does not
  /// fill and no rule's action sets, so a rule reading it sees only its default (a misspelt name?).
  std::vector<std::string> warnings;
  std::size_t passed() const;
  std::size_t failed() const;
  /// Loaded, at least one scenario, every scenario passed, every rule file tested.
  bool ok() const;
  /// A report for people: load errors, failures with their reasons, a summary line; with
  /// `verbose`, every scenario with the prefilter's explanation.
  std::string to_text(bool verbose = false) const;
  /// The report as JSON (for the API): loaded, ok, version, files, load_errors, untested_files, warnings,
  /// passed, failed and every scenario with its failures (the directory is left out).
  std::string to_json() const;
};

struct RuleCheckOptions {
  std::filesystem::path tests_dir;  ///< default: DIR/tests
};

/// Loads the rule base in `dir` and runs its scenario tests, in this process. Never throws for a
/// broken rule base: the errors are in the report.
RuleCheckReport check_rule_base(const std::filesystem::path& dir, const RuleCheckOptions& options = {});

/// The limits of the child process a sandboxed check runs in.
struct RuleCheckSandbox {
  double cpu_s = 10.0;                                     ///< CPU time (RLIMIT_CPU), seconds
  std::size_t address_space_bytes = std::size_t{1} << 30;  ///< address space beyond the child's start (RLIMIT_AS)
  double wall_s = 30.0;                                    ///< wall-clock time before the parent kills it, seconds
  /// Runs in the child before the check (tests make the child crash or hang with it); empty: none.
  std::function<void()> in_child;
};

/// check_rule_base in a child process (fork, no exec) under `limits`; its report comes back over
/// a pipe. A child that crashes, runs out of CPU time or hangs gives a report that did not load,
/// with the reason as its load error (e.g. "the check was killed by SIGSEGV").
RuleCheckReport check_rule_base_sandboxed(const std::filesystem::path& dir, const RuleCheckOptions& options = {},
                                          const RuleCheckSandbox& limits = {});

}  // namespace wikaf::app
