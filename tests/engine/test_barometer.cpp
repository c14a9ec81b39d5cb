#include <gtest/gtest.h>

#include <cmath>

#include "engine/barometer.hpp"
#include "engine/characteristic.hpp"

using namespace wikaf::engine;

namespace {
// Spec section 8's worked example.
constexpr double kFromHpa = 980.00;
constexpr double kToHpa = 979.55;
AirState worked_example_air() {
  AirState air;
  air.temperature_c = 15.0;
  air.relative_humidity_pct = 50.0;
  air.latitude_deg = 48.2;
  air.mean_height_m = 0.0;
  return air;
}
}  // namespace

TEST(Barometer, WorkedExampleHypsometricWithVirtualTemperature) {
  const double h = height_difference_hypsometric_m(kFromHpa, kToHpa, worked_example_air());
  EXPECT_NEAR(h, 3.887, 0.01);
  EXPECT_NEAR(h, 3.8856, 0.0005);  // normal gravity at 48.2 deg (9.80909 m/s^2)
  // The spec's 3.887 is the same formula in geopotential metres (standard gravity).
  EXPECT_NEAR(height_difference_hypsometric_m(kFromHpa, kToHpa, worked_example_air(), true), 3.887, 0.0005);
}

TEST(Barometer, WorkedExampleJordanFull) {
  const double h = height_difference_jordan_m(kFromHpa, kToHpa, worked_example_air());
  EXPECT_NEAR(h, 3.883, 0.01);
  EXPECT_NEAR(h, 3.883, 0.0006);
  // The 2H/r term: at the standard-atmosphere height of 980 hPa (282 m) it adds 0.3 mm.
  AirState air = worked_example_air();
  air.mean_height_m = 282.0;
  EXPECT_NEAR(height_difference_jordan_m(kFromHpa, kToHpa, air) - h, h * 2.0 * 282.0 / 6370000.0, 1e-9);
}

TEST(Barometer, WorkedExampleCentralEuropean) {
  const double h = height_difference_central_european_m(kFromHpa, kToHpa, 15.0);
  EXPECT_NEAR(h, 3.885, 0.01);
  EXPECT_NEAR(h, 3.885, 0.0006);
}

TEST(Barometer, WorkedExamplePaperCharacteristic) {
  const auto h = height_change_m(paper_building_characteristic(), kFromHpa - kToHpa);
  ASSERT_TRUE(h.has_value());
  EXPECT_NEAR(*h, 3.815, 0.01);
  EXPECT_NEAR(*h, (0.45 - 0.012) / 0.1148, 1e-12);
}

TEST(Barometer, DispatcherMatchesTheFormulas) {
  const AirState air = worked_example_air();
  EXPECT_DOUBLE_EQ(height_difference_m(HeightFormula::hypsometric, kFromHpa, kToHpa, air),
                   height_difference_hypsometric_m(kFromHpa, kToHpa, air));
  EXPECT_DOUBLE_EQ(height_difference_m(HeightFormula::jordan, kFromHpa, kToHpa, air),
                   height_difference_jordan_m(kFromHpa, kToHpa, air));
  EXPECT_DOUBLE_EQ(height_difference_m(HeightFormula::central_european, kFromHpa, kToHpa, air),
                   height_difference_central_european_m(kFromHpa, kToHpa, 15.0));
  EXPECT_STREQ(to_string(HeightFormula::jordan), "jordan");
}

TEST(Barometer, SignConventionAndZero) {
  const AirState air = worked_example_air();
  for (auto f : {HeightFormula::hypsometric, HeightFormula::jordan, HeightFormula::central_european}) {
    const double up = height_difference_m(f, kFromHpa, kToHpa, air);
    const double down = height_difference_m(f, kToHpa, kFromHpa, air);
    EXPECT_GT(up, 0.0);
    EXPECT_NEAR(down, -up, 1e-12);  // the mean pressure is symmetric, so is the formula
    EXPECT_DOUBLE_EQ(height_difference_m(f, 1000.0, 1000.0, air), 0.0);
    EXPECT_TRUE(std::isnan(height_difference_m(f, 0.0, 1000.0, air)));
    EXPECT_TRUE(std::isnan(height_difference_m(f, 1000.0, -1.0, air)));
  }
}

TEST(Barometer, VapourPressureMagnus) {
  // Magnus (Sonntag 1990 coefficients) against the tabulated saturation vapour pressure over
  // water (6.112 / 17.04 / 23.39 hPa at 0 / 15 / 20 C): Magnus is within 0.2 %.
  EXPECT_NEAR(saturation_vapour_pressure_hpa(0.0), 6.112, 1e-9);
  EXPECT_NEAR(saturation_vapour_pressure_hpa(15.0), 17.04, 0.04);
  EXPECT_NEAR(saturation_vapour_pressure_hpa(20.0), 23.39, 0.07);
  EXPECT_NEAR(saturation_vapour_pressure_hpa(15.0), 6.112 * std::exp(17.62 * 15.0 / 258.12), 1e-12);
  EXPECT_NEAR(vapour_pressure_hpa(15.0, 50.0), 8.508, 0.001);
  EXPECT_DOUBLE_EQ(vapour_pressure_hpa(15.0, 0.0), 0.0);
  // Virtual temperature: dry air unchanged, moist air warmer.
  EXPECT_DOUBLE_EQ(virtual_temperature_k(15.0, 0.0, 1000.0), 288.15);
  EXPECT_NEAR(virtual_temperature_k(15.0, 8.52, 980.0), 288.15 * (1.0 + 0.378 * 8.52 / 980.0), 0.01);
}

TEST(Barometer, NormalGravity) {
  EXPECT_NEAR(normal_gravity_mps2(0.0), 9.7803253359, 1e-9);
  EXPECT_NEAR(normal_gravity_mps2(90.0), 9.8321849378, 1e-8);
  EXPECT_NEAR(normal_gravity_mps2(45.0), 9.80620, 1e-4);
  EXPECT_NEAR(normal_gravity_mps2(48.2), 9.80909, 1e-4);
  EXPECT_NEAR(normal_gravity_mps2(-48.2), normal_gravity_mps2(48.2), 1e-12);
  EXPECT_NEAR(normal_gravity_mps2(45.0, 1000.0), normal_gravity_mps2(45.0) - 3.086e-3, 1e-12);
}

TEST(Barometer, JordanAndApproximationDifferBySomeCentimetresForBuildings) {
  // Paper 2.3: for 3 m to 25 m height differences the two differ by 1-5.5 cm at most.
  const AirState air = worked_example_air();
  for (double dp_hpa : {0.35, 1.0, 2.0, 2.9}) {
    const double j = height_difference_jordan_m(980.0, 980.0 - dp_hpa, air);
    const double e = height_difference_central_european_m(980.0, 980.0 - dp_hpa, 15.0);
    EXPECT_GT(j, 2.9);
    EXPECT_LT(j, 25.5);
    EXPECT_LT(std::abs(j - e), 0.055);
    EXPECT_GT(std::abs(j - e), 0.0);
  }
  // About 8.6 m per hPa near 980 hPa and 15 C.
  EXPECT_NEAR(height_difference_central_european_m(980.0, 979.0, 15.0), 8.6, 0.3);
}
