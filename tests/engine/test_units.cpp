#include <gtest/gtest.h>

#include "engine/units.hpp"

using namespace wikaf::engine;

TEST(Units, WrapAngleIntoHalfOpenInterval) {
  EXPECT_DOUBLE_EQ(wrap_angle_rad(kPi), kPi);
  EXPECT_DOUBLE_EQ(wrap_angle_rad(-kPi), kPi);
  EXPECT_NEAR(wrap_angle_rad(3 * kPi + 0.1), -kPi + 0.1, 1e-12);
  EXPECT_NEAR(wrap_angle_rad(-0.25), -0.25, 1e-15);
}

TEST(Units, GonAndDegreeConversions) {
  EXPECT_DOUBLE_EQ(gon_to_rad(200.0), kPi);
  EXPECT_DOUBLE_EQ(deg_to_rad(180.0), kPi);
  EXPECT_NEAR(rad_to_gon(gon_to_rad(3.5)), 3.5, 1e-12);
}

TEST(Units, SincSeriesMatchesClosedFormAtTheSwitch) {
  for (double x : {1e-4, 2e-4, -1e-4}) {
    EXPECT_NEAR(sinc(x), std::sin(x) / x, 1e-15);
    EXPECT_NEAR(sinc(x * 0.999), std::sin(x * 0.999) / (x * 0.999), 1e-15);
  }
  EXPECT_DOUBLE_EQ(sinc(0.0), 1.0);
  const double h = 1e-6;
  for (double x : {0.0, 1e-5, 0.3, -1.2}) {
    EXPECT_NEAR(sinc_derivative(x), (sinc(x + h) - sinc(x - h)) / (2 * h), 1e-8);
  }
}
