#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

#include "engine/device_profile.hpp"
#include "engine/measurement_models.hpp"
#include "engine/motion_models.hpp"
#include "engine/stochastic_model.hpp"
#include "test_support.hpp"

using namespace wikaf::engine;
using wikaf::engine::testing::numeric_jacobian;

namespace {

StateVector state(const StateLayout& s, double alpha, double v, double ar) {
  StateVector x = StateVector::Zero(s.size);
  x(s.y) = 3.0, x(s.x) = -2.0, x(s.alpha) = alpha, x(s.v) = v;
  if (s.ar >= 0) x(s.ar) = ar;
  x(s.scale) = 1.0;
  return x;
}

void expect_matrix_near(const StateMatrix& a, const StateMatrix& b, double tol) {
  ASSERT_EQ(a.rows(), b.rows());
  for (int i = 0; i < a.rows(); ++i)
    for (int j = 0; j < a.cols(); ++j) EXPECT_NEAR(a(i, j), b(i, j), tol) << "element (" << i << "," << j << ")";
}

}  // namespace

TEST(CircularMotionModel, JacobianMatchesNumericWhileWalkingAndTurning) {
  const StateLayout s = StateLayout::for_model(MotionModelKind::circular);
  const CircularMotionModel m(s, {});
  for (double alpha : {0.3, -2.9, 3.1}) {
    for (double ar : {0.0, 0.8, -1.5}) {
      const StateVector x = state(s, alpha, 1.3, ar);
      const auto f = [&](const StateVector& xx) { return m.f(xx, 1.0); };
      expect_matrix_near(m.jacobian(x, 1.0), numeric_jacobian(f, x, s.alpha), 1e-6);
    }
  }
}

TEST(CircularMotionModel, StandingStillIsFiniteAndItsJacobianMatches) {
  const StateLayout s = StateLayout::for_model(MotionModelKind::circular);
  const CircularMotionModel m(s, {});
  for (double v : {0.0, 1e-9, -0.05}) {
    const StateVector x = state(s, 1.0, v, 0.7);
    const StateVector next = m.f(x, 1.0);
    ASSERT_TRUE(next.allFinite());
    // Standing still: a radial acceleration cannot spin the heading (turn rate -> 0 with v).
    EXPECT_NEAR(wrap_angle_rad(next(s.alpha) - x(s.alpha)), 0.7 * v / (v * v + 0.04), 1e-12);
    const auto f = [&](const StateVector& xx) { return m.f(xx, 1.0); };
    expect_matrix_near(m.jacobian(x, 1.0), numeric_jacobian(f, x, s.alpha), 1e-6);
  }
  // Far from standstill the regularised turn rate is a_r / v.
  EXPECT_NEAR(m.turn_rate_rad_s(1.3, 0.5), 0.5 / 1.3, 0.5 / 1.3 * 0.03);
}

TEST(CircularMotionModel, PaperEquationsForStraightWalk) {
  const StateLayout s = StateLayout::for_model(MotionModelKind::circular);
  const CircularMotionModel m(s, {});
  const StateVector x = state(s, kPi / 2, 1.2, 0.0);  // walking east
  const StateVector n = m.f(x, 2.0);
  EXPECT_NEAR(n(s.y), 3.0 + 2.4, 1e-12);
  EXPECT_NEAR(n(s.x), -2.0, 1e-12);
}

TEST(CausalMotionModel, JacobiansMatchNumericIncludingZeroTurn) {
  const StateLayout s = StateLayout::for_model(MotionModelKind::causal);
  const CausalMotionModel m(s, {});
  for (double u : {0.0, 1e-7, -3e-5, 0.2, -1.4}) {
    const StateVector x = state(s, 2.0, 1.3, 0.0);
    const auto f = [&](const StateVector& xx) { return m.f(xx, 1.0, u); };
    expect_matrix_near(m.jacobian(x, 1.0, u), numeric_jacobian(f, x, s.alpha), 1e-6);
    // Control Jacobian G_u against numeric differentiation in u.
    const double h = 1e-6;
    StateVector d = m.f(x, 1.0, u + h) - m.f(x, 1.0, u - h);
    d(s.alpha) = wrap_angle_rad(d(s.alpha));
    const StateVector g = m.control_jacobian(x, 1.0, u);
    for (int i = 0; i < s.size; ++i) EXPECT_NEAR(g(i), d(i) / (2 * h), 1e-6) << "row " << i << " u=" << u;
  }
}

TEST(WalkedSpeed, PredictionInStepSpeedHasTheJacobianOfTheComposedModel) {
  // The filter keeps the step speed w; the models move with k w. The composed prediction
  // x+ = T^-1(f(T(x))) and its F, Q from from_walked_speed against numeric differentiation.
  for (const MotionModelKind kind : {MotionModelKind::circular, MotionModelKind::causal}) {
    const StateLayout s = StateLayout::for_model(kind, {false, true}, true);
    StateVector x = state(s, 0.4, 1.2, 0.3);
    x(s.scale) = 1.07;
    const double u = 0.15;
    const auto model_f = [&](const StateVector& xm) {
      if (kind == MotionModelKind::circular) return CircularMotionModel(s, {}).f(xm, 1.0);
      return CausalMotionModel(s, {}).f(xm, 1.0, u);
    };
    const auto composed = [&](const StateVector& xx) {
      StateVector xp = model_f(to_walked_speed(s, xx));
      StateMatrix F = StateMatrix::Identity(s.size, s.size), Q = StateMatrix::Zero(s.size, s.size);
      from_walked_speed(s, xx, xp, F, Q);
      return xp;
    };
    const StateVector xm = to_walked_speed(s, x);
    EXPECT_DOUBLE_EQ(xm(s.v), 1.07 * 1.2);
    StateVector xp = model_f(xm);
    StateMatrix F, Q;
    if (kind == MotionModelKind::circular) {
      const CircularMotionModel m(s, {});
      F = m.jacobian(xm, 1.0), Q = m.process_noise(xm, 1.0);
    } else {
      const CausalMotionModel m(s, {});
      F = m.jacobian(xm, 1.0, u), Q = m.process_noise(xm, 1.0, u, 0.05);
    }
    Q(s.scale, s.scale) += 1e-5;  // the scale's own random walk (augmented_transition)
    const StateMatrix Qm = Q;
    const double k1 = xp(s.scale), vm1 = xp(s.v);
    from_walked_speed(s, x, xp, F, Q);
    EXPECT_NEAR(xp(s.v), vm1 / k1, 1e-15);
    expect_matrix_near(F, numeric_jacobian(composed, x, s.alpha), 1e-6);
    StateMatrix Jinv = StateMatrix::Identity(s.size, s.size);
    Jinv(s.v, s.v) = 1.0 / k1;
    Jinv(s.v, s.scale) = -vm1 / (k1 * k1);
    expect_matrix_near(Q, Jinv * Qm * Jinv.transpose(), 1e-15);
  }
}

TEST(WalkedSpeed, WithoutAStepCountTheScaleIsHeld) {
  // No step count in the epoch: the mapping holds the scale, so nothing couples it to the
  // position, and the step speed is the walked speed over the (constant) scale.
  const StateLayout s = StateLayout::for_model(MotionModelKind::causal);
  StateVector x = state(s, 0.4, 1.2, 0.0);
  x(s.scale) = 1.07;
  const CausalMotionModel m(s, {});
  const StateVector xm = to_walked_speed(s, x);
  StateVector xp = m.f(xm, 1.0, 0.1);
  StateMatrix F = m.jacobian(xm, 1.0, 0.1), Q = m.process_noise(xm, 1.0, 0.1, 0.05);
  Q(s.scale, s.scale) += 1e-5;
  from_walked_speed(s, x, xp, F, Q, false);
  EXPECT_EQ(F(s.y, s.scale), 0.0);
  EXPECT_EQ(F(s.x, s.scale), 0.0);
  EXPECT_EQ(F(s.v, s.scale), 0.0);
  EXPECT_EQ(Q(s.v, s.scale), 0.0);
  EXPECT_NEAR(xp(s.v), 1.2, 1e-12);
  EXPECT_NEAR(F(s.y, s.v), 1.07 * m.jacobian(xm, 1.0, 0.1)(s.y, s.v), 1e-12);
}

TEST(WalkedSpeed, TheSpeedBoundHoldsForTheWalkedSpeed) {
  const StateLayout s = StateLayout::for_model(MotionModelKind::causal);
  StateVector x = state(s, 0.0, 20.0, 0.0);
  x(s.scale) = 0.5;
  const StateBound bound{s.v, -0.5, 8.0, s.scale};
  EXPECT_TRUE(bound.apply(x));
  EXPECT_DOUBLE_EQ(walked_speed_mps(x, s), 8.0);
  x(s.v) = 15.0;  // walked 7.5 m/s: inside
  EXPECT_FALSE(bound.apply(x));
  EXPECT_DOUBLE_EQ(x(s.v), 15.0);
}

TEST(WalkedSpeed, SpeedAndItsSigmaIncludeTheScale) {
  const StateLayout s = StateLayout::for_model(MotionModelKind::causal);
  StateVector x = state(s, 0.0, 1.25, 0.0);
  x(s.scale) = 1.04;
  StateMatrix P = StateMatrix::Identity(s.size, s.size) * 0.01;
  P(s.v, s.scale) = P(s.scale, s.v) = -0.002;
  EXPECT_DOUBLE_EQ(walked_speed_mps(x, s), 1.04 * 1.25);
  StateVector j = StateVector::Zero(s.size);
  j(s.v) = 1.04, j(s.scale) = 1.25;
  EXPECT_NEAR(walked_speed_sigma_mps(x, P, s), std::sqrt(j.dot(P * j)), 1e-15);
}

TEST(CausalMotionModel, SincFormEqualsThePapersFormula) {
  const StateLayout s = StateLayout::for_model(MotionModelKind::causal);
  const CausalMotionModel m(s, {});
  const double a = 0.7, v = 1.4, dt = 1.0, u = 0.35;
  const StateVector n = m.f(state(s, a, v, 0.0), dt, u);
  // Paper: Y+ = Y + v dt / u [cos(a)(1 - cos u) + sin(a) sin u], X+ = X + v dt / u [-sin(a)(1 - cos u) + cos(a) sin u]
  EXPECT_NEAR(n(s.y), 3.0 + v * dt / u * (std::cos(a) * (1 - std::cos(u)) + std::sin(a) * std::sin(u)), 1e-12);
  EXPECT_NEAR(n(s.x), -2.0 + v * dt / u * (-std::sin(a) * (1 - std::cos(u)) + std::cos(a) * std::sin(u)), 1e-12);
  // Equal compass readings (u = 0) are no special case: a straight step.
  const StateVector z = m.f(state(s, a, v, 0.0), dt, 0.0);
  EXPECT_NEAR(z(s.y), 3.0 + v * std::sin(a), 1e-12);
  EXPECT_NEAR(z(s.x), -2.0 + v * std::cos(a), 1e-12);
}

TEST(MotionModels, ProcessNoiseIsSymmetricPositiveSemidefinite) {
  for (MotionModelKind k : {MotionModelKind::circular, MotionModelKind::causal}) {
    const StateLayout s = StateLayout::for_model(k);
    const StateVector x = state(s, 0.4, 1.1, 0.3);
    const StateMatrix Q = k == MotionModelKind::circular ? CircularMotionModel(s, {}).process_noise(x, 1.0)
                                                         : CausalMotionModel(s, {}).process_noise(x, 1.0, 0.1, 0.05);
    EXPECT_LT((Q - Q.transpose()).norm(), 1e-15);
    const Eigen::MatrixXd Qd = Q;
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(Qd);
    EXPECT_GE(es.eigenvalues().minCoeff(), -1e-15);
  }
}

TEST(AugmentedStates, GaussMarkovDecayAndStationaryRaise) {
  const StateLayout s = StateLayout::for_model(MotionModelKind::causal);
  StateVector x = StateVector::Zero(s.size);
  x(s.bias_e[0]) = 2.0;
  StateMatrix F = StateMatrix::Identity(s.size, s.size), Q = StateMatrix::Zero(s.size, s.size);
  AugmentedNoise n;
  n.gnss_bias_sigma_m = {3.0, 5.0};
  n.gnss_bias_tau_s = {40.0, 20.0};
  n.previous_gnss_bias_sigma_m = {0.1, 5.0};
  augmented_transition(s, n, 1.0, x, F, Q);
  EXPECT_NEAR(x(s.bias_e[0]), 2.0 * std::exp(-1.0 / 40.0), 1e-12);
  EXPECT_NEAR(F(s.bias_e[0], s.bias_e[0]), std::exp(-1.0 / 40.0), 1e-12);
  // Receiver 0's class got worse (stationary sigma 0.1 m -> 3 m): Gauss-Markov noise plus the
  // difference of the stationary variances.
  const double phi2 = std::exp(-2.0 / 40.0);
  EXPECT_NEAR(Q(s.bias_e[0], s.bias_e[0]), (1 - phi2) * 9.0 + (9.0 - 0.01), 1e-12);
  // Receiver 1 unchanged: only the Gauss-Markov noise (no reset to stationary after updates).
  EXPECT_NEAR(Q(s.bias_n[1], s.bias_n[1]), (1 - std::exp(-2.0 / 20.0)) * 25.0, 1e-12);
}

TEST(LowpassTransition, SluggishCompassStateFollowsHeadingAndItsJacobianMatches) {
  const StateLayout s = StateLayout::for_model(MotionModelKind::causal, {false, true});
  ASSERT_GE(s.lowpass[1], 0);
  EXPECT_EQ(s.lowpass[0], -1);
  const CausalMotionModel m(s, {});
  const std::array<double, 2> lag{0.0, 2.0};
  StateVector x = state(s, 3.0, 1.3, 0.0);
  x(s.lowpass[1]) = -3.0;  // across the wrap from alpha
  const double u = 0.4;
  const auto f = [&](const StateVector& xx) {
    StateVector out = m.f(xx, 1.0, u);
    StateMatrix F = StateMatrix::Identity(s.size, s.size), Q = StateMatrix::Zero(s.size, s.size);
    lowpass_transition(s, lag, 1.0, out, F, Q);
    return out;
  };
  StateVector out = m.f(x, 1.0, u);
  StateMatrix F = m.jacobian(x, 1.0, u), Q = m.process_noise(x, 1.0, u, 0.1);
  const double q_aa = Q(s.alpha, s.alpha);
  lowpass_transition(s, lag, 1.0, out, F, Q);
  const double g = 1.0 - std::exp(-0.5);
  EXPECT_NEAR(out(s.lowpass[1]), wrap_angle_rad(-3.0 + g * wrap_angle_rad(wrap_angle_rad(3.4) + 3.0)), 1e-12);
  // Jacobian row of the low-pass state, numerically (wrap-aware).
  const StateMatrix J = numeric_jacobian(f, x, s.alpha);
  for (int j = 0; j < s.size; ++j) EXPECT_NEAR(F(s.lowpass[1], j), J(s.lowpass[1], j), 1e-6) << j;
  // The heading's process noise reaches the low-pass state with the factor g.
  EXPECT_NEAR(Q(s.lowpass[1], s.alpha), g * q_aa, 1e-12);
  EXPECT_NEAR(Q(s.lowpass[1], s.lowpass[1]), g * g * q_aa + 2.5e-5, 1e-12);
}

TEST(MagneticDisturbance, GaussMarkovEquivalentOfHalfSineEvents) {
  // Fixed amplitude A and duration D: variance r A^2 D / 2, correlation time 4 D / pi^2.
  const MagneticDisturbanceProfile fixed = half_sine_disturbances(0.01, 1.0, 0.5, 0.5, 4.0, 4.0);
  EXPECT_NEAR(fixed.sigma_rad, std::sqrt(0.01 * 0.25 * 4.0 / 2.0), 1e-9);
  EXPECT_NEAR(fixed.tau_s, 16.0 / (kPi * kPi), 1e-9);
  // Vienna's streets: 1 per 100 m at 1.3 m/s, 15-60 gon, 2-8 s: E[A^2] = 1575 gon^2, E[D] = 5 s,
  // E[D^2] = 28 s^2.
  const MagneticDisturbanceProfile v = paper_table1_model().magnetic;
  EXPECT_NEAR(v.sigma_rad / kRadPerGon, std::sqrt(0.013 * 1575.0 * 5.0 / 2.0), 1e-6);
  EXPECT_NEAR(v.tau_s, 4.0 * 28.0 / (kPi * kPi * 5.0), 1e-9);
}

TEST(MagneticDisturbance, AFieldOfThePlaceDecorrelatesWithTheDistanceWalkedNotWithTime) {
  const MagneticDisturbanceProfile street = paper_table1_model().magnetic;
  ASSERT_GT(street.tau_s, 0.0);
  ASSERT_EQ(street.correlation_length_m, 0.0);
  EXPECT_NEAR(disturbance_persistence(street, street.tau_s, 0.0), std::exp(-1.0), 1e-15);
  EXPECT_NEAR(disturbance_persistence(street, street.tau_s, 100.0), std::exp(-1.0), 1e-15);
  MagneticDisturbanceProfile building{.sigma_rad = 0.2, .tau_s = 0.0, .correlation_length_m = 4.0};
  EXPECT_EQ(disturbance_persistence(building, 600.0, 0.0), 1.0);  // standing: the field stays
  EXPECT_NEAR(disturbance_persistence(building, 0.5, 4.0), std::exp(-1.0), 1e-15);
  EXPECT_NEAR(disturbance_persistence(building, 0.5, -2.0), std::exp(-0.5), 1e-15);  // walking backwards
  // The phone profile's: 13 degrees over 4 m.
  const MagneticDisturbanceProfile phone =
      session_options_for(DeviceProfile::phone, MotionModelKind::causal).stochastic.magnetic;
  EXPECT_NEAR(phone.sigma_rad, deg_to_rad(13.0), 1e-15);
  EXPECT_EQ(phone.correlation_length_m, 4.0);
}

TEST(MagneticDisturbance, BothCompassesSeeItTheSluggishOneThroughItsLowpass) {
  const StateLayout s = StateLayout::for_model(MotionModelKind::causal, {false, true}, true);
  ASSERT_GE(s.disturbance, 0);
  ASSERT_GE(s.lowpass[1], 0);
  StateVector x = state(s, 0.5, 1.3, 0.0);
  x(s.disturbance) = 0.2;
  x(s.lowpass[1]) = 0.6;
  x(s.offset[0]) = 0.05;
  // The fast compass shows heading + disturbance + offset; the sluggish one its low-pass + offset.
  const CompassMeasurement fast(s, 0), slow(s, 1);
  EXPECT_NEAR(fast.h(x)(0), 0.75, 1e-12);
  EXPECT_EQ(fast.jacobian(x)(0, s.disturbance), 1.0);
  EXPECT_NEAR(slow.h(x)(0), 0.6, 1e-12);
  EXPECT_EQ(slow.jacobian(x)(0, s.disturbance), 0.0);
  // The low-pass follows heading + disturbance, and its Jacobian row matches.
  const std::array<double, 2> lag{0.0, 2.0};
  const auto f = [&](const StateVector& xx) {
    StateVector out = xx;
    StateMatrix F = StateMatrix::Identity(s.size, s.size), Q = StateMatrix::Zero(s.size, s.size);
    lowpass_transition(s, lag, 1.0, out, F, Q);
    return out;
  };
  StateVector out = x;
  StateMatrix F = StateMatrix::Identity(s.size, s.size), Q = StateMatrix::Zero(s.size, s.size);
  Q(s.alpha, s.alpha) = 0.01, Q(s.disturbance, s.disturbance) = 0.004,
             Q(s.alpha, s.disturbance) = Q(s.disturbance, s.alpha) = -0.001;
  lowpass_transition(s, lag, 1.0, out, F, Q);
  const double g = 1.0 - std::exp(-0.5);
  EXPECT_NEAR(out(s.lowpass[1]), 0.6 + g * (0.7 - 0.6), 1e-12);
  const StateMatrix J = numeric_jacobian(f, x, s.alpha);
  for (int j = 0; j < s.size; ++j) EXPECT_NEAR(F(s.lowpass[1], j), J(s.lowpass[1], j), 1e-6) << j;
  EXPECT_NEAR(Q(s.lowpass[1], s.lowpass[1]), g * g * (0.01 + 0.004 - 0.002) + 2.5e-5, 1e-12);
  // Q stays positive semi-definite.
  const Eigen::MatrixXd Qd = Q;
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(Qd);
  EXPECT_GT(es.eigenvalues()(0), -1e-12);
}
