#pragma once
// Side by side: the current and a candidate rule base judge the same walks (simulated seeds of a
// scenario, or stored epochs as JSON lines), each in its own engine session; what differs is
// listed: the epochs whose verdicts changed, and the accuracy of both tracks against the truth
// where the walk has one (else how far the two tracks lie apart). Used by `wikaf rules check
// CANDIDATE --against CURRENT`. Pure computation over the engine.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "engine/prefilter.hpp"
#include "engine/session.hpp"
#include "sim/simulator.hpp"

namespace wikaf::app {

/// One walk to replay: its epochs and, for simulated walks, the truth of each.
struct ReplayWalk {
  std::string name;
  std::vector<engine::Epoch> epochs;
  std::vector<engine::SimTruth> truth;  ///< empty, or one per epoch
};

struct VerdictChange {
  std::string walk;
  std::size_t epoch_index = 0;
  double t_s = 0.0;
  std::string reading;  ///< "gnss[0]", "compass[1]", ...
  engine::Verdict current = engine::Verdict::accept;
  engine::Verdict candidate = engine::Verdict::accept;
  std::string candidate_codes;  ///< the candidate's reason codes for that reading
};

struct WalkComparison {
  std::string name;
  std::size_t epochs = 0;
  std::size_t readings = 0;             ///< readings judged (by the current rule base)
  std::size_t changed = 0;              ///< readings whose verdict changed
  std::optional<double> current_rms_m;  ///< horizontal r.m.s. against the truth
  std::optional<double> candidate_rms_m;
  double track_difference_mean_m = 0.0;  ///< between the two live estimates
  double track_difference_max_m = 0.0;
};

struct RuleComparison {
  std::vector<WalkComparison> walks;
  std::vector<VerdictChange> changes;  ///< the first `max_listed` changes, in walk order
  std::size_t readings = 0, changed = 0;
  std::optional<double> current_rms_m, candidate_rms_m;  ///< over all walks with truth
};

RuleComparison compare_rule_bases(const engine::Prefilter& current, const engine::Prefilter& candidate,
                                  const std::vector<ReplayWalk>& walks, const engine::SessionOptions& options,
                                  std::size_t max_listed = 50);

/// A report for people: one line per walk, the listed changes, and the totals.
std::string comparison_text(const RuleComparison& c);

}  // namespace wikaf::app
