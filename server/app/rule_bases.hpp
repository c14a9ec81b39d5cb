#pragma once
// The service's rule bases: the active one, every version the service has run (kept in storage
// with their files, so that stored epochs replay through the rule base that judged them), and the
// run-time swap.
//
// A candidate (uploaded files) is first validated by us (file names, sizes), then loaded and
// checked as `wikaf rules check` does, in a child process with limits on CPU time and address
// space (check_rule_base_sandboxed: the sandbox of the environment, parse errors with file and
// line, every scenario test passes, every rule file tested; a check that crashes or hangs is a
// refusal with its reason). Only a candidate whose check passed is stored and activated; a failed
// one changes nothing. Sessions switch at their next epoch boundary, and each switch is
// recorded per session (SessionManager), so a restart replays the same verdicts.
//
// At start the configured rule base (--rules DIR, or the built-in rules/) is registered. It is the
// active one unless the last activation was an upload and no --rules was given: an uploaded rule
// base stays active across restarts until another is uploaded or --rules names one, provided it
// passes the sandboxed check again at start; if it does not, the configured one runs, the reason
// is logged and kept (fallback_reason, reported by /readyz).
//
// An uploaded rule base whose rules keep being stopped at run time (the sandbox's deadline or
// memory ceiling, or a CLIPS error: the epoch's RULE_ERROR) is taken out of service after
// kRuleErrorsToRevert such epochs: the configured rule base is activated again (recorded, so a
// restart keeps it), and the reason is logged and kept for /readyz. Each stopped epoch costs only
// that epoch; this bounds what a broken or hostile rule base costs the service in all.
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "engine/prefilter.hpp"
#include "server/codec/rule_base_messages.hpp"
#include "server/store/storage.hpp"

namespace wikaf::app {

/// Our own validation of an upload before CLIPS sees it; the problems found ("file:line: what"),
/// empty if none.
std::vector<std::string> validate_rule_upload(const RuleBaseUpload& upload);

struct ActiveRuleBase {
  std::string version;  ///< content hash, or "pass-through"
  std::shared_ptr<const engine::Prefilter> prefilter;
  RuleActivationRecord activation;  ///< how it became active
  std::vector<std::string> files;   ///< its .clp file names in load order
};

/// Epochs an uploaded rule base may have stopped (RULE_ERROR) before the configured one replaces it.
constexpr std::uint64_t kRuleErrorsToRevert = 50;

class RuleBases {
 public:
  /// A fixed prefilter and nothing stored: version = its name.
  explicit RuleBases(std::shared_ptr<const engine::Prefilter> fixed);
  /// The service's: registers the configured prefilter and rule base in storage and restores
  /// the active one (see above). Null with error if the configured rule base does not load.
  static std::unique_ptr<RuleBases> open(Storage& storage, const std::string& prefilter_name,
                                         const std::string& rules_dir, std::string& error);

  ActiveRuleBase active() const;
  /// Why the activated rule base is not the one running ("" if it is): it failed its check at start.
  std::string fallback_reason() const;
  /// The prefilter of a version this service has run (cached after the first load from storage);
  /// null with error if it is unknown or no longer loads.
  std::shared_ptr<const engine::Prefilter> by_version(const std::string& version, std::string& error);
  /// Whether rule bases can be checked and swapped here (a CLIPS build with storage, running clips).
  bool swappable() const;
  /// Validates and checks a candidate; changes nothing.
  RuleCandidateResult check(const RuleBaseUpload& upload) const;
  /// Validates, checks and, if the check passed, stores and activates a candidate.
  RuleCandidateResult activate(const RuleBaseUpload& upload, const std::string& key_id);
  /// A cluster: makes the newest stored activation (another node's upload or revert, announced on
  /// the bus's wikaf_rules) the active rule base here; sessions switch at their next epoch, as
  /// after an upload. false with error if that rule base does not load (the active one stays).
  bool follow_stored_activation(std::string& error);
  /// Counts the rules named in an epoch's explanation, per version; an epoch of the active uploaded
  /// rule base with RULE_ERROR counts towards kRuleErrorsToRevert.
  void count_firings(const std::string& version, const std::vector<engine::Reason>& reasons);
  /// Firing counts of a version since start, by rule.
  std::map<std::string, std::uint64_t> firings(const std::string& version) const;

 private:
  RuleBases() = default;
  RuleCandidateResult check_locked(const RuleBaseUpload& upload,
                                   std::shared_ptr<const engine::Prefilter>* loaded) const;

  Storage* storage_ = nullptr;
  std::string prefilter_name_;
  mutable std::mutex mutex_;   ///< guards active_, cache_, firings_
  std::mutex activate_mutex_;  ///< one activation at a time
  /// Puts the configured rule base back in service (the uploaded one failed at run time).
  void revert_to_configured(const std::string& version, std::uint64_t errors);

  ActiveRuleBase active_;
  ActiveRuleBase configured_;                         ///< the rule base of --rules or the built-in one
  std::map<std::string, std::uint64_t> rule_errors_;  ///< epochs with RULE_ERROR, per version
  std::string fallback_reason_;
  std::map<std::string, std::shared_ptr<const engine::Prefilter>> cache_;
  std::map<std::string, std::map<std::string, std::uint64_t>> firings_;
};

}  // namespace wikaf::app
