// Rule-base status, check, upload and run-time swap (issues 3 and 5): an in-process service on
// 127.0.0.1, port 0, running the CLIPS knowledge base from the source tree, with a temporary
// database. The candidate rule bases are the built-in one plus one file.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "service_test_util.hpp"
#include "server/codec/api_json.hpp"
#include "server/app/rule_bases.hpp"

#ifdef WIKAF_HAVE_CLIPS
#include "engine/clips/clips_prefilter.hpp"
#endif

namespace wikaf::app {
namespace {

namespace fs = std::filesystem;

std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// The built-in rule base as an upload: its .clp files in load order and its tests.
json builtin_upload() {
  json files = json::array(), tests = json::array();
  std::istringstream order(read_text(fs::path(WIKAF_SOURCE_RULES_DIR) / "load-order.txt"));
  for (std::string line; std::getline(order, line);) {
    if (line.empty() || line[0] == '#') continue;
    files.push_back({{"name", line}, {"text", read_text(fs::path(WIKAF_SOURCE_RULES_DIR) / line)}});
  }
  for (const auto& e : fs::directory_iterator(fs::path(WIKAF_SOURCE_RULES_DIR) / "tests"))
    if (e.path().extension() == ".json")
      tests.push_back({{"name", e.path().filename().string()}, {"text", read_text(e.path())}});
  return {{"files", files}, {"tests", tests}};
}

/// A rule that changes verdicts only from t = 1e6 s on (no built-in scenario reaches that time):
/// compass B is not trusted. Its own scenario test names the file.
constexpr const char* kCandidateRule = R"clp(;;; A candidate's extra rule: from t = 1e6 s on, compass B is not trusted.
(defrule candidate-distrusts-compass-b "late epochs: compass B is rejected"
  (epoch (t ?t&:(>= ?t 1000000.0)) (c1 yes))
  =>
  (assert (verdict (sensor compass) (slot 1) (verdict reject) (code CANDIDATE_COMPASS_B)
                   (rule candidate-distrusts-compass-b) (text "the candidate rule base does not trust compass B"))))
)clp";

constexpr const char* kCandidateTest = R"json({"rule_file": "candidate.clp",
 "scenarios": [
  {"name": "late epochs reject compass B", "epoch": {"t_s": 1000010, "dt_s": 1,
     "compass": [{"sensor": 0, "azimuth_gon": 100}, {"sensor": 1, "azimuth_gon": 100}]},
   "expect": {"compass": {"1": {"verdict": "reject", "code": "CANDIDATE_COMPASS_B"}}}},
  {"name": "early epochs keep compass B", "epoch": {"t_s": 10, "dt_s": 1,
     "compass": [{"sensor": 0, "azimuth_gon": 100}, {"sensor": 1, "azimuth_gon": 100}]},
   "expect": {"compass": {"1": {"verdict": "accept"}}}}]})json";

json candidate_upload() {
  json u = builtin_upload();
  u["files"].push_back({{"name", "candidate.clp"}, {"text", kCandidateRule}});
  u["tests"].push_back({{"name", "candidate.json"}, {"text", kCandidateTest}});
  return u;
}

/// The walk with its times moved to t >= 1e6 s, where the candidate rule applies.
std::vector<std::string> late_walk() {
  std::vector<std::string> out;
  for (const std::string& text : walk_epochs_json(11)) {
    json j = json::parse(text);
    j["t_s"] = j["t_s"].get<double>() + 1e6;
    out.push_back(j.dump());
  }
  return out;
}

bool has_reason(const json& estimate, const std::string& code) {
  for (const auto& r : estimate["explanation"]["reasons"])
    if (r.value("code", "") == code) return true;
  return false;
}

class RulesApiTest : public ::testing::Test {
 protected:
  void SetUp() override {
#ifndef WIKAF_HAVE_CLIPS
    GTEST_SKIP() << "this build has no CLIPS";
#endif
    start();
    operator_key_ = api_.make_key("operator", "ops");
    device_key_ = api_.make_key("device", "walker");
  }
  void start() {
    ServiceConfig c = test_config(dir_);
    c.prefilter = "clips";
    c.max_body_bytes = 4u << 20;
    c.rules_dir = rules_dir_;
    if (checkpoint_every_epochs_ > 0) c.checkpoint_every_epochs = checkpoint_every_epochs_, c.checkpoint_interval_s = 0;
    std::string error;
    service_ = Service::start(c, error);
    ASSERT_TRUE(service_) << error;
    api_.port = service_->http_port();
  }
  void restart() {
    service_.reset();
    start();
  }
  json status() {
    auto r = api_.call("GET", "/v1/rules", operator_key_);
    EXPECT_EQ(r.status, 200) << r.body;
    EXPECT_SCHEMA(r.body, "RuleStatus");
    return body_json(r);
  }
  void expect_problem(const HttpClientResponse& r, int status, const std::string& code) {
    EXPECT_EQ(r.status, status) << r.body;
    EXPECT_EQ(r.content_type, "application/problem+json") << r.body;
    EXPECT_EQ(body_json(r).value("code", ""), code) << r.body;
    EXPECT_SCHEMA(r.body, "Problem");
  }

  TempDir dir_;
  std::unique_ptr<Service> service_;
  Api api_;
  std::string operator_key_, device_key_;
  std::int64_t checkpoint_every_epochs_ = 0;  ///< > 0: the service's, with no checkpoints by time
  std::string rules_dir_;                     ///< --rules ("" = the stored active one)
};

TEST_F(RulesApiTest, StatusShowsTheConfiguredRuleBaseAndItsFiles) {
  const json s = status();
  EXPECT_EQ(s["prefilter"], "clips");
  EXPECT_TRUE(s["swappable"].get<bool>());
  const std::string version = s["active"]["version"];
  EXPECT_EQ(version.size(), 16u) << version;
  EXPECT_EQ(s["active"]["files"][0], "templates.clp");
  EXPECT_EQ(s["active"]["activation"]["source"], "config");
  EXPECT_EQ(s["activations"].size(), 1u);

  auto r = api_.call("GET", "/v1/rules/versions/" + version, operator_key_);
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_SCHEMA(r.body, "RuleBase");
  const json rb = body_json(r);
  EXPECT_TRUE(rb["active"].get<bool>());
  EXPECT_EQ(rb["files"].size(), s["active"]["files"].size());
  EXPECT_EQ(rb["files"][0]["text"], read_text(fs::path(WIKAF_SOURCE_RULES_DIR) / "templates.clp"));
  EXPECT_GE(rb["tests"].size(), 7u);
  expect_problem(api_.call("GET", "/v1/rules/versions/0123456789abcdef", operator_key_), 404, "not_found");

  // Firing counts follow the epochs processed.
  const std::string id = api_.open_session(device_key_);
  const auto epochs = walk_epochs_json();
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + id + "/epochs", device_key_, json_array(epochs, 0, 60)).status, 200);
  const json after = status();
  ASSERT_FALSE(after["firings"].empty());
  EXPECT_GT(after["firings"][0]["count"].get<int>(), 0);
}

TEST_F(RulesApiTest, RolesOfTheRuleRoutes) {
  const std::string body = candidate_upload().dump();
  EXPECT_EQ(api_.call("GET", "/v1/rules").status, 401);
  EXPECT_EQ(api_.call("GET", "/v1/rules", device_key_).status, 403);
  EXPECT_EQ(api_.call("POST", "/v1/rules", operator_key_, body).status, 403);
  EXPECT_EQ(api_.call("POST", "/v1/rules/check", operator_key_, body).status, 403);
  EXPECT_EQ(api_.call("POST", "/v1/rules", device_key_, body).status, 403);
  EXPECT_EQ(api_.call("GET", "/v1/rules", kTestAdminKey).status, 200);
  expect_problem(api_.call("POST", "/v1/rules", kTestAdminKey, body, "text/plain"), 415, "unsupported_media_type");
  expect_problem(api_.call("POST", "/v1/rules", kTestAdminKey, "{\"files\": 3}"), 400, "malformed");
  expect_problem(api_.call("POST", "/v1/rules", kTestAdminKey, "{\"files\": [], \"extra\": 1}"), 400, "malformed");
  EXPECT_EQ(status()["activations"].size(), 1u);
}

TEST_F(RulesApiTest, CheckReportsAParseErrorWithFileAndLineAndActivatesNothing) {
  const std::string before = status()["active"]["version"];
  json u = builtin_upload();
  for (auto& f : u["files"])
    if (f["name"] == "gnss.clp") f["text"] = f["text"].get<std::string>() + "\n(defrule broken (epoch) =>\n";
  auto r = api_.call("POST", "/v1/rules/check", kTestAdminKey, u.dump());
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_SCHEMA(r.body, "RuleCandidate");
  const json c = body_json(r);
  EXPECT_EQ(c["status"], "failed_check");
  EXPECT_FALSE(c["report"]["loaded"].get<bool>());
  ASSERT_FALSE(c["report"]["load_errors"].empty());
  const std::string first = c["report"]["load_errors"][0];
  EXPECT_EQ(first.rfind("gnss.clp:", 0), 0u) << first;  // relative to the rule base, with a line
  EXPECT_EQ(first.find("/tmp"), std::string::npos) << first;

  r = api_.call("POST", "/v1/rules", kTestAdminKey, u.dump());
  expect_problem(r, 422, "rule_check_failed");
  EXPECT_FALSE(body_json(r)["report"]["loaded"].get<bool>());
  EXPECT_EQ(status()["active"]["version"], before);
}

TEST_F(RulesApiTest, AFailingScenarioTestBlocksTheActivation) {
  const std::string before = status()["active"]["version"];
  // A rule that flags every epoch: the built-in scenarios that expect no other flags fail.
  json u = builtin_upload();
  u["files"].push_back(
      {{"name", "noisy.clp"},
       {"text", "(defrule noisy (epoch) => (assert (flag (code NOISY) (rule noisy) (text \"always\"))))\n"}});
  u["tests"].push_back({{"name", "noisy.json"},
                        {"json",
                         {{"rule_file", "noisy.clp"},
                          {"scenarios", json::array({{{"name", "flags"},
                                                      {"epoch", {{"t_s", 5}, {"dt_s", 1}}},
                                                      {"expect", {{"flags", {"NOISY"}}}}}})}}}});
  auto r = api_.call("POST", "/v1/rules", kTestAdminKey, u.dump());
  expect_problem(r, 422, "rule_check_failed");
  const json report = body_json(r)["report"];
  EXPECT_TRUE(report["loaded"].get<bool>());
  EXPECT_GT(report["failed"].get<int>(), 0);
  EXPECT_EQ(status()["active"]["version"], before);

  // A file no scenario names fails the check too.
  json untested = builtin_upload();
  untested["files"].push_back({{"name", "helpers.clp"}, {"text", "(deffunction twice (?x) (* 2 ?x))\n"}});
  r = api_.call("POST", "/v1/rules/check", kTestAdminKey, untested.dump());
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(body_json(r)["status"], "failed_check");
  EXPECT_EQ(body_json(r)["report"]["untested_files"][0], "helpers.clp");
}

TEST_F(RulesApiTest, CodeThatReachesOutsideIsRefusedByTheCheckAndRunsNothing) {
  const fs::path marker = fs::path(dir_.path()) / "touched";
  const fs::path written = fs::path(dir_.path()) / "written";
  for (const std::string& payload : std::vector<std::string>{
           "(defglobal ?*y* = (system \"touch " + marker.string() + "\"))",
           "(defglobal ?*a* = (funcall open \"" + written.string() +
               "\" fo \"w\"))\n(defglobal ?*b* = (printout fo \"x\"))",
           "(defglobal ?*l* = (progn (funcall open \"/etc/passwd\" rd \"r\") (funcall readline rd)))",
           "(defglobal ?*z* = (funcall exit))", "(defglobal ?*z* = (funcall load \"/etc/passwd\"))"}) {
    json u = builtin_upload();
    u["files"].push_back({{"name", "evil.clp"}, {"text", ";; \"(system\" in a comment is fine\n" + payload + "\n"}});
    auto r = api_.call("POST", "/v1/rules/check", kTestAdminKey, u.dump());
    ASSERT_EQ(r.status, 200) << r.body;
    const json p = body_json(r);
    EXPECT_EQ(p["status"], "failed_check") << r.body;
    EXPECT_NE(r.body.find("is not allowed in a rule base"), std::string::npos) << r.body;
    EXPECT_EQ(r.body.find("root:"), std::string::npos) << r.body;
  }
  EXPECT_FALSE(fs::exists(marker));
  EXPECT_FALSE(fs::exists(written));
  EXPECT_EQ(api_.call("GET", "/livez", "").status, 200);  // exit and load ended nothing

  RuleBaseUpload bad;
  bad.files = {{"../escape.clp", "(deffacts a)"}, {"ok.clp", "(defrule r (epoch) => (printout t \"x\"))"}};
  bad.tests = {{"t.txt", "{}"}};
  const auto problems = validate_rule_upload(bad);
  ASSERT_EQ(problems.size(), 2u);
  EXPECT_NE(problems[0].find("files[0].name"), std::string::npos) << problems[0];
  EXPECT_NE(problems[1].find("tests[0].name"), std::string::npos) << problems[1];
}

TEST_F(RulesApiTest, RecursionIsRefusedWithItsCycleNamed) {
  const std::string before = status()["active"]["version"];
  json u = builtin_upload();
  u["files"].push_back(
      {{"name", "deep.clp"}, {"text", "(deffunction f (?n) (+ 1 (f (+ ?n 1))))\n(defrule deep (epoch) => (f 0))\n"}});
  auto r = api_.call("POST", "/v1/rules", kTestAdminKey, u.dump());
  expect_problem(r, 422, "rule_check_failed");
  EXPECT_NE(r.body.find("(f -> f)"), std::string::npos) << r.body;
  EXPECT_EQ(status()["active"]["version"], before);
}

TEST_F(RulesApiTest, AStoredRuleBaseThatFailsTheCheckAtStartIsNotLoaded) {
  json ready = body_json(api_.call("GET", "/readyz", ""));
  EXPECT_EQ(ready["rules"]["status"], "ok");
  // An upload activated before the sandbox existed: recursion, stored as the last activation.
  service_.reset();
  {
    std::string error;
    auto storage = Storage::open({dir_.file("wikaf.db"), false, 16}, error);
    ASSERT_TRUE(storage) << error;
    json u = builtin_upload();
    u["files"].push_back({{"name", "deep.clp"}, {"text", "(deffunction f (?n) (+ 1 (f (+ ?n 1))))\n"}});
    std::vector<NamedText> files, tests;
    for (const auto& f : u["files"]) files.push_back({f["name"], f["text"]});
    for (const auto& t : u["tests"]) tests.push_back({t["name"], t["text"]});
    RuleBaseRecord record{
        "0123456789abcdef", "clips", encode_named_texts(files), encode_named_texts(tests), "upload", "admin", 1};
    RuleActivationRecord activation;
    activation.version = record.version;
    activation.source = "upload";
    activation.activated_by = "admin";
    activation.activated_unix_s = 2;
    WriteBatch b;
    b.insert_rule_bases.push_back(record);
    b.insert_rule_activations.push_back(activation);
    ASSERT_EQ(storage->write(std::move(b)), "");
  }
  start();
  const auto r = api_.call("GET", "/readyz", "");
  EXPECT_EQ(r.status, 200) << r.body;
  EXPECT_SCHEMA(r.body, "Readiness");
  ready = body_json(r);
  EXPECT_EQ(ready["rules"]["status"], "fallback") << r.body;
  EXPECT_NE(status()["active"]["version"], "0123456789abcdef");
}

#ifdef WIKAF_HAVE_CLIPS
/// The in-process engine's estimates for the walk, judged by `first` up to epoch `switch_at`
/// (exclusive) and by `then` from there on.
std::vector<std::string> reference(const std::vector<std::string>& epochs, const engine::Prefilter& first,
                                   const engine::Prefilter& then, std::size_t switch_at) {
  engine::SessionOptions so;
  so.origin = small_walk_scenario().origin;
  engine::Session session(so, first);
  std::vector<std::string> out;
  for (std::size_t i = 0; i < epochs.size(); ++i) {
    if (i == switch_at) session.set_prefilter(then);
    std::vector<engine::Epoch> e;
    EXPECT_FALSE(decode_epochs(epochs[i], e));
    out.push_back(encode_estimate(session.process(e.at(0)), false));
  }
  return out;
}
#endif

TEST_F(RulesApiTest, SwapAtAnEpochBoundaryPersistsAndReplaysAfterARestart) {
#ifdef WIKAF_HAVE_CLIPS
  const json builtin_status = status();
  const std::string builtin_version = builtin_status["active"]["version"];
  const auto epochs = late_walk();
  ASSERT_GT(epochs.size(), 120u);
  const std::string id = api_.open_session(device_key_);
  const std::string path = "/v1/sessions/" + id + "/epochs";

  auto r = api_.call("POST", path + "?explain=true", device_key_, json_array(epochs, 0, 50));
  ASSERT_EQ(r.status, 200) << r.body;
  json batch = body_json(r);
  ASSERT_EQ(batch["estimates"].size(), 50u);
  for (const auto& e : batch["estimates"]) ASSERT_FALSE(has_reason(e, "CANDIDATE_COMPASS_B"));

  // A check alone changes nothing.
  r = api_.call("POST", "/v1/rules/check", kTestAdminKey, candidate_upload().dump());
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(body_json(r)["status"], "checked") << r.body;
  EXPECT_EQ(status()["active"]["version"], builtin_version);

  r = api_.call("POST", "/v1/rules", kTestAdminKey, candidate_upload().dump());
  ASSERT_EQ(r.status, 201) << r.body;
  EXPECT_SCHEMA(r.body, "RuleCandidate");
  const std::string candidate_version = body_json(r)["version"];
  EXPECT_NE(candidate_version, builtin_version);
  EXPECT_EQ(body_json(r)["status"], "activated");
  // Uploading it again changes nothing.
  r = api_.call("POST", "/v1/rules", kTestAdminKey, candidate_upload().dump());
  EXPECT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(body_json(r)["status"], "unchanged");

  json s = status();
  EXPECT_EQ(s["active"]["version"], candidate_version);
  EXPECT_EQ(s["active"]["activation"]["source"], "upload");
  EXPECT_EQ(s["active"]["files"].back(), "candidate.clp");
  ASSERT_EQ(s["activations"].size(), 2u);
  EXPECT_EQ(s["activations"][1]["version"], builtin_version);

  // The open session switches at its next epoch.
  r = api_.call("POST", path + "?explain=true", device_key_, json_array(epochs, 50, 100));
  ASSERT_EQ(r.status, 200) << r.body;
  batch = body_json(r);
  ASSERT_EQ(batch["estimates"].size(), 50u);
  for (const auto& e : batch["estimates"]) ASSERT_TRUE(has_reason(e, "CANDIDATE_COMPASS_B")) << e.dump();

  // After a restart the uploaded rule base is still active and the session resumes exactly:
  // its first 50 epochs replayed through the built-in rule base, the next through the candidate.
  restart();
  s = status();
  EXPECT_EQ(s["active"]["version"], candidate_version);
  r = api_.call("POST", path, device_key_, json_array(epochs, 100, epochs.size()));
  ASSERT_EQ(r.status, 200) << r.body;
  const json items = body_json(r)["estimates"];

  const fs::path candidate_dir = fs::path(dir_.path()) / "candidate";
  fs::create_directories(candidate_dir / "tests");
  std::ofstream order(candidate_dir / "load-order.txt");
  const json upload = candidate_upload();
  for (const auto& f : upload["files"]) {
    std::ofstream(candidate_dir / f["name"].get<std::string>()) << f["text"].get<std::string>();
    order << f["name"].get<std::string>() << "\n";
  }
  order.close();
  auto builtin = clips::ClipsPrefilter::load(WIKAF_SOURCE_RULES_DIR);
  auto candidate = clips::ClipsPrefilter::load(candidate_dir);
  ASSERT_TRUE(builtin.ok() && candidate.ok()) << builtin.error_text() << candidate.error_text();
  EXPECT_EQ(candidate.prefilter->version(), candidate_version);
  const auto expected = reference(epochs, *builtin.prefilter, *candidate.prefilter, 50);
  const auto wrong = reference(epochs, *candidate.prefilter, *candidate.prefilter, 0);
  ASSERT_EQ(items.size(), epochs.size() - 100);
  std::size_t equal_to_wrong = 0;
  for (std::size_t i = 0; i < items.size(); ++i) {
    EXPECT_TRUE(json_equal(items[i].dump(), expected[100 + i])) << i << ": " << items[i].dump() << "\n"
                                                                << expected[100 + i];
    equal_to_wrong += json_equal(items[i].dump(), wrong[100 + i]);
  }
  EXPECT_LT(equal_to_wrong, items.size()) << "the reference cannot tell the rule bases apart";

  // The smoothed track replays through the same rule bases.
  r = api_.call("GET", "/v1/sessions/" + id + "/track?smoothed=true&limit=1000", device_key_);
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(body_json(r)["items"].size(), epochs.size());

  // A restart with --rules naming a directory activates that one again.
  service_.reset();
  ServiceConfig c = test_config(dir_);
  c.prefilter = "clips";
  c.rules_dir = WIKAF_SOURCE_RULES_DIR;
  std::string error;
  service_ = Service::start(c, error);
  ASSERT_TRUE(service_) << error;
  api_.port = service_->http_port();
  s = status();
  EXPECT_EQ(s["active"]["version"], builtin_version);
  EXPECT_EQ(s["active"]["activation"]["source"], "config");
#endif
}

TEST_F(RulesApiTest, ACheckpointResumesOnTheRuleBaseInForceAtItsEpoch) {
#ifdef WIKAF_HAVE_CLIPS
  checkpoint_every_epochs_ = 30;
  restart();
  const auto epochs = late_walk();
  ASSERT_GT(epochs.size(), 120u);
  const std::string id = api_.open_session(device_key_);
  std::vector<json> got;
  const auto post = [&](std::size_t from, std::size_t to) {
    auto r = api_.call("POST", "/v1/sessions/" + id + "/epochs", device_key_, json_array(epochs, from, to));
    ASSERT_EQ(r.status, 200) << r.body;
    const json answer = body_json(r);
    for (const json& e : answer["estimates"]) got.push_back(e);
  };
  post(0, 50);  // a checkpoint after epoch 50, under the built-in rule base
  auto r = api_.call("POST", "/v1/rules", kTestAdminKey, candidate_upload().dump());
  ASSERT_EQ(r.status, 201) << r.body;
  post(50, 65);  // the switch to the candidate from epoch 51 on; no checkpoint
  restart();     // from the checkpoint before the switch: epochs 51..65 replayed through the candidate
  post(65, 90);  // a checkpoint after epoch 90, under the candidate
  post(90, 100);
  // A restart with --rules: the built-in rule base is active again, but the session's epochs up to
  // 100 were judged by the candidate; its checkpoint after 90 is restored under the candidate and
  // epochs 91..100 replayed through it; from epoch 101 on the built-in one judges.
  rules_dir_ = WIKAF_SOURCE_RULES_DIR;
  restart();
  post(100, epochs.size());
  ASSERT_EQ(got.size(), epochs.size());

  const fs::path candidate_dir = fs::path(dir_.path()) / "candidate";
  fs::create_directories(candidate_dir);
  std::ofstream order(candidate_dir / "load-order.txt");
  const json upload = candidate_upload();
  for (const auto& f : upload["files"]) {
    std::ofstream(candidate_dir / f["name"].get<std::string>()) << f["text"].get<std::string>();
    order << f["name"].get<std::string>() << "\n";
  }
  order.close();
  auto builtin = clips::ClipsPrefilter::load(WIKAF_SOURCE_RULES_DIR);
  auto candidate = clips::ClipsPrefilter::load(candidate_dir);
  ASSERT_TRUE(builtin.ok() && candidate.ok()) << builtin.error_text() << candidate.error_text();
  engine::SessionOptions so;
  so.origin = small_walk_scenario().origin;
  engine::Session session(so, *builtin.prefilter);
  std::size_t differs_from_builtin = 0;
  const auto all_builtin = reference(epochs, *builtin.prefilter, *builtin.prefilter, 0);
  for (std::size_t i = 0; i < epochs.size(); ++i) {
    if (i == 50) session.set_prefilter(*candidate.prefilter);
    if (i == 100) session.set_prefilter(*builtin.prefilter);
    std::vector<engine::Epoch> e;
    ASSERT_FALSE(decode_epochs(epochs[i], e));
    const std::string expected = encode_estimate(session.process(e.at(0)), false);
    EXPECT_TRUE(json_equal(got[i].dump(), expected)) << i << ": " << got[i].dump() << "\n" << expected;
    differs_from_builtin += !json_equal(expected, all_builtin[i]);
  }
  EXPECT_GT(differs_from_builtin, 0u) << "the reference cannot tell the rule bases apart";
#endif
}

/// A rule that errs at run time from t = 1e6 s on (adds a string: CLIPS cannot tell from the text),
/// with a test of the early epochs only, so that it passes the check.
constexpr const char* kErringRule = R"clp(;;; From t = 1e6 s on this rule errs: a number plus a string.
(deffunction candidate-as-is (?v) ?v)
(defrule candidate-errs-late "late epochs: a type error"
  (epoch (t ?t&:(>= ?t 1000000.0)))
  =>
  (bind ?x (+ 1 (candidate-as-is (str-cat ?t)))))
)clp";

constexpr const char* kErringTest = R"json({"rule_file": "candidate.clp",
 "scenarios": [
  {"name": "early epochs keep compass B", "epoch": {"t_s": 10, "dt_s": 1,
     "compass": [{"sensor": 0, "azimuth_gon": 100}, {"sensor": 1, "azimuth_gon": 100}]},
   "expect": {"compass": {"1": {"verdict": "accept"}}}}]})json";

TEST_F(RulesApiTest, AnUploadWhoseRulesKeepFailingIsTakenOutOfService) {
#ifdef WIKAF_HAVE_CLIPS
  const std::string builtin_version = status()["active"]["version"];
  json upload = builtin_upload();
  upload["files"].push_back({{"name", "candidate.clp"}, {"text", kErringRule}});
  upload["tests"].push_back({{"name", "candidate.json"}, {"text", kErringTest}});
  auto r = api_.call("POST", "/v1/rules", kTestAdminKey, upload.dump());
  ASSERT_EQ(r.status, 201) << r.body;
  const std::string candidate_version = body_json(r)["version"];
  const auto epochs = late_walk();
  const std::size_t n = kRuleErrorsToRevert + 20;
  ASSERT_GT(epochs.size(), n + 10);
  const std::string id = api_.open_session(device_key_);
  r = api_.call("POST", "/v1/sessions/" + id + "/epochs?explain=true", device_key_, json_array(epochs, 0, n));
  ASSERT_EQ(r.status, 200) << r.body;
  const json estimates = body_json(r)["estimates"];
  ASSERT_EQ(estimates.size(), n);
  std::size_t stopped = 0;
  for (const auto& e : estimates) stopped += has_reason(e, "RULE_ERROR");
  EXPECT_EQ(stopped, n) << "each stopped epoch is answered, with RULE_ERROR";
  // Sessions switch at their next request's epochs: the configured rules judge those.
  r = api_.call("POST", "/v1/sessions/" + id + "/epochs?explain=true", device_key_, json_array(epochs, n, n + 10));
  ASSERT_EQ(r.status, 200) << r.body;
  for (const auto& e : body_json(r)["estimates"]) EXPECT_FALSE(has_reason(e, "RULE_ERROR")) << e.dump();
  json s = status();
  EXPECT_EQ(s["active"]["version"], builtin_version);
  EXPECT_EQ(s["active"]["activation"]["source"], "config");
  EXPECT_EQ(s["active"]["activation"]["activated_by"], "rule-errors");
  EXPECT_EQ(body_json(api_.call("GET", "/readyz"))["rules"]["status"], "fallback");
  restart();  // recorded: the failing upload is not restored
  EXPECT_EQ(status()["active"]["version"], builtin_version);
  EXPECT_NE(builtin_version, candidate_version);
#endif
}

TEST(RulesApiPassThrough, UploadsAreRefusedWhenTheServiceRunsWithoutTheKnowledgeBase) {
  TempDir dir;
  std::string error;
  auto service = Service::start(test_config(dir), error);  // pass-through
  ASSERT_TRUE(service) << error;
  Api api{service->http_port()};
  auto r = api.call("GET", "/v1/rules", kTestAdminKey);
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_SCHEMA(r.body, "RuleStatus");
  EXPECT_EQ(body_json(r)["prefilter"], "pass-through");
  EXPECT_FALSE(body_json(r)["swappable"].get<bool>());
  r = api.call("POST", "/v1/rules", kTestAdminKey, candidate_upload().dump());
  EXPECT_EQ(r.status, 409) << r.body;
  EXPECT_EQ(body_json(r).value("code", ""), "rules_not_swappable");
}

}  // namespace
}  // namespace wikaf::app
