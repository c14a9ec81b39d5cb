// Filter integrity, property tests: random and adversarial epoch sequences (random jumps, extreme
// values within the decoder's ranges, long gaps, time jitter and repeats, compass flips, repeated
// anchors, step counters running backwards) through engine::Session for both motion models. After
// every epoch: no NaN or infinity in the estimate, the state or the covariance, and positive
// variances; and, strictly, that the covariance and the 2x2 position covariance of each estimate
// are symmetric and positive definite (StrictCovarianceIntegrity).
// A diverged filter resets itself and says so (flag FILTER_RESET), and a later fix starts it
// again. Fixed seeds, so a failure names its seed and epoch.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>

#include "engine/prefilter.hpp"
#include "engine/session.hpp"
#include "engine/units.hpp"

namespace wikaf::engine {
namespace {

bool has_flag(const Estimate& e, const std::string& f) {
  return std::find(e.flags.begin(), e.flags.end(), f) != e.flags.end();
}

/// Strict: the covariance is exactly symmetric and positive definite (Cholesky succeeds, no
/// eigenvalue below rounding). It found two engine bugs, fixed in engine/ekf.cpp: Ekf::predict and
/// Ekf::update symmetrised with P = 0.5 * (P + P.transpose()), which aliases in Eigen (NDEBUG) and
/// left a quarter of the asymmetry; and Ekf::check looked at the diagonal only, so a covariance that
/// had lost definiteness (after cancellation in the Joseph form, at the decoder's extreme accuracies
/// and gaps) was kept instead of resetting the filter. Not strict: finite everything, positive
/// variances.
bool g_strict = false;

/// The properties that must hold after every epoch; "" if they do, else what broke.
std::string check(const Session& s, const Estimate& e) {
  const double values[] = {e.lat_deg,           e.lon_deg,
                           e.y_east_m,          e.x_north_m,
                           e.cov_yy_m2,         e.cov_yx_m2,
                           e.cov_xx_m2,         e.sigma_m,
                           e.heading_rad,       e.heading_sigma_rad,
                           e.speed_mps,         e.speed_sigma_mps,
                           e.floor_probability, e.height_m.value_or(0.0)};
  for (double v : values)
    if (!std::isfinite(v)) return "a non-finite value in the estimate";
  if (e.valid && !(e.sigma_m > 0)) return "a valid estimate without a positive sigma";
  if (e.valid && !(e.cov_yy_m2 > 0 && e.cov_xx_m2 > 0)) return "a valid estimate without positive position variances";
  if (g_strict && e.valid && !(e.cov_yy_m2 * e.cov_xx_m2 - e.cov_yx_m2 * e.cov_yx_m2 > 0))
    return "the position covariance of the estimate is not positive definite";  // today: causal seed 1003 epoch 292
  const Ekf& f = s.filter();
  if (!f.initialised()) return e.valid ? "a valid estimate from an uninitialised filter" : "";
  if (!f.x().allFinite()) return "a non-finite state";
  const StateMatrix& P = f.P();
  if (!P.allFinite()) return "a non-finite covariance";
  if (!(P.diagonal().minCoeff() > 0)) return "a non-positive variance";
  if (!g_strict) return "";
  const double scale = std::max(1.0, P.cwiseAbs().maxCoeff());
  const double asymmetry = (P - P.transpose()).cwiseAbs().maxCoeff();
  if (asymmetry > 0.0)  // today: up to 4e-4 of the largest element (causal, seed 1002, epoch 1)
    return "an asymmetric covariance (" + std::to_string(asymmetry) + " of " + std::to_string(scale) + ")";
  const Eigen::MatrixXd Pd = P;
  if (Eigen::LLT<Eigen::MatrixXd>(Pd).info() != Eigen::Success)
    return "a covariance that is not positive definite (Cholesky fails)";
  // Rounding: extreme but valid inputs (a fix with accuracy_m = 1e6) give condition numbers near 1e16.
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(Pd, Eigen::EigenvaluesOnly);
  if (!(eig.eigenvalues().minCoeff() > -1e-12 * eig.eigenvalues().maxCoeff()))
    return "a covariance with a negative eigenvalue (" + std::to_string(eig.eigenvalues().minCoeff()) + ")";
  return "";
}

/// Adversarial epochs: every value within the decoder's ranges (server/codec/json_codec.cpp), but as
/// hostile as those ranges allow.
class EpochGenerator {
 public:
  explicit EpochGenerator(std::uint64_t seed) : rng_(seed) {}

  Epoch next() {
    Epoch e;
    // Time: mostly 0.2..2 s steps with jitter; sometimes a repeat (dt = 0), a long gap, a huge
    // jump, or a step backwards (refused by the session, which must change nothing).
    const double r = u(0, 1);
    bool back = false;
    if (r < 0.05)
      t_s_ += 0;
    else if (r < 0.08)
      t_s_ += u(600, 86400);
    else if (r < 0.085)
      t_s_ += u(1e6, 1e9);
    else if (r < 0.10)
      back = true;
    else if (r < 0.11)
      t_s_ += 1e-9;
    else
      t_s_ += u(0.2, 2.0) + u(-0.05, 0.05);
    t_s_ = std::clamp(t_s_, -1e12, 1e12);
    e.t_s = back ? t_s_ - u(0.1, 100) : t_s_;  // a step back in time, once
    e.seq = seq_++;
    // Position: a walk near the origin with random jumps, sometimes anywhere on earth, the poles
    // and the antimeridian included.
    if (u(0, 1) < 0.03) lat_ = u(-90, 90), lon_ = u(-180, 180);
    if (u(0, 1) < 0.02) lat_ = u(0, 1) < 0.5 ? 90.0 : -90.0;
    if (u(0, 1) < 0.02) lon_ = u(0, 1) < 0.5 ? 180.0 : -180.0;
    if (u(0, 1) < 0.05) lat_ += u(-0.05, 0.05), lon_ += u(-0.05, 0.05);  // kilometre jumps
    lat_ = std::clamp(lat_ + u(-1e-5, 1e-5), -90.0, 90.0);
    lon_ = std::clamp(lon_ + u(-1e-5, 1e-5), -180.0, 180.0);
    for (int rx = 0; rx < kSensorSlots; ++rx) {
      if (u(0, 1) < 0.35) continue;
      GnssFix f;
      f.receiver = rx;
      f.lat_deg = std::clamp(lat_ + u(-2e-5, 2e-5), -90.0, 90.0);
      f.lon_deg = std::clamp(lon_ + u(-2e-5, 2e-5), -180.0, 180.0);
      if (u(0, 1) < 0.7) f.accuracy_m = pick({0.0, 1e-9, 0.5, 2.0, 30.0, 1e4, 1e6, u(0, 50)});
      if (u(0, 1) < 0.5) f.height_m = pick({-1000.0, 0.0, 180.0, 1e5, u(0, 500)});
      if (u(0, 1) < 0.5) f.satellites = static_cast<int>(pick({0.0, 1.0, 4.0, 12.0, 1000.0}));
      if (u(0, 1) < 0.5) f.hdop = pick({0.0, 0.5, 1.0, 50.0, 1000.0});
      if (u(0, 1) < 0.4) f.speed_mps = pick({0.0, 1.3, 30.0, 1000.0, u(0, 3)});
      if (u(0, 1) < 0.4) f.course_rad = deg_to_rad(pick({-360.0, 0.0, 359.999, 360.0, u(-360, 360)}));
      e.gnss.push_back(f);
    }
    // Compasses: slow drift, 180 degree flips, full-range random readings, extreme fields.
    if (u(0, 1) < 0.05) heading_rad_ += kPi;
    heading_rad_ += u(-0.05, 0.05);
    for (int c = 0; c < kSensorSlots; ++c) {
      if (u(0, 1) < 0.2) continue;
      CompassReading cr;
      cr.sensor = c;
      cr.azimuth_rad =
          u(0, 1) < 0.1 ? wrap_angle_rad(deg_to_rad(u(-360, 360))) : wrap_angle_rad(heading_rad_ + u(-0.02, 0.02));
      if (u(0, 1) < 0.3) cr.field_ut = pick({0.0, 48.0, 10000.0, u(0, 200)});
      e.compass.push_back(cr);
    }
    for (int b = 0; b < kSensorSlots; ++b) {
      if (u(0, 1) < 0.5) continue;
      PressureReading p;
      p.sensor = b;
      p.pressure_hpa = u(0, 1) < 0.1 ? pick({100.0, 1200.0, u(100, 1200)}) : 990.0 + u(-0.5, 0.5);
      if (u(0, 1) < 0.3) p.temperature_c = pick({-90.0, 15.0, 70.0});
      e.pressure.push_back(p);
    }
    if (u(0, 1) < 0.8) {
      const double s = u(0, 1);
      if (s < 0.03)
        steps_ = 0;  // counter restarted
      else if (s < 0.05)
        steps_ = 1000000000000LL;  // the decoder's maximum
      else if (s < 0.07)
        steps_ = std::max<std::int64_t>(0, steps_ - 50);  // backwards
      else
        steps_ += static_cast<std::int64_t>(u(0, 4));
      StepReading st;
      st.count = steps_;
      if (u(0, 1) < 0.5) st.step_length_m = pick({0.05, 0.7, 3.0});
      e.steps = st;
    }
    // Anchors: rare, often the same point again, sometimes far away or with extreme sigmas.
    if (u(0, 1) < 0.04) {
      Anchor a;
      if (u(0, 1) < 0.6)
        a.lat_deg = anchor_lat_, a.lon_deg = anchor_lon_;
      else
        a.lat_deg = u(-90, 90), a.lon_deg = u(-180, 180);
      a.sigma_m = pick({0.01, 1.0, 1e5});
      if (u(0, 1) < 0.5) a.floor = static_cast<int>(pick({-200.0, 0.0, 3.0, 300.0}));
      e.anchor = a;
    }
    return e;
  }

 private:
  double u(double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng_); }
  double pick(std::initializer_list<double> v) {
    return *(v.begin() + std::uniform_int_distribution<std::size_t>(0, v.size() - 1)(rng_));
  }
  std::mt19937_64 rng_;
  double t_s_ = 0.0;
  std::int64_t seq_ = 0;
  double lat_ = 48.2, lon_ = 16.37;
  double anchor_lat_ = 48.2, anchor_lon_ = 16.37;
  double heading_rad_ = 0.3;
  std::int64_t steps_ = 0;
};

struct RunTotals {
  long long epochs = 0, valid = 0, resets = 0, backwards = 0;
};

void run_sequences(MotionModelKind model, int sequences, int length, RunTotals& total) {
  static const PassThroughPrefilter prefilter;
  for (int seq = 0; seq < sequences; ++seq) {
    SessionOptions o;
    o.motion_model = model;
    if (seq % 3 == 1) o.origin = GeoPoint{48.2, 16.37, 180.0};
    Session s(o, prefilter);
    EpochGenerator gen(1000 + static_cast<std::uint64_t>(seq));
    for (int i = 0; i < length; ++i) {
      const Epoch e = gen.next();
      const Estimate est = s.process(e);
      const std::string broken = check(s, est);
      ASSERT_EQ(broken, "") << to_string(model) << " seed " << 1000 + seq << " epoch " << i << " t_s " << e.t_s;
      ++total.epochs;
      total.valid += est.valid;
      total.backwards += has_flag(est, "TIME_BACKWARDS");
    }
    total.resets += s.resets();
  }
}

TEST(FilterIntegrity, AdversarialSequencesKeepTheFilterFiniteWithPositiveVariances) {
  const auto t0 = std::chrono::steady_clock::now();
  for (MotionModelKind model : {MotionModelKind::causal, MotionModelKind::circular}) {
    RunTotals total;
    run_sequences(model, 100, 300, total);
    std::printf(
        "[filter integrity] %s: %lld adversarial epochs, %lld valid estimates, %lld resets, %lld refused "
        "as time going backwards; no NaN or infinity, variances positive after every epoch\n",
        to_string(model), total.epochs, total.valid, total.resets, total.backwards);
    EXPECT_GT(total.valid, total.epochs / 4) << "the generator must let the filter run, not only refuse";
  }
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 10.0);
}

// Seed 1000, epoch 8 (causal) failed Cholesky before the engine/ekf.cpp fix.
TEST(FilterIntegrity, StrictCovarianceIntegrity) {
  g_strict = true;
  for (MotionModelKind model : {MotionModelKind::causal, MotionModelKind::circular}) {
    RunTotals total;
    run_sequences(model, 100, 300, total);
  }
  g_strict = false;
}

/// A plain walk: a fix every second, heading north at 1.3 m/s, compass and steps.
Epoch walk_epoch(double t_s, int k, bool with_fix, std::int64_t steps) {
  Epoch e;
  e.t_s = t_s;
  if (with_fix) {
    GnssFix f;
    f.lat_deg = 48.2 + 1.3 * k / 111000.0;  // k-th second of walking
    f.lon_deg = 16.37;
    f.accuracy_m = 2.0;
    e.gnss.push_back(f);
  }
  e.compass.push_back(CompassReading{0, 0.0, std::nullopt});
  e.steps = StepReading{steps, 0.7};
  return e;
}

TEST(FilterIntegrity, ADivergedSessionResetsItselfAndSaysSo) {
  static const PassThroughPrefilter prefilter;
  for (MotionModelKind model : {MotionModelKind::causal, MotionModelKind::circular}) {
    SCOPED_TRACE(to_string(model));
    SessionOptions o;
    o.motion_model = model;
    Session s(o, prefilter);
    std::int64_t steps = 0;
    double t = 0;
    for (; t < 20; t += 1) {
      const Estimate e = s.process(walk_epoch(t, static_cast<int>(t), true, steps += 2));
      ASSERT_EQ(check(s, e), "");
    }
    ASSERT_TRUE(s.filter().initialised());
    ASSERT_EQ(s.resets(), 0);
    // Months of dead reckoning without a fix: the position variance passes the filter's bound
    // (10 km 1-sigma), the filter has diverged.
    t += 1e7;
    const Estimate diverged = s.process(walk_epoch(t, 20, false, steps += 2));
    EXPECT_TRUE(has_flag(diverged, "FILTER_RESET")) << "flags of the diverged epoch";
    EXPECT_EQ(s.resets(), 1);
    EXPECT_FALSE(diverged.valid) << "no position is claimed after the reset";
    EXPECT_EQ(check(s, diverged), "");
    // The next fix starts the filter again.
    const Estimate again = s.process(walk_epoch(t + 1, 21, true, steps += 2));
    EXPECT_TRUE(again.valid);
    EXPECT_TRUE(has_flag(again, "FILTER_INITIALISED"));
    EXPECT_EQ(check(s, again), "");
    EXPECT_LT(again.sigma_m, 100.0);
    for (int i = 2; i < 10; ++i) {
      const Estimate e = s.process(walk_epoch(t + i, 20 + i, true, steps += 2));
      ASSERT_EQ(check(s, e), "");
      EXPECT_TRUE(e.valid);
      EXPECT_FALSE(has_flag(e, "FILTER_RESET"));
    }
    EXPECT_EQ(s.resets(), 1);
  }
}

}  // namespace
}  // namespace wikaf::engine

namespace wikaf::engine {
namespace {

// Either model with every optional state (both low-pass compasses, the magnetic disturbance, the
// gyroscope's rate bias) fits the fixed-capacity state vector.
TEST(StateLayoutCapacity, EveryOptionalStateFits) {
  const StateLayout causal = StateLayout::for_model(MotionModelKind::causal, {true, true}, true, true);
  const StateLayout circular = StateLayout::for_model(MotionModelKind::circular, {true, true}, true, true);
  EXPECT_EQ(causal.size, 15);
  EXPECT_EQ(circular.size, 15) << "the circular model has no rate-bias state";
  EXPECT_LE(causal.size, kMaxStates);
  EXPECT_LE(circular.size, kMaxStates);
  EXPECT_LT(causal.rate_bias, causal.size);
  EXPECT_EQ(circular.rate_bias, -1);
}

}  // namespace
}  // namespace wikaf::engine
