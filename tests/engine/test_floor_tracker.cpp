#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <random>
#include <vector>

#include "engine/floor_tracker.hpp"

using namespace wikaf::engine;

namespace {

// Pressure at height h (m) over a base pressure, consistent with the tracker's default formula
// (Central-European at 15 C): h = K log10(P/p).
constexpr double kK = 18464.0 * (1.0 + 0.003665 * 15.0);
double pressure_at_hpa(double base_hpa, double height_m) { return base_hpa * std::pow(10.0, -height_m / kK); }

struct Walk {
  std::function<double(double)> height_m;  ///< true height over time
  double duration_s = 600.0;
  double rate_hz = 1.0;
  double drift_hpa_per_h = 0.0;            ///< weather drift of the base pressure
  double sigma_a_m = 0.2;                  ///< PTB-like barometer A noise (0: absent)
  double sigma_b_m = 1.0;                  ///< DRM-like barometer B noise (0: absent)
  std::function<double(double)> bias_b_m;  ///< extra error of barometer B, m
  std::function<bool(double)> standstill;  ///< walker standing still
  std::optional<int> anchor_floor = 0;     ///< known floor at the first epoch
  unsigned seed = 42;
};

struct SimRun {
  std::vector<FloorEstimate> estimates;
  std::vector<double> t_s;
  std::vector<FloorTransition> transitions;  ///< detected ones (not by anchor)
};

SimRun simulate(const Walk& w, FloorTracker& tracker) {
  std::mt19937 rng(w.seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  SimRun run;
  const int n = static_cast<int>(w.duration_s * w.rate_hz);
  for (int i = 0; i <= n; ++i) {
    const double t = i / w.rate_hz;
    const double base = 980.0 + w.drift_hpa_per_h * t / 3600.0;
    const double h = w.height_m(t);
    std::vector<PressureReading> readings;
    FloorTrackerInput in;
    in.t_s = t;
    if (w.sigma_a_m > 0.0) {
      readings.push_back({0, pressure_at_hpa(base, h + w.sigma_a_m * unit(rng)), std::nullopt});
      in.decisions[0] = {Verdict::accept, w.sigma_a_m};
    }
    if (w.sigma_b_m > 0.0) {
      const double bias = w.bias_b_m ? w.bias_b_m(t) : 0.0;
      // Barometer B reads a different absolute pressure (device offset of 1.3 hPa).
      readings.push_back({1, pressure_at_hpa(base, h + bias + w.sigma_b_m * unit(rng)) + 1.3, std::nullopt});
      in.decisions[1] = {Verdict::accept, w.sigma_b_m};
    }
    in.pressure = readings;
    in.standstill = w.standstill ? w.standstill(t) : false;
    if (i == 0) in.known_floor = w.anchor_floor;
    const FloorEstimate e = tracker.update(in);
    run.estimates.push_back(e);
    run.t_s.push_back(t);
    if (e.transition && !e.transition->by_anchor) run.transitions.push_back(*e.transition);
  }
  return run;
}

// A ramp between two heights starting at t0 with a vertical speed (stairs ~0.25 m/s).
double ramp(double t, double t0, double from_m, double to_m, double speed_mps) {
  const double duration = std::abs(to_m - from_m) / speed_mps;
  if (t <= t0) return from_m;
  if (t >= t0 + duration) return to_m;
  return from_m + (to_m - from_m) * (t - t0) / duration;
}

}  // namespace

TEST(FloorTracker, WeatherDriftOverAnHourGivesNoFalseFloorChange) {
  Walk w;
  w.duration_s = 3600.0;
  w.drift_hpa_per_h = 0.5;                  // 4.3 m/h of apparent height
  w.height_m = [](double) { return 6.0; };  // floor 2 at the default 3 m
  w.anchor_floor = 2;
  // Alternating: 2 min walking (small height wobble), 1 min standing.
  w.standstill = [](double t) { return std::fmod(t, 180.0) >= 120.0; };
  for (unsigned seed : {1u, 2u, 3u}) {
    w.seed = seed;
    FloorTracker tracker;
    const SimRun run = simulate(w, tracker);
    EXPECT_TRUE(run.transitions.empty()) << "seed " << seed << ": false change at " << run.transitions.front().t_s
                                         << " s";
    int off_floor = 0;
    for (const auto& e : run.estimates) off_floor += e.floor != std::optional<int>(2);
    EXPECT_EQ(off_floor, 0) << "seed " << seed;
    // The re-zeroing held the height on the floor's level despite the 4.3 m of drift.
    EXPECT_NEAR(run.estimates.back().height_m, 6.0, 0.5);
    EXPECT_GT(run.estimates.back().probability, 0.9);
  }
  // Control: without re-zeroing the same hour does drift off the floor (so the test can fail).
  FloorTrackerOptions no_rezero;
  no_rezero.rezero_gate_m = 0.0;
  FloorTracker drifting(no_rezero);
  w.seed = 1;
  const SimRun run = simulate(w, drifting);
  EXPECT_FALSE(run.transitions.empty());
}

TEST(FloorTracker, FloorChangesUpAndDownDetectedWithTheirTimes) {
  // Floor 0 -> 1 (t 60-72 s), -> 2 (t 200-212 s), -> 0 (t 400-424 s), -> -1 (t 500-512 s).
  Walk w;
  w.duration_s = 620.0;
  w.rate_hz = 2.0;
  w.height_m = [](double t) {
    if (t < 150.0) return ramp(t, 60.0, 0.0, 3.0, 0.25);
    if (t < 300.0) return ramp(t, 200.0, 3.0, 6.0, 0.25);
    if (t < 450.0) return ramp(t, 400.0, 6.0, 0.0, 0.25);
    return ramp(t, 500.0, 0.0, -3.0, 0.25);
  };
  FloorTracker tracker;
  const SimRun run = simulate(w, tracker);
  // Expected: the boundary crossings (midpoints between levels) of each ramp.
  struct Expected {
    int from, to;
    double t_cross_s;
  };
  const std::vector<Expected> expected = {{0, 1, 66.0}, {1, 2, 206.0}, {2, 1, 406.0}, {1, 0, 418.0}, {0, -1, 506.0}};
  ASSERT_EQ(run.transitions.size(), expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) {
    const FloorTransition& tr = run.transitions[i];
    ASSERT_TRUE(tr.from_floor.has_value());
    EXPECT_EQ(*tr.from_floor, expected[i].from) << i;
    EXPECT_EQ(tr.to_floor, expected[i].to) << i;
    EXPECT_NEAR(tr.t_s, expected[i].t_cross_s, 2.0) << i;
    EXPECT_GE(tr.detected_t_s, tr.t_s);
    EXPECT_LT(tr.detected_t_s - expected[i].t_cross_s, 8.0) << i;
    EXPECT_FALSE(tr.by_anchor);
  }
  // Between changes the floor and its probability are right.
  auto at = [&](double t) { return run.estimates[static_cast<std::size_t>(t * w.rate_hz)]; };
  EXPECT_EQ(at(140.0).floor, 1);
  EXPECT_EQ(at(290.0).floor, 2);
  EXPECT_EQ(at(480.0).floor, 0);
  EXPECT_EQ(at(610.0).floor, -1);
  EXPECT_GT(at(290.0).probability, 0.9);
  EXPECT_NEAR(at(290.0).height_m, 6.0, 0.4);
  // Mid-stairs, on the boundary, the floor is uncertain.
  EXPECT_LT(at(206.0).probability, 0.8);
}

TEST(FloorTracker, PoorBarometerAloneCannotChangeTheFloor) {
  // Only barometer B (sigma 1 m), and the walker really climbs 3 m: the height follows, the
  // floor stays.
  Walk w;
  w.duration_s = 200.0;
  w.sigma_a_m = 0.0;
  w.height_m = [](double t) { return ramp(t, 50.0, 0.0, 3.0, 0.25); };
  FloorTracker tracker;
  const SimRun run = simulate(w, tracker);
  EXPECT_TRUE(run.transitions.empty());
  EXPECT_EQ(run.estimates.back().floor, 0);
  EXPECT_GT(run.estimates.back().height_m, 2.0);
  EXPECT_LT(run.estimates.back().probability, 0.5);  // it knows the floor is doubtful

  // Both barometers, the walker stays, barometer B goes 4 m wrong for a minute: no change.
  Walk w2;
  w2.duration_s = 300.0;
  w2.height_m = [](double) { return 0.0; };
  w2.bias_b_m = [](double t) { return t > 100.0 && t < 160.0 ? 4.0 : 0.0; };
  FloorTracker tracker2;
  const SimRun run2 = simulate(w2, tracker2);
  EXPECT_TRUE(run2.transitions.empty());
  for (const auto& e : run2.estimates) EXPECT_LT(std::abs(e.height_m), 1.0);

  // With a good barometer the same climb is a floor change (the control).
  Walk w3 = w;
  w3.sigma_a_m = 0.2;
  FloorTracker tracker3;
  const SimRun run3 = simulate(w3, tracker3);
  ASSERT_EQ(run3.transitions.size(), 1u);
  EXPECT_EQ(run3.transitions[0].to_floor, 1);
}

TEST(FloorTracker, RejectedReadingsAreSkipped) {
  FloorTracker tracker;
  std::vector<PressureReading> r = {{0, 980.0, std::nullopt}};
  FloorTrackerInput in;
  in.pressure = r;
  in.decisions[0] = {Verdict::accept, 0.2};
  in.known_floor = 0;
  tracker.update(in);
  in.known_floor.reset();
  for (int i = 1; i <= 20; ++i) {
    in.t_s = i;
    r[0].pressure_hpa = 975.0;  // a 42 m spike, rejected by the prefilter
    in.decisions[0] = {Verdict::reject, 0.2};
    const FloorEstimate e = tracker.update(in);
    EXPECT_EQ(e.floor, 0);
    EXPECT_NEAR(e.height_m, 0.0, 1e-9);
  }
  // Down-weighted readings count, with their sigma.
  r[0].pressure_hpa = 980.0 - 0.35;  // 3 m up
  for (int i = 21; i <= 40; ++i) {
    in.t_s = i;
    in.decisions[0] = {Verdict::downweight, 0.4};
    tracker.update(in);
  }
  EXPECT_EQ(tracker.estimate().floor, 1);
}

TEST(FloorTracker, BuildingLevelHeightsAreUsedWhenGiven) {
  FloorTrackerOptions o;
  o.levels = {{-1, -4.5}, {0, 0.0}, {1, 5.0}, {2, 9.0}, {4, 16.0}};
  FloorTracker tracker(o);
  EXPECT_DOUBLE_EQ(tracker.level_height_m(1), 5.0);
  EXPECT_DOUBLE_EQ(tracker.level_height_m(3), 12.5);   // interpolated between 2 and 4
  EXPECT_DOUBLE_EQ(tracker.level_height_m(5), 19.0);   // above the table: default 3 m
  EXPECT_DOUBLE_EQ(tracker.level_height_m(-2), -7.5);  // below the table: default 3 m
  EXPECT_EQ(tracker.floor_at_height(2.4), 0);
  EXPECT_EQ(tracker.floor_at_height(2.6), 1);
  EXPECT_EQ(tracker.floor_at_height(7.2), 2);  // band of 2: 7.0 .. 10.75
  EXPECT_EQ(tracker.floor_at_height(-2.3), -1);
  FloorTracker unknown;
  EXPECT_EQ(unknown.floor_at_height(5.0), 2);  // 3 m floors: 5 m is floor 2
  EXPECT_DOUBLE_EQ(unknown.level_height_m(-2), -6.0);

  // A 5 m climb is one floor in this building (two at the default 3 m).
  Walk w;
  w.duration_s = 200.0;
  w.height_m = [](double t) { return ramp(t, 50.0, 0.0, 5.0, 0.25); };
  FloorTracker building(o);
  const SimRun run = simulate(w, building);
  ASSERT_EQ(run.transitions.size(), 1u);
  EXPECT_EQ(run.transitions[0].to_floor, 1);
  EXPECT_NEAR(run.transitions[0].t_s, 60.0, 2.0);  // crossing 2.5 m
  EXPECT_NEAR(run.estimates.back().height_m, 5.0, 0.4);
  EXPECT_GT(run.estimates.back().probability, 0.95);
  FloorTracker generic;
  const SimRun run2 = simulate(w, generic);
  EXPECT_EQ(run2.estimates.back().floor, 2);
}

TEST(FloorTracker, BuildingCharacteristicInsteadOfTheStandardFormula) {
  // The paper's building: dp = 0.1148 dh + 0.012, 3.70 m floors. Its air is "thinner" than the
  // standard formula's (0.1148 hPa/m vs about 0.116), so 3 floors up read 11.1 m with it.
  FloorTrackerOptions o;
  o.characteristic = paper_building_characteristic();
  for (int l = 0; l <= 5; ++l) o.levels.push_back({l, 3.7 * l});
  FloorTracker tracker(o);
  std::vector<PressureReading> r = {{0, 0.0, std::nullopt}};
  FloorTrackerInput in;
  in.pressure = r;
  in.decisions[0] = {Verdict::accept, 0.2};
  const double p_ground = 981.0;                                // pressure on the ground floor
  auto p_at = [&](double h) { return p_ground - 0.1148 * h; };  // offset only shifts the datum
  r[0].pressure_hpa = p_at(3.7);
  in.known_floor = 1;
  tracker.update(in);
  in.known_floor.reset();
  FloorEstimate e;
  for (int i = 1; i <= 120; ++i) {
    in.t_s = i;
    r[0].pressure_hpa = p_at(ramp(i, 20.0, 3.7, 14.8, 0.3));
    e = tracker.update(in);
  }
  EXPECT_EQ(e.floor, 4);
  EXPECT_NEAR(e.height_m, 14.8, 0.05);
  // The standard formula on the same pressures reads about 1 % short.
  FloorTrackerOptions std_opts;
  std_opts.levels = o.levels;
  FloorTracker standard(std_opts);
  r[0].pressure_hpa = p_at(3.7);
  in.t_s = 0;
  in.known_floor = 1;
  standard.update(in);
  in.known_floor.reset();
  r[0].pressure_hpa = p_at(14.8);
  in.t_s = 1;
  e = standard.update(in);
  EXPECT_GT(std::abs(e.height_m - 14.8), 0.05);
}

TEST(FloorTracker, AnchorSetsTheFloorAndReference) {
  FloorTracker tracker;
  std::vector<PressureReading> r = {{0, 990.0, std::nullopt}};
  FloorTrackerInput in;
  in.pressure = r;
  in.decisions[0] = {Verdict::accept, 0.2};
  FloorEstimate e = tracker.update(in);
  EXPECT_TRUE(e.valid);
  EXPECT_FALSE(e.floor.has_value());  // no floor known yet
  EXPECT_DOUBLE_EQ(e.probability, 0.0);
  in.t_s = 1;
  in.known_floor = -2;
  e = tracker.update(in);
  ASSERT_TRUE(e.transition.has_value());
  EXPECT_TRUE(e.transition->by_anchor);
  EXPECT_FALSE(e.transition->from_floor.has_value());
  EXPECT_EQ(e.floor, -2);
  EXPECT_NEAR(e.height_m, -6.0, 1e-9);
  ASSERT_TRUE(tracker.reference_pressure_hpa(0).has_value());
  EXPECT_NEAR(*tracker.reference_pressure_hpa(0), 990.0, 1e-6);  // read on the anchor floor
  EXPECT_FALSE(tracker.reference_pressure_hpa(1).has_value());
  // 3 m up (floor -1) is about 0.35 hPa less.
  ASSERT_TRUE(tracker.pressure_for_height_hpa(0, -3.0).has_value());
  EXPECT_NEAR(990.0 - *tracker.pressure_for_height_hpa(0, -3.0), 0.35, 0.01);
  // A later anchor on another floor corrects the floor and reports it.
  in.t_s = 2;
  in.known_floor = 0;
  e = tracker.update(in);
  ASSERT_TRUE(e.transition.has_value());
  EXPECT_EQ(e.transition->from_floor, -2);
  EXPECT_EQ(e.transition->to_floor, 0);
  EXPECT_EQ(e.floor, 0);
  EXPECT_NEAR(e.height_m, 0.0, 1e-9);
  // No readings yet at all: not valid; a known floor given then is kept for the first reading.
  FloorTracker empty;
  FloorTrackerInput none;
  none.known_floor = 3;
  EXPECT_FALSE(empty.update(none).valid);
  in.t_s = 5;
  in.known_floor.reset();
  e = empty.update(in);
  EXPECT_TRUE(e.valid);
  EXPECT_EQ(e.floor, 3);
  EXPECT_NEAR(e.height_m, 9.0, 1e-9);
}

TEST(FloorTracker, DefaultFloorHeightCopesWithOtherBuildings) {
  // Unknown buildings with other floor heights: two floors up in one go, a stay, two down.
  for (double floor_m : {2.7, 3.0, 3.5, 3.8}) {
    Walk w;
    w.duration_s = 400.0;
    w.rate_hz = 2.0;
    w.sigma_b_m = 0.0;  // a phone: one barometer
    w.height_m = [floor_m](double t) {
      if (t < 200.0) return ramp(t, 30.0, 0.0, 2.0 * floor_m, 0.3);
      return ramp(t, 200.0, 2.0 * floor_m, 0.0, 0.3);
    };
    FloorTracker tracker;
    const SimRun run = simulate(w, tracker);
    EXPECT_EQ(run.estimates[2 * 190].floor, 2) << floor_m;
    EXPECT_EQ(run.estimates.back().floor, 0) << floor_m;
    ASSERT_FALSE(run.transitions.empty());
    EXPECT_EQ(run.transitions.front().from_floor, 0);
  }
}

TEST(FloorTracker, TheAveragedVerticalSpeedWaitsOutTheStartAndFollowsAClimb) {
  // Level for 60 s, then stairs up at 0.25 m/s for 12 s, then level again (PTB-like barometer).
  Walk w;
  w.height_m = [](double t) { return ramp(t, 60.0, 0.0, 3.0, 0.25); };
  w.duration_s = 120.0;
  w.rate_hz = 2.0;
  w.sigma_b_m = 0.0;
  FloorTracker tracker;
  const SimRun run = simulate(w, tracker);
  const double tau_s = FloorTrackerOptions{}.vertical_speed_average_tau_s;
  double flat_max = 0.0, climb_min = 1e9, after = 1e9;
  for (std::size_t i = 0; i < run.t_s.size(); ++i) {
    const double t = run.t_s[i];
    const std::optional<double>& v = run.estimates[i].vertical_speed_average_mps;
    if (t < 2.0 * tau_s) {
      EXPECT_FALSE(v) << "t " << t;  // the start's transient is not handed on
      continue;
    }
    ASSERT_TRUE(v) << "t " << t;
    if (t < 60.0) flat_max = std::max(flat_max, std::abs(*v));
    if (t >= 64.0 && t <= 72.0) climb_min = std::min(climb_min, *v);
    if (t >= 80.0) after = std::min(after, -std::abs(*v));
  }
  EXPECT_LT(flat_max, 0.12);
  EXPECT_GT(climb_min, 0.18);  // the knowledge base's stairs threshold
  EXPECT_GT(after, -0.12);     // and back to level within 8 s of the landing
}

TEST(FloorTracker, NoAveragedVerticalSpeedOnceTheReadingsStop) {
  // A climb at 0.25 m/s whose barometer stops mid-flight: the speed would run on unseen.
  FloorTracker tracker;
  FloorEstimate e;
  for (int i = 0; i <= 40; ++i) {
    const double t = 0.5 * i;
    const std::vector<PressureReading> readings{{0, pressure_at_hpa(980.0, ramp(t, 10.0, 0.0, 3.0, 0.25)), {}}};
    FloorTrackerInput in;
    in.t_s = t;
    in.pressure = readings;
    in.decisions[0] = {Verdict::accept, 0.2};
    if (i == 0) in.known_floor = 0;
    e = tracker.update(in);
  }
  ASSERT_TRUE(e.vertical_speed_average_mps);
  EXPECT_GT(*e.vertical_speed_average_mps, 0.1);
  const double settle_s = 2.0 * FloorTrackerOptions{}.vertical_speed_average_tau_s;
  for (int i = 1; i <= 20; ++i) {
    FloorTrackerInput in;
    in.t_s = 20.0 + 0.5 * i;
    e = tracker.update(in);  // an epoch without a reading
    EXPECT_EQ(e.vertical_speed_average_mps.has_value(), 0.5 * i <= settle_s) << "t " << in.t_s;
  }
}
