#include <gtest/gtest.h>

#include "engine/measurement_models.hpp"
#include "test_support.hpp"

using namespace wikaf::engine;

namespace {

void check_jacobian(const MeasurementModel& m, const StateVector& x) {
  const MeasurementJacobian H = m.jacobian(x);
  const double h = 1e-6;
  for (int j = 0; j < x.size(); ++j) {
    StateVector a = x, b = x;
    a(j) += h;
    b(j) -= h;
    MeasurementVector d = m.h(a) - m.h(b);
    for (int i = 0; i < d.size(); ++i) {
      if (m.is_angle(i)) d(i) = wrap_angle_rad(d(i));
      EXPECT_NEAR(H(i, j), d(i) / (2 * h), 1e-6) << m.name() << " (" << i << "," << j << ")";
    }
  }
}

}  // namespace

TEST(MeasurementModels, JacobiansMatchNumericForBothLayouts) {
  for (MotionModelKind k : {MotionModelKind::circular, MotionModelKind::causal}) {
    const StateLayout s = StateLayout::for_model(k);
    StateVector x = StateVector::Random(s.size);
    x(s.alpha) = 3.1;  // near the wrap
    x(s.scale) = 1.07;
    x(s.v) = 1.2;
    check_jacobian(GnssPositionMeasurement(s, 0), x);
    check_jacobian(GnssPositionMeasurement(s, 1), x);
    check_jacobian(CompassMeasurement(s, 0), x);
    check_jacobian(CompassMeasurement(s, 1), x);
    check_jacobian(StepSpeedMeasurement(s), x);
    check_jacobian(StandstillMeasurement(s), x);
    check_jacobian(AnchorMeasurement(s), x);
  }
}

TEST(MeasurementModels, CompassSeesHeadingPlusOffsetWrapped) {
  const StateLayout s = StateLayout::for_model(MotionModelKind::causal);
  StateVector x = StateVector::Zero(s.size);
  x(s.alpha) = 3.1;
  x(s.offset[1]) = 0.1;
  EXPECT_NEAR(CompassMeasurement(s, 1).h(x)(0), 3.2 - 2 * kPi, 1e-12);
}
