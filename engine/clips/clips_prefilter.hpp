#pragma once
// The knowledge-based prefilter: the CLIPS rule base in rules/*.clp behind engine::Prefilter.
//
// A rule base is a directory of .clp files, read into memory once at load (so every thread builds
// its environment from the same text, whatever happens to the files later) and identified by a
// process-unique generation and a content hash (its version). Each rule base keeps a pool of CLIPS
// environments shared by all threads, a shelf per CPU: an epoch takes the one given back last on
// its CPU (the one most likely still in that CPU's caches) and gives it back after, so the pool
// holds as many environments as epochs were ever judged at once, not one per thread, and never
// one per session. Everything a rule needs about a session arrives in PrefilterInput and is
// asserted as facts for each epoch, so one ClipsPrefilter serves any number of sessions from any
// number of threads.
//
// No CLIPS header is included here (pimpl): clips.h defines about 980 macros that clash with C++.
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "engine/prefilter.hpp"

namespace wikaf::clips {

/// One problem found while loading a rule base.
struct LoadError {
  std::string file;     ///< the .clp file (path as loaded), empty if not file-specific
  long line = 0;        ///< 1-based line where CLIPS stopped, 0 if unknown
  std::string message;  ///< what is wrong, CLIPS's own words
  /// "file:line: message".
  std::string to_string() const;
};

/// Thrown by the ClipsPrefilter constructor when the rule base does not load.
class RuleBaseError : public std::runtime_error {
 public:
  explicit RuleBaseError(std::vector<LoadError> errors);
  const std::vector<LoadError>& errors() const { return errors_; }

 private:
  std::vector<LoadError> errors_;
};

/// The order in which the files of `dir` are loaded: the names listed in `dir/load-order.txt`
/// (one per line, '#' starts a comment) if that file exists, otherwise templates.clp first and the
/// other *.clp files in alphabetical order. Throws RuleBaseError if a listed file is missing.
std::vector<std::filesystem::path> rule_files(const std::filesystem::path& dir);

class ClipsPrefilter;

/// How a ClipsPrefilter runs its rule base.
struct ClipsOptions {
  /// Device profile that selects the rows of the sigma table: "" (default) is the session's own
  /// (StochasticModel::profile); a name overrides it for every session (tests, `wikaf rules check`).
  std::string profile;
  long long max_rule_firings = 10000;  ///< per epoch; more is reported as a runtime error
  /// CPU time the rules may take on one epoch (asserting its facts and running), seconds of the
  /// judging thread's CPU; longer is stopped and reported as a runtime error (RULE_ERROR), and the
  /// environment is rebuilt.
  double epoch_deadline_s = 0.05;
  /// Time loading may take (defglobal initialisers run then), seconds.
  double load_deadline_s = 2.0;
  /// CLIPS memory of one environment (EnvMemUsed), bytes: past it the evaluation is halted at the
  /// next periodic check, past twice it the allocation is refused and the environment discarded.
  std::size_t memory_ceiling_bytes = std::size_t{64} << 20;
};

/// The CLIPS functions a rule base may call (every other one raises an error in the environment).
const std::vector<std::string>& allowed_functions();

struct LoadResult {
  std::shared_ptr<const ClipsPrefilter> prefilter;  ///< null when loading failed
  std::vector<LoadError> errors;
  bool ok() const { return prefilter != nullptr; }
  /// All errors, one "file:line: message" per line.
  std::string error_text() const;
};

class ClipsPrefilter final : public engine::Prefilter {
 public:
  using Options = ClipsOptions;

  /// Loads the rule base in `dir` (see rule_files) and builds one environment to check it.
  /// Throws RuleBaseError with file, line and message if any file fails to parse.
  explicit ClipsPrefilter(const std::filesystem::path& dir);
  ClipsPrefilter(const std::filesystem::path& dir, Options options);
  ~ClipsPrefilter() override;
  ClipsPrefilter(const ClipsPrefilter&) = delete;
  ClipsPrefilter& operator=(const ClipsPrefilter&) = delete;

  /// Like the constructor, but returns the errors instead of throwing.
  static LoadResult load(const std::filesystem::path& dir, Options options = {});

  /// Judges one epoch: starts from engine::default_decisions(in) and applies the verdicts,
  /// situation, flags and reasons the rules assert. Thread-safe; uses this thread's environment.
  /// A runtime error inside the rules (or too many firings) never passes silently: the epoch gets
  /// the a priori decisions plus the flag RULE_ERROR with CLIPS's message as its reason.
  engine::PrefilterOutput assess(const engine::PrefilterInput& in) const override;

  /// "clips " + version().
  std::string name() const override;
  /// Content hash (FNV-1a 64 of the file names, without directory, and texts) in hex, e.g.
  /// "9f3a0c2b7d41e655": the same files give the same version wherever they are.
  const std::string& version() const;
  /// Unique per loaded rule base in this process; the key of the per-thread environment cache.
  std::uint64_t generation() const;
  /// The files in load order.
  const std::vector<std::filesystem::path>& files() const;
  /// Each file's path as loaded and its text, as read at load (what CLIPS parsed).
  const std::vector<std::pair<std::string, std::string>>& sources() const;
  /// "template.slot" for each slot of the input templates (epoch, gnss-fix, compass-reading,
  /// context, prediction) that the bridge does not fill: unless a rule sets it, a rule reading it
  /// sees only its default, as after a misspelt slot name (`wikaf rules check` warns).
  const std::vector<std::string>& unfilled_input_slots() const;
  const Options& options() const;

  /// Runtime errors seen by assess() on any thread since load.
  std::uint64_t runtime_error_count() const;
  /// Environments created for this rule base so far (the pool's size at its largest, plus any
  /// replaced after the sandbox's watch stopped one).
  std::uint64_t environments_created() const;
  /// Entries in CLIPS's fact hash table of a pooled environment (for the tests: 0, since the
  /// bridge skips that table, which only finds duplicate facts, and every environment allows them).
  std::size_t hashed_facts() const;
  /// CLIPS environments alive in this process (all rule bases, all threads), about 1.7 MB each.
  /// A swapped-out rule base's environments go with its last reference (an epoch still judged by
  /// it holds one).
  static std::uint64_t live_environments();

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace wikaf::clips
