#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <vector>

#include "clients/import/getsensordata.hpp"
#include "clients/import/ipin_score.hpp"
#include "clients/import/phone_adapter.hpp"
#include "synthetic_log.hpp"

namespace wi = wikaf::import;

namespace {

// Distances are compared to 1e-4 m: the fixtures place points in a plane at (kLat0, kLon0), the
// scorer measures in a plane at each landmark (a few ppm of scale apart).
constexpr double kLat0 = 49.4612;
constexpr double kLon0 = 11.1110;

/// A point east_m / north_m from (kLat0, kLon0).
void offset(double east_m, double north_m, double& lat, double& lon) {
  wi::LocalPlane p(kLat0, kLon0);
  p.to_geodetic(east_m, north_m, lat, lon);
}

wi::Landmark landmark(double t, int counter, double east_m, double north_m, int floor) {
  wi::Landmark m;
  m.t_s = t;
  m.counter = counter;
  offset(east_m, north_m, m.lat_deg, m.lon_deg);
  m.floor = floor;
  return m;
}

wi::EstimateRow row(double t, double east_m, double north_m, int floor) {
  wi::EstimateRow r;
  r.t_s = t;
  offset(east_m, north_m, r.lat_deg, r.lon_deg);
  r.floor = floor;
  return r;
}

}  // namespace

TEST(Percentile, LinearInterpolationBetweenOrderStatistics) {
  // h = (n - 1) p
  EXPECT_DOUBLE_EQ(wi::percentile({4.0, 1.0, 3.0, 2.0}, 0.75), 3.25);  // h = 2.25
  EXPECT_DOUBLE_EQ(wi::percentile({4.0, 1.0, 3.0, 2.0}, 0.5), 2.5);
  EXPECT_DOUBLE_EQ(wi::percentile({1.0, 2.0, 3.0, 4.0, 5.0}, 0.75), 4.0);  // h = 3
  EXPECT_DOUBLE_EQ(wi::percentile({10.0, 0.0, 20.0}, 0.75), 15.0);         // h = 1.5
  EXPECT_DOUBLE_EQ(wi::percentile({7.0}, 0.75), 7.0);
  EXPECT_DOUBLE_EQ(wi::percentile({1.0, 2.0}, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(wi::percentile({1.0, 2.0}, 1.0), 2.0);
  EXPECT_DOUBLE_EQ(wi::percentile({}, 0.75), 0.0);
}

TEST(LocalPlane, MetresPerDegreeAndRoundTrip) {
  // WGS84 at 49.4612 deg (computed independently): M = a (1 - e2) / (1 - e2 sin^2)^1.5 gives
  // 111.2187 m per 0.001 deg of latitude, N cos(phi) 72.4938 m per 0.001 deg of longitude.
  EXPECT_NEAR(wi::horizontal_distance_m(kLat0, kLon0, kLat0 + 0.001, kLon0), 111.2187, 0.001);
  EXPECT_NEAR(wi::horizontal_distance_m(kLat0, kLon0, kLat0, kLon0 + 0.001), 72.4938, 0.001);
  EXPECT_NEAR(wi::horizontal_distance_m(kLat0, kLon0, kLat0 + 0.0003, kLon0 + 0.0004), 44.2054, 0.001);
  wi::LocalPlane p(kLat0, kLon0);
  double lat, lon, e, n;
  p.to_geodetic(123.4, -56.7, lat, lon);
  p.to_local(lat, lon, e, n);
  EXPECT_NEAR(e, 123.4, 1e-9);
  EXPECT_NEAR(n, -56.7, 1e-9);
}

TEST(Score, HandComputedErrorsWithInterpolationAndFloorPenalty) {
  // Landmarks: the start (not scored) and four more.
  std::vector<wi::Landmark> lm = {
      landmark(0.0, 1, 0.0, 0.0, 0),     // start
      landmark(10.0, 2, 10.0, 0.0, 0),   // estimate interpolated between rows at 5 s and 15 s
      landmark(20.0, 3, 10.0, 10.0, 0),  // estimate 3 m east, right floor
      landmark(30.0, 4, 0.0, 10.0, -1),  // estimate exact, floor 0: +15 m
      landmark(40.0, 5, 0.0, 0.0, -2),   // estimate 4 m north, floor 0: 4 + 30 m
  };
  std::vector<wi::EstimateRow> rows = {
      row(0.0, 0.0, 0.0, 0),    row(5.0, 6.0, 0.0, 0),  // at 10 s: halfway between (6, 0) and (12, 8) = (9, 4): 1 m W, 4 m N
      row(15.0, 12.0, 8.0, 0),  row(20.0, 13.0, 10.0, 0), row(29.0, 0.0, 10.0, 0),
      row(31.5, 0.0, 10.0, -1),  // nearest row to 30 s is at 29 s (floor 0), not this one
      row(45.0, 0.0, 4.0, 0),
  };
  // Rows out of order are sorted.
  std::swap(rows[1], rows[4]);
  wi::WalkScore w = wi::score_walk("hand", rows, lm);
  ASSERT_EQ(w.errors.size(), 4u);
  EXPECT_EQ(w.errors[0].counter, 2);
  EXPECT_NEAR(w.errors[0].horizontal_m, std::hypot(1.0, 4.0), 1e-4);
  EXPECT_NEAR(w.errors[0].error_m, std::hypot(1.0, 4.0), 1e-4);
  EXPECT_NEAR(w.errors[1].error_m, 3.0, 1e-4);
  EXPECT_NEAR(w.errors[2].horizontal_m, 0.0, 1e-4);
  EXPECT_EQ(w.errors[2].floor_estimated, 0);
  EXPECT_NEAR(w.errors[2].error_m, 15.0, 1e-4);
  // At 40 s: between (0, 10) at 31.5 s and (0, 4) at 45 s: north = 10 - 6 * 8.5/13.5.
  const double n40 = 10.0 - 6.0 * 8.5 / 13.5;
  EXPECT_NEAR(w.errors[3].horizontal_m, n40, 1e-4);
  EXPECT_EQ(w.errors[3].floor_estimated, 0);  // nearest row: 45 s
  EXPECT_NEAR(w.errors[3].error_m, n40 + 30.0, 1e-4);
  EXPECT_FALSE(w.errors[3].extrapolated);

  const double e0 = std::hypot(1.0, 4.0);
  std::vector<double> sorted = {3.0, e0, 15.0, n40 + 30.0};  // 3 < 4.12 < 15 < 36.1
  EXPECT_EQ(w.summary.count, 4u);
  EXPECT_EQ(w.summary.missing, 0u);
  EXPECT_NEAR(w.summary.p75_m, 15.0 + 0.25 * (n40 + 30.0 - 15.0), 1e-4);  // h = 2.25
  EXPECT_NEAR(w.summary.median_m, 0.5 * (e0 + 15.0), 1e-4);
  EXPECT_NEAR(w.summary.max_m, n40 + 30.0, 1e-4);
  double sq = 0.0;
  for (double x : sorted) sq += x * x;
  EXPECT_NEAR(w.summary.rms_m, std::sqrt(sq / 4.0), 1e-4);
  EXPECT_DOUBLE_EQ(w.summary.floor_hit_rate, 0.5);
  EXPECT_NEAR(w.summary.horizontal_p75_m, wi::percentile({e0, 3.0, 0.0, n40}, 0.75), 1e-4);
}

TEST(Score, HoldsOutsideTheRowsAndFlagsExtrapolation) {
  std::vector<wi::Landmark> lm = {landmark(0.0, 1, 0.0, 0.0, 0), landmark(5.0, 2, 0.0, 0.0, 0),
                                  landmark(50.0, 3, 0.0, 0.0, 0)};
  std::vector<wi::EstimateRow> rows = {row(10.0, 3.0, 4.0, 0), row(20.0, 6.0, 8.0, 0)};
  wi::WalkScore w = wi::score_walk("x", rows, lm);
  ASSERT_EQ(w.errors.size(), 2u);
  EXPECT_TRUE(w.errors[0].extrapolated);
  EXPECT_NEAR(w.errors[0].error_m, 5.0, 1e-4);
  EXPECT_TRUE(w.errors[1].extrapolated);
  EXPECT_NEAR(w.errors[1].error_m, 10.0, 1e-4);
  // No rows: every landmark after the first is missing.
  wi::WalkScore none = wi::score_walk("none", {}, lm);
  EXPECT_TRUE(none.errors.empty());
  EXPECT_EQ(none.summary.missing, 2u);
  EXPECT_EQ(none.summary.count, 0u);
}

TEST(Score, PoolingUsesAllLandmarksOfAllWalks) {
  std::vector<wi::Landmark> lm = {landmark(0.0, 1, 0.0, 0.0, 0), landmark(1.0, 2, 0.0, 1.0, 0),
                                  landmark(2.0, 3, 0.0, 2.0, 0)};
  std::vector<wi::EstimateRow> at_origin = {row(0.0, 0.0, 0.0, 0), row(3.0, 0.0, 0.0, 0)};
  std::vector<wi::EstimateRow> exact = {row(0.0, 0.0, 0.0, 0), row(2.0, 0.0, 2.0, 0)};
  auto a = wi::score_walk("a", at_origin, lm);  // errors 1, 2
  auto b = wi::score_walk("b", exact, lm);      // errors 0, 0
  wi::ScoreSummary p = wi::pool({a, b});
  EXPECT_EQ(p.count, 4u);
  EXPECT_NEAR(p.p75_m, 1.0 + 0.25 * 1.0, 1e-4);  // {0, 0, 1, 2}: h = 2.25
  EXPECT_NEAR(p.median_m, 0.5, 1e-4);
  EXPECT_DOUBLE_EQ(p.floor_hit_rate, 1.0);
}

TEST(Baselines, RawGnssTakesTheLatestSatelliteFixAndTheStartFloor) {
  wi::SensorLog log;
  log.landmarks = {landmark(10.0, 1, 0.0, 0.0, -2), landmark(20.0, 2, 10.0, 0.0, -2), landmark(30.0, 3, 20.0, 0.0, 0)};
  auto fix = [](double t, double east, int sats) {
    wi::GnssSample g;
    g.app_t_s = t;
    g.utc_s = 1000.0 + t;
    offset(east, 1.0, g.lat_deg, g.lon_deg);
    g.satellites_in_use = sats;
    return g;
  };
  log.gnss = {fix(15.0, 5.0, 12), fix(19.0, 9.0, 12), fix(19.5, 100.0, 0), fix(25.0, 30.0, 12)};
  auto rows = wi::raw_gnss_baseline(log);
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[1].floor, -2);
  auto w = wi::score_walk("g", rows, log.landmarks);
  ASSERT_EQ(w.errors.size(), 2u);
  EXPECT_NEAR(w.errors[0].horizontal_m, std::hypot(1.0, 1.0), 1e-4);  // fix at 19 s, not the SatInUse=0 one
  EXPECT_NEAR(w.errors[1].error_m, std::hypot(10.0, 1.0) + 30.0, 1e-4);

  wi::GnssBaselineOptions with_sat0;
  with_sat0.use_no_satellite_fixes = true;
  auto w0 = wi::score_walk("g0", wi::raw_gnss_baseline(log, with_sat0), log.landmarks);
  EXPECT_NEAR(w0.errors[0].horizontal_m, std::hypot(90.0, 1.0), 1e-4);

  // Before the first fix: the start position.
  log.gnss = {fix(25.0, 30.0, 12)};
  auto w1 = wi::score_walk("g1", wi::raw_gnss_baseline(log), log.landmarks);
  EXPECT_NEAR(w1.errors[0].horizontal_m, 10.0, 1e-4);
}

TEST(Baselines, StepsAndHeadingFromTheStartLandmark) {
  wi::SensorLog log;
  log.landmarks = {landmark(10.0, 1, 0.0, 0.0, 0), landmark(20.0, 2, 0.0, 7.0, 0), landmark(30.0, 3, 7.0, 7.0, 0)};
  log.last_t_s = 40.0;
  wi::AdaptedLog a;
  // 10 steps of 0.7 m north between 10 and 20 s, then 10 east; one step before the start.
  a.steps.push_back({5.0, 0.7, 2.0});
  for (int i = 1; i <= 10; ++i) a.steps.push_back({10.0 + i - 0.5, 0.7, 2.0});
  for (int i = 1; i <= 10; ++i) a.steps.push_back({20.0 + i - 0.5, 0.7, 2.0});
  for (double t = 0.0; t < 40.0; t += 0.02) {
    wi::HeadingSample h;
    h.t_s = t;
    h.azimuth_rad = t < 20.0 ? 0.0 : wikaf::test::kPiT / 2;
    a.ahrs_heading.push_back(h);
    h.azimuth_rad += 0.5;  // the magnetometer is off by 0.5 rad
    a.mag_heading.push_back(h);
  }
  auto rows = wi::pdr_baseline(log, a);
  EXPECT_EQ(rows.size(), 1u + 20u + 1u);
  EXPECT_DOUBLE_EQ(rows.front().t_s, 10.0);
  EXPECT_DOUBLE_EQ(rows.back().t_s, 40.0);
  auto w = wi::score_walk("pdr", rows, log.landmarks);
  ASSERT_EQ(w.errors.size(), 2u);
  // At 20 s: interpolated between the 10th step (19.5 s, 7 m north) and the 11th (20.5 s).
  EXPECT_NEAR(w.errors[0].horizontal_m, 0.35, 1e-4);
  EXPECT_NEAR(w.errors[1].horizontal_m, 0.0, 1e-4);  // 10 steps east end at (7, 7)

  wi::PdrBaselineOptions mag;
  mag.compass = 0;
  mag.heading_offset_rad = -0.5;
  auto wm = wi::score_walk("pdr-mag", wi::pdr_baseline(log, a, mag), log.landmarks);
  EXPECT_NEAR(wm.errors[0].horizontal_m, 0.35, 1e-4);
  EXPECT_NEAR(wm.errors[1].horizontal_m, 0.0, 1e-4);
  mag.step_length_scale = 2.0;
  auto w2 = wi::score_walk("pdr-mag2", wi::pdr_baseline(log, a, mag), log.landmarks);
  EXPECT_NEAR(w2.errors[1].horizontal_m, std::hypot(7.0, 7.0), 1e-4);  // ends at (14, 14)
}

TEST(Baselines, EndToEndOnASyntheticWalk) {
  wikaf::test::SyntheticWalk walk;
  walk.azimuth_deg = 45.0;
  walk.speed_mps = 1.8 * 0.66;  // the walk's length matches the Weinberg steps (~0.66 m)
  const wi::SensorLog log = wi::parse_getsensordata(wikaf::test::make_log(walk));
  const wi::AdaptedLog a = wi::adapt_phone_log(log);
  auto pdr = wi::score_walk("pdr", wi::pdr_baseline(log, a), log.landmarks);
  ASSERT_EQ(pdr.errors.size(), 2u);
  // 20 s at 1.19 m/s = 23.8 m; the estimate ends within a step or two of the end landmark.
  EXPECT_LT(pdr.errors[1].horizontal_m, 2.0);
  auto gnss = wi::score_walk("gnss", wi::raw_gnss_baseline(log), log.landmarks);
  ASSERT_EQ(gnss.errors.size(), 2u);
  // The latest fix at the end is at most 1 s of walking behind.
  EXPECT_LT(gnss.errors[1].horizontal_m, 1.3);
}

TEST(EstimatesCsv, ReadsRowsAndSkipsBadOnes) {
  auto path = std::filesystem::temp_directory_path() / "wikaf_test_estimates.csv";
  {
    std::ofstream out(path);
    out << "t,lat,lon,floor,sigma_m\n"
           "61.5,49.4612,11.1110,0,1.2\n"
           "62.0,49.4613,11.1111,-2,1.3\r\n"
           "62.5,bad,11.1111,0,1\n"
           "\n"
           "63.0,49.4614,11.1112,,1\n";
  }
  std::string error;
  std::size_t bad = 0;
  auto rows = wi::read_estimates_csv(path, &error, &bad);
  ASSERT_TRUE(rows) << error;
  ASSERT_EQ(rows->size(), 3u);
  EXPECT_EQ(bad, 1u);
  EXPECT_DOUBLE_EQ((*rows)[1].t_s, 62.0);
  EXPECT_EQ((*rows)[1].floor, -2);
  EXPECT_EQ((*rows)[2].floor, 0);
  {
    std::ofstream out(path);
    out << "time,x\n1,2\n";
  }
  EXPECT_FALSE(wi::read_estimates_csv(path, &error));
  std::filesystem::remove(path);
  EXPECT_FALSE(wi::read_estimates_csv(path, &error));
}
