#include <gtest/gtest.h>

#include <cmath>

#include "sim/evaluation.hpp"
#include "test_support.hpp"

using namespace wikaf::engine;
using wikaf::engine::testing::l_walk;

// Filter consistency: on walks whose sensors follow the filter's own noise model, the average
// NEES of the position (2 dof) lies inside the 95 % band of its chi-square distribution.
TEST(Evaluation, CausalFilterIsConsistentOnSimulatedWalks) {
  ScenarioEvalOptions o;
  o.seeds = 20;
  o.session.motion_model = MotionModelKind::causal;
  PassThroughPrefilter pf;
  const ScenarioEvaluation ev = evaluate_scenario(l_walk(), pf, o);
  EXPECT_GT(ev.anees, ev.nees_band_low);
  EXPECT_LT(ev.anees, ev.nees_band_high);
  EXPECT_EQ(ev.resets, 0);
  ASSERT_EQ(ev.sections.size(), 1u);
  EXPECT_LT(ev.sections[0].rms_m, 6.0);
  EXPECT_LT(ev.sections[0].smoothed_rms_m, ev.sections[0].rms_m);
}

namespace {

/// The L walk with a second report section over its first 100 m (good GNSS), over `seeds` seeds.
ScenarioEvaluation evaluate_l_walk_with_north(int seeds, bool reference_columns = true) {
  Scenario sc = l_walk();
  sc.sections.push_back({"north", 0, 100, "good", 3.0});
  ScenarioEvalOptions o;
  o.seeds = seeds;
  o.reference_columns = reference_columns;
  PassThroughPrefilter pf;
  return evaluate_scenario(sc, pf, o);
}

}  // namespace

// The raw column: receiver A's fixes as delivered, r.m.s. against the truth; none in a gap.
TEST(Evaluation, RawReceiverColumnMeasuresTheDeliveredFixes) {
  const ScenarioEvaluation ev = evaluate_l_walk_with_north(5);
  ASSERT_EQ(ev.sections.size(), 2u);
  EXPECT_TRUE(std::isnan(ev.sections[0].raw_gnss_a_rms_m));  // the gap
  // Receiver A in the good class: 2 m of correlated error plus 0.3 m white per axis.
  EXPECT_GT(ev.sections[1].raw_gnss_a_rms_m, 1.0);
  EXPECT_LT(ev.sections[1].raw_gnss_a_rms_m, 3.5);
  EXPECT_LT(ev.sections[1].rms_m, ev.sections[1].raw_gnss_a_rms_m * 1.2);
}

// The ideal column: an r.m.s. per section, below what receiver A's own fixes give where the fixes
// decide the position (1.84 against 2.06 m on these 20 seeds), and well below the live filter in
// the gap, where it knows the path and the live filter has to dead-reckon it (1.24 against
// 1.66 m). (The live filter is not held to stay above it elsewhere: on 20 seeds it can come out
// below by chance, and here it is within 2 % of it.)
TEST(Evaluation, IdealColumnPerSection) {
  const ScenarioEvaluation ev = evaluate_l_walk_with_north(20);
  ASSERT_EQ(ev.sections.size(), 2u);
  for (const SectionResult& s : ev.sections) {
    ASSERT_TRUE(std::isfinite(s.ideal_rms_m)) << s.name;
    EXPECT_GT(s.ideal_rms_m, 0.0) << s.name;
  }
  EXPECT_LT(ev.sections[0].ideal_rms_m, 0.85 * ev.sections[0].rms_m);
  EXPECT_LT(ev.sections[1].ideal_rms_m, 0.95 * ev.sections[1].raw_gnss_a_rms_m);
  // Without the reference columns: the same track, no raw or ideal figures.
  const ScenarioEvaluation bare = evaluate_l_walk_with_north(20, false);
  for (size_t s = 0; s < bare.sections.size(); ++s) {
    EXPECT_TRUE(std::isnan(bare.sections[s].ideal_rms_m));
    EXPECT_TRUE(std::isnan(bare.sections[s].raw_gnss_a_rms_m));
    EXPECT_EQ(bare.sections[s].rms_m, ev.sections[s].rms_m);
  }
}

// The oracle rejects exactly the readings the simulator disturbed, nothing else.
TEST(Evaluation, OraclePrefilterRejectsExactlyTheDisturbedReadings) {
  Scenario sc = l_walk();
  for (int c = 0; c < 3; ++c) sc.gnss[c][0].outlier_rate = 0.05, sc.gnss[c][0].outlier_m = 30.0;
  sc.disturbance_rate_per_100m = 2.0;
  sc.disturbance_bias_min_rad = gon_to_rad(15.0), sc.disturbance_bias_max_rad = gon_to_rad(60.0);
  ScenarioEvalOptions o;
  o.seeds = 4;
  const OraclePrefilter oracle(o.gnss_jump_threshold_m, o.compass_disturbance_threshold_rad);
  const ScenarioEvaluation ev = evaluate_scenario(sc, oracle, o);
  EXPECT_EQ(ev.prefilter, "oracle");
  ASSERT_GT(ev.gnss.outliers, 10);
  ASSERT_GT(ev.compass.outliers, 10);
  EXPECT_EQ(ev.gnss.outliers_caught, ev.gnss.outliers);
  EXPECT_EQ(ev.compass.outliers_caught, ev.compass.outliers);
  EXPECT_EQ(ev.compass.clean_rejected, 0);
  EXPECT_EQ(ev.compass.clean_downweighted, 0);
  // Innovation gating alone misses some of the same disturbances: the catches are the oracle's.
  const PassThroughPrefilter pass;
  const ScenarioEvaluation ev_pass = evaluate_scenario(sc, pass, o);
  EXPECT_LT(ev_pass.compass.outliers_caught, ev_pass.compass.outliers);
}

// The paper expected model (b) to damp the overshoot of model (a) at corners. The turns lie in
// GNSS gaps, so that the motion model alone carries the walk around them.
TEST(Evaluation, CausalModelOvershootsLessAtCorners) {
  Scenario sc = l_walk();
  sc.route[0].gnss = {{105, GnssClass::good}, {120, GnssClass::none}};
  sc.route[1].gnss = {{25, GnssClass::none}, {55, GnssClass::good}, {80, GnssClass::none}};
  sc.route[2].gnss = {{25, GnssClass::none}, {60, GnssClass::good}};
  PassThroughPrefilter pf;
  ScenarioEvalOptions o;
  o.seeds = 10;
  o.session.motion_model = MotionModelKind::circular;
  const ScenarioEvaluation a = evaluate_scenario(sc, pf, o);
  o.session.motion_model = MotionModelKind::causal;
  const ScenarioEvaluation b = evaluate_scenario(sc, pf, o);
  EXPECT_LT(b.corner_cross_track_mean_m, a.corner_cross_track_mean_m);
  EXPECT_GT(a.corner_cross_track_mean_m, 0.0);
}
