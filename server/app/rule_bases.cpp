#include "server/app/rule_bases.hpp"

#include "server/app/cluster_bus.hpp"

#include <stdlib.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string_view>
#include <system_error>

#include "server/codec/api_json.hpp"
#include "server/obs/log.hpp"
#include "server/app/prefilters.hpp"
#include "server/app/session_manager.hpp"

#ifdef WIKAF_HAVE_CLIPS
#include "engine/clips/clips_prefilter.hpp"
#include "server/app/rules_check.hpp"
#endif

namespace wikaf::app {
namespace {

namespace fs = std::filesystem;

constexpr const char* kPassThroughVersion = "pass-through";

bool valid_name(const std::string& name, std::string_view extension) {
  if (name.empty() || name.size() > 64 || name.size() <= extension.size()) return false;
  if (name.compare(name.size() - extension.size(), extension.size(), extension) != 0) return false;
  if (!std::isalnum(static_cast<unsigned char>(name[0]))) return false;
  return std::all_of(name.begin(), name.end(), [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.';
  });
}

bool write_file(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
  return static_cast<bool>(out.flush());
}

/// A temporary directory holding a rule base's files, removed at the end of the scope.
class RuleDir {
 public:
  RuleDir() {
    std::string templ = (fs::temp_directory_path() / "wikaf-rules-XXXXXX").string();
    if (::mkdtemp(templ.data())) path_ = templ;
  }
  ~RuleDir() {
    std::error_code ec;
    if (!path_.empty()) fs::remove_all(path_, ec);
  }
  RuleDir(const RuleDir&) = delete;
  RuleDir& operator=(const RuleDir&) = delete;
  /// Writes the files (with load-order.txt) and the tests; false with error.
  bool fill(const std::vector<NamedText>& files, const std::vector<NamedText>& tests, std::string& error) {
    if (path_.empty()) return error = "cannot create a temporary directory", false;
    std::string order = "# load order of an uploaded rule base\n";
    for (const auto& f : files) {
      if (!write_file(path_ / f.name, f.text)) return error = "cannot write " + f.name, false;
      order += f.name + "\n";
    }
    if (!write_file(path_ / "load-order.txt", order)) return error = "cannot write load-order.txt", false;
    std::error_code ec;
    fs::create_directory(path_ / "tests", ec);
    for (const auto& t : tests)
      if (!write_file(path_ / "tests" / t.name, t.text)) return error = "cannot write tests/" + t.name, false;
    return true;
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

#ifdef WIKAF_HAVE_CLIPS
std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// The .clp files (in load order) and the tests of a rule base directory.
void read_rule_dir(const fs::path& dir, const std::vector<fs::path>& files, std::vector<NamedText>& clp,
                   std::vector<NamedText>& tests) {
  for (const auto& f : files) clp.push_back({f.filename().string(), read_text(f)});
  std::error_code ec;
  std::vector<fs::path> names;
  for (const auto& e : fs::directory_iterator(dir / "tests", ec))
    if (e.is_regular_file() && e.path().extension() == ".json") names.push_back(e.path());
  std::sort(names.begin(), names.end());
  for (const auto& p : names) tests.push_back({p.filename().string(), read_text(p)});
}
#endif

/// The sandboxed check (rules_check) of a stored rule base with its stored tests: empty if it
/// passed, else why not.
std::string restored_check(Storage& storage, const std::string& version) {
#ifdef WIKAF_HAVE_CLIPS
  const std::optional<RuleBaseRecord> r = storage.rule_base(version);
  if (!r) return "rule base version " + version + " is not stored";
  std::vector<NamedText> files, tests;
  if (!decode_named_texts(r->files_json, files) || !decode_named_texts(r->tests_json, tests))
    return "rule base " + version + ": stored files unreadable";
  RuleDir dir;
  std::string error;
  if (!dir.fill(files, tests, error)) return error;
  const RuleCheckReport report = check_rule_base_sandboxed(dir.path());
  if (!report.loaded)
    return "it does not load: " + (report.load_errors.empty() ? std::string("?") : report.load_errors.front());
  if (!report.ok()) return std::to_string(report.failed()) + " of its scenario tests fail";
  return "";
#else
  (void)storage;
  return "rule base " + version + " needs CLIPS, which this build lacks";
#endif
}

std::vector<std::string> names_of(const std::vector<NamedText>& items) {
  std::vector<std::string> out;
  for (const auto& t : items) out.push_back(t.name);
  return out;
}

}  // namespace

std::vector<std::string> validate_rule_upload(const RuleBaseUpload& upload) {
  std::vector<std::string> problems;
  if (upload.files.empty()) problems.push_back("files: at least one .clp file is needed");
  if (upload.files.size() > kMaxRuleFiles)
    problems.push_back("files: at most " + std::to_string(kMaxRuleFiles) + " files");
  if (upload.tests.size() > kMaxRuleTestFiles)
    problems.push_back("tests: at most " + std::to_string(kMaxRuleTestFiles) + " files");
  std::set<std::string> seen;
  const auto check_item = [&](const NamedText& item, const std::string& where, std::string_view extension) {
    if (!valid_name(item.name, extension)) {
      problems.push_back(where + ".name: '" + item.name.substr(0, 80) +
                         "' must be 1..64 letters, digits, '_', '-', '.', start with a letter or digit and end in " +
                         std::string(extension));
      return false;
    }
    if (!seen.insert(where.substr(0, 5) + item.name).second)
      problems.push_back(where + ".name: '" + item.name + "' twice");
    if (item.text.size() > kMaxRuleFileBytes)
      problems.push_back(where + ": " + item.name + " is larger than " + std::to_string(kMaxRuleFileBytes) + " bytes");
    if (item.text.find('\0') != std::string::npos)
      problems.push_back(where + ": " + item.name + " contains a NUL byte");
    return true;
  };
  for (std::size_t i = 0; i < upload.files.size() && i < kMaxRuleFiles; ++i)
    check_item(upload.files[i], "files[" + std::to_string(i) + "]", ".clp");
  for (std::size_t i = 0; i < upload.tests.size() && i < kMaxRuleTestFiles; ++i)
    check_item(upload.tests[i], "tests[" + std::to_string(i) + "]", ".json");
  return problems;
}

RuleBases::RuleBases(std::shared_ptr<const engine::Prefilter> fixed) {
  prefilter_name_ = fixed->name();
  active_.version = fixed->name();
  active_.prefilter = fixed;
  cache_[active_.version] = std::move(fixed);
}

std::unique_ptr<RuleBases> RuleBases::open(Storage& storage, const std::string& prefilter_name,
                                           const std::string& rules_dir, std::string& error) {
  std::unique_ptr<RuleBases> rb(new RuleBases());
  rb->storage_ = &storage;
  rb->prefilter_name_ = prefilter_name == "none" ? "pass-through" : prefilter_name;
  std::shared_ptr<const engine::Prefilter> configured = make_prefilter(prefilter_name, rules_dir, error);
  if (!configured) return nullptr;
  RuleBaseRecord record;
  record.prefilter = rb->prefilter_name_;
  record.source = "config";
  record.created_unix_s = unix_now_s();
  std::vector<NamedText> files, tests;
#ifdef WIKAF_HAVE_CLIPS
  if (auto clips = std::dynamic_pointer_cast<const clips::ClipsPrefilter>(configured)) {
    record.version = clips->version();
    const fs::path dir = rules_dir.empty() ? fs::path(default_rules_dir()) : fs::path(rules_dir);
    record.origin = fs::absolute(dir).lexically_normal().string();
    read_rule_dir(dir, clips->files(), files, tests);
  }
#endif
  if (record.version.empty()) record.version = kPassThroughVersion;
  record.files_json = encode_named_texts(files);
  record.tests_json = encode_named_texts(tests);
  rb->cache_[record.version] = configured;
  rb->configured_ = ActiveRuleBase{record.version, configured, {}, names_of(files)};

  const std::vector<RuleActivationRecord> last = storage.rule_activations(1);
  // An uploaded rule base stays active across restarts, unless --rules names one.
  if (rules_dir.empty() && record.prefilter == "clips" && !last.empty() && last[0].source == "upload" &&
      last[0].version != record.version) {
    std::string why = restored_check(storage, last[0].version);
    std::shared_ptr<const engine::Prefilter> uploaded;
    if (why.empty()) uploaded = rb->by_version(last[0].version, why);
    if (uploaded) {
      WriteBatch b;
      b.insert_rule_bases.push_back(record);  // known, so that it can be activated again later
      if (std::string e = storage.write(std::move(b)); !e.empty()) return error = e, nullptr;
      std::vector<NamedText> up_files;
      if (auto r = storage.rule_base(last[0].version)) decode_named_texts(r->files_json, up_files);
      rb->active_ = ActiveRuleBase{last[0].version, uploaded, last[0], names_of(up_files)};
      log_event("info", "rules_restored",
                {LogField::str("version", last[0].version), LogField::str("configured", record.version)});
      return rb;
    }
    log_event("warn", "rules_restore_failed", {LogField::str("version", last[0].version), LogField::str("error", why)});
    rb->fallback_reason_ = "the activated rule base " + last[0].version + " failed its check at start, so the " +
                           "configured one runs: " + why;
  }
  RuleActivationRecord activation;
  if (!last.empty() && last[0].version == record.version) {
    activation = last[0];
  } else {
    activation.version = record.version;
    activation.source = "config";
    activation.activated_by = "start";
    activation.activated_unix_s = unix_now_s();
  }
  WriteBatch b;
  b.insert_rule_bases.push_back(record);
  const bool new_activation = activation.n == 0;
  if (new_activation) b.insert_rule_activations.push_back(activation);
  if (std::string e = storage.write(std::move(b)); !e.empty()) return error = e, nullptr;
  if (new_activation) {
    const auto now_last = storage.rule_activations(1);
    if (!now_last.empty()) activation = now_last[0];
  }
  rb->active_ = ActiveRuleBase{record.version, configured, activation, names_of(files)};
  return rb;
}

std::string RuleBases::fallback_reason() const {
  std::lock_guard lock(mutex_);
  return fallback_reason_;
}

ActiveRuleBase RuleBases::active() const {
  std::lock_guard lock(mutex_);
  return active_;
}

bool RuleBases::swappable() const {
#ifdef WIKAF_HAVE_CLIPS
  return storage_ != nullptr && prefilter_name_ == "clips";
#else
  return false;
#endif
}

std::shared_ptr<const engine::Prefilter> RuleBases::by_version(const std::string& version, std::string& error) {
  {
    std::lock_guard lock(mutex_);
    if (auto it = cache_.find(version); it != cache_.end()) return it->second;
  }
  if (!storage_) return error = "unknown rule base version " + version, nullptr;
  const std::optional<RuleBaseRecord> r = storage_->rule_base(version);
  if (!r) return error = "rule base version " + version + " is not stored", nullptr;
  std::shared_ptr<const engine::Prefilter> p;
  if (r->prefilter == "pass-through") {
    p = std::make_shared<engine::PassThroughPrefilter>();
  } else {
#ifdef WIKAF_HAVE_CLIPS
    std::vector<NamedText> files;
    if (!decode_named_texts(r->files_json, files))
      return error = "rule base " + version + ": stored files unreadable", nullptr;
    RuleDir dir;
    if (!dir.fill(files, {}, error)) return nullptr;
    clips::LoadResult loaded = clips::ClipsPrefilter::load(dir.path());
    if (!loaded.ok()) return error = "rule base " + version + " does not load: " + loaded.error_text(), nullptr;
    if (loaded.prefilter->version() != version)
      return error = "rule base " + version + " loads as version " + loaded.prefilter->version(), nullptr;
    p = loaded.prefilter;
#else
    return error = "rule base " + version + " needs CLIPS, which this build lacks", nullptr;
#endif
  }
  std::lock_guard lock(mutex_);
  return cache_.emplace(version, p).first->second;
}

RuleCandidateResult RuleBases::check(const RuleBaseUpload& upload) const { return check_locked(upload, nullptr); }

RuleCandidateResult RuleBases::check_locked(const RuleBaseUpload& upload,
                                            std::shared_ptr<const engine::Prefilter>* loaded) const {
  RuleCandidateResult r;
  if (!swappable()) {
    r.status = RuleCandidateResult::Status::not_swappable;
    r.detail = prefilter_name_ == "clips" ? "this service keeps no rule bases"
                                          : "the service runs the " + prefilter_name_ +
                                                " prefilter; rule bases can be swapped only under clips";
    return r;
  }
  r.problems = validate_rule_upload(upload);
  if (!r.problems.empty()) {
    r.status = RuleCandidateResult::Status::invalid;
    r.detail = "the upload is not a rule base this service accepts: " + r.problems.front();
    return r;
  }
#ifdef WIKAF_HAVE_CLIPS
  std::vector<NamedText> tests = upload.tests;
  if (tests.empty()) {  // the active rule base's tests
    const std::string version = active().version;
    if (auto rec = storage_->rule_base(version)) decode_named_texts(rec->tests_json, tests);
  }
  RuleDir dir;
  std::string error;
  if (!dir.fill(upload.files, tests, error)) {
    r.status = RuleCandidateResult::Status::storage_error;
    r.detail = error;
    return r;
  }
  const RuleCheckReport report = check_rule_base_sandboxed(dir.path());
  r.report_json = report.to_json();
  r.version = report.version;
  if (!report.ok()) {
    r.status = RuleCandidateResult::Status::failed_check;
    r.detail = !report.loaded ? "the rule base does not load: " +
                                    (report.load_errors.empty() ? std::string("?") : report.load_errors.front())
               : report.failed() > 0 ? std::to_string(report.failed()) + " of " +
                                           std::to_string(report.scenarios.size()) + " scenario tests failed"
               : report.scenarios.empty() ? std::string("the rule base has no scenario tests")
                                          : "rule files without scenario tests: " + report.untested_files.front();
    return r;
  }
  if (loaded) {
    clips::LoadResult lr = clips::ClipsPrefilter::load(dir.path());
    if (!lr.ok() || lr.prefilter->version() != report.version) {
      r.status = RuleCandidateResult::Status::failed_check;
      r.detail = "the rule base loaded for the check but not again";
      return r;
    }
    *loaded = lr.prefilter;
  }
  r.status = RuleCandidateResult::Status::checked;
  r.detail = "the rule base loads and passes " + std::to_string(report.passed()) + " scenario tests";
  return r;
#else
  (void)loaded;
  r.status = RuleCandidateResult::Status::not_swappable;
  r.detail = "this build has no CLIPS";
  return r;
#endif
}

RuleCandidateResult RuleBases::activate(const RuleBaseUpload& upload, const std::string& key_id) {
  std::lock_guard one_at_a_time(activate_mutex_);
  std::shared_ptr<const engine::Prefilter> loaded;
  RuleCandidateResult r = check_locked(upload, &loaded);
  if (r.status != RuleCandidateResult::Status::checked) return r;
  if (r.version == active().version) {
    r.status = RuleCandidateResult::Status::unchanged;
    r.detail = "rule base " + r.version + " is already active";
    return r;
  }
  std::vector<NamedText> tests = upload.tests;
  if (tests.empty())
    if (auto rec = storage_->rule_base(active().version)) decode_named_texts(rec->tests_json, tests);
  RuleBaseRecord record{r.version, "clips",     encode_named_texts(upload.files), encode_named_texts(tests), "upload",
                        key_id,    unix_now_s()};
  RuleActivationRecord activation;
  activation.version = r.version;
  activation.source = "upload";
  activation.activated_by = key_id;
  activation.activated_unix_s = unix_now_s();
  activation.report_json = r.report_json;
  WriteBatch b;
  b.insert_rule_bases.push_back(record);
  b.insert_rule_activations.push_back(activation);
  b.notify.emplace_back(kChannelRules, r.version);  // the other nodes of a cluster follow
  if (std::string e = storage_->write(std::move(b)); !e.empty()) {
    r.status = RuleCandidateResult::Status::storage_error;
    r.detail = e;
    return r;
  }
  const auto last = storage_->rule_activations(1);
  if (!last.empty()) activation = last[0];
  {
    std::lock_guard lock(mutex_);
    loaded = cache_.emplace(r.version, loaded).first->second;  // an earlier load of the same version wins
    active_ = ActiveRuleBase{r.version, loaded, activation, names_of(upload.files)};
    fallback_reason_.clear();
  }
  log_event("info", "rules_activated", {LogField::str("version", r.version), LogField::str("key_id", key_id)});
  r.status = RuleCandidateResult::Status::activated;
  r.detail = "rule base " + r.version + " is active; sessions switch at their next epoch";
  return r;
}

void RuleBases::count_firings(const std::string& version, const std::vector<engine::Reason>& reasons) {
  if (reasons.empty()) return;
  std::uint64_t errors = 0;
  {
    std::lock_guard lock(mutex_);
    auto& counts = firings_[version];
    for (const auto& reason : reasons) {
      if (!reason.rule.empty()) ++counts[reason.rule];
      if (reason.code == "RULE_ERROR" && version == active_.version && active_.activation.source == "upload" &&
          version != configured_.version)
        errors = ++rule_errors_[version];
    }
  }
  if (errors == kRuleErrorsToRevert) revert_to_configured(version, errors);  // once: the count only grows
}

void RuleBases::revert_to_configured(const std::string& version, std::uint64_t errors) {
  std::lock_guard one_at_a_time(activate_mutex_);
  if (active().version != version || !storage_) return;  // another activation came first
  RuleActivationRecord activation;
  activation.version = configured_.version;
  activation.source = "config";
  activation.activated_by = "rule-errors";
  activation.activated_unix_s = unix_now_s();
  WriteBatch b;
  b.insert_rule_activations.push_back(activation);
  b.notify.emplace_back(kChannelRules, activation.version);
  const std::string e = storage_->write(std::move(b));
  const auto last = storage_->rule_activations(1);
  if (e.empty() && !last.empty()) activation = last[0];
  const std::string why = "the activated rule base " + version + " stopped " + std::to_string(errors) +
                          " epochs at run time (RULE_ERROR), so the configured one runs again";
  {
    std::lock_guard lock(mutex_);
    active_ = configured_;
    active_.activation = activation;
    fallback_reason_ = why;
  }
  log_event("warn", "rules_reverted",
            {LogField::str("version", version), LogField::str("configured", configured_.version),
             LogField::num("rule_errors", static_cast<double>(errors)), LogField::str("storage_error", e)});
}

bool RuleBases::follow_stored_activation(std::string& error) {
  if (!storage_) return true;
  std::lock_guard one_at_a_time(activate_mutex_);
  const std::vector<RuleActivationRecord> last = storage_->rule_activations(1);
  if (last.empty() || last[0].n == active().activation.n) return true;
  auto prefilter = by_version(last[0].version, error);
  if (!prefilter) {
    log_event("error", "rules_follow_failed",
              {LogField::str("version", last[0].version), LogField::str("error", error)});
    return false;
  }
  std::vector<NamedText> files;
  if (auto r = storage_->rule_base(last[0].version)) decode_named_texts(r->files_json, files);
  {
    std::lock_guard lock(mutex_);
    active_ = ActiveRuleBase{last[0].version, prefilter, last[0], names_of(files)};
    fallback_reason_.clear();
  }
  log_event("info", "rules_followed",
            {LogField::str("version", last[0].version), LogField::num("activation", static_cast<double>(last[0].n))});
  return true;
}

std::map<std::string, std::uint64_t> RuleBases::firings(const std::string& version) const {
  std::lock_guard lock(mutex_);
  auto it = firings_.find(version);
  return it == firings_.end() ? std::map<std::string, std::uint64_t>{} : it->second;
}

}  // namespace wikaf::app
