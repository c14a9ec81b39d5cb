#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "clients/import/getsensordata.hpp"
#include "clients/import/phone_adapter.hpp"
#include "engine/units.hpp"
#include "synthetic_log.hpp"

namespace wi = wikaf::import;
namespace we = wikaf::engine;
using wikaf::test::SyntheticWalk;

namespace {

double angle_diff_deg(double a_rad, double b_deg) {
  return we::rad_to_deg(we::wrap_angle_rad(a_rad - we::deg_to_rad(b_deg)));
}

}  // namespace

TEST(StepDetection, CountsTheStepsOfASinusoidalWalk) {
  SyntheticWalk w;
  wi::SensorLog log = wi::parse_getsensordata(wikaf::test::make_log(w));
  ASSERT_EQ(log.malformed_lines, 0u);
  std::vector<wi::StepEvent> steps = wi::detect_steps(log.accel);
  const int expected = wikaf::test::expected_steps(w);  // 36
  EXPECT_EQ(expected, 36);
  EXPECT_NEAR(static_cast<double>(steps.size()), expected, 1.0);
  for (const wi::StepEvent& s : steps) {
    EXPECT_GE(s.t_s, w.walk_start_s);
    EXPECT_LE(s.t_s, w.walk_end_s + 0.5);
  }
  // Intervals close to the step period.
  for (std::size_t i = 2; i < steps.size(); ++i) {
    EXPECT_NEAR(steps[i].t_s - steps[i - 1].t_s, 1.0 / w.step_hz, 0.09) << i;
  }
  // Weinberg: L = K swing^(1/4); the low-pass attenuates the 2 x 2 m/s^2 swing a little.
  const wi::StepEvent& mid = steps[steps.size() / 2];
  EXPECT_GT(mid.swing_mps2, 2.5);
  EXPECT_LT(mid.swing_mps2, 4.01);
  EXPECT_NEAR(mid.length_m, 0.5 * std::pow(mid.swing_mps2, 0.25), 1e-9);
  EXPECT_GT(mid.length_m, 0.6);
  EXPECT_LT(mid.length_m, 0.75);
}

TEST(StepDetection, UsesSensorTimestampsAndFindsFasterAndSlowerCadence) {
  for (double hz : {1.2, 2.2}) {
    SyntheticWalk w;
    w.step_hz = hz;
    w.app_time_jitter = true;
    wi::SensorLog log = wi::parse_getsensordata(wikaf::test::make_log(w));
    auto steps = wi::detect_steps(log.accel);
    EXPECT_NEAR(static_cast<double>(steps.size()), wikaf::test::expected_steps(w), 1.0) << hz;
  }
}

TEST(StepDetection, StandingStillHasNoSteps) {
  SyntheticWalk w;
  w.bounce_mps2 = 0.0;
  wi::SensorLog log = wi::parse_getsensordata(wikaf::test::make_log(w));
  EXPECT_TRUE(wi::detect_steps(log.accel).empty());
  // Small vibration below the threshold is no step either.
  w.bounce_mps2 = 0.3;
  log = wi::parse_getsensordata(wikaf::test::make_log(w));
  EXPECT_TRUE(wi::detect_steps(log.accel).empty());
}

TEST(StepDetection, MinimumIntervalSuppressesDoublePeaks) {
  SyntheticWalk w;
  w.step_hz = 4.0;  // peaks every 0.25 s: faster than min_interval_s = 0.3
  wi::SensorLog log = wi::parse_getsensordata(wikaf::test::make_log(w));
  wi::StepOptions o;
  o.lowpass_hz = 8.0;
  auto steps = wi::detect_steps(log.accel, o);
  for (std::size_t i = 1; i < steps.size(); ++i) EXPECT_GE(steps[i].t_s - steps[i - 1].t_s, 0.3 - 1e-9);
  EXPECT_LT(static_cast<double>(steps.size()), 0.9 * wikaf::test::expected_steps(w));
}

TEST(Headings, TiltCompensatedMagnetometerAndAhrsGiveTheAzimuth) {
  for (double az : {30.0, 120.0, -100.0, 179.0}) {
    for (double pitch : {0.0, 45.0, 85.0}) {
      SyntheticWalk w;
      w.azimuth_deg = az;
      w.pitch_deg = pitch;
      w.duration_s = 8.0;
      wi::SensorLog log = wi::parse_getsensordata(wikaf::test::make_log(w));
      auto mag = wi::magnetometer_headings(log.accel, log.mag);
      ASSERT_FALSE(mag.empty());
      // During the walk the vertical bounce does not tilt the gravity estimate.
      for (std::size_t i = 10; i < mag.size(); i += 37) {
        EXPECT_NEAR(angle_diff_deg(mag[i].azimuth_rad, az), 0.0, 0.5) << az << " " << pitch;
        EXPECT_NEAR(mag[i].field_ut, std::hypot(20.0, 44.0), 1e-3);
      }
      for (auto source : {wi::AhrsHeadingSource::quaternion, wi::AhrsHeadingSource::yaw_negated}) {
        auto ahrs = wi::ahrs_headings(log.ahrs, source);
        ASSERT_EQ(ahrs.size(), log.ahrs.size());
        EXPECT_NEAR(angle_diff_deg(ahrs[ahrs.size() / 2].azimuth_rad, az), 0.0, 0.01) << az << " " << pitch;
      }
      auto plus = wi::ahrs_headings(log.ahrs, wi::AhrsHeadingSource::yaw);
      EXPECT_NEAR(angle_diff_deg(plus[0].azimuth_rad, -az), 0.0, 0.01);
    }
  }
}

TEST(Headings, DeclinationIsAdded) {
  SyntheticWalk w;
  w.azimuth_deg = 10.0;
  w.duration_s = 4.0;
  wi::SensorLog log = wi::parse_getsensordata(wikaf::test::make_log(w));
  wi::HeadingOptions o;
  o.declination_rad = we::deg_to_rad(4.0);
  auto mag = wi::magnetometer_headings(log.accel, log.mag, o);
  ASSERT_FALSE(mag.empty());
  EXPECT_NEAR(angle_diff_deg(mag.back().azimuth_rad, 14.0), 0.0, 0.1);
}

TEST(Headings, CircularMeanAcrossTheDateLine) {
  std::vector<wi::HeadingSample> h;
  for (int i = 0; i < 10; ++i) {
    wi::HeadingSample s;
    s.t_s = i * 0.1;
    s.azimuth_rad = we::deg_to_rad(i % 2 ? 179.0 : -179.0);
    h.push_back(s);
  }
  auto m = wi::circular_mean_rad(h, -1.0, 1.0);
  ASSERT_TRUE(m);
  EXPECT_NEAR(std::abs(we::rad_to_deg(*m)), 180.0, 1e-6);
  EXPECT_FALSE(wi::circular_mean_rad(h, 5.0, 6.0));
  // The window is (t0, t1]: only the samples at 0.1 and 0.2.
  h[1].azimuth_rad = 0.1;
  h[2].azimuth_rad = 0.3;
  EXPECT_NEAR(*wi::circular_mean_rad(h, 0.05, 0.2), 0.2, 1e-9);
}

TEST(PhoneAdapter, BuildsEpochsWithAnchorStepsHeadingsPressureAndGnss) {
  SyntheticWalk w;
  w.azimuth_deg = 60.0;
  const wi::SensorLog log = wi::parse_getsensordata(wikaf::test::make_log(w));
  ASSERT_EQ(log.landmarks.size(), 3u);
  const wi::AdaptedLog a = wi::adapt_phone_log(log);
  ASSERT_TRUE(a.start_anchor);
  EXPECT_DOUBLE_EQ(a.start_t_s, 2.0);
  ASSERT_FALSE(a.epochs.empty());

  // Epochs: the first at the anchor, then every 0.5 s; only the first carries an anchor.
  EXPECT_DOUBLE_EQ(a.epochs.front().t_s, 2.0);
  ASSERT_TRUE(a.epochs.front().anchor);
  EXPECT_DOUBLE_EQ(a.epochs.front().anchor->lat_deg, log.landmarks[0].lat_deg);
  EXPECT_EQ(a.epochs.front().anchor->floor, 0);
  for (std::size_t k = 1; k < a.epochs.size(); ++k) {
    EXPECT_FALSE(a.epochs[k].anchor) << k;
    EXPECT_NEAR(a.epochs[k].t_s, 2.0 + 0.5 * static_cast<double>(k), 1e-9);
    EXPECT_EQ(a.epochs[k].seq, static_cast<std::int64_t>(k));
  }
  EXPECT_LE(a.epochs.back().t_s, log.last_t_s + 1e-9);

  // Steps: cumulative, non-decreasing, ending at the detected number; lengths where steps happened.
  std::int64_t last = 0;
  int with_length = 0;
  for (const auto& e : a.epochs) {
    ASSERT_TRUE(e.steps);
    EXPECT_GE(e.steps->count, last);
    if (e.steps->count > last) {
      ASSERT_TRUE(e.steps->step_length_m);
      EXPECT_GT(*e.steps->step_length_m, 0.3);
      ++with_length;
    } else {
      EXPECT_FALSE(e.steps->step_length_m);
    }
    last = e.steps->count;
  }
  EXPECT_EQ(last, static_cast<std::int64_t>(a.steps.size()));
  EXPECT_GT(with_length, 30);

  // Headings: two compasses, slot 0 (gyroscope, aligned with slot 1 at the start) and slot 1
  // (AHRS), both ~60 deg.
  int gnss_epochs = 0, sat0 = 0;
  for (const auto& e : a.epochs) {
    ASSERT_EQ(e.compass.size(), 2u);
    EXPECT_EQ(e.compass[0].sensor, 0);
    EXPECT_EQ(e.compass[1].sensor, 1);
    EXPECT_NEAR(angle_diff_deg(e.compass[0].azimuth_rad, 60.0), 0.0, 0.5);
    EXPECT_NEAR(angle_diff_deg(e.compass[1].azimuth_rad, 60.0), 0.0, 0.05);
    EXPECT_FALSE(e.compass[0].field_ut);
    ASSERT_EQ(e.pressure.size(), 1u);
    EXPECT_NEAR(e.pressure[0].pressure_hpa, 980.0, 1e-9);
    EXPECT_LE(e.gnss.size(), 1u);
    for (const auto& g : e.gnss) {
      ++gnss_epochs;
      EXPECT_EQ(g.receiver, 0);
      ASSERT_TRUE(g.satellites);
      if (*g.satellites == 0) ++sat0;
      ASSERT_TRUE(g.accuracy_m);
      EXPECT_DOUBLE_EQ(*g.accuracy_m, 5.0);
      // The stale fix (altitude 366 m, the others 346 m) is never in an epoch.
      ASSERT_TRUE(g.height_m);
      EXPECT_DOUBLE_EQ(*g.height_m, 346.0);
      if (g.speed_mps && *g.speed_mps > 0.0) {
        ASSERT_TRUE(g.course_rad);
        EXPECT_NEAR(angle_diff_deg(*g.course_rad, 60.0), 0.0, 1e-6);
      }
    }
  }
  // Fixes at t = 1..29 s (one per second), the first before the anchor epoch's window.
  EXPECT_EQ(log.gnss.size(), 30u);  // 29 fixes + the stale one, duplicates removed
  EXPECT_EQ(a.gnss_stale_dropped, 1u);
  EXPECT_EQ(a.gnss_no_satellite_fixes, 1u);
  EXPECT_EQ(sat0, 1);  // kept, marked with satellites = 0
  EXPECT_EQ(gnss_epochs, 28);

  wi::AdapterOptions drop;
  drop.drop_no_satellite_fixes = true;
  const wi::AdaptedLog b = wi::adapt_phone_log(log, drop);
  int b_fixes = 0;
  for (const auto& e : b.epochs) {
    for (const auto& g : e.gnss) {
      EXPECT_NE(*g.satellites, 0);
      ++b_fixes;
    }
  }
  EXPECT_EQ(b_fixes, 27);
}

TEST(PhoneAdapter, SlotZeroCarriesTheGyroscopeTurnsOrTheMagnetometer) {
  SyntheticWalk w;
  w.azimuth_deg = -100.0;
  w.gyro_bias_dps = 0.5;  // the phone does not turn; its gyroscope says 0.5 deg/s clockwise
  const wi::SensorLog log = wi::parse_getsensordata(wikaf::test::make_log(w));
  const wi::AdaptedLog a = wi::adapt_phone_log(log);
  ASSERT_GT(a.epochs.size(), 20u);
  // Aligned with the phone's orientation at the first epoch, then it turns with the gyroscope only.
  const auto& first = a.epochs.front();
  const auto& last = a.epochs.back();
  ASSERT_EQ(first.compass.size(), 2u);
  ASSERT_EQ(last.compass.size(), 2u);
  EXPECT_NEAR(angle_diff_deg(first.compass[0].azimuth_rad, -100.0), 0.0, 0.1);
  const double elapsed_s = last.t_s - first.t_s;
  EXPECT_NEAR(angle_diff_deg(last.compass[0].azimuth_rad, -100.0 + 0.5 * elapsed_s), 0.0, 0.3);
  EXPECT_NEAR(angle_diff_deg(last.compass[1].azimuth_rad, -100.0), 0.0, 0.05);

  // The magnetometer instead: its heading and field strength.
  wi::AdapterOptions mag;
  mag.control_source = wi::ControlHeadingSource::magnetometer;
  const wi::AdaptedLog m = wi::adapt_phone_log(log, mag);
  ASSERT_EQ(m.epochs.back().compass.size(), 2u);
  EXPECT_NEAR(angle_diff_deg(m.epochs.back().compass[0].azimuth_rad, -100.0), 0.0, 0.5);
  EXPECT_TRUE(m.epochs.back().compass[0].field_ut);

  // No gyroscope in the log: no slot 0 (never the magnetometer under the gyroscope's name).
  w.write_gyro = false;
  const wi::AdaptedLog n = wi::adapt_phone_log(wi::parse_getsensordata(wikaf::test::make_log(w)));
  for (const auto& e : n.epochs) {
    ASSERT_EQ(e.compass.size(), 1u);
    EXPECT_EQ(e.compass[0].sensor, 1);
  }
}

TEST(Headings, GyroscopeIntegratesTheTurnAboutTheVertical) {
  // 3 s of a 30 deg/s clockwise turn, the phone pitched by 0, 45 or 80 degrees.
  for (double pitch : {0.0, 45.0, 80.0}) {
    std::vector<wi::AccelSample> accel;
    std::vector<wi::GyroSample> gyro;
    for (int i = 0; i <= 300; ++i) {
      const double t = 0.01 * i;
      const double az = wikaf::engine::deg_to_rad(10.0 + 30.0 * t);
      const auto r = wikaf::test::device_to_world(az, wikaf::engine::deg_to_rad(pitch));
      wi::AccelSample a;
      a.app_t_s = t, a.sensor_t_s = 100.0 + t;
      a.accel_mps2 = wikaf::test::to_device(r, {0.0, 0.0, 9.81});
      accel.push_back(a);
      wi::GyroSample g;
      g.app_t_s = t, g.sensor_t_s = 100.0 + t;
      g.rate_radps = wikaf::test::to_device(r, {0.0, 0.0, -wikaf::engine::deg_to_rad(30.0)});
      gyro.push_back(g);
    }
    const auto h = wi::gyroscope_headings(accel, gyro);
    ASSERT_EQ(h.size(), gyro.size());
    EXPECT_DOUBLE_EQ(h.front().azimuth_rad, 0.0);
    EXPECT_NEAR(angle_diff_deg(h.back().azimuth_rad, 90.0), 0.0, 0.5) << pitch;
    EXPECT_EQ(h.back().field_ut, 0.0);
  }
}

TEST(PhoneAdapter, OptionsForRateAndLogStart) {
  SyntheticWalk w;
  w.duration_s = 10.0;
  const wi::SensorLog log = wi::parse_getsensordata(wikaf::test::make_log(w));
  wi::AdapterOptions o;
  o.epoch_rate_hz = 5.0;
  o.start_at_anchor = false;
  const wi::AdaptedLog a = wi::adapt_phone_log(log, o);
  ASSERT_GT(a.epochs.size(), 40u);
  EXPECT_NEAR(a.epochs[0].t_s, 0.2, 1e-9);  // first grid time at or after the first sample
  int anchors = 0;
  for (const auto& e : a.epochs) {
    if (e.anchor) {
      ++anchors;
      EXPECT_DOUBLE_EQ(e.t_s, 2.0);
    }
  }
  EXPECT_EQ(anchors, 1);
  for (std::size_t k = 1; k < a.epochs.size(); ++k) EXPECT_GT(a.epochs[k].t_s, a.epochs[k - 1].t_s);
}

TEST(PhoneAdapter, EmptyLogGivesNoEpochs) {
  const wi::AdaptedLog a = wi::adapt_phone_log(wi::SensorLog{});
  EXPECT_FALSE(a.start_anchor);
  EXPECT_LE(a.epochs.size(), 1u);
}

TEST(PhoneAdapter, StaleFixDetection) {
  std::vector<wi::GnssSample> g(5);
  for (int i = 0; i < 5; ++i) {
    g[i].app_t_s = i;
    g[i].utc_s = 1000.0 + i + 0.2;
  }
  g[0].utc_s = 1000.0 - 30.0;     // stale first fix
  g[3].utc_s = 1000.0 + 3 - 1.0;  // 1 s late: within the tolerance
  auto stale = wi::stale_gnss_fixes(g);
  EXPECT_TRUE(stale[0]);
  EXPECT_FALSE(stale[1]);
  EXPECT_FALSE(stale[3]);
  EXPECT_EQ(std::count(stale.begin(), stale.end(), true), 1);
}

// Found by fuzzing: one sample with an absurd AppTimestamp (1.6e10 s) made the adapter plan
// 3e10 epochs. The epochs now end at max_duration_s and the result says it was truncated.
TEST(PhoneAdapter, CorruptTimestampDoesNotExplodeTheEpochs) {
  const std::string text =
      "% LogFile created by the GetSensorData App\n"
      "ACCE;0.010;65093.540;0.12;9.71;1.02;3\n"
      "PRES;16000005093.550;1001.25;3\n"
      "PRES;0.5;65094.0;1001.25;3\n";
  const wikaf::import::SensorLog log = wikaf::import::parse_getsensordata(text);
  wikaf::import::AdapterOptions options;
  options.max_duration_s = 600.0;
  const wikaf::import::AdaptedLog a = wikaf::import::adapt_phone_log(log, options);
  EXPECT_LE(a.epochs.size(), static_cast<size_t>(600.0 * options.epoch_rate_hz) + 2);
  EXPECT_TRUE(a.truncated || log.last_t_s < 600.0);
}
