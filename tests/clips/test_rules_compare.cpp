// The side-by-side replay of `wikaf rules check CANDIDATE --against CURRENT` (issue 3): a rule base
// against itself changes nothing; a candidate with one more rule lists exactly the readings that
// rule judges differently, with its reason codes.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "clips_test_support.hpp"
#include "sim/simulator.hpp"
#include "sim/rules_compare.hpp"

namespace wikaf::clips {
namespace {

namespace fs = std::filesystem;

/// A straight 150 m walk at 1 Hz under good GNSS; receiver B reports 6 m.
engine::Scenario straight_walk() {
  engine::Scenario s;
  s.name = "straight";
  s.origin = {48.2, 16.37, 180.0};
  s.route = {{"north", 0, 150, {{150, engine::GnssClass::good}}}};
  for (int c = 0; c < 4; ++c) {
    s.gnss[c][0] = {2.0, 40, 0.95, 0.0, 0.0, 0.3};
    s.gnss[c][1] = {6.0, 20, 0.95, 0.0, 0.0, 1.0};
  }
  return s;
}

std::vector<app::ReplayWalk> walks(int seeds) {
  std::vector<app::ReplayWalk> out;
  for (int seed = 1; seed <= seeds; ++seed) {
    engine::SimulationOptions so;
    so.seed = static_cast<std::uint64_t>(seed);
    app::ReplayWalk w;
    w.name = "seed " + std::to_string(seed);
    for (auto& se : engine::simulate(straight_walk(), so)) {
      w.epochs.push_back(se.epoch);
      w.truth.push_back(se.truth);
    }
    out.push_back(std::move(w));
  }
  return out;
}

engine::SessionOptions options() {
  engine::SessionOptions o;
  o.origin = straight_walk().origin;
  return o;
}

TEST(RulesCompare, ARuleBaseAgainstItselfChangesNothing) {
  const auto c = app::compare_rule_bases(testing::source_prefilter(), testing::source_prefilter(), walks(2), options());
  ASSERT_EQ(c.walks.size(), 2u);
  EXPECT_GT(c.readings, 400u);
  EXPECT_EQ(c.changed, 0u);
  EXPECT_TRUE(c.changes.empty());
  ASSERT_TRUE(c.current_rms_m && c.candidate_rms_m);
  EXPECT_EQ(*c.current_rms_m, *c.candidate_rms_m);
  EXPECT_EQ(c.walks[0].track_difference_max_m, 0.0);
}

TEST(RulesCompare, ACandidateRuleIsListedWithItsCodes) {
  const fs::path dir = fs::temp_directory_path() / ("wikaf-compare-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::copy(testing::rules_dir(), dir, fs::copy_options::recursive);
  std::ofstream(dir / "load-order.txt", std::ios::app) << "candidate.clp\n";
  std::ofstream(dir / "candidate.clp")
      << "(defrule candidate-distrust-b \"receiver B worse than 4 m is down-weighted\"\n"
         "  (gnss-fix (r 1) (acc ?a&:(> ?a 4.0)))\n  =>\n"
         "  (assert (verdict (sensor gnss) (slot 1) (verdict downweight) (sigma (* 2.0 ?a)) (code CANDIDATE_B_POOR)\n"
         "                   (rule candidate-distrust-b) (text \"receiver B reports worse than 4 m\"))))\n";
  LoadResult candidate = ClipsPrefilter::load(dir);
  fs::remove_all(dir);
  ASSERT_TRUE(candidate.ok()) << candidate.error_text();
  const auto c = app::compare_rule_bases(testing::source_prefilter(), *candidate.prefilter, walks(2), options(), 5);
  EXPECT_GT(c.changed, 50u);
  ASSERT_EQ(c.changes.size(), 5u);
  for (const auto& ch : c.changes) {
    EXPECT_EQ(ch.reading, "gnss[1]");
    EXPECT_EQ(ch.current, engine::Verdict::accept);
    EXPECT_EQ(ch.candidate, engine::Verdict::downweight);
    EXPECT_NE(ch.candidate_codes.find("CANDIDATE_B_POOR"), std::string::npos) << ch.candidate_codes;
  }
  EXPECT_GT(c.walks[0].track_difference_max_m, 0.0);
  const std::string text = app::comparison_text(c);
  EXPECT_NE(text.find("gnss[1]     accept     -> downweight CANDIDATE_B_POOR"), std::string::npos) << text;
  EXPECT_NE(text.find("verdicts changed"), std::string::npos);
}

}  // namespace
}  // namespace wikaf::clips
