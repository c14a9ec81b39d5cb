#include <gtest/gtest.h>

#include <cmath>

#include "engine/prefilter.hpp"

using namespace wikaf::engine;

// At 2 Hz a walker's epoch often holds no step: that is not standing still; only a pause of
// standstill_after_s without any step is.
TEST(DefaultDecisions, NoStepBetweenTwoStepsIsNotAStandstill) {
  Epoch e;
  e.t_s = 10.0;
  e.steps = StepReading{12, std::nullopt};
  e.compass.push_back({0, 0.0, {}});
  const std::vector<LocalFix> fixes;
  const Prediction pred;
  SessionKnowledge know;
  know.last_step_count = 12;
  know.last_step_t_s = 9.5;  // a step half a second ago
  const StochasticModel model = paper_table1_model();
  const PrefilterInput walking{e, fixes, pred, know, model, 0.5};
  const PrefilterOutput out = default_decisions(walking);
  EXPECT_FALSE(out.situation.standstill);
  EXPECT_EQ(out.steps.verdict, Verdict::accept);
  EXPECT_GT(out.steps.sigma, 0.1);  // zero steps in half a second: count quantisation
  EXPECT_DOUBLE_EQ(out.compass[0].sigma, model.compass[0].sigma_walking_rad);
  know.last_step_t_s = 8.0;  // no step for 2 s: standing
  const PrefilterInput standing{e, fixes, pred, know, model, 0.5};
  const PrefilterOutput still = default_decisions(standing);
  EXPECT_TRUE(still.situation.standstill);
  EXPECT_EQ(still.situation.gait, Gait::standing);
  EXPECT_DOUBLE_EQ(still.compass[0].sigma, model.compass[0].sigma_static_rad);
}

TEST(DefaultDecisions, GnssSigmaFromReportedAccuracyFlooredByProfile) {
  Epoch e;
  e.t_s = 1.0;
  GnssFix f;
  e.gnss.push_back(f);
  const std::vector<LocalFix> fixes = {{0, 0.0, 0.0, 0.1}, {1, 0.0, 0.0, 8.0}};
  const Prediction pred;
  const SessionKnowledge know;
  const StochasticModel model = paper_table1_model();
  const PrefilterOutput out = default_decisions({e, fixes, pred, know, model, 1.0});
  EXPECT_NEAR(out.gnss[0].sigma, model.gnss[0].min_accuracy_m / std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(out.gnss[1].sigma, 8.0 / std::sqrt(2.0), 1e-12);
  EXPECT_EQ(out.situation.gnss_class, GnssClass::very_good);  // best accuracy (floored) 0.5 m
}
