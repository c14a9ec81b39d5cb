// The working memory's contract with the bridge: the bridge fills the input slots a rule base's
// templates declare and skips the others; a `context` or `prediction` template, if defined, gets
// its fact; slots the bridge does not write get their defaults (dynamic ones too); and the floats
// the bridge keeps alive between epochs survive whatever the rules retract or modify.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <iterator>

#include "clips_test_support.hpp"

namespace wikaf::clips {
namespace {

namespace fs = std::filesystem;

class WorkingMemory : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("wikaf-wm-" + std::to_string(::getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    testing::copy_source_rules(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  void add_file(const std::string& name, const std::string& text) {
    std::ofstream(dir_ / name) << text;
    std::ofstream(dir_ / "load-order.txt", std::ios::app) << name << "\n";
  }
  /// Loads the rule base in dir_ (the test's output shows why it failed).
  ::testing::AssertionResult load() {
    loaded_ = ClipsPrefilter::load(dir_);
    if (loaded_.ok()) return ::testing::AssertionSuccess();
    return ::testing::AssertionFailure() << loaded_.error_text();
  }
  const ClipsPrefilter& rules() const { return *loaded_.prefilter; }
  fs::path dir_;
  LoadResult loaded_;
  const engine::StochasticModel model_ = engine::paper_table1_model();
};

bool has_flag(const engine::PrefilterOutput& o, const std::string& code) {
  return std::find(o.flags.begin(), o.flags.end(), code) != o.flags.end();
}

/// One walking epoch with both receivers and both compasses, `k` seconds in.
struct Walk {
  engine::Epoch ep;
  std::vector<engine::LocalFix> local;
  engine::Prediction pr;
  engine::SessionKnowledge cx;
  explicit Walk(int k) {
    ep.t_s = k;
    for (int r = 0; r < 2; ++r) {
      engine::GnssFix f;
      f.receiver = r;
      f.accuracy_m = r == 0 ? 2.5 : 6.0;
      f.satellites = 8;
      ep.gnss.push_back(f);
      local.push_back({r, 1.3 * k + 0.1 * r, 0.2 * r, r == 0 ? 2.5 : 6.0});
    }
    ep.compass = {{0, 1.57 + 0.01 * (k % 3), 48.0}, {1, 1.57, 47.0}};
    ep.steps = engine::StepReading{2 * k, std::nullopt};
    pr.valid = k > 0;
    pr.y_east_m = 1.3 * k;
    pr.cov_yy_m2 = pr.cov_xx_m2 = 2.0;
    pr.heading_rad = 1.57;
    pr.heading_sigma_rad = 0.05;
    if (k > 0) {
      for (int r = 0; r < 2; ++r) {
        cx.last_accepted_fix[r] = {true, k - 1.0, 1.3 * (k - 1) + 0.1 * r, 0.2 * r};
        cx.last_fix[r] = cx.last_accepted_fix[r];
      }
      cx.last_compass_rad = {1.57, 1.57};
      cx.last_step_count = 2 * (k - 1);
      cx.last_epoch_t_s = k - 1.0;
      cx.epochs_seen = k;
    }
  }
};

TEST_F(WorkingMemory, SlotsATemplateLeavesOutAreSkippedAndDeclaredOnesAreFilled) {
  // The built-in epoch has no c0-az; a rule base that declares it gets the raw azimuth.
  std::string t;
  {
    std::ifstream f(dir_ / "templates.clp");
    t.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  }
  const std::string anchor = "(slot dt (default 0.0)))";
  ASSERT_NE(t.find(anchor), std::string::npos);
  t.replace(t.find(anchor), anchor.size(), "(slot dt (default 0.0)) (slot c0-az (default nil)))");
  std::ofstream(dir_ / "templates.clp") << t;
  add_file("raw.clp",
           "(defrule raw-azimuth (epoch (c0-az ?a&~nil&:(> ?a 1.0))) =>\n"
           "  (assert (flag (code RAW_AZIMUTH) (rule raw-azimuth) (text \"seen\"))))\n");
  ASSERT_TRUE(load());
  Walk w(5);
  const engine::PrefilterOutput o = rules().assess({w.ep, w.local, w.pr, w.cx, model_, 1.0});
  EXPECT_TRUE(has_flag(o, "RAW_AZIMUTH"));
  EXPECT_EQ(rules().runtime_error_count(), 0u);
}

TEST_F(WorkingMemory, AContextOrPredictionTemplateGetsItsFact) {
  add_file(
      "past.clp",
      "(deftemplate context (slot profile) (slot epochs-seen (default 0)))\n"
      "(deftemplate prediction (slot valid (default no)) (slot heading (default 0.0)))\n"
      "(defrule seen-before (context (epochs-seen ?n&:(> ?n 3))) (prediction (valid yes) (heading ?h&:(> ?h 1.0)))\n"
      "  => (assert (flag (code SEEN_BEFORE) (rule seen-before) (text \"context and prediction facts\"))))\n");
  ASSERT_TRUE(load());
  Walk late(5), early(2);
  EXPECT_TRUE(has_flag(rules().assess({late.ep, late.local, late.pr, late.cx, model_, 1.0}), "SEEN_BEFORE"));
  EXPECT_FALSE(has_flag(rules().assess({early.ep, early.local, early.pr, early.cx, model_, 1.0}), "SEEN_BEFORE"));
}

TEST_F(WorkingMemory, RulesThatRetractOrModifyTheReadingsDoNotDisturbTheBridge) {
  // The bridge keeps the floats it writes again and again alive across epochs; rules that
  // retract a reading or change its floats must not leave it holding a freed value.
  add_file("rough.clp",
           "(deftemplate rough-done (slot r))\n"
           "(defrule rough-modify ?g <- (gnss-fix (r ?r) (acc ?a)) (not (rough-done (r ?r))) =>\n"
           "  (assert (rough-done (r ?r))) (modify ?g (acc (+ ?a 0.123456)) (sigma (* ?a 1.5))))\n"
           "(defrule rough-retract (declare (salience -90)) ?c <- (compass-reading (s 1)) => (retract ?c))\n");
  ASSERT_TRUE(load());
  const Walk seventh(7);
  const engine::PrefilterInput in7{seventh.ep, seventh.local, seventh.pr, seventh.cx, model_, 1.0};
  const engine::PrefilterOutput reference = rules().assess(in7);
  for (int k = 0; k < 300; ++k) {
    Walk w(k);
    const engine::PrefilterOutput o = rules().assess({w.ep, w.local, w.pr, w.cx, model_, k == 0 ? 0.0 : 1.0});
    ASSERT_FALSE(has_flag(o, "RULE_ERROR")) << k;
  }
  // The environment is still sound: the same epoch gives the same answer as before the run.
  EXPECT_EQ(testing::fingerprint(rules().assess(in7)), testing::fingerprint(reference));
  EXPECT_EQ(rules().runtime_error_count(), 0u);
}

TEST_F(WorkingMemory, DynamicDefaultsAndMultislotsOfAnInputTemplateAreStillFilled) {
  // The bridge starts a fact of a template whose slots all have constant defaults as a copy of
  // them; a template with a dynamic default or a multislot gets CLIPS's own defaults, fact by fact.
  add_file("dyn.clp",
           "(defglobal ?*calls* = 0)\n"
           "(deffunction next-call () (bind ?*calls* (+ ?*calls* 1)) ?*calls*)\n"
           "(deftemplate context (slot profile) (slot call (default-dynamic (next-call)))\n"
           "                     (multislot tags (default a b)))\n"
           "(defrule dyn-default (context (call ?n&:(> ?n 1)) (tags a b))\n"
           "  => (assert (flag (code DYNAMIC_DEFAULT) (rule dyn-default) (text \"seen\"))))\n");
  ASSERT_TRUE(load());
  Walk w(5);
  const engine::PrefilterInput in{w.ep, w.local, w.pr, w.cx, model_, 1.0};
  EXPECT_FALSE(has_flag(rules().assess(in), "DYNAMIC_DEFAULT"));  // the first context: call 1
  EXPECT_TRUE(has_flag(rules().assess(in), "DYNAMIC_DEFAULT"));   // evaluated again: call 2
  EXPECT_EQ(rules().runtime_error_count(), 0u);
}

TEST_F(WorkingMemory, ALongRunWithManyDistinctValuesAnswersAsAFreshEnvironment) {
  // The bridge keeps the float nodes it has written in a small table of its own; thousands of
  // epochs of distinct values push them out again and again. An epoch must then get the same
  // answer as from a rule base that has seen nothing else.
  const Walk probe(7);
  const engine::PrefilterInput probe_in{probe.ep, probe.local, probe.pr, probe.cx, model_, 1.0};
  const LoadResult fresh = ClipsPrefilter::load(dir_);
  ASSERT_TRUE(fresh.ok()) << fresh.error_text();
  const std::string reference = testing::fingerprint(fresh.prefilter->assess(probe_in));
  const LoadResult used = ClipsPrefilter::load(dir_);
  ASSERT_TRUE(used.ok()) << used.error_text();
  for (int k = 0; k < 3000; ++k) {
    Walk w(k % 400);
    for (auto& f : w.local) f.y_east_m += 0.001 * k;  // a new value in every epoch
    for (auto& c : w.ep.compass) c.azimuth_rad += 1e-4 * k;
    w.pr.cov_yy_m2 += 1e-3 * k;
    const engine::PrefilterOutput o = used.prefilter->assess({w.ep, w.local, w.pr, w.cx, model_, k == 0 ? 0.0 : 1.0});
    ASSERT_FALSE(has_flag(o, "RULE_ERROR")) << k;
  }
  EXPECT_EQ(testing::fingerprint(used.prefilter->assess(probe_in)), reference);
  EXPECT_EQ(used.prefilter->runtime_error_count(), 0u);
}

TEST_F(WorkingMemory, AValueSeenOnceIsTheNodeCLIPSWouldGiveAndOutlivesItsReading) {
  // A float the bridge writes for the first time is not kept in its table (most such values never
  // come again): its node is CLIPS's own, so a rule that computes the same value gets the same
  // node (eq), and a rule that retracts the reading leaves the node to the facts that still hold
  // it. The garbage is collected once, at the end of the epoch.
  add_file("copy.clp",
           "(deftemplate copy (slot v))\n"
           "(defrule copy-t (declare (salience 20)) (epoch (t ?t)) => (assert (copy (v (+ ?t 0.0)))))\n"
           "(defrule same-node (declare (salience 10)) (copy (v ?v)) (epoch (t ?t&:(eq ?t ?v)))\n"
           "  => (assert (flag (code SAME_NODE) (rule same-node) (text \"eq\"))))\n"
           "(defrule drop-epoch (declare (salience 5)) ?e <- (epoch) (copy) => (retract ?e))\n"
           "(defrule copy-outlives (declare (salience 1)) (copy (v ?v&:(> ?v 0.0))) (not (epoch))\n"
           "  => (assert (flag (code COPY_KEPT) (rule copy-outlives) (text (str-cat ?v)))))\n");
  ASSERT_TRUE(load());
  for (int k = 0; k < 3000; ++k) {
    Walk w(k % 50);
    w.ep.t_s = 1000.0 + 0.37 * k;  // a new value in every epoch
    const engine::PrefilterOutput o = rules().assess({w.ep, w.local, w.pr, w.cx, model_, k == 0 ? 0.0 : 1.0});
    ASSERT_FALSE(has_flag(o, "RULE_ERROR")) << k;
    ASSERT_TRUE(has_flag(o, "SAME_NODE")) << k;
    ASSERT_TRUE(has_flag(o, "COPY_KEPT")) << k;
  }
  EXPECT_EQ(rules().runtime_error_count(), 0u);
}

TEST_F(WorkingMemory, FactsAreNotHashedAndDuplicatesStayAllowed) {
  // CLIPS's fact hash table only finds duplicate facts, which every environment allows: the bridge
  // skips it, so neither the sigma table's deffacts nor an epoch's facts are hashed, and a rule may
  // still assert a fact twice.
  add_file("twice.clp",
           "(defrule twice (epoch (t ?t&:(> ?t 2.0))) =>\n"
           "  (assert (flag (code TWICE) (rule twice) (text \"once\")))\n"
           "  (assert (flag (code TWICE) (rule twice) (text \"once\"))))\n");
  ASSERT_TRUE(load());
  EXPECT_EQ(rules().hashed_facts(), 0u);
  Walk w(5);
  const engine::PrefilterOutput o = rules().assess({w.ep, w.local, w.pr, w.cx, model_, 1.0});
  EXPECT_EQ(std::count_if(o.reasons.begin(), o.reasons.end(), [](const auto& r) { return r.code == "TWICE"; }), 2);
  EXPECT_EQ(rules().hashed_facts(), 0u);
  EXPECT_EQ(rules().runtime_error_count(), 0u);
}

}  // namespace
}  // namespace wikaf::clips
