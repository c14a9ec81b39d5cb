#include <gtest/gtest.h>

#include <cmath>

#include "engine/ekf.hpp"
#include "engine/units.hpp"
#include "test_support.hpp"

using namespace wikaf::engine;

namespace {

Ekf make_filter(double pos_var = 4.0) {
  return wikaf::engine::testing::filter_at_origin(StateLayout::for_model(MotionModelKind::causal), pos_var);
}

MeasurementVector z2(double a, double b) {
  MeasurementVector z(2);
  z << a, b;
  return z;
}

MeasurementMatrix r2(double v) { return MeasurementMatrix::Identity(2, 2) * v; }

}  // namespace

TEST(Ekf, ChiSquareTableFromSpec) {
  EXPECT_DOUBLE_EQ(chi2_quantile(2, 0.999), 13.816);
  EXPECT_DOUBLE_EQ(chi2_quantile(1, 0.95), 3.841);
  EXPECT_DOUBLE_EQ(chi2_quantile(3, 0.99), 11.345);
}

TEST(Ekf, UpdateMovesTowardsMeasurementAndShrinksCovariance) {
  Ekf f = make_filter(4.0);
  const StateLayout& s = f.layout();
  const AnchorMeasurement m(s);
  const UpdateResult r = f.update(m, z2(2.0, 0.0), r2(4.0), chi2_quantile(2, 0.999));
  ASSERT_EQ(r.status, UpdateStatus::applied);
  EXPECT_NEAR(f.x()(s.y), 1.0, 1e-12);  // equal weights
  EXPECT_NEAR(f.P()(s.y, s.y), 2.0, 1e-12);
  EXPECT_NEAR(r.test_statistic, 4.0 / 8.0, 1e-12);
}

TEST(Ekf, GateRejectsOutlierAndLeavesStateUnchanged) {
  Ekf f = make_filter(1.0);
  const StateVector before = f.x();
  const UpdateResult r = f.update(AnchorMeasurement(f.layout()), z2(30.0, 0.0), r2(1.0), chi2_quantile(2, 0.999));
  EXPECT_EQ(r.status, UpdateStatus::gated);
  EXPECT_NEAR(r.test_statistic, 900.0 / 2.0, 1e-9);
  EXPECT_EQ(f.x(), before);
}

TEST(Ekf, RejectsNonFiniteInputs) {
  Ekf f = make_filter();
  const StateVector before = f.x();
  const AnchorMeasurement m(f.layout());
  EXPECT_EQ(f.update(m, z2(NAN, 0.0), r2(1.0), 0.0).status, UpdateStatus::invalid_input);
  EXPECT_EQ(f.update(m, z2(INFINITY, 0.0), r2(1.0), 0.0).status, UpdateStatus::invalid_input);
  EXPECT_EQ(f.update(m, z2(1.0, 0.0), r2(NAN), 0.0).status, UpdateStatus::invalid_input);
  EXPECT_EQ(f.update(m, z2(1.0, 0.0), r2(-1.0), 0.0).status, UpdateStatus::invalid_input);
  EXPECT_EQ(f.x(), before);
  EXPECT_TRUE(f.healthy());
  StateMatrix F = StateMatrix::Identity(f.layout().size, f.layout().size);
  StateVector xp = f.x();
  xp(0) = NAN;
  EXPECT_FALSE(f.predict(xp, F, StateMatrix::Zero(F.rows(), F.cols())));
  EXPECT_TRUE(f.healthy());
}

TEST(Ekf, ZeroMeasurementNoiseIsFlooredNotSingular) {
  Ekf f = make_filter();
  const UpdateResult r = f.update(AnchorMeasurement(f.layout()), z2(1.0, 1.0), r2(0.0), 0.0);
  EXPECT_EQ(r.status, UpdateStatus::applied);
  EXPECT_TRUE(f.healthy());
  EXPECT_GT(f.P()(0, 0), 0.0);
}

TEST(Ekf, HeadingInnovationIsWrapped) {
  Ekf f = make_filter();
  const StateLayout& s = f.layout();
  StateVector x = f.x();
  x(s.alpha) = 3.1;
  StateMatrix P = f.P();
  P(s.alpha, s.alpha) = 0.01;
  f.reset(s, x, P);
  MeasurementVector z(1);
  z << -3.1;  // 0.083 rad away across the wrap, not 6.2
  const UpdateResult r = f.update(CompassMeasurement(s, 0), z, MeasurementMatrix::Identity(1, 1) * 0.01, 6.635);
  ASSERT_EQ(r.status, UpdateStatus::applied);
  EXPECT_NEAR(r.innovation(0), 2 * kPi - 6.2, 1e-12);
  EXPECT_GT(std::abs(f.x()(s.alpha)), 3.1);  // moved towards pi, stays wrapped
  EXPECT_LE(std::abs(f.x()(s.alpha)), kPi);
}

TEST(Ekf, DivergedPositionIsUnhealthy) {
  Ekf f = make_filter(2e8);
  EXPECT_FALSE(f.healthy());
}

TEST(Ekf, ConstrainClampsState) {
  Ekf f = make_filter();
  EXPECT_TRUE(f.constrain(StateBound{f.layout().v, 0.5, 2.0}));
  EXPECT_DOUBLE_EQ(f.x()(f.layout().v), 0.5);
  EXPECT_FALSE(f.constrain(StateBound{f.layout().v, 0.0, 2.0}));
}

TEST(SandwichProduct, EqualsTheDenseProduct) {
  const StateLayout s = StateLayout::for_model(MotionModelKind::circular, {false, true});
  StateMatrix F = StateMatrix::Identity(s.size, s.size);
  F.block(0, 0, 5, 5) = StateMatrix::Random(5, 5);
  F(s.bias_e[0], s.bias_e[0]) = 0.97;
  F.row(s.lowpass[1]) = 0.4 * F.row(s.alpha);
  F(s.lowpass[1], s.lowpass[1]) += 0.6;
  const StateMatrix R = StateMatrix::Random(s.size, s.size);
  const StateMatrix P = R * R.transpose() + StateMatrix::Identity(s.size, s.size);
  const StateMatrix dense = F * P * F.transpose();
  EXPECT_LT((sandwich_product(F, P) - dense).cwiseAbs().maxCoeff(), 1e-12 * dense.cwiseAbs().maxCoeff());
}

TEST(Ekf, UpdateHoldingLeavesTheHeldStateAndConsidersItsUncertainty) {
  // The walked speed k v measured, k held. P couples v and k; the Schmidt update by hand.
  const StateLayout s = StateLayout::for_model(MotionModelKind::causal);
  StateVector x = StateVector::Zero(s.size);
  x(s.v) = 1.2;
  x(s.scale) = 0.9;
  StateMatrix P = StateMatrix::Identity(s.size, s.size) * 0.5;
  P(s.v, s.v) = 0.09;
  P(s.scale, s.scale) = 0.01;
  P(s.v, s.scale) = P(s.scale, s.v) = -0.02;
  P(s.y, s.v) = P(s.v, s.y) = 0.1;
  Ekf f;
  f.reset(s, x, P);
  const WalkedSpeedMeasurement m(s);
  MeasurementVector z(1);
  z << 0.7;
  const MeasurementMatrix R = MeasurementMatrix::Identity(1, 1) * 0.0025;
  const UpdateResult r = f.update_holding(m, z, R, 0.0, s.scale);
  ASSERT_EQ(r.status, UpdateStatus::applied);
  // h = k v, H = [k on v, v on k]: S counts the scale's variance too.
  const double hv = 0.9, hk = 1.2;
  const double S = hv * hv * 0.09 + hk * hk * 0.01 + 2.0 * hv * hk * -0.02 + 0.0025;
  const double d = 0.7 - 0.9 * 1.2;
  EXPECT_NEAR(r.test_statistic, d * d / S, 1e-12);
  // The scale and its variance stay; the speed and the position move by their gains.
  EXPECT_EQ(f.x()(s.scale), 0.9);
  EXPECT_NEAR(f.P()(s.scale, s.scale), 0.01, 1e-15);
  const double kv = (0.09 * hv + -0.02 * hk) / S, ky = (0.1 * hv) / S;
  EXPECT_NEAR(f.x()(s.v), 1.2 + kv * d, 1e-12);
  EXPECT_NEAR(f.x()(s.y), ky * d, 1e-12);
  // The covariance of v and k follows: P(v,k) - kv (H P)(k) with (H P)(k) = hv P(v,k) + hk P(k,k).
  EXPECT_NEAR(f.P()(s.v, s.scale), -0.02 - kv * (hv * -0.02 + hk * 0.01), 1e-12);
  // A plain update would have moved the scale.
  Ekf g;
  g.reset(s, x, P);
  ASSERT_EQ(g.update(m, z, R, 0.0).status, UpdateStatus::applied);
  EXPECT_GT(std::abs(g.x()(s.scale) - 0.9), 1e-3);
}
