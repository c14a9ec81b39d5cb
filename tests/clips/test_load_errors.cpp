// A rule base that does not load is a clear error naming file and line, never a pass-through; a
// rule that fails at run time is flagged on the epoch.
#include <gtest/gtest.h>

#include <fstream>
#include <iterator>

#include "clips_test_support.hpp"

namespace wikaf::clips {
namespace {

namespace fs = std::filesystem;

class BrokenRuleBase : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("wikaf-rules-" + std::to_string(::getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    testing::copy_source_rules(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  void write(const std::string& name, const std::string& text) { std::ofstream(dir_ / name) << text; }
  void append(const std::string& name, const std::string& text) { std::ofstream(dir_ / name, std::ios::app) << text; }
  fs::path dir_;
};

long count_lines(const fs::path& p) {
  std::ifstream f(p);
  return static_cast<long>(std::count(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>(), '\n'));
}

TEST_F(BrokenRuleBase, ACopyOfTheSourceLoads) {
  const LoadResult r = ClipsPrefilter::load(dir_);
  EXPECT_TRUE(r.ok()) << r.error_text();
}

TEST_F(BrokenRuleBase, AMissingParenthesisNamesFileAndLine) {
  const long line = count_lines(dir_ / "compass.clp") + 3;
  append("compass.clp", "\n\n(defrule broken-rule\n  (compass-reading (s ?c)\n  =>\n  (assert (flag (code X))))\n");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_FALSE(r.ok());
  ASSERT_FALSE(r.errors.empty());
  EXPECT_NE(r.errors[0].file.find("compass.clp"), std::string::npos) << r.error_text();
  EXPECT_GE(r.errors[0].line, line) << r.error_text();
  EXPECT_LE(r.errors[0].line, line + 4) << r.error_text();
  EXPECT_NE(r.errors[0].message.find("broken-rule"), std::string::npos) << r.error_text();
  EXPECT_NE(r.error_text().find("compass.clp:"), std::string::npos);
}

TEST_F(BrokenRuleBase, AnUnknownSlotIsAnError) {
  append("gnss.clp", "\n(defrule uses-unknown-slot (gnss-fix (no-such-slot ?x)) => (assert (flag (code X))))\n");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error_text().find("gnss.clp"), std::string::npos) << r.error_text();
  EXPECT_NE(r.error_text().find("no-such-slot"), std::string::npos) << r.error_text();
}

TEST_F(BrokenRuleBase, TheConstructorThrowsWithTheSameErrors) {
  append("steps.clp", "\n(deffunction oops (?x) (+ ?x)\n");
  try {
    ClipsPrefilter pf(dir_);
    FAIL() << "loaded a broken rule base";
  } catch (const RuleBaseError& e) {
    EXPECT_NE(std::string(e.what()).find("steps.clp"), std::string::npos) << e.what();
    EXPECT_FALSE(e.errors().empty());
  }
}

TEST_F(BrokenRuleBase, AMissingListedFileIsAnError) {
  append("load-order.txt", "extra.clp\n");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error_text().find("load-order.txt:"), std::string::npos) << r.error_text();
  EXPECT_NE(r.error_text().find("extra.clp"), std::string::npos) << r.error_text();
}

TEST_F(BrokenRuleBase, AMissingTemplateOrSlotIsAnError) {
  write("templates.clp", "(deftemplate epoch (slot t))\n");
  write("load-order.txt", "templates.clp\n");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error_text().find("gnss-fix"), std::string::npos) << r.error_text();
}

TEST_F(BrokenRuleBase, RulesCheckWarnsOfASlotThatNothingFills) {
  // The shipped rule base: every slot of the input templates is filled by the bridge or set by a rule.
  const app::RuleCheckReport good = app::check_rule_base(dir_, {testing::rules_dir() / "tests"});
  EXPECT_TRUE(good.warnings.empty()) << good.to_text();
  // A misspelt slot loads (the bridge fills what the template declares and skips the rest), but a
  // rule reading it would only ever see its default: a warning names it.
  for (const char* f : {"templates.clp", "compass.clp"}) {
    std::ifstream in(dir_ / f);
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    for (std::size_t at; (at = text.find("e-pred")) != std::string::npos;) text.replace(at, 6, "e-prde");
    write(f, text);
  }
  const app::RuleCheckReport bad = app::check_rule_base(dir_, {testing::rules_dir() / "tests"});
  ASSERT_TRUE(bad.loaded) << bad.to_text();
  ASSERT_EQ(bad.warnings.size(), 1u) << bad.to_text();
  EXPECT_NE(bad.warnings[0].find("compass-reading.e-prde"), std::string::npos) << bad.warnings[0];
  EXPECT_NE(bad.to_text().find("WARNING slot compass-reading.e-prde"), std::string::npos);
  EXPECT_NE(bad.to_json().find("\"warnings\":[\"slot compass-reading.e-prde"), std::string::npos) << bad.to_json();
}

TEST_F(BrokenRuleBase, NotADirectoryIsAnError) {
  const LoadResult r = ClipsPrefilter::load(dir_ / "nope");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error_text().find("not a directory"), std::string::npos);
}

TEST_F(BrokenRuleBase, RulesCheckReportsTheParseError) {
  append("barometer.clp", "\n(defrule baro-broken (epoch (b0 yes)) => (assert (verdict (sensor pressure) (slot 0)))\n");
  const app::RuleCheckReport report = app::check_rule_base(dir_, {testing::rules_dir() / "tests"});
  EXPECT_FALSE(report.ok());
  EXPECT_FALSE(report.loaded);
  ASSERT_FALSE(report.load_errors.empty());
  EXPECT_NE(report.load_errors[0].find("barometer.clp:"), std::string::npos) << report.to_text();
  EXPECT_NE(report.to_text().find("DOES NOT LOAD"), std::string::npos);
}

TEST_F(BrokenRuleBase, ARuntimeErrorFlagsTheEpochInsteadOfPassingSilently) {
  append("steps.clp", "\n(defrule divide-by-zero (epoch (steps yes)) => (bind ?x (/ 1 0)))\n");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_TRUE(r.ok()) << r.error_text();
  app::ScenarioInput in;
  in.epoch.t_s = 10;
  in.dt_s = 1;
  in.epoch.steps = engine::StepReading{10, std::nullopt};
  in.context.last_step_count = 8;
  const engine::PrefilterOutput out = r.prefilter->assess(in.input());
  ASSERT_FALSE(out.flags.empty());
  EXPECT_EQ(out.flags.back(), "RULE_ERROR");
  EXPECT_NE(out.reasons.back().text.find("divide by zero"), std::string::npos) << out.reasons.back().text;
  EXPECT_EQ(r.prefilter->runtime_error_count(), 1u);
  // The environment recovers: the next epoch gives the same error again, nothing leaks between them.
  const engine::PrefilterOutput again = r.prefilter->assess(in.input());
  EXPECT_EQ(testing::fingerprint(again), testing::fingerprint(out));
}

TEST_F(BrokenRuleBase, AnEndlessLoopIsStopped) {
  append("steps.clp",
         "\n(deftemplate tick (slot n))\n(defrule loop-start (epoch) => (assert (tick (n 0))))\n"
         "(defrule loop ?t <- (tick (n ?n)) => (retract ?t) (assert (tick (n (+ ?n 1)))))\n");
  ClipsOptions o;
  o.max_rule_firings = 500;
  const LoadResult r = ClipsPrefilter::load(dir_, o);
  ASSERT_TRUE(r.ok()) << r.error_text();
  app::ScenarioInput in;
  const engine::PrefilterOutput out = r.prefilter->assess(in.input());
  ASSERT_FALSE(out.flags.empty());
  EXPECT_EQ(out.flags.back(), "RULE_ERROR");
  EXPECT_NE(out.reasons.back().text.find("fired"), std::string::npos);
}

}  // namespace
}  // namespace wikaf::clips
