#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "sim/ideal_filter.hpp"
#include "sim/evaluation.hpp"

using namespace wikaf::engine;

namespace {

/// A walk north at 1.3 m/s, one fix of receiver A an epoch with the given error (east, north).
/// Receiver A's error is white only (its sigma is all white part), receiver B delivers nothing.
struct StraightWalk {
  Scenario scenario;
  std::vector<SimEpoch> walk;
  std::vector<std::array<double, 2>> seen_m;  ///< the errors as the local frame gives them back
};

StraightWalk straight_walk(const std::vector<std::array<double, 2>>& errors_m) {
  StraightWalk w;
  w.scenario.origin = {48.2, 16.37, 180.0};
  w.scenario.gnss[static_cast<int>(GnssClass::good)][0] = {0.5 * std::sqrt(2.0), 40, 1.0, 0.0, 0.0, 0.5};
  const LocalFrame frame(48.2, 16.37, 180.0);
  for (size_t k = 0; k < errors_m.size(); ++k) {
    SimEpoch se;
    se.truth.t_s = se.epoch.t_s = static_cast<double>(k);
    se.truth.x_north_m = se.truth.distance_m = 1.3 * static_cast<double>(k);
    se.truth.gnss_class = GnssClass::good;
    se.truth.gnss_delivered[0] = true;
    const GeoPoint g = frame.to_geo(errors_m[k][0], se.truth.x_north_m + errors_m[k][1]);
    GnssFix f;
    f.receiver = 0;
    f.lat_deg = g.lat_deg;
    f.lon_deg = g.lon_deg;
    f.accuracy_m = 0.7;
    se.epoch.gnss.push_back(f);
    const LocalPoint p = frame.to_local(g.lat_deg, g.lon_deg);
    w.seen_m.push_back({p.y_east_m - se.truth.y_east_m, p.x_north_m - se.truth.x_north_m});
    w.walk.push_back(se);
  }
  return w;
}

/// The ideal filter's horizontal errors, m.
std::vector<double> ideal_errors_m(const Scenario& sc, const std::vector<SimEpoch>& walk, const IdealFilterOptions& o) {
  std::vector<double> out;
  for (const IdealFilterEpoch& e : run_ideal_filter(sc, walk, o)) out.push_back(e.error_m());
  return out;
}

}  // namespace

// With white fix errors and the path known exactly, the best causal estimate of a fixed offset
// is the running mean of the fixes: the ideal filter's error is the mean of the errors so far.
TEST(IdealFilter, WithThePathKnownItIsTheRunningMeanOfWhiteFixes) {
  std::vector<std::array<double, 2>> e;
  for (int k = 0; k < 12; ++k) e.push_back({0.4 * std::sin(1.7 * k), 0.3 * std::cos(0.9 * k) + 0.1});
  const StraightWalk w = straight_walk(e);
  const std::vector<double> err = ideal_errors_m(w.scenario, w.walk, {0.0, 0.0});
  ASSERT_EQ(err.size(), e.size());
  double se = 0, sn = 0;
  for (size_t k = 0; k < e.size(); ++k) {
    se += w.seen_m[k][0], sn += w.seen_m[k][1];
    const double n = static_cast<double>(k + 1);
    EXPECT_NEAR(err[k], std::hypot(se / n, sn / n), 1e-4) << "epoch " << k;
  }
}

// A path whose steps are 3 % too long (along the walk), or turned by 0.03 rad (across it), runs
// away from exact fixes in proportion to the distance walked. With the scale, or the heading,
// unknown a priori the ideal filter learns the error from the fixes; with both held known it trusts the
// path, and the estimate lags the fixes by half the run-away.
TEST(IdealFilter, ScaleAndHeadingPriorsLearnTheErrorsOfThePath) {
  const StraightWalk w = straight_walk(std::vector<std::array<double, 2>>(30, {0.0, 0.0}));
  const double run_away = 0.03 * 1.3 * 29;
  for (const bool along : {true, false}) {
    IdealFilterOptions held{0.0, 0.0};
    held.scale_error = along ? 0.03 : 0.0;
    held.heading_error_rad = along ? 0.0 : 0.03;
    const double known = ideal_errors_m(w.scenario, w.walk, held).back();
    EXPECT_NEAR(known, run_away / 2.0, 0.03 * run_away) << (along ? "along" : "across");
    IdealFilterOptions learn = held;
    (along ? learn.scale_sigma : learn.heading_sigma_rad) = 0.1;
    EXPECT_LT(ideal_errors_m(w.scenario, w.walk, learn).back(), 0.05 * known) << (along ? "along" : "across");
    // The other unknown does not explain it.
    IdealFilterOptions other = held;
    (along ? other.heading_sigma_rad : other.scale_sigma) = 0.1;
    EXPECT_NEAR(ideal_errors_m(w.scenario, w.walk, other).back(), known, 0.02 * known) << (along ? "along" : "across");
  }
}

// No fix yet: no estimate. A jump the simulator injected is left out.
TEST(IdealFilter, StartsWithTheFirstFixAndLeavesOutInjectedJumps) {
  std::vector<std::array<double, 2>> e;
  for (int k = 0; k < 6; ++k) e.push_back({0.2 + 0.05 * k, -0.1});
  StraightWalk w = straight_walk(e);
  w.walk[0].epoch.gnss.clear();
  const GeoPoint far = LocalFrame(48.2, 16.37, 180.0).to_geo(20.0, w.walk[3].truth.x_north_m);
  w.walk[3].epoch.gnss[0].lat_deg = far.lat_deg, w.walk[3].epoch.gnss[0].lon_deg = far.lon_deg;
  w.walk[3].truth.gnss_outlier_m[0] = 20.0;
  const std::vector<double> err = ideal_errors_m(w.scenario, w.walk, {0.0, 0.0});
  EXPECT_TRUE(std::isnan(err[0]));
  EXPECT_NEAR(err[1], std::hypot(w.seen_m[1][0], w.seen_m[1][1]), 1e-6);
  double se = 0, sn = 0;
  for (const int k : {1, 2, 4, 5}) se += w.seen_m[k][0], sn += w.seen_m[k][1];
  EXPECT_NEAR(err[5], std::hypot(se / 4, sn / 4), 1e-6);
}

// The session's priors: its scale sigma (0 when the scale is held) and the compasses' offset
// sigmas combined.
TEST(IdealFilter, OptionsComeFromTheSessionsPriors) {
  SessionOptions s;
  const IdealFilterOptions o = ideal_filter_options(s);
  EXPECT_DOUBLE_EQ(o.scale_sigma, s.stochastic.steps.scale_sigma);
  const double a = s.stochastic.compass[0].offset_sigma_rad, b = s.stochastic.compass[1].offset_sigma_rad;
  EXPECT_NEAR(o.heading_sigma_rad, a * b / std::hypot(a, b), 1e-12);
  s.estimate_step_scale = false;
  EXPECT_EQ(ideal_filter_options(s).scale_sigma, 0.0);
}

// The filter is consistent with the simulator: on walks through every GNSS class (each with its
// own sigma and tau for each receiver, and a gap), with the path's scale and heading errors drawn
// from the priors the filter allows for, the mean NEES of its position (2 dof) is 2. A filter
// that ignored the class changes, the Gauss-Markov part, receiver B's own noise or the path's
// errors would not be.
TEST(IdealFilter, IsConsistentWithTheSimulatorThroughEveryClass) {
  Scenario sc;
  sc.origin = {48.2, 16.37, 180.0};
  sc.route = {{"north",
               0,
               240,
               {{60, GnssClass::very_good}, {130, GnssClass::good}, {190, GnssClass::little}, {240, GnssClass::none}}},
              {"east", 120, 240, {{30, GnssClass::none}, {120, GnssClass::good}}}};
  const int vg = static_cast<int>(GnssClass::very_good), g = static_cast<int>(GnssClass::good),
            li = static_cast<int>(GnssClass::little);
  sc.gnss[vg] = {GnssBehaviour{1.3, 60, 1.0, 0, 0, 0.3}, GnssBehaviour{4.0, 30, 0.95, 0, 0, 2.5}};
  sc.gnss[g] = {GnssBehaviour{2.5, 40, 0.95, 0, 0, 0.3}, GnssBehaviour{7.0, 20, 0.7, 0, 0, 2.5}};
  sc.gnss[li] = {GnssBehaviour{5.0, 20, 0.4, 0, 0, 0.3}, GnssBehaviour{10.0, 10, 0.15, 0, 0, 2.5}};
  std::mt19937_64 rng(7);
  std::normal_distribution<double> unit(0.0, 1.0);
  double nees_sum = 0.0;
  long n = 0;
  for (int seed = 1; seed <= 200; ++seed) {
    SimulationOptions so;
    so.seed = static_cast<std::uint64_t>(seed);
    const std::vector<SimEpoch> walk = simulate(sc, so);
    IdealFilterOptions o{0.10, 0.06};
    o.scale_error = o.scale_sigma * unit(rng);
    o.heading_error_rad = o.heading_sigma_rad * unit(rng);
    for (const IdealFilterEpoch& e : run_ideal_filter(sc, walk, o)) {
      if (!std::isfinite(e.error_east_m)) continue;
      const double det = e.cov_ee_m2 * e.cov_nn_m2 - e.cov_en_m2 * e.cov_en_m2;
      ASSERT_GT(det, 0.0);
      nees_sum += (e.cov_nn_m2 * e.error_east_m * e.error_east_m - 2 * e.cov_en_m2 * e.error_east_m * e.error_north_m +
                   e.cov_ee_m2 * e.error_north_m * e.error_north_m) /
                  det;
      ++n;
    }
  }
  ASSERT_GT(n, 200 * 250);
  EXPECT_NEAR(nees_sum / static_cast<double>(n), 2.0, 0.15);
}
