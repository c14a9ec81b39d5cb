#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <optional>
#include <set>
#include <span>

#include "sim/evaluation.hpp"
#include "engine/device_profile.hpp"
#include "engine/session.hpp"
#include "engine/smoother.hpp"
#include "sim/random.hpp"
#include "test_support.hpp"

using namespace wikaf::engine;
using wikaf::engine::testing::l_walk;

namespace {

// The tests' local frame: sessions whose origin is fixed there, so fixes can be placed in metres.
const GeoPoint kOrigin{48.2, 16.37, 0};
const LocalFrame& test_frame() {
  static const LocalFrame frame(kOrigin.lat_deg, kOrigin.lon_deg, kOrigin.height_m);
  return frame;
}
SessionOptions at_origin(MotionModelKind model = MotionModelKind::causal) {
  SessionOptions o;
  o.motion_model = model;
  o.origin = kOrigin;
  return o;
}

Epoch fix_epoch(double t, const LocalFrame& frame, double y, double x, std::int64_t steps) {
  Epoch e;
  e.t_s = t;
  const GeoPoint g = frame.to_geo(y, x);
  GnssFix f;
  f.lat_deg = g.lat_deg, f.lon_deg = g.lon_deg, f.accuracy_m = 2.0;
  e.gnss.push_back(f);
  e.compass.push_back({0, 0.0, {}});
  e.compass.push_back({1, 0.0, {}});
  e.steps = StepReading{steps, std::nullopt};
  return e;
}

/// A pass-through session with these options over a simulated walk, keeping the smoother's history
/// (and its live estimates in `live`, when given).
std::unique_ptr<Session> run_with_history(const std::vector<SimEpoch>& walk, SessionOptions o,
                                          std::vector<Estimate>* live = nullptr) {
  static const PassThroughPrefilter pass;
  o.keep_history = true;
  auto s = std::make_unique<Session>(o, pass);
  for (const SimEpoch& se : walk) {
    Estimate e = s->process(se.epoch);
    if (live) live->push_back(std::move(e));
  }
  return s;
}

std::unique_ptr<Session> run_with_history(const Scenario& sc, const std::vector<SimEpoch>& walk,
                                          MotionModelKind model = MotionModelKind::causal, bool compass_lag = true) {
  SessionOptions o;
  o.origin = sc.origin;
  o.motion_model = model;
  o.model_compass_lag = compass_lag;
  return run_with_history(walk, o);
}

/// The learned step scale at the end of a pass-through session over the scenario, less the walk's
/// true one (distance over counted steps x nominal length), averaged over seeds 1..seeds
/// (magnetic disturbances off). With `count_every_other_epoch` every other epoch carries no step
/// count. NaN (and a failure) when a walk leaves the filter without a position.
double mean_final_scale_bias(const Scenario& sc, MotionModelKind model, int seeds, bool count_every_other_epoch) {
  static const PassThroughPrefilter pass;
  double bias_sum = 0.0;
  for (int seed = 1; seed <= seeds; ++seed) {
    SimulationOptions so;
    so.seed = static_cast<std::uint64_t>(seed);
    so.magnetic_disturbances = false;
    std::vector<SimEpoch> walk = simulate(sc, so);
    SessionOptions o = at_origin(model);
    o.origin = sc.origin;
    Session session(o, pass);
    const SimEpoch* last_counted = nullptr;
    for (size_t i = 0; i < walk.size(); ++i) {
      if (count_every_other_epoch && i % 2) walk[i].epoch.steps.reset();
      session.process(walk[i].epoch);
      if (walk[i].epoch.steps) last_counted = &walk[i];
    }
    if (!session.filter().initialised() || !last_counted) {
      ADD_FAILURE() << "seed " << seed << ": no position or no step count";
      return NAN;
    }
    const double truth = last_counted->truth.distance_m /
                         (static_cast<double>(last_counted->epoch.steps->count) * o.stochastic.steps.step_length_m);
    bias_sum += session.filter().x()(session.layout().scale) - truth;
  }
  return bias_sum / seeds;
}

}  // namespace

TEST(Session, UninitialisedUntilAPositionArrives) {
  PassThroughPrefilter pf;
  Session s({}, pf);
  Epoch e;
  e.t_s = 0;
  e.compass.push_back({0, 0.3, {}});
  const Estimate est = s.process(e);
  EXPECT_FALSE(est.valid);
  EXPECT_EQ(est.mode, EstimateMode::uninitialised);
}

TEST(Session, TimeGoingBackwardsChangesNothing) {
  PassThroughPrefilter pf;
  Session s(at_origin(), pf);
  const LocalFrame& frame = test_frame();
  s.process(fix_epoch(10, frame, 0, 0, 0));
  const StateVector before = s.filter().x();
  const Estimate est = s.process(fix_epoch(9, frame, 50, 50, 3));
  EXPECT_NE(std::find(est.flags.begin(), est.flags.end(), "TIME_BACKWARDS"), est.flags.end());
  EXPECT_EQ(s.filter().x(), before);
}

TEST(Session, AFixInRadiansGetsAUnitsHint) {
  const auto has_hint = [](const Estimate& est) {
    return std::find(est.flags.begin(), est.flags.end(), "GNSS_UNITS_RADIANS") != est.flags.end();
  };
  const auto radians = [](Epoch e) {  // the same fix, in radians: lat_deg 0.84 for 48.2 degrees
    e.gnss[0].lat_deg = deg_to_rad(e.gnss[0].lat_deg);
    e.gnss[0].lon_deg = deg_to_rad(e.gnss[0].lon_deg);
    return e;
  };
  PassThroughPrefilter pf;
  const LocalFrame& frame = test_frame();
  // Against the configured origin, in the first epoch.
  Session s(at_origin(), pf);
  Estimate est = s.process(radians(fix_epoch(0, frame, 0, 0, 0)));
  ASSERT_TRUE(has_hint(est));
  const auto reason = std::find_if(est.reasons.begin(), est.reasons.end(),
                                   [](const Reason& r) { return r.code == "GNSS_UNITS_RADIANS"; });
  ASSERT_NE(reason, est.reasons.end());
  EXPECT_EQ(reason->reading, "gnss[0]");
  EXPECT_NE(reason->text.find("from the session's origin"), std::string::npos) << reason->text;
  EXPECT_NE(reason->text.find("48.2000, 16.3700 deg"), std::string::npos) << reason->text;
  // In degrees: no hint; in a session without an origin the first fix and the previous one are the references.
  Session t({}, pf);
  EXPECT_FALSE(has_hint(t.process(fix_epoch(0, frame, 0, 0, 0))));
  EXPECT_FALSE(has_hint(t.process(fix_epoch(1, frame, 1, 0, 2))));
  est = t.process(radians(fix_epoch(2, frame, 2, 0, 4)));
  EXPECT_TRUE(has_hint(est));
  // Far away but no unit error (Sydney, whose radians lie nowhere near): no hint.
  Epoch sydney = fix_epoch(3, frame, 3, 0, 6);
  sydney.gnss[0].lat_deg = -33.87, sydney.gnss[0].lon_deg = 151.21;
  EXPECT_FALSE(has_hint(t.process(sydney)));
}

TEST(Session, StandingStillHoldsPositionAndSaysSo) {
  for (MotionModelKind k : {MotionModelKind::circular, MotionModelKind::causal}) {
    PassThroughPrefilter pf;
    Session s(at_origin(k), pf);
    const LocalFrame& frame = test_frame();
    Estimate est;
    for (int t = 0; t < 30; ++t) {
      Epoch e = fix_epoch(t, frame, 0, 0, 5);
      if (t > 3) e.gnss.clear();  // no GNSS: dead reckoning on a standing walker
      est = s.process(e);
      ASSERT_TRUE(s.filter().healthy()) << to_string(k) << " t=" << t;
    }
    EXPECT_EQ(est.mode, EstimateMode::standstill);
    EXPECT_NEAR(est.speed_mps, 0.0, 0.05);
    EXPECT_LT(std::hypot(est.y_east_m, est.x_north_m), 1.0) << to_string(k);
  }
}

TEST(Session, APhoneStandingStillKeepsWhatItLearnedOfTheBuildingsField) {
  // The phone's field disturbance belongs to the place: standing, its variance stays where the
  // fused orientation put it; walking on without that compass, it returns to the prior.
  PassThroughPrefilter pf;
  SessionOptions o = session_options_for(DeviceProfile::phone, MotionModelKind::causal);
  o.origin = kOrigin;
  o.keep_history = true;
  Session s(o, pf);
  const int d = s.layout().disturbance;
  ASSERT_GE(d, 0);
  const double prior = o.stochastic.magnetic.sigma_rad * o.stochastic.magnetic.sigma_rad;
  const LocalFrame& frame = test_frame();
  std::int64_t steps = 0;
  double t = 0.0, north = 0.0;
  const auto epoch = [&](bool walking, bool orientation, bool fix) {
    Epoch e;
    e.t_s = t;
    if (fix) {
      const GeoPoint g = frame.to_geo(0.0, north);
      GnssFix f;
      f.lat_deg = g.lat_deg, f.lon_deg = g.lon_deg, f.accuracy_m = 3.0;
      e.gnss.push_back(f);
    }
    e.compass.push_back({0, 0.0, {}});                   // the gyroscope: no turn
    if (orientation) e.compass.push_back({1, 0.0, {}});  // the fused orientation
    if (walking) steps += 1, north += 0.65;
    e.steps = StepReading{steps, std::nullopt};
    const Estimate est = s.process(e);
    t += 0.5;
    return est;
  };
  for (int i = 0; i < 60; ++i) epoch(true, true, true);  // 39 m north, heading and field seen
  {
    // Its persistence over a step is exp(-walked / L), the walked distance being scale x step
    // speed x dt from the state the step starts from (the scale learned away from 1 tells it from
    // the step distance).
    const std::vector<FilterStep>& h = s.history();
    ASSERT_GE(h.size(), 2u);
    const FilterStep& before = h[h.size() - 2];
    const FilterStep& last = h.back();
    const StateLayout& L = s.layout();
    const double k = before.x_filt(L.scale), w = before.x_filt(L.v);
    ASSERT_GT(std::abs(k - 1.0), 1e-4);
    const double walked = std::abs(k * w) * (last.t_s - before.t_s);
    EXPECT_NEAR(last.F(d, d), std::exp(-walked / o.stochastic.magnetic.correlation_length_m), 1e-12);
    EXPECT_LT(last.F(d, d), 0.95);
  }
  for (int i = 0; i < 4; ++i) epoch(false, false, false);  // stopping (standstill after 1.5 s)
  const double learned = s.filter().P()(d, d);
  ASSERT_LT(learned, 0.9 * prior);
  Estimate est;
  for (int i = 0; i < 60; ++i) est = epoch(false, false, false);  // 30 s standing
  EXPECT_EQ(est.mode, EstimateMode::standstill);
  EXPECT_NEAR(s.filter().P()(d, d), learned, 0.01 * learned);
  EXPECT_GT(s.history().back().F(d, d), 0.999);           // standing: the field stays
  for (int i = 0; i < 60; ++i) epoch(true, false, true);  // 39 m on without the fused orientation
  EXPECT_GT(s.filter().P()(d, d), 0.95 * prior);
}

TEST(Session, AFieldDisturbanceGetsAStateOnlyWithASizeAndACorrelation) {
  // A size and a correlation in time (the street) or in the distance walked (a building's field):
  // a state; without either, none, whichever the other is.
  PassThroughPrefilter pf;
  struct Case {
    MagneticDisturbanceProfile profile;
    bool state;
  };
  const Case cases[] = {{{.sigma_rad = 0.0, .tau_s = 2.3, .correlation_length_m = 0.0}, false},
                        {{.sigma_rad = 0.0, .tau_s = 0.0, .correlation_length_m = 4.0}, false},
                        {{.sigma_rad = 0.2, .tau_s = 0.0, .correlation_length_m = 0.0}, false},
                        {{.sigma_rad = 0.2, .tau_s = 2.3, .correlation_length_m = 0.0}, true},
                        {{.sigma_rad = 0.2, .tau_s = 0.0, .correlation_length_m = 4.0}, true}};
  for (const Case& c : cases) {
    EXPECT_EQ(c.profile.modelled(), c.state);
    SessionOptions o;
    o.stochastic.magnetic = c.profile;
    EXPECT_EQ(Session(o, pf).layout().disturbance >= 0, c.state)
        << c.profile.sigma_rad << " rad, " << c.profile.tau_s << " s, " << c.profile.correlation_length_m << " m";
    o.model_magnetic_disturbance = false;  // the option turns it off
    EXPECT_LT(Session(o, pf).layout().disturbance, 0);
  }
}

TEST(Session, DeadReckoningThroughAGapAndBackToFused) {
  const Scenario sc = l_walk();
  SimulationOptions so;
  so.seed = 7;
  const auto walk = simulate(sc, so);
  PassThroughPrefilter pf;
  SessionOptions o;
  o.origin = sc.origin;
  Session s(o, pf);
  bool saw_dr = false;
  double max_gap_error = 0;
  Estimate last;
  for (const SimEpoch& se : walk) {
    last = s.process(se.epoch);
    ASSERT_TRUE(last.valid);
    if (se.truth.gnss_class == GnssClass::none && se.truth.distance_m > 150) {
      saw_dr = saw_dr || last.mode == EstimateMode::dead_reckoning;
      max_gap_error = std::max(max_gap_error, horizontal_error_m(last, se.truth));
    }
  }
  EXPECT_TRUE(saw_dr);
  EXPECT_LT(max_gap_error, 8.0);  // 40 m without GNSS
  EXPECT_EQ(last.mode, EstimateMode::fused);
  EXPECT_LT(horizontal_error_m(last, walk.back().truth), 5.0);
}

/// The pass-through's decisions, saying whether it reads the prediction, and noting what it got.
class RecordingPrefilter final : public Prefilter {
 public:
  explicit RecordingPrefilter(bool reads) : reads_(reads) {}
  PrefilterOutput assess(const PrefilterInput& in) const override {
    valid_predictions_ += in.prediction.valid ? 1 : 0;
    return default_decisions(in);
  }
  std::string name() const override { return "recording"; }
  bool reads_prediction() const override { return reads_; }
  mutable int valid_predictions_ = 0;

 private:
  bool reads_;
};

TEST(Session, APrefilterThatDoesNotReadThePredictionGetsNoneAndTheSameEstimates) {
  const Scenario sc = l_walk();
  SimulationOptions so;
  so.seed = 11;
  const auto walk = simulate(sc, so);
  SessionOptions o;
  o.origin = sc.origin;
  const RecordingPrefilter reads(true), skips(false);
  Session a(o, reads), b(o, skips);
  for (const SimEpoch& se : walk) {
    const Estimate ea = a.process(se.epoch), eb = b.process(se.epoch);
    ASSERT_EQ(ea.valid, eb.valid);
    ASSERT_EQ(ea.y_east_m, eb.y_east_m) << se.epoch.t_s;
    ASSERT_EQ(ea.x_north_m, eb.x_north_m) << se.epoch.t_s;
    ASSERT_EQ(ea.sigma_m, eb.sigma_m) << se.epoch.t_s;
  }
  EXPECT_GT(reads.valid_predictions_, static_cast<int>(walk.size()) / 2);
  EXPECT_EQ(skips.valid_predictions_, 0);
}

/// The pass-through's decisions, noting receiver 0's predicted h(x) at each epoch's time.
class GnssPredictionRecorder final : public Prefilter {
 public:
  PrefilterOutput assess(const PrefilterInput& in) const override {
    if (in.prediction.valid) seen_.push_back({in.epoch.t_s, in.prediction.gnss[0]});
    return default_decisions(in);
  }
  std::string name() const override { return "gnss-prediction-recorder"; }
  mutable std::vector<std::pair<double, GnssPrediction>> seen_;
};

TEST(Session, ThePrefilterGetsTheEkfsGnssPredictionWithTheBiasStates) {
  const Scenario sc = l_walk();
  SimulationOptions so;
  so.seed = 5;
  const auto walk = simulate(sc, so);
  SessionOptions o;
  o.origin = sc.origin;
  o.keep_history = true;
  const GnssPredictionRecorder rec;
  Session s(o, rec);
  for (const SimEpoch& se : walk) s.process(se.epoch);
  const StateLayout& L = s.layout();
  int compared = 0;
  double largest_bias_m = 0.0;
  for (const FilterStep& h : s.history()) {
    const auto it = std::find_if(rec.seen_.begin(), rec.seen_.end(), [&](const auto& p) { return p.first == h.t_s; });
    if (it == rec.seen_.end()) continue;
    const GnssPrediction& g = it->second;
    ASSERT_TRUE(g.valid);
    const int y = L.y, x = L.x, be = L.bias_e[0], bn = L.bias_n[0];
    EXPECT_NEAR(g.y_east_m, h.x_pred(y) + h.x_pred(be), 1e-9) << h.t_s;
    EXPECT_NEAR(g.x_north_m, h.x_pred(x) + h.x_pred(bn), 1e-9) << h.t_s;
    const StateMatrix& P = h.P_pred;
    EXPECT_NEAR(g.cov_yy_m2, P(y, y) + 2 * P(y, be) + P(be, be), 1e-9) << h.t_s;
    EXPECT_NEAR(g.cov_xx_m2, P(x, x) + 2 * P(x, bn) + P(bn, bn), 1e-9) << h.t_s;
    EXPECT_NEAR(g.cov_yx_m2, P(y, x) + P(y, bn) + P(be, x) + P(be, bn), 1e-9) << h.t_s;
    largest_bias_m = std::max(largest_bias_m, std::abs(h.x_pred(be)));
    ++compared;
  }
  EXPECT_GT(compared, static_cast<int>(walk.size()) / 2);
  EXPECT_GT(largest_bias_m, 0.1) << "the bias states are part of h(x)";
}

TEST(Session, GapEscapeFollowsAConsistentStreamOfFixes) {
  // The filter is told it is somewhere else with confidence (a wrong anchor); then every fix
  // says 60 m east. The gate refuses the first few, then the escape re-opens the position.
  PassThroughPrefilter pf;
  Session s(at_origin(), pf);
  const LocalFrame& frame = test_frame();
  Epoch first = fix_epoch(0, frame, 0, 0, 0);
  first.gnss.clear();
  first.anchor = Anchor{48.2, 16.37, std::nullopt, 0.5};
  s.process(first);
  bool escaped = false;
  Estimate est;
  for (int t = 1; t <= 15; ++t) {
    est = s.process(fix_epoch(t, frame, 60, 0, 0));
    escaped = escaped || std::find(est.flags.begin(), est.flags.end(), "GNSS_GATE_ESCAPE") != est.flags.end();
  }
  EXPECT_TRUE(escaped);
  EXPECT_NEAR(est.y_east_m, 60.0, 3.0);
}

TEST(Session, IsolatedJumpsDoNotTriggerTheEscape) {
  PassThroughPrefilter pf;
  Session s(at_origin(), pf);
  const LocalFrame& frame = test_frame();
  Estimate est;
  for (int t = 0; t < 60; ++t) {
    // Every other fix jumps 40 m in a different direction.
    const double a = t * 2.4;
    const bool jump = t > 5 && t % 2 == 0;
    est = s.process(fix_epoch(t, frame, jump ? 40 * std::sin(a) : 0.0, jump ? 40 * std::cos(a) : 0.0, 0));
    EXPECT_EQ(std::find(est.flags.begin(), est.flags.end(), "GNSS_GATE_ESCAPE"), est.flags.end()) << "t=" << t;
  }
  EXPECT_LT(std::hypot(est.y_east_m, est.x_north_m), 2.0);
}

TEST(Session, AdversarialInputsNeverBreakTheFilter) {
  Rng rng(99);
  for (MotionModelKind k : {MotionModelKind::circular, MotionModelKind::causal}) {
    PassThroughPrefilter pf;
    Session s(at_origin(k), pf);
    const LocalFrame& frame = test_frame();
    double t = 0;
    for (int i = 0; i < 2000; ++i) {
      t += rng.uniform() < 0.1 ? rng.uniform(0, 600) : rng.uniform(0, 2);
      Epoch e = fix_epoch(t, frame, rng.normal(0, 1) * std::pow(10, rng.uniform(0, 5)), rng.normal(0, 1000), i * 2);
      e.gnss[0].accuracy_m = std::pow(10, rng.uniform(-3, 4));
      e.compass[0].azimuth_rad = rng.uniform(-10, 10);
      if (rng.uniform() < 0.2) e.steps->count = static_cast<std::int64_t>(rng.uniform(0, 1e6));
      const Estimate est = s.process(e);
      if (est.valid) {
        ASSERT_TRUE(std::isfinite(est.y_east_m) && std::isfinite(est.sigma_m)) << i;
        ASSERT_GT(est.cov_yy_m2, 0.0);
        ASSERT_GT(est.cov_xx_m2, 0.0);
      }
      if (s.filter().initialised()) {
        ASSERT_TRUE(s.filter().healthy()) << i;
      }
    }
  }
}

TEST(Smoother, SmoothedTrackIsBetterThanTheLiveFilter) {
  const Scenario sc = l_walk();
  double live2 = 0, smooth2 = 0;
  int n = 0;
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    SimulationOptions so;
    so.seed = seed;
    const auto walk = simulate(sc, so);
    PassThroughPrefilter pf;
    SessionOptions o;
    o.origin = sc.origin;
    o.keep_history = true;
    Session s(o, pf);
    std::vector<Estimate> est;
    for (const SimEpoch& se : walk) est.push_back(s.process(se.epoch));
    const auto sm = rts_smooth(s.history(), s.layout());
    ASSERT_EQ(sm.size(), s.history().size());
    ASSERT_EQ(sm.size(), walk.size());
    const StateLayout& L = s.layout();
    for (size_t i = 0; i < walk.size(); ++i) {
      live2 += std::pow(horizontal_error_m(est[i], walk[i].truth), 2);
      smooth2 +=
          std::pow(sm[i].x(L.y) - walk[i].truth.y_east_m, 2) + std::pow(sm[i].x(L.x) - walk[i].truth.x_north_m, 2);
      ++n;
    }
    // The last smoothed state is the last filtered one.
    EXPECT_EQ(sm.back().x, s.filter().x());
  }
  EXPECT_LT(std::sqrt(smooth2 / n), 0.95 * std::sqrt(live2 / n));
}

TEST(Smoother, AStepTheFilterRanOnAnotherBranchDoesNotSpreadBackwards) {
  // Model (a) can spin through a turn for a few epochs (seed 74 of vienna-tg2: its smoothed walk
  // was 7.0 m r.m.s. against 2.4 m live). Here one prediction is put half a turn off: the
  // backward step from it cannot be bridged, so the run restarts there and the steps before it
  // are smoothed as without it.
  const Scenario sc = l_walk();
  SimulationOptions so;
  so.seed = 3;
  const auto walk = simulate(sc, so);
  const auto s = run_with_history(sc, walk, MotionModelKind::circular);
  const StateLayout& L = s->layout();
  std::vector<FilterStep> h = s->history();
  const size_t k0 = 60;
  ASSERT_GT(h.size(), 2 * k0);
  const auto clean = rts_smooth(h, L, s->state_bounds());
  h[k0].x_pred(L.alpha) = wrap_angle_rad(h[k0].x_pred(L.alpha) + kPi);
  const auto spun = rts_smooth(h, L, s->state_bounds());
  EXPECT_EQ(spun[k0 - 1].x, h[k0 - 1].x_filt);  // a new backward run
  for (size_t i = 0; i + 1 < k0; ++i) {
    EXPECT_NEAR(wrap_angle_rad(spun[i].x(L.alpha) - clean[i].x(L.alpha)), 0.0, 0.3) << i;
    EXPECT_NEAR(spun[i].x(L.y), clean[i].x(L.y), 3.0) << i;
  }
}

TEST(Session, EstimateCarriesFloorFromTheBarometers) {
  PassThroughPrefilter pf;
  Session s(at_origin(), pf);
  const LocalFrame& frame = test_frame();
  Rng rng(3);
  bool changed = false;
  Estimate est;
  for (int t = 0; t < 120; ++t) {
    Epoch e = fix_epoch(t, frame, 0, 0, t);
    if (t == 0) e.anchor = Anchor{48.2, 16.37, 0, 1.0};
    // Up one 3.5 m floor between t = 40 and 50 s: about 0.41 hPa less at this altitude.
    const double height_m = t < 40 ? 0.0 : (t < 50 ? 0.35 * (t - 40) : 3.5);
    e.pressure.push_back({0, 1000.0 - 0.1176 * height_m + rng.normal(0, 0.0235), std::nullopt});
    est = s.process(e);
    changed = changed || std::find(est.flags.begin(), est.flags.end(), "FLOOR_CHANGE") != est.flags.end();
    if (t == 30) {
      ASSERT_TRUE(est.floor.has_value());
      EXPECT_EQ(*est.floor, 0);
    }
  }
  EXPECT_TRUE(changed);
  ASSERT_TRUE(est.floor.has_value());
  EXPECT_EQ(*est.floor, 1);
  ASSERT_TRUE(est.height_m.has_value());
  EXPECT_NEAR(*est.height_m, 3.5, 0.8);
  EXPECT_GT(est.floor_probability, 0.5);
}

namespace {

// A walk due north at 1 m/s (2 Hz epochs, one 0.5 m step per epoch, a fix every epoch on the
// track). Compass slot 0 reads `control(t)`, slot 1 (when `with_compass_1`) the true heading 0.
std::vector<Epoch> north_walk(double duration_s, bool walking, bool with_compass_1,
                              const std::function<double(double)>& control) {
  std::vector<Epoch> out;
  for (int k = 0; k * 0.5 <= duration_s; ++k) {
    const double t = 0.5 * k;
    const double x = walking ? t : 0.0;
    Epoch e = fix_epoch(t, test_frame(), 0.0, x, walking ? k : 0);
    e.gnss.front().accuracy_m = 3.0;
    e.compass.clear();
    e.compass.push_back({0, wrap_angle_rad(control(t)), {}});
    if (with_compass_1) e.compass.push_back({1, 0.0, {}});
    e.steps = StepReading{walking ? k : 0, walking ? std::optional<double>(0.5) : std::nullopt};
    out.push_back(e);
  }
  return out;
}

SessionOptions gyroscope_control(double rate_bias_sigma_radps) {
  SessionOptions o = at_origin();
  o.stochastic.compass[0] = {.sigma_walking_rad = deg_to_rad(1.0),
                             .sigma_static_rad = deg_to_rad(1.0),
                             .lag_s = 0.0,
                             .offset_sigma_rad = deg_to_rad(20.0),
                             .gyroscope = true,
                             .rate_bias_sigma_radps = rate_bias_sigma_radps};
  o.stochastic.compass[1] = {.sigma_walking_rad = deg_to_rad(6.0),
                             .sigma_static_rad = deg_to_rad(2.0),
                             .lag_s = 0.0,
                             .offset_sigma_rad = deg_to_rad(20.0)};
  return o;
}

}  // namespace

TEST(Session, GyroscopeControlEstimatesItsRateBias) {
  // The control "compass" is a gyroscope whose heading drifts by 0.5 deg/s while the walk goes
  // straight; the absolute compass and the fixes tell the filter so.
  const double bias_radps = deg_to_rad(0.5);
  PassThroughPrefilter pf;
  Session s(gyroscope_control(deg_to_rad(1.0)), pf);
  ASSERT_GE(s.layout().rate_bias, 0);
  Estimate last;
  for (const Epoch& e : north_walk(200.0, true, true, [&](double t) { return bias_radps * t; })) last = s.process(e);
  ASSERT_TRUE(last.valid);
  EXPECT_NEAR(s.filter().x()(s.layout().rate_bias), bias_radps, deg_to_rad(0.1));
  EXPECT_NEAR(wrap_angle_rad(s.filter().x()(s.layout().alpha)), 0.0, deg_to_rad(3.0));

  // Without the bias state the drifting turns pull the heading off the walk.
  Session plain(gyroscope_control(0.0), pf);
  EXPECT_EQ(plain.layout().rate_bias, -1);
  for (const Epoch& e : north_walk(200.0, true, true, [&](double t) { return bias_radps * t; })) plain.process(e);
  EXPECT_GT(std::abs(wrap_angle_rad(plain.filter().x()(plain.layout().alpha))),
            std::abs(wrap_angle_rad(s.filter().x()(s.layout().alpha))));

  // Only the causal model has control turns; the circular one does not take the gyroscope's
  // drifting heading for an absolute one.
  SessionOptions circular = gyroscope_control(deg_to_rad(1.0));
  circular.motion_model = MotionModelKind::circular;
  Session c(circular, pf);
  EXPECT_EQ(c.layout().rate_bias, -1);
  for (const Epoch& e : north_walk(200.0, true, true, [&](double t) { return bias_radps * t; })) c.process(e);
  EXPECT_NEAR(wrap_angle_rad(c.filter().x()(c.layout().alpha)), 0.0, deg_to_rad(3.0));
}

TEST(Session, CompassOffsetDriftsWithTheDistanceWalkedNotWithTime) {
  // Slot 1 is never read, so its offset variance is its prior plus the process noise alone.
  const double q_rad2_per_m = 1e-3;
  PassThroughPrefilter pf;
  auto offset_variance_growth = [&](bool walking) {
    SessionOptions o = gyroscope_control(0.0);
    o.stochastic.compass[1].offset_drift_rad2_per_m = q_rad2_per_m;
    Session s(o, pf);
    const double prior = o.stochastic.compass[1].offset_sigma_rad * o.stochastic.compass[1].offset_sigma_rad;
    for (const Epoch& e : north_walk(100.0, walking, false, [](double) { return 0.0; })) s.process(e);
    const int off = s.layout().offset[1];
    return s.filter().P()(off, off) - prior;
  };
  const double walked = offset_variance_growth(true);  // about 100 m
  const double standing = offset_variance_growth(false);
  EXPECT_NEAR(walked, q_rad2_per_m * 100.0, 0.2 * q_rad2_per_m * 100.0);
  EXPECT_LT(standing, 0.02 * q_rad2_per_m * 100.0);
}

TEST(Session, StepScaleIsLearnedWithoutBias) {
  // A 600 m square under little GNSS (5 m, 20 s correlated; 40 % of fixes) with steps 4 % longer
  // than the nominal 0.72 m. The learned scale must end near the walk's true one (distance over
  // counted steps x nominal length), on average over seeds: a step measurement v / scale biased it
  // about 3 % upward.
  Scenario s = l_walk();
  s.route = {{"north", 0, 150, {{150, GnssClass::little}}},
             {"east", 150, 150, {{150, GnssClass::little}}},
             {"south", 150, 0, {{150, GnssClass::little}}},
             {"west", 0, 0, {{150, GnssClass::little}}}};
  s.gnss[static_cast<int>(GnssClass::little)][0] = {5.0, 20, 0.4, 0.0, 0.0, 0.3};
  s.gnss[static_cast<int>(GnssClass::little)][1] = {10.0, 10, 0.15, 0.0, 0.0, 1.0};
  s.step_length_m = 0.75;
  s.step_miss_rate = s.step_extra_rate = 0.0;
  s.sections.clear();
  // Model (a) keeps a smaller upward bias of its own (+0.013 to +0.017 over blocks of 12 seeds;
  // it was +0.053 with the old measurement).
  for (const auto& [model, tolerance] :
       {std::pair{MotionModelKind::causal, 0.01}, std::pair{MotionModelKind::circular, 0.025}})
    EXPECT_NEAR(mean_final_scale_bias(s, model, 12, false), 0.0, tolerance) << to_string(model);
}

TEST(Session, WithoutAStepCounterTheScaleStaysAndTheSpeedFollowsGnss) {
  // GNSS only: the scale is not observable, so it must stay where it started, and the walked
  // speed must not be bounded through it. A runner at 5 m/s on a 1 km straight.
  Scenario s = l_walk();
  s.route = {{"north", 0, 1000, {{1000, GnssClass::good}}}};
  s.speed_mps = 5.0;
  s.sections.clear();
  const PassThroughPrefilter pass;
  for (const MotionModelKind model : {MotionModelKind::causal, MotionModelKind::circular}) {
    SimulationOptions so;
    so.magnetic_disturbances = false;
    std::vector<SimEpoch> walk = simulate(s, so);
    SessionOptions o = at_origin(model);
    o.origin = s.origin;
    Session session(o, pass);
    double speed_sum = 0.0;
    int n = 0;
    for (SimEpoch& se : walk) {
      se.epoch.steps.reset();
      const Estimate e = session.process(se.epoch);
      if (se.truth.distance_m > 200) speed_sum += e.speed_mps, ++n;
    }
    ASSERT_GT(n, 100);
    for (const StateBound& b : session.state_bounds()) {  // the speed bound holds for the walked speed
      if (b.index == session.layout().v) {
        EXPECT_EQ(b.times_index, session.layout().scale);
      }
    }
    EXPECT_NEAR(session.filter().x()(session.layout().scale), 1.0, 0.01) << to_string(model);
    EXPECT_NEAR(speed_sum / n, 5.0, 0.15) << to_string(model);
  }
}

TEST(Session, AReadingThatIsNotANumberIsLeftOut) {
  // A NaN azimuth of the control compass used to become the turn and reset the filter every epoch.
  const PassThroughPrefilter pass;
  for (const MotionModelKind model : {MotionModelKind::causal, MotionModelKind::circular}) {
    Session s(at_origin(model), pass);
    int invalid = 0;
    for (int i = 0; i < 120; ++i) {
      Epoch e = fix_epoch(i, test_frame(), 0.0, 1.3 * i, 2 * i);
      e.compass[0].azimuth_rad = std::nan("");
      e.pressure.push_back({0, i % 2 ? std::nan("") : 1000.0, std::nullopt});
      if (i == 60) e.anchor = Anchor{std::nan(""), 16.37, std::nullopt, 1.0};
      const Estimate est = s.process(e);
      invalid += std::count(est.flags.begin(), est.flags.end(), "READING_INVALID") > 0;
      ASSERT_TRUE(std::isfinite(est.y_east_m) && std::isfinite(est.x_north_m)) << i;
    }
    EXPECT_EQ(s.resets(), 0) << to_string(model);
    EXPECT_EQ(invalid, 120);
    EXPECT_NEAR(s.filter().x()(s.layout().x), 1.3 * 119, 3.0) << to_string(model);
  }
}

TEST(Session, IntermittentStepCountsMeasureTheSpeedOverTheirOwnSpan) {
  // Every other epoch without a count (an event-driven pedometer, an API client that sends the
  // count now and then): the count difference spans two epochs. Divided by one epoch's dt it
  // doubled the speed, and the scale ran to its 0.5 bound.
  for (const MotionModelKind model : {MotionModelKind::causal, MotionModelKind::circular})
    EXPECT_NEAR(mean_final_scale_bias(l_walk(), model, 6, true), 0.0, 0.03) << to_string(model);
}

TEST(Smoother, ProgressTellsEachEstimateFinalOnceAndNeverTouchesItAgain) {
  // smooth_in_place's progress: `first` never grows and ends at 0; the estimates that became
  // final at a call are, at that moment, what the track returns (the pass writes them no more),
  // in the storage that the track holds. A progress that claimed estimates before the pass wrote
  // them, or a pass that wrote one after claiming it, fails here.
  const Scenario sc = l_walk();
  SimulationOptions so;
  so.seed = 3;
  SessionOptions o;
  o.origin = sc.origin;
  std::vector<Estimate> live;
  const auto session = run_with_history(simulate(sc, so), o, &live);
  const Session& s = *session;
  const std::size_t n = live.size();
  std::vector<std::optional<Estimate>> seen(n);  // each estimate as it was when it became final
  std::size_t last_first = n, calls = 0;
  const Estimate* storage = nullptr;
  SmoothedTrack track;
  track.estimates = live;
  track.smoothed = smooth_in_place(s, track.estimates, [&](std::size_t first, std::span<Estimate> all) {
    ASSERT_EQ(all.size(), n);
    ASSERT_LE(first, last_first) << "first grew at call " << calls;
    storage = all.data();
    for (std::size_t i = first; i < last_first; ++i) seen[i] = all[i];
    last_first = first;
    ++calls;
  });
  EXPECT_EQ(last_first, 0u) << "the last call says every estimate is final";
  EXPECT_GT(calls, n / 2) << "the pass tells its progress as it goes, not once at the end";
  EXPECT_EQ(storage, track.estimates.data());
  int smoothed = 0;
  for (std::size_t i = 0; i < n; ++i) {
    ASSERT_TRUE(seen[i]) << i;
    EXPECT_EQ(seen[i]->y_east_m, track.estimates[i].y_east_m) << i;
    EXPECT_EQ(seen[i]->x_north_m, track.estimates[i].x_north_m) << i;
    EXPECT_EQ(seen[i]->sigma_m, track.estimates[i].sigma_m) << i;
    smoothed += track.smoothed[i] && track.estimates[i].x_north_m != live[i].x_north_m;
  }
  EXPECT_GT(smoothed, static_cast<int>(n / 2)) << "the pass changed the estimates it smoothed";
  // The same track without a progress, and from smoothed_estimates.
  const SmoothedTrack quiet = smoothed_estimates(s, live);
  EXPECT_EQ(quiet.smoothed, track.smoothed);
  for (std::size_t i = 0; i < n; ++i) EXPECT_EQ(quiet.estimates[i].x_north_m, track.estimates[i].x_north_m) << i;
}

TEST(Smoother, AnAnchorsLargeCorrectionIsCarriedBackIntoTheGap) {
  // An ungated anchor 25 m from the dead-reckoned position at the end of the GNSS gap: the models
  // are linear in position, so the backward steps carry the correction into the gap (the guard
  // against another branch looks at heading, speed and radial acceleration only).
  const Scenario sc = l_walk();
  SimulationOptions so;
  so.seed = 2;
  std::vector<SimEpoch> walk = simulate(sc, so);
  size_t k = 0;
  while (k < walk.size() && walk[k].truth.distance_m < 178.0) ++k;
  ASSERT_LT(k + 1, walk.size());
  const LocalFrame frame(sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.height_m);
  const GeoPoint a = frame.to_geo(walk[k].truth.y_east_m, walk[k].truth.x_north_m + 25.0);
  walk[k].epoch.anchor = Anchor{a.lat_deg, a.lon_deg, std::nullopt, 1.0};
  const auto s = run_with_history(sc, walk);
  const StateLayout& L = s->layout();
  const auto sm = rts_smooth(s->history(), L, s->state_bounds());
  const FilterStep& before = s->history()[k - 1];
  ASSERT_NE(sm[k - 1].x, before.x_filt);  // no new run started at the anchor
  // The step before the anchor is pulled most of the way towards it.
  EXPECT_GT(sm[k - 1].x(L.x) - before.x_filt(L.x), 10.0);
}

TEST(Smoother, FixedSizePassesEqualTheEigenReferenceBitForBit) {
  // rts_smooth's fixed-size backward passes reproduce the Eigen expressions' order of operations:
  // every smoothed state and covariance equal, for every layout size that has a fixed-size pass
  // (11 to 14 states: both models, with and without the compass low-pass state and the
  // disturbance state, a gyroscope's rate bias), and with a backward run restarted by the guard.
  const Scenario sc = l_walk();
  SimulationOptions so;
  so.seed = 5;
  const auto walk = simulate(sc, so);
  std::vector<SessionOptions> variants;
  for (const MotionModelKind model : {MotionModelKind::causal, MotionModelKind::circular}) {
    for (const bool lag : {false, true}) {
      for (const bool disturbance : {false, true}) {
        SessionOptions o;
        o.origin = sc.origin;
        o.motion_model = model;
        o.model_compass_lag = lag;
        o.model_magnetic_disturbance = disturbance;
        variants.push_back(o);
      }
    }
  }
  SessionOptions gyro;
  gyro.origin = sc.origin;
  gyro.stochastic.compass[gyro.control_compass].gyroscope = true;
  gyro.stochastic.compass[gyro.control_compass].rate_bias_sigma_radps = 0.002;
  variants.push_back(gyro);
  std::set<int> sizes;
  for (const SessionOptions& o : variants) {
    const auto s = run_with_history(walk, o);
    const StateLayout& L = s->layout();
    sizes.insert(L.size);
    for (const bool spin : {false, true}) {
      std::vector<FilterStep> h = s->history();
      if (spin) h[50].x_pred(L.alpha) = wrap_angle_rad(h[50].x_pred(L.alpha) + kPi);
      const auto fast = rts_smooth(h, L, s->state_bounds());
      const auto ref = rts_smooth_reference(h, L, s->state_bounds());
      ASSERT_EQ(fast.size(), ref.size());
      for (size_t i = 0; i < fast.size(); ++i) {
        ASSERT_EQ(fast[i].x, ref[i].x) << "layout " << L.size << " step " << i;
        ASSERT_EQ(fast[i].P, ref[i].P) << "layout " << L.size << " step " << i;
      }
      if (spin) {
        EXPECT_EQ(fast[49].x, h[49].x_filt);  // the guard restarted the run there
      }
    }
  }
  EXPECT_EQ(sizes, (std::set<int>{11, 12, 13, 14}));
}
