// A gyroscope's integrated heading in a compass slot (the phone profile's slot 0) is not judged by
// the compass rules: its absolute value drifts with the integral of the rate bias, and the rules
// would take that drift for a magnetic disturbance and reject the control turns.
#include <gtest/gtest.h>

#include "clips_test_support.hpp"

namespace wikaf::clips {
namespace {

/// One epoch, walking north at 1.3 m/s under good GNSS, with compass slot 0 reading
/// `slot0_off_deg` away from the heading and slot 1 on it.
engine::PrefilterOutput assess_epoch(const engine::StochasticModel& model, double slot0_off_deg) {
  const ClipsPrefilter& pf = testing::source_prefilter();
  engine::SessionKnowledge cx;
  cx.epochs_seen = 10;
  cx.last_epoch_t_s = 9.0;
  cx.last_step_count = 20;
  cx.last_step_t_s = 9.0;
  cx.last_compass_rad = {engine::deg_to_rad(slot0_off_deg), 0.0};
  engine::Epoch ep;
  ep.t_s = 10.0;
  engine::GnssFix f;
  f.receiver = 0;
  f.accuracy_m = 2.0;
  f.satellites = 9;
  ep.gnss.push_back(f);
  const std::vector<engine::LocalFix> local = {{0, 0.0, 13.0, 2.0}};
  ep.compass = {{0, engine::deg_to_rad(slot0_off_deg), std::nullopt}, {1, 0.0, std::nullopt}};
  ep.steps = engine::StepReading{22, std::nullopt};
  engine::Prediction pr;
  pr.valid = true;
  pr.x_north_m = 13.0;
  pr.cov_yy_m2 = pr.cov_xx_m2 = 1.0;
  pr.heading_rad = 0.0;
  pr.heading_sigma_rad = engine::deg_to_rad(2.0);
  pr.speed_mps = 1.3;
  pr.speed_sigma_mps = 0.1;
  pr.compass_offset_sigma_rad = {engine::deg_to_rad(1.0), engine::deg_to_rad(1.0)};
  pr.compass_predicted_rad = {0.0, 0.0};
  pr.compass_predicted_sigma_rad = {engine::deg_to_rad(2.0), engine::deg_to_rad(2.0)};
  return pf.assess({ep, local, pr, cx, model, 1.0});
}

bool mentions(const engine::PrefilterOutput& o, const std::string& reading) {
  for (const engine::Reason& r : o.reasons)
    if (r.reading == reading) return true;
  return false;
}

TEST(GyroscopeSlot, ItsDriftIsNoDisturbanceButAMagneticCompassSoFarOffIs) {
  engine::StochasticModel magnetic = engine::paper_table1_model();
  engine::StochasticModel gyro = magnetic;
  gyro.compass[0].gyroscope = true;
  gyro.compass[0].rate_bias_sigma_radps = engine::deg_to_rad(1.0);

  // 40 degrees away from the prediction and from compass 1: a magnetic compass is disturbed ...
  const engine::PrefilterOutput as_compass = assess_epoch(magnetic, 40.0);
  EXPECT_NE(as_compass.compass[0].verdict, engine::Verdict::accept);
  EXPECT_TRUE(mentions(as_compass, "compass[0]"));

  // ... a gyroscope that has drifted 40 degrees keeps its a priori decision, and nothing is said
  // about it or about a magnetic disturbance.
  const engine::PrefilterOutput as_gyro = assess_epoch(gyro, 40.0);
  EXPECT_EQ(as_gyro.compass[0].verdict, engine::Verdict::accept);
  EXPECT_FALSE(mentions(as_gyro, "compass[0]"));
  EXPECT_FALSE(as_gyro.situation.magnetic_disturbance);
  EXPECT_EQ(as_gyro.compass[1].verdict, engine::Verdict::accept) << "compass 1 agrees with the prediction";
}

}  // namespace
}  // namespace wikaf::clips
