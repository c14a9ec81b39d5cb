// The per-sensor updaters alone: a filter state and one reading in, the outcome (applied, gated,
// not offered), the flags and reasons, and the effect on x and P out.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "engine/ekf.hpp"
#include "engine/floor_tracker.hpp"
#include "engine/local_frame.hpp"
#include "engine/update_anchor.hpp"
#include "engine/update_compass.hpp"
#include "engine/update_floor.hpp"
#include "engine/update_gnss.hpp"
#include "engine/update_steps.hpp"
#include "engine/units.hpp"
#include "test_support.hpp"

using namespace wikaf::engine;

namespace {

/// A filter at the origin (testing::filter_at_origin), the position's variance as given.
Ekf make_filter(const StateLayout& s, double position_variance_m2 = 1.0) {
  return wikaf::engine::testing::filter_at_origin(s, position_variance_m2);
}

bool has_flag(const Estimate& e, const char* code) {
  return std::find(e.flags.begin(), e.flags.end(), code) != e.flags.end();
}

bool has_reason(const Estimate& e, const char* code, const char* rule) {
  return std::any_of(e.reasons.begin(), e.reasons.end(),
                     [&](const Reason& r) { return r.code == code && r.rule == rule; });
}

const StateLayout kCausal = StateLayout::for_model(MotionModelKind::causal);

}  // namespace

// --- anchor -------------------------------------------------------------------------------------

TEST(UpdateAnchor, AKnownPointPullsThePositionAndShrinksItsVariance) {
  Ekf f = make_filter(kCausal, 100.0);
  const LocalFrame frame(48.2, 16.37);
  const GeoPoint p = frame.to_geo(10.0, -4.0);
  const auto out = update_anchor(f, kCausal, frame, Anchor{p.lat_deg, p.lon_deg, std::nullopt, 1.0});
  ASSERT_TRUE(out);
  EXPECT_EQ(out->reading, "anchor");
  EXPECT_EQ(out->update, UpdateStatus::applied);
  EXPECT_TRUE(out->used);
  EXPECT_DOUBLE_EQ(out->sigma, 1.0);
  // R = sigma^2 / 2 per axis against a prior of 100 m^2: the anchor nearly wins.
  EXPECT_NEAR(f.x()(kCausal.y), 10.0 * 100.0 / 100.5, 1e-3);
  EXPECT_NEAR(f.x()(kCausal.x), -4.0 * 100.0 / 100.5, 1e-3);
  EXPECT_NEAR(f.P()(kCausal.y, kCausal.y), 100.0 * 0.5 / 100.5, 1e-3);
}

TEST(UpdateAnchor, AnAnchorWithoutASigmaIsNotUsed) {
  Ekf f = make_filter(kCausal, 100.0);
  const StateVector x0 = f.x();
  const StateMatrix P0 = f.P();
  const LocalFrame frame(48.2, 16.37);
  EXPECT_FALSE(update_anchor(f, kCausal, frame, Anchor{48.2001, 16.37, std::nullopt, 0.0}));
  EXPECT_EQ(f.x(), x0);
  EXPECT_EQ(f.P(), P0);
}

// --- GNSS ---------------------------------------------------------------------------------------

namespace {

constexpr double kAccuracyM = 3.0;
const ReadingDecision kGnssAccept{Verdict::accept, kAccuracyM / std::sqrt(2.0)};

GnssUpdate offer(GnssUpdater& u, Ekf& f, double t_s, double east_m, double north_m, SessionKnowledge& know,
                 Estimate& est, const ReadingDecision& d = kGnssAccept) {
  return u.update(f, kCausal, LocalFix{0, east_m, north_m, kAccuracyM}, d, GnssReceiverProfile{}, t_s, 0.999, know,
                  est);
}

}  // namespace

TEST(UpdateGnss, AFixThatAgreesIsAppliedAndRemembered) {
  Ekf f = make_filter(kCausal, 4.0);
  GnssUpdater u(5);
  SessionKnowledge know;
  know.consecutive_gnss_rejections[0] = 3;
  Estimate est;
  const GnssUpdate g = offer(u, f, 7.0, 1.0, 0.5, know, est);
  EXPECT_EQ(g.outcome.reading, "gnss[0]");
  EXPECT_EQ(g.outcome.update, UpdateStatus::applied);
  EXPECT_TRUE(g.outcome.used);
  EXPECT_EQ(g.escape_inflation_m2, 0.0);
  // The profile's error sigma for a 3 m fix: sqrt(3^2 / 2 - 0.3^2).
  ASSERT_TRUE(g.bias_sigma_m);
  EXPECT_NEAR(*g.bias_sigma_m, std::sqrt(4.5 - 0.09), 1e-12);
  EXPECT_GT(f.x()(kCausal.y), 0.5);
  EXPECT_LT(f.P()(kCausal.y, kCausal.y), 4.0);
  EXPECT_EQ(know.consecutive_gnss_rejections[0], 0);
  EXPECT_TRUE(know.last_accepted_fix[0].valid);
  EXPECT_EQ(know.last_accepted_fix[0].t_s, 7.0);
  EXPECT_EQ(know.last_fix[0].y_east_m, 1.0);
  EXPECT_TRUE(est.flags.empty());
}

TEST(UpdateGnss, AFixThePrefilterRejectedIsNotOfferedButCounted) {
  Ekf f = make_filter(kCausal, 4.0);
  const StateVector x0 = f.x();
  GnssUpdater u(5);
  SessionKnowledge know;
  Estimate est;
  const GnssUpdate g = offer(u, f, 1.0, 1.0, 0.5, know, est, ReadingDecision{Verdict::reject, 2.0});
  EXPECT_EQ(g.outcome.verdict, Verdict::reject);
  EXPECT_FALSE(g.outcome.update);
  EXPECT_FALSE(g.outcome.used);
  EXPECT_FALSE(g.bias_sigma_m);
  EXPECT_EQ(f.x(), x0);
  EXPECT_EQ(know.consecutive_gnss_rejections[0], 1);
  EXPECT_FALSE(know.last_accepted_fix[0].valid);
  EXPECT_TRUE(know.last_fix[0].valid);  // seen, though not used
}

TEST(UpdateGnss, AFarFixIsGatedWithItsReasonAndChangesNothing) {
  Ekf f = make_filter(kCausal, 1.0);
  const StateVector x0 = f.x();
  const StateMatrix P0 = f.P();
  GnssUpdater u(5);
  SessionKnowledge know;
  Estimate est;
  const GnssUpdate g = offer(u, f, 1.0, 60.0, 0.0, know, est);
  EXPECT_EQ(g.outcome.update, UpdateStatus::gated);
  EXPECT_FALSE(g.outcome.used);
  EXPECT_GT(g.outcome.test_statistic, chi2_quantile(2, 0.999));
  EXPECT_EQ(f.x(), x0);
  EXPECT_EQ(f.P(), P0);
  EXPECT_TRUE(has_flag(est, "GNSS_GATED"));
  EXPECT_TRUE(has_reason(est, "GNSS_GATED", "filter.innovation_gate"));
  EXPECT_FALSE(has_flag(est, "GNSS_GATE_ESCAPE"));
  EXPECT_EQ(know.consecutive_gnss_rejections[0], 1);
  EXPECT_EQ(u.gap_escape().consistent_refusals(0), 1);
}

TEST(UpdateGnss, AGatedFixsReasonPrintsItsTestStatisticWhateverItsSize) {
  for (const double north_m : {60.0, 6e6}) {  // a fix in radians lands thousands of km away
    Ekf f = make_filter(kCausal, 1.0);
    GnssUpdater u(5);
    SessionKnowledge know;
    Estimate est;
    const GnssUpdate g = offer(u, f, 1.0, north_m, 0.0, know, est);
    ASSERT_EQ(g.outcome.update, UpdateStatus::gated);
    const auto reason =
        std::find_if(est.reasons.begin(), est.reasons.end(), [](const Reason& r) { return r.code == "GNSS_GATED"; });
    ASSERT_NE(reason, est.reasons.end());
    const auto at = reason->text.find("innovation test ");
    ASSERT_NE(at, std::string::npos) << reason->text;
    const double printed = std::strtod(reason->text.c_str() + at + 16, nullptr);
    EXPECT_NEAR(printed / g.outcome.test_statistic, 1.0, 5e-3) << reason->text;
  }
}

TEST(UpdateGnss, FiveRefusedFixesThatAgreeReopenThePosition) {
  Ekf f = make_filter(kCausal, 1.0);
  GnssUpdater u(5);
  SessionKnowledge know;
  for (int t = 1; t <= 4; ++t) {
    Estimate est;
    const GnssUpdate g = offer(u, f, t, 60.0, 0.0, know, est);
    EXPECT_EQ(g.outcome.update, UpdateStatus::gated) << "t=" << t;
    EXPECT_FALSE(has_flag(est, "GNSS_GATE_ESCAPE")) << "t=" << t;
    EXPECT_EQ(u.gap_escape().consistent_refusals(0), t);
  }
  EXPECT_NEAR(f.x()(kCausal.y), 0.0, 1e-12);
  Estimate est;
  const GnssUpdate g = offer(u, f, 5.0, 60.0, 0.0, know, est);
  EXPECT_TRUE(has_flag(est, "GNSS_GATE_ESCAPE"));
  EXPECT_TRUE(has_reason(est, "GNSS_GATE_ESCAPE", "filter.gap_escape"));
  EXPECT_FALSE(has_flag(est, "GNSS_GATED"));  // the second try passed
  EXPECT_EQ(g.outcome.update, UpdateStatus::applied);
  EXPECT_TRUE(g.outcome.used);
  // The position was re-opened by the squared innovation (60^2 m^2) and follows the fix.
  EXPECT_NEAR(g.escape_inflation_m2, 3600.0, 1e-6);
  EXPECT_NEAR(f.x()(kCausal.y), 60.0, 1.0);
  EXPECT_EQ(u.gap_escape().consistent_refusals(0), 0);
  EXPECT_EQ(know.consecutive_gnss_rejections[0], 0);
}

TEST(UpdateGnss, IsolatedJumpsInDifferentDirectionsDoNotEscape) {
  Ekf f = make_filter(kCausal, 1.0);
  const StateVector x0 = f.x();
  GnssUpdater u(5);
  SessionKnowledge know;
  for (int t = 1; t <= 12; ++t) {
    const double a = t * 2.4;
    Estimate est;
    const GnssUpdate g = offer(u, f, t, 40.0 * std::sin(a), 40.0 * std::cos(a), know, est);
    EXPECT_EQ(g.outcome.update, UpdateStatus::gated) << "t=" << t;
    EXPECT_FALSE(has_flag(est, "GNSS_GATE_ESCAPE")) << "t=" << t;
    EXPECT_EQ(u.gap_escape().consistent_refusals(0), 1) << "t=" << t;
  }
  EXPECT_EQ(f.x(), x0);
  EXPECT_EQ(know.consecutive_gnss_rejections[0], 12);
}

TEST(GapEscape, AgreementNeedsCloseInnovationsAndAShortGap) {
  GapEscape e(5);
  const double white2 = 0.09;  // tolerance 3 sqrt(2) 0.3 + 0.3 gap + 1 = 2.57 m at a 1 s gap
  EXPECT_FALSE(e.refused(0, 1.0, 60.0, 0.0, white2));
  EXPECT_FALSE(e.refused(0, 2.0, 62.0, 0.0, white2));  // 2 m apart: agrees
  EXPECT_EQ(e.consistent_refusals(0), 2);
  EXPECT_FALSE(e.refused(0, 3.0, 65.0, 0.0, white2));  // 3 m apart: starts again
  EXPECT_EQ(e.consistent_refusals(0), 1);
  EXPECT_FALSE(e.refused(0, 34.0, 65.0, 0.0, white2));  // the same, but 31 s later: too old
  EXPECT_EQ(e.consistent_refusals(0), 1);
  EXPECT_EQ(e.consistent_refusals(1), 0);  // per receiver
  for (int t = 35; t <= 37; ++t) EXPECT_FALSE(e.refused(0, t, 65.0, 0.0, white2));
  EXPECT_TRUE(e.refused(0, 38.0, 65.0, 0.0, white2));  // the fifth in a row
  e.applied(0);
  EXPECT_EQ(e.consistent_refusals(0), 0);
  EXPECT_FALSE(e.refused(0, 39.0, 65.0, 0.0, white2));  // an applied fix breaks the row
}

// --- compass ------------------------------------------------------------------------------------

TEST(UpdateCompass, AReadingPullsTheHeading) {
  Ekf f = make_filter(kCausal);
  Estimate est;
  const ReadingOutcome out = update_compass(f, kCausal, CompassReading{0, 0.1, std::nullopt},
                                            ReadingDecision{Verdict::accept, 0.1}, 0.999, est);
  EXPECT_EQ(out.reading, "compass[0]");
  EXPECT_EQ(out.update, UpdateStatus::applied);
  EXPECT_TRUE(out.used);
  // Heading and offset (both variance 0.01) share the 0.1 rad against R = 0.01.
  EXPECT_NEAR(f.x()(kCausal.alpha), 0.1 / 3.0, 1e-9);
  EXPECT_NEAR(f.x()(kCausal.offset[0]), 0.1 / 3.0, 1e-9);
  EXPECT_LT(f.P()(kCausal.alpha, kCausal.alpha), 0.01);
  EXPECT_TRUE(est.flags.empty());
}

TEST(UpdateCompass, AnInnovationIsWrappedToTheShortWayRound) {
  Ekf f = make_filter(kCausal);
  Estimate est;
  // 2 pi - 0.1 is 0.1 rad to the left of heading 0.
  update_compass(f, kCausal, CompassReading{0, 2 * kPi - 0.1, std::nullopt}, ReadingDecision{Verdict::accept, 0.1},
                 0.999, est);
  EXPECT_NEAR(f.x()(kCausal.alpha), -0.1 / 3.0, 1e-9);
}

TEST(UpdateCompass, AFarReadingIsGatedAndARejectedOneNotOffered) {
  Ekf f = make_filter(kCausal);
  const StateVector x0 = f.x();
  Estimate est;
  const ReadingOutcome gated = update_compass(f, kCausal, CompassReading{1, 2.0, std::nullopt},
                                              ReadingDecision{Verdict::accept, 0.05}, 0.999, est);
  EXPECT_EQ(gated.update, UpdateStatus::gated);
  EXPECT_FALSE(gated.used);
  EXPECT_TRUE(has_flag(est, "COMPASS_GATED"));
  EXPECT_EQ(f.x(), x0);
  // Without a gate the same reading is applied.
  Estimate ungated_est;
  Ekf g = make_filter(kCausal);
  EXPECT_EQ(update_compass(g, kCausal, CompassReading{1, 2.0, std::nullopt}, ReadingDecision{Verdict::accept, 0.05},
                           0.0, ungated_est)
                .update,
            UpdateStatus::applied);
  Estimate est2;
  const ReadingOutcome rejected = update_compass(f, kCausal, CompassReading{0, 0.1, std::nullopt},
                                                 ReadingDecision{Verdict::reject, 0.1}, 0.999, est2);
  EXPECT_FALSE(rejected.update);
  EXPECT_FALSE(rejected.used);
  EXPECT_EQ(f.x(), x0);
}

// --- steps --------------------------------------------------------------------------------------

TEST(UpdateSteps, AStepCountMeasuresTheStepSpeed) {
  Ekf f = make_filter(kCausal);
  f.inflate(kCausal.v, 0.99);  // step speed prior 1 (m/s)^2
  const StepsUpdateOptions o{0.72, 0.02, 0.999};
  // 4 steps of 0.5 m over 2 s: 1 m/s.
  const ReadingOutcome out =
      update_steps(f, kCausal, StepsReading{4, 2.0, 0.5}, ReadingDecision{Verdict::accept, 0.01}, Situation{}, o);
  EXPECT_EQ(out.reading, "steps");
  EXPECT_EQ(out.update, UpdateStatus::applied);
  EXPECT_TRUE(out.used);
  EXPECT_NEAR(f.x()(kCausal.v), 1.0 / 1.0001, 1e-9);  // R 1e-4
  // Without the device's step length the profile's is used: 0.72 m x 4 / 2 s.
  Ekf g = make_filter(kCausal);
  g.inflate(kCausal.v, 0.99);
  update_steps(g, kCausal, StepsReading{4, 2.0, std::nullopt}, ReadingDecision{Verdict::accept, 0.01}, Situation{}, o);
  EXPECT_NEAR(g.x()(kCausal.v), 1.44 / 1.0001, 1e-9);
  // A speed the filter cannot believe is gated: 10 m/s against a prior of 0.1 m/s.
  Ekf h = make_filter(kCausal);
  const ReadingOutcome gated =
      update_steps(h, kCausal, StepsReading{20, 1.0, 0.5}, ReadingDecision{Verdict::accept, 0.01}, Situation{}, o);
  EXPECT_EQ(gated.update, UpdateStatus::gated);
  EXPECT_EQ(h.x()(kCausal.v), 0.0);
}

TEST(UpdateSteps, OnStairsAStepIsOneGoingAndTheScaleIsHeld) {
  Ekf f = make_filter(kCausal);
  f.inflate(kCausal.v, 0.99);  // step speed prior 1 (m/s)^2
  StateVector x = f.x();
  x(kCausal.scale) = 0.9;
  StateMatrix P = f.P();
  P(kCausal.scale, kCausal.scale) = 0.01;
  P(kCausal.v, kCausal.scale) = P(kCausal.scale, kCausal.v) = -0.02;  // as GNSS updates leave it
  f.reset(kCausal, x, P);
  const StepsUpdateOptions o{0.72, 0.02, 0.999, 0.28, 0.03};
  Situation stairs;
  stairs.vertical = Vertical::stairs;
  // 4 steps over 2 s on stairs: 4 x 0.28 m / 2 s = 0.56 m/s walked, whatever the 0.7 m step length.
  const ReadingOutcome out =
      update_steps(f, kCausal, StepsReading{4, 2.0, 0.7}, ReadingDecision{Verdict::accept, 0.01}, stairs, o);
  EXPECT_EQ(out.update, UpdateStatus::applied);
  EXPECT_NEAR(f.x()(kCausal.scale) * f.x()(kCausal.v), 0.56, 0.01);
  EXPECT_EQ(f.x()(kCausal.scale), 0.9);  // held, although it is correlated with the speed
  EXPECT_EQ(f.P()(kCausal.scale, kCausal.scale), 0.01);
  // The same count on the level measures the step speed with the step length: 1.4 m/s.
  Ekf g = make_filter(kCausal);
  g.inflate(kCausal.v, 0.99);
  update_steps(g, kCausal, StepsReading{4, 2.0, 0.7}, ReadingDecision{Verdict::accept, 0.01}, Situation{}, o);
  EXPECT_NEAR(g.x()(kCausal.v), 1.4, 0.01);
}

TEST(UpdateSteps, StandingStillHoldsTheSpeedAndTheTurnRate) {
  const StateLayout circular = StateLayout::for_model(MotionModelKind::circular);
  StateVector x = StateVector::Zero(circular.size);
  x(circular.scale) = 1.0;
  x(circular.v) = 0.8;
  x(circular.ar) = 0.3;
  Ekf f;
  f.reset(circular, x, StateMatrix::Identity(circular.size, circular.size) * 0.01);
  // Standing still, the prefilter's sigma does not matter: v = 0 (and a_r = 0), no gate.
  const ReadingOutcome out =
      update_steps(f, circular, StepsReading{0, 1.0, std::nullopt}, ReadingDecision{Verdict::accept, 0.0},
                   Situation{.standstill = true}, StepsUpdateOptions{});
  EXPECT_EQ(out.update, UpdateStatus::applied);
  EXPECT_NEAR(f.x()(circular.v), 0.0, 0.8 * 0.05);
  EXPECT_NEAR(f.x()(circular.ar), 0.3 * 0.0025 / 0.0125, 1e-9);  // R 0.05^2 against a prior of 0.01
}

TEST(UpdateSteps, ARejectedCountOrOneWithoutASigmaChangesNothing) {
  Ekf f = make_filter(kCausal);
  const StateVector x0 = f.x();
  const ReadingOutcome rejected = update_steps(
      f, kCausal, StepsReading{4, 2.0, 0.5}, ReadingDecision{Verdict::reject, 0.01}, Situation{}, StepsUpdateOptions{});
  EXPECT_FALSE(rejected.update);
  EXPECT_FALSE(rejected.used);
  const ReadingOutcome no_sigma = update_steps(
      f, kCausal, StepsReading{4, 2.0, 0.5}, ReadingDecision{Verdict::accept, 0.0}, Situation{}, StepsUpdateOptions{});
  EXPECT_FALSE(no_sigma.used);
  EXPECT_NE(no_sigma.update, UpdateStatus::applied);
  EXPECT_EQ(f.x(), x0);
}

// --- floor --------------------------------------------------------------------------------------

namespace {

Epoch pressure_epoch(double t_s, double pressure_hpa, std::optional<int> known_floor = std::nullopt) {
  Epoch e;
  e.t_s = t_s;
  e.pressure.push_back(PressureReading{0, pressure_hpa, std::nullopt});
  if (known_floor) e.anchor = Anchor{48.2, 16.37, known_floor, 1.0};
  return e;
}

PrefilterOutput barometer_verdict(Verdict v = Verdict::accept) {
  PrefilterOutput out;
  out.pressure[0] = {v, 0.1};
  return out;
}

}  // namespace

TEST(UpdateFloor, AnAnchorsFloorSetsTheFloorWithoutAFloorChange) {
  FloorTracker tracker;
  SessionKnowledge know;
  Estimate est;
  const FloorEstimate fe = update_floor(tracker, pressure_epoch(0.0, 1000.0, 2), barometer_verdict(), know, est);
  ASSERT_TRUE(fe.transition);
  EXPECT_TRUE(fe.transition->by_anchor);
  EXPECT_EQ(est.floor, 2);
  ASSERT_TRUE(est.height_m);
  EXPECT_NEAR(*est.height_m, 6.0, 1e-9);  // the default 3 m a floor
  EXPECT_GT(est.floor_probability, 0.9);
  EXPECT_FALSE(has_flag(est, "FLOOR_CHANGE"));
  ASSERT_TRUE(know.reference_pressure_hpa);
  EXPECT_NEAR(*know.reference_pressure_hpa, 1000.0, 1e-6);
}

TEST(UpdateFloor, AClimbSeenByTheBarometerIsAFloorChange) {
  FloorTracker tracker;
  SessionKnowledge know;
  Estimate start;
  update_floor(tracker, pressure_epoch(0.0, 1000.0, 0), barometer_verdict(), know, start);
  // About 0.12 hPa a metre: 3 m up, held.
  bool changed = false;
  Estimate est;
  for (int t = 1; t <= 20 && !changed; ++t) {
    est = Estimate{};
    update_floor(tracker, pressure_epoch(t, 1000.0 - 0.36), barometer_verdict(), know, est);
    changed = has_flag(est, "FLOOR_CHANGE");
  }
  ASSERT_TRUE(changed);
  EXPECT_TRUE(has_reason(est, "FLOOR_CHANGE", "floor_tracker.transition"));
  EXPECT_EQ(est.floor, 1);
  ASSERT_TRUE(know.reference_pressure_hpa);
  EXPECT_LT(*know.reference_pressure_hpa, 1000.0 - 0.3);  // the new floor's pressure
}

TEST(UpdateFloor, ARejectedReadingLeavesTheEstimateWithoutAHeight) {
  FloorTracker tracker;
  SessionKnowledge know;
  Estimate est;
  const FloorEstimate fe =
      update_floor(tracker, pressure_epoch(0.0, 1000.0), barometer_verdict(Verdict::reject), know, est);
  EXPECT_FALSE(fe.valid);
  EXPECT_FALSE(est.height_m);
  EXPECT_FALSE(est.floor);
  EXPECT_FALSE(know.reference_pressure_hpa);
}
