// The sandbox of rule code (issue 18): the allow-list in every environment, the static check of
// the constructs, the watch at run time, and the check in a child process.
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <thread>

#include "clips_test_support.hpp"
#include "server/app/rules_check.hpp"

namespace wikaf::clips {
namespace {

namespace fs = std::filesystem;

class Sandbox : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("wikaf-sandbox-" + std::to_string(::getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    testing::copy_source_rules(dir_);
    target_ = dir_.string() + ".written";
    fs::remove(target_);
  }
  void TearDown() override {
    fs::remove_all(dir_);
    fs::remove(target_);
  }
  void append(const std::string& text) { std::ofstream(dir_ / "steps.clp", std::ios::app) << "\n" << text << "\n"; }
  fs::path dir_;
  std::string target_;
};

app::ScenarioInput epoch_at(double t_s) {
  app::ScenarioInput in;
  in.epoch = testing::epoch_with_fix_a(t_s);
  in.epoch.t_s = t_s;
  in.dt_s = 1;
  in.gnss_local.push_back({0, 1.0, 2.0, 2.5});
  return in;
}

TEST_F(Sandbox, ADefglobalCannotOpenAFileDirectlyOrThroughFuncall) {
  for (const std::string& call :
       std::vector<std::string>{"(open \"" + target_ + "\" fo \"w\")", "(funcall open \"" + target_ + "\" fo \"w\")"}) {
    SetUp();
    append("(defglobal ?*a* = " + call + ")\n(defglobal ?*b* = (printout fo \"x\"))");
    const LoadResult r = ClipsPrefilter::load(dir_);
    EXPECT_FALSE(r.ok()) << call;
    EXPECT_NE(r.error_text().find("is not allowed"), std::string::npos) << r.error_text();
    EXPECT_FALSE(fs::exists(target_)) << call;
  }
}

TEST_F(Sandbox, FuncallOpenAndReadlineCannotReadPasswd) {
  append("(defglobal ?*l* = (progn (funcall open \"/etc/passwd\" rd \"r\") (funcall readline rd)))");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error_text().find("root:"), std::string::npos) << r.error_text();
  EXPECT_NE(r.error_text().find("funcall is not allowed"), std::string::npos) << r.error_text();
}

TEST_F(Sandbox, LoadBatchBuildExitAndSystemNeitherCrashNorEndTheProcess) {
  for (const std::string& f :
       std::vector<std::string>{"load", "batch*", "batch", "build", "eval", "exit", "system", "constructs-to-c"}) {
    SetUp();
    append("(defglobal ?*x* = (funcall " + f + " \"" + target_ + "\"))\n(defglobal ?*y* = (" + f + " \"" + target_ +
           "\"))");
    const LoadResult r = ClipsPrefilter::load(dir_);
    EXPECT_FALSE(r.ok()) << f;
    EXPECT_NE(r.error_text().find("not allowed"), std::string::npos) << f << ": " << r.error_text();
  }
}

TEST_F(Sandbox, ACallOutsideTheAllowListInARuleIsRefusedAtLoad) {
  append("(defrule writes (epoch (t 99999)) => (open \"" + target_ + "\" fo \"w\"))");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error_text().find("defrule writes calls open"), std::string::npos) << r.error_text();
}

TEST_F(Sandbox, DirectRecursionIsRefusedWithItsCycleNamed) {
  append("(deffunction f (?n) (+ 1 (f (+ ?n 1))))\n(defrule deep (epoch) => (f 0))");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error_text().find("(f -> f)"), std::string::npos) << r.error_text();
}

TEST_F(Sandbox, MutualRecursionIsRefusedWithItsCycleNamed) {
  append(
      "(deffunction ping (?n))\n(deffunction pong (?n) (ping\n ?n))\n"
      "(deffunction ping (?n) ( pong (+ ?n 1)))\n(defrule deep (epoch) => (ping 0))");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error_text().find("ping -> pong -> ping"), std::string::npos) << r.error_text();
}

TEST_F(Sandbox, DefgenericIsRefused) {
  append("(defgeneric g)\n(defmethod g ((?n INTEGER)) (g (+ ?n 1)))");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error_text().find("defgeneric"), std::string::npos) << r.error_text();
}

TEST_F(Sandbox, AMessageHandlerIsRefused) {
  append("(defmessage-handler USER init after () (while TRUE (bind ?i 1)))");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error_text().find("defmessage-handler USER init"), std::string::npos) << r.error_text();
}

/// Runs epoch 13 (the one the bad rule fires on), then epoch 14, which must be judged exactly as
/// the built-in rules judge it.
void expect_one_epoch_lost(const ClipsPrefilter& pf, const std::string& reason) {
  const auto start = std::chrono::steady_clock::now();
  const engine::PrefilterOutput bad = pf.assess(epoch_at(13).input());
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(5));
  ASSERT_FALSE(bad.flags.empty());
  EXPECT_EQ(bad.flags.back(), "RULE_ERROR");
  EXPECT_NE(bad.reasons.back().text.find(reason), std::string::npos) << bad.reasons.back().text;
  const engine::PrefilterOutput next = pf.assess(epoch_at(14).input());
  EXPECT_EQ(testing::fingerprint(next), testing::fingerprint(testing::source_prefilter().assess(epoch_at(14).input())));
}

TEST_F(Sandbox, AnEndlessLoopCostsOneEpoch) {
  append("(defrule spin (epoch (t ?t&:(= ?t 13))) => (bind ?i 0) (while TRUE (bind ?i (+ ?i 1))))");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_TRUE(r.ok()) << r.error_text();
  expect_one_epoch_lost(*r.prefilter, "ran longer than 0.05 s");
}

TEST_F(Sandbox, AnEndlessLoopInATestConditionCostsOneEpoch) {
  append(
      "(deffunction spin () (while TRUE (bind ?i 1)) TRUE)\n(defrule spins (epoch (t ?t&:(= ?t 13))) (test (spin)) "
      "=>)");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_TRUE(r.ok()) << r.error_text();
  expect_one_epoch_lost(*r.prefilter, "ran longer than");
}

TEST_F(Sandbox, ACreateDoublingLoopCostsOneEpoch) {
  append("(defrule grow (epoch (t ?t&:(= ?t 13))) => (bind ?x (create$ 1)) (while TRUE (bind ?x (create$ ?x ?x))))");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_TRUE(r.ok()) << r.error_text();
  expect_one_epoch_lost(*r.prefilter, "MiB");
}

TEST_F(Sandbox, OneHugeAllocationIsRefusedBeforeItIsMade) {
  std::string copies;
  for (int i = 0; i < 200; ++i) copies += " ?x";
  append(
      "(defrule burst (epoch (t ?t&:(= ?t 13))) => (bind ?x (create$ 1 2 3 4 5 6 7 8))\n"
      " (while TRUE (bind ?x (create$" +
      copies + "))))");
  const LoadResult r = ClipsPrefilter::load(dir_);
  ASSERT_TRUE(r.ok()) << r.error_text();
  expect_one_epoch_lost(*r.prefilter, "asked for more than 128 MiB");
}

TEST_F(Sandbox, AnEndlessLoopInADefglobalStopsTheLoad) {
  append("(defglobal ?*x* = (progn (while TRUE (bind ?i 1)) 1))");
  ClipsOptions o;
  o.load_deadline_s = 0.2;
  const LoadResult r = ClipsPrefilter::load(dir_, o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error_text().find("ran longer than 0.2 s"), std::string::npos) << r.error_text();
}

TEST(SandboxedCheck, TheBuiltInRulesPass) {
  const app::RuleCheckReport r = app::check_rule_base_sandboxed(testing::rules_dir());
  EXPECT_TRUE(r.ok()) << r.to_text();
  EXPECT_EQ(r.version, testing::source_prefilter().version());
  EXPECT_GT(r.passed(), 10u);
}

TEST(SandboxedCheck, ACrashingCheckIsRefusedWithTheSignal) {
  app::RuleCheckSandbox limits;
  limits.in_child = [] { ::raise(SIGSEGV); };
  const app::RuleCheckReport r = app::check_rule_base_sandboxed(testing::rules_dir(), {}, limits);
  EXPECT_FALSE(r.ok());
  ASSERT_EQ(r.load_errors.size(), 1u);
  EXPECT_EQ(r.load_errors[0], "the check was killed by SIGSEGV");
}

TEST(SandboxedCheck, ACheckOutOfCpuTimeIsRefused) {
  app::RuleCheckSandbox limits;
  limits.cpu_s = 1;
  limits.in_child = [] {
    volatile unsigned long spins = 0;
    for (;;) spins = spins + 1;  // C++20 deprecates compound assignment to a volatile
  };
  const app::RuleCheckReport r = app::check_rule_base_sandboxed(testing::rules_dir(), {}, limits);
  ASSERT_EQ(r.load_errors.size(), 1u);
  EXPECT_EQ(r.load_errors[0], "the check ran out of its 1 s CPU time");
}

TEST(SandboxedCheck, AHangingCheckIsStoppedByTheWallClock) {
  app::RuleCheckSandbox limits;
  limits.wall_s = 0.5;
  limits.in_child = [] { std::this_thread::sleep_for(std::chrono::seconds(30)); };
  const auto start = std::chrono::steady_clock::now();
  const app::RuleCheckReport r = app::check_rule_base_sandboxed(testing::rules_dir(), {}, limits);
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(5));
  ASSERT_EQ(r.load_errors.size(), 1u);
  EXPECT_EQ(r.load_errors[0], "the check did not finish within 0.5 s and was stopped");
}

}  // namespace
}  // namespace wikaf::clips
