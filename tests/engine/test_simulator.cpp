#include <gtest/gtest.h>

#include <cmath>

#include "sim/evaluation.hpp"
#include "sim/simulator.hpp"
#include "test_support.hpp"

using namespace wikaf::engine;
using wikaf::engine::testing::l_walk;

TEST(Simulator, DeterministicPerSeedAndDifferentAcrossSeeds) {
  const Scenario sc = l_walk();
  SimulationOptions a, b;
  a.seed = b.seed = 3;
  const auto w1 = simulate(sc, a), w2 = simulate(sc, b);
  ASSERT_EQ(w1.size(), w2.size());
  for (size_t i = 0; i < w1.size(); ++i) {
    ASSERT_EQ(w1[i].epoch.gnss.size(), w2[i].epoch.gnss.size());
    for (size_t j = 0; j < w1[i].epoch.gnss.size(); ++j)
      EXPECT_EQ(w1[i].epoch.gnss[j].lat_deg, w2[i].epoch.gnss[j].lat_deg);
  }
  b.seed = 4;
  EXPECT_NE(simulate(sc, b)[10].epoch.compass[0].azimuth_rad, w1[10].epoch.compass[0].azimuth_rad);
}

TEST(Simulator, WalkGeometryAndSensorStatistics) {
  Scenario sc = l_walk();
  EXPECT_DOUBLE_EQ(route_length_m(sc), 260.0);
  ASSERT_EQ(corner_distances_m(sc).size(), 2u);
  EXPECT_DOUBLE_EQ(corner_distances_m(sc)[0], 120.0);
  SimulationOptions so;
  so.seed = 11;
  const auto walk = simulate(sc, so);
  EXPECT_EQ(walk.size(), static_cast<size_t>(std::floor(260.0 / 1.3)) + 1);
  const LocalFrame frame(sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.height_m);
  int delivered = 0, possible = 0;
  double err2 = 0, heading_err2 = 0;
  for (const SimEpoch& se : walk) {
    if (se.truth.gnss_class == GnssClass::none)
      EXPECT_TRUE(se.epoch.gnss.empty());
    else
      ++possible;
    for (const GnssFix& f : se.epoch.gnss) {
      if (f.receiver != 0) continue;
      ++delivered;
      // The fix lies on the local plane: its height is the origin's (the plane rises above the
      // ellipsoid by only d^2 / 2R, 3 mm at 200 m from the origin).
      ASSERT_TRUE(f.height_m.has_value());
      EXPECT_NEAR(*f.height_m, sc.origin.height_m, 0.05);
      const LocalPoint p = frame.to_local(f.lat_deg, f.lon_deg);
      err2 += std::pow(p.y_east_m - se.truth.y_east_m, 2) + std::pow(p.x_north_m - se.truth.x_north_m, 2);
    }
    // Compass A: no lag, offset 1.5 gon, noise 4 gon.
    heading_err2 +=
        std::pow(wrap_angle_rad(se.epoch.compass[0].azimuth_rad - se.truth.heading_rad - gon_to_rad(1.5)), 2);
  }
  EXPECT_NEAR(static_cast<double>(delivered) / possible, 0.95, 0.05);
  EXPECT_NEAR(std::sqrt(err2 / delivered), 2.0, 1.0);  // DRMS 2 m (time-correlated: loose)
  EXPECT_NEAR(rad_to_gon(std::sqrt(heading_err2 / walk.size())), 4.0, 1.0);
  // Steps: 2 % missed, 1 % extra, 0.72 m steps.
  const double steps = static_cast<double>(walk.back().epoch.steps->count);
  EXPECT_NEAR(steps * 0.72 / 260.0, 0.99, 0.04);
  // Barometers drift with the weather: 0.5 hPa/h over 200 s is ~0.03 hPa, noise 0.2 m ~ 0.024 hPa.
  EXPECT_NEAR(walk.back().epoch.pressure[0].pressure_hpa - walk.front().epoch.pressure[0].pressure_hpa, 0.028, 0.1);
}

TEST(Simulator, InjectsMarkedOutliersAndDisturbances) {
  Scenario sc = l_walk();
  for (auto& cls : sc.gnss) cls[0].outlier_rate = 0.1, cls[0].outlier_m = 30;
  sc.disturbance_rate_per_100m = 3.0;
  sc.disturbance_bias_min_rad = gon_to_rad(20), sc.disturbance_bias_max_rad = gon_to_rad(40);
  SimulationOptions so;
  so.seed = 5;
  const auto walk = simulate(sc, so);
  int jumps = 0, disturbed = 0;
  for (const SimEpoch& se : walk) {
    jumps += se.truth.gnss_outlier_m[0] > 0;
    disturbed += std::abs(se.truth.compass_disturbance_rad[0]) > gon_to_rad(5);
    // The slow compass sees less of a short disturbance than the fast one.
    EXPECT_LE(std::abs(se.truth.compass_disturbance_rad[1]),
              std::abs(se.truth.compass_disturbance_rad[0]) + gon_to_rad(40));
  }
  EXPECT_GT(jumps, 5);
  EXPECT_GT(disturbed, 5);
  so.gnss_outliers = so.magnetic_disturbances = false;
  for (const SimEpoch& se : simulate(sc, so)) {
    EXPECT_EQ(se.truth.gnss_outlier_m[0], 0.0);
    EXPECT_EQ(se.truth.compass_disturbance_rad[0], 0.0);
  }
}

// Without jumps or disturbances the walk is the same walk: the same GNSS noise, steps and
// compass noise, only the injected errors are gone (the draws are made either way).
TEST(Simulator, WithoutInjectedErrorsTheWalkIsTheSame) {
  Scenario sc = l_walk();
  for (int c = 0; c < 3; ++c) sc.gnss[c][0].outlier_rate = 0.05, sc.gnss[c][0].outlier_m = 30.0;
  sc.disturbance_rate_per_100m = 2.0;
  sc.disturbance_bias_min_rad = gon_to_rad(15), sc.disturbance_bias_max_rad = gon_to_rad(60);
  SimulationOptions with, without;
  with.seed = without.seed = 9;
  without.gnss_outliers = without.magnetic_disturbances = false;
  const auto a = simulate(sc, with), b = simulate(sc, without);
  ASSERT_EQ(a.size(), b.size());
  int jumped = 0, disturbed = 0, same_fixes = 0, same_compass = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].epoch.gnss.size(), b[i].epoch.gnss.size()) << i;
    ASSERT_EQ(a[i].epoch.steps->count, b[i].epoch.steps->count) << i;
    for (size_t j = 0; j < a[i].epoch.gnss.size(); ++j) {
      const int r = a[i].epoch.gnss[j].receiver;
      EXPECT_EQ(b[i].truth.gnss_outlier_m[r], 0.0);
      if (a[i].truth.gnss_outlier_m[r] != 0.0)
        ++jumped;
      else
        same_fixes += a[i].epoch.gnss[j].lat_deg == b[i].epoch.gnss[j].lat_deg;
    }
    EXPECT_EQ(b[i].truth.compass_disturbance_rad[0], 0.0);
    if (a[i].truth.compass_disturbance_rad[0] != 0.0 || a[i].truth.compass_disturbance_rad[1] != 0.0)
      ++disturbed;
    else
      same_compass += a[i].epoch.compass[0].azimuth_rad == b[i].epoch.compass[0].azimuth_rad;
  }
  EXPECT_GT(jumped, 5);
  EXPECT_GT(disturbed, 5);
  int clean_fixes = 0, clean_compass = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    for (size_t j = 0; j < a[i].epoch.gnss.size(); ++j)
      clean_fixes += a[i].truth.gnss_outlier_m[a[i].epoch.gnss[j].receiver] == 0.0;
    clean_compass += a[i].truth.compass_disturbance_rad[0] == 0.0 && a[i].truth.compass_disturbance_rad[1] == 0.0;
  }
  EXPECT_EQ(same_fixes, clean_fixes);
  EXPECT_EQ(same_compass, clean_compass);
}
