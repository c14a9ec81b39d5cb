#pragma once
// The messages of rule-base management (POST /v1/rules, /v1/rules/check): an upload, the limits
// our own validation holds it to, and the outcome of checking it (server/app/rule_bases.hpp).
#include <cstddef>
#include <string>
#include <vector>

namespace wikaf::app {

struct NamedText {
  std::string name;
  std::string text;
};

/// A candidate rule base: .clp files in load order, and scenario tests (JSON texts). Without
/// tests, the active rule base's tests are used.
struct RuleBaseUpload {
  std::vector<NamedText> files;
  std::vector<NamedText> tests;
};

/// Limits of an upload.
inline constexpr std::size_t kMaxRuleFiles = 64;
inline constexpr std::size_t kMaxRuleTestFiles = 256;
inline constexpr std::size_t kMaxRuleFileBytes = 1u << 20;

/// The outcome of checking (and, for an upload, activating) a candidate.
struct RuleCandidateResult {
  enum class Status { checked, activated, unchanged, invalid, failed_check, not_swappable, storage_error };
  Status status = Status::invalid;
  std::string version;                ///< the candidate's version (once it loaded)
  std::string report_json = "null";   ///< RuleCheckReport::to_json(), once it was checked
  std::vector<std::string> problems;  ///< for invalid: what is wrong with the upload
  std::string detail;                 ///< a sentence for people
};

}  // namespace wikaf::app
