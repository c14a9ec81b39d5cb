#include "sim/evaluation.hpp"

#include <algorithm>
#include <cmath>
#include <map>

#include "engine/smoother.hpp"

namespace wikaf::engine {

namespace {

// Wilson-Hilferty approximation of the chi-square quantile (good to ~0.1 % for dof >= 10).
double chi2_quantile_wh(double dof, double z) {
  const double a = 2.0 / (9.0 * dof);
  const double c = 1.0 - a + z * std::sqrt(a);
  return dof * c * c * c;
}

const ReadingOutcome* find_reading(const Estimate& e, const std::string& name) {
  for (const ReadingOutcome& r : e.readings)
    if (r.reading == name) return &r;
  return nullptr;
}

// The readings the simulator disturbed on purpose, at or above a threshold: what the oracle
// rejects and what the counts call an outlier.
bool injected_jump(const SimTruth& t, int receiver, double threshold_m) {
  return t.gnss_outlier_m[receiver] >= threshold_m;
}
bool injected_disturbance(const SimTruth& t, int compass, double threshold_rad) {
  return std::abs(t.compass_disturbance_rad[compass]) >= threshold_rad;
}

void count(ReadingCounts& c, bool outlier, const ReadingOutcome* r) {
  if (!r) return;
  const bool gated = r->update && *r->update == UpdateStatus::gated;
  if (outlier) {
    ++c.outliers;
    if (r->verdict != Verdict::accept || gated) ++c.outliers_caught;
  } else {
    ++c.clean;
    if (r->verdict == Verdict::reject || gated)
      ++c.clean_rejected;
    else if (r->verdict == Verdict::downweight)
      ++c.clean_downweighted;
  }
}

}  // namespace

PrefilterOutput OraclePrefilter::assess(const PrefilterInput& in) const {
  PrefilterOutput out = default_decisions(in);
  if (!truth_) return out;
  for (int r = 0; r < kSensorSlots; ++r)
    if (injected_jump(*truth_, r, gnss_jump_m_)) out.gnss[r] = {Verdict::reject, 0.0};
  for (int c = 0; c < kSensorSlots; ++c)
    if (injected_disturbance(*truth_, c, compass_rad_)) out.compass[c] = {Verdict::reject, 0.0};
  return out;
}

IdealFilterOptions ideal_filter_options(const SessionOptions& session) {
  IdealFilterOptions o;
  o.scale_sigma = session.estimate_step_scale ? session.stochastic.steps.scale_sigma : 0.0;
  double information = 0.0;
  for (const CompassProfile& c : session.stochastic.compass)
    if (c.offset_sigma_rad > 0) information += 1.0 / (c.offset_sigma_rad * c.offset_sigma_rad);
  o.heading_sigma_rad = information > 0 ? 1.0 / std::sqrt(information) : 0.0;
  return o;
}

double horizontal_error_m(const Estimate& e, const SimTruth& t) {
  return std::hypot(e.y_east_m - t.y_east_m, e.x_north_m - t.x_north_m);
}

namespace {

/// One seed's walk through a session: the estimates, their smoothed counterparts and the ideal
/// causal filter's epochs (empty ones without the reference columns).
struct SeedRun {
  std::vector<SimEpoch> walk;
  std::vector<Estimate> estimates;
  SmoothedTrack smoothed;
  std::vector<IdealFilterEpoch> ideal;
  int resets = 0;
};

SeedRun run_seed(const Scenario& scenario, const Prefilter& prefilter, const ScenarioEvalOptions& opt,
                 const IdealFilterOptions& ideal_opt, int k) {
  SeedRun run;
  SimulationOptions so = opt.simulation;
  so.seed = opt.first_seed + static_cast<std::uint64_t>(k);
  run.walk = simulate(scenario, so);
  SessionOptions sopt = opt.session;
  sopt.keep_history = true;
  sopt.origin = scenario.origin;
  Session session(sopt, prefilter);
  run.estimates.reserve(run.walk.size());
  const auto* oracle = dynamic_cast<const OraclePrefilter*>(&prefilter);
  struct Unshow {
    const OraclePrefilter* o;
    ~Unshow() {
      if (o) o->show(nullptr);
    }
  } unshow{oracle};
  for (const SimEpoch& se : run.walk) {
    if (oracle) oracle->show(&se.truth);
    run.estimates.push_back(session.process(se.epoch));
  }
  run.resets = session.resets();
  run.smoothed = smoothed_estimates(session, run.estimates);
  run.ideal = opt.reference_columns ? run_ideal_filter(scenario, run.walk, ideal_opt)
                                    : std::vector<IdealFilterEpoch>(run.walk.size());
  return run;
}

/// The sums behind a scenario evaluation, added seed by seed and epoch by epoch.
class EvaluationSums {
 public:
  EvaluationSums(const Scenario& scenario, const ScenarioEvalOptions& opt)
      : scenario_(scenario),
        opt_(opt),
        nsec_(scenario.sections.size()),
        sec_sum_(nsec_, 0.0),
        sec_sum_s_(nsec_, 0.0),
        raw_sum_(nsec_, 0.0),
        ideal_sum_(nsec_, 0.0),
        sec_n_(nsec_, 0),
        raw_n_(nsec_, 0),
        ideal_n_(nsec_, 0),
        frame_(scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.height_m),
        corners_(corner_distances_m(scenario)) {}

  void add_seed(const SeedRun& run, ScenarioEvaluation& ev) {
    ev.resets += run.resets;
    if (nees_sum_.size() < run.walk.size()) nees_sum_.resize(run.walk.size(), 0.0), nees_n_.resize(run.walk.size(), 0);
    std::vector<double> corner_max(corners_.size(), 0.0);
    for (size_t i = 0; i < run.walk.size(); ++i) {
      add_references(run.walk[i], run.ideal[i]);
      const Estimate& e = run.estimates[i];
      if (!e.valid) continue;
      add_estimate(i, e, run.smoothed.smoothed[i] ? &run.smoothed.estimates[i] : nullptr, run.walk[i].truth, corner_max,
                   ev);
    }
    for (double m : corner_max) {
      corner_sum_ += m;
      ev.corner_cross_track_max_m = std::max(ev.corner_cross_track_max_m, m);
      ++corner_n_;
    }
  }

  void finish(ScenarioEvaluation& ev) const {
    for (size_t s = 0; s < nsec_; ++s) {
      SectionResult r;
      r.name = scenario_.sections[s].name;
      r.paper_gnss = scenario_.sections[s].paper_gnss;
      r.paper_rms_m = scenario_.sections[s].paper_rms_m;
      r.samples = sec_n_[s];
      r.rms_m = sec_n_[s] ? std::sqrt(sec_sum_[s] / sec_n_[s]) : NAN;
      r.smoothed_rms_m = sec_n_[s] ? std::sqrt(sec_sum_s_[s] / sec_n_[s]) : NAN;
      r.raw_gnss_a_rms_m = raw_n_[s] ? std::sqrt(raw_sum_[s] / raw_n_[s]) : NAN;
      r.ideal_rms_m = ideal_n_[s] ? std::sqrt(ideal_sum_[s] / ideal_n_[s]) : NAN;
      ev.sections.push_back(r);
    }
    ev.walk_rms_m = walk_n_ ? std::sqrt(walk_sum_ / walk_n_) : NAN;
    ev.walk_smoothed_rms_m = walk_n_ ? std::sqrt(walk_sum_s_ / walk_n_) : NAN;
    ev.mean_sigma_m = walk_n_ ? sigma_sum_ / walk_n_ : NAN;
    const double dof = 2.0 * opt_.seeds;
    ev.nees_band_low = chi2_quantile_wh(dof, -1.959964) / opt_.seeds;
    ev.nees_band_high = chi2_quantile_wh(dof, 1.959964) / opt_.seeds;
    double anees_sum = 0;
    int anees_n = 0, in_band = 0;
    for (size_t i = 0; i < nees_sum_.size(); ++i) {
      if (nees_n_[i] != opt_.seeds) continue;
      const double a = nees_sum_[i] / nees_n_[i];
      anees_sum += a;
      ++anees_n;
      if (a >= ev.nees_band_low && a <= ev.nees_band_high) ++in_band;
    }
    ev.anees = anees_n ? anees_sum / anees_n : NAN;
    ev.fraction_epochs_in_band = anees_n ? static_cast<double>(in_band) / anees_n : NAN;
    ev.corner_cross_track_mean_m = corner_n_ ? corner_sum_ / corner_n_ : NAN;
  }

 private:
  bool in_section(const SimTruth& t, size_t s) const {
    return t.distance_m >= scenario_.sections[s].from_m && t.distance_m <= scenario_.sections[s].to_m;
  }

  /// Receiver A's raw fixes and the ideal filter, per section.
  void add_references(const SimEpoch& se, const IdealFilterEpoch& ideal) {
    const SimTruth& t = se.truth;
    for (const GnssFix& g : se.epoch.gnss) {
      if (g.receiver != 0 || !opt_.reference_columns) continue;
      const LocalPoint p = frame_.to_local(g.lat_deg, g.lon_deg);
      const double e2 = std::pow(p.y_east_m - t.y_east_m, 2) + std::pow(p.x_north_m - t.x_north_m, 2);
      for (size_t s = 0; s < nsec_; ++s) {
        if (in_section(t, s)) raw_sum_[s] += e2, ++raw_n_[s];
      }
    }
    if (const double ie = ideal.error_m(); std::isfinite(ie)) {
      for (size_t s = 0; s < nsec_; ++s) {
        if (in_section(t, s)) ideal_sum_[s] += ie * ie, ++ideal_n_[s];
      }
    }
  }

  /// A valid estimate (and its smoothed state, if any) of epoch i against the truth: errors per
  /// section and walk, NEES, the cross-track error after corners, and the prefilter's catches.
  void add_estimate(size_t i, const Estimate& e, const Estimate* smoothed, const SimTruth& t,
                    std::vector<double>& corner_max, ScenarioEvaluation& ev) {
    const double err = horizontal_error_m(e, t);
    const double err_s = smoothed ? horizontal_error_m(*smoothed, t) : err;
    walk_sum_ += err * err;
    walk_sum_s_ += err_s * err_s;
    sigma_sum_ += e.sigma_m;
    ++walk_n_;
    for (size_t s = 0; s < nsec_; ++s) {
      if (in_section(t, s)) {
        sec_sum_[s] += err * err;
        sec_sum_s_[s] += err_s * err_s;
        ++sec_n_[s];
      }
    }
    // NEES of the horizontal position (2 dof).
    const double dy = e.y_east_m - t.y_east_m, dx = e.x_north_m - t.x_north_m;
    const double det = e.cov_yy_m2 * e.cov_xx_m2 - e.cov_yx_m2 * e.cov_yx_m2;
    if (det > 0) {
      nees_sum_[i] += (e.cov_xx_m2 * dy * dy - 2 * e.cov_yx_m2 * dy * dx + e.cov_yy_m2 * dx * dx) / det;
      ++nees_n_[i];
    }
    for (size_t c = 0; c < corners_.size(); ++c) {
      if (t.distance_m < corners_[c] || t.distance_m > corners_[c] + opt_.corner_window_m) continue;
      double y0, x0, h;
      int leg;
      route_point(scenario_, corners_[c] + 1e-6, y0, x0, h, leg);
      const double cross = std::abs((e.y_east_m - y0) * std::cos(h) - (e.x_north_m - x0) * std::sin(h));
      corner_max[c] = std::max(corner_max[c], cross);
    }
    for (int r = 0; r < kSensorSlots; ++r) {
      if (!t.gnss_delivered[r]) continue;
      count(ev.gnss, injected_jump(t, r, opt_.gnss_jump_threshold_m),
            find_reading(e, "gnss[" + std::to_string(r) + "]"));
    }
    for (int c = 0; c < kSensorSlots; ++c) {
      count(ev.compass, injected_disturbance(t, c, opt_.compass_disturbance_threshold_rad),
            find_reading(e, "compass[" + std::to_string(c) + "]"));
    }
  }

  const Scenario& scenario_;
  const ScenarioEvalOptions& opt_;
  const size_t nsec_;
  std::vector<double> sec_sum_, sec_sum_s_, raw_sum_, ideal_sum_;
  std::vector<int> sec_n_, raw_n_, ideal_n_;
  const LocalFrame frame_;
  std::vector<double> nees_sum_;
  std::vector<int> nees_n_;
  double walk_sum_ = 0, walk_sum_s_ = 0, sigma_sum_ = 0;
  long walk_n_ = 0;
  const std::vector<double> corners_;
  double corner_sum_ = 0;
  int corner_n_ = 0;
};

}  // namespace

ScenarioEvaluation evaluate_scenario(const Scenario& scenario, const Prefilter& prefilter,
                                     const ScenarioEvalOptions& opt) {
  ScenarioEvaluation ev;
  ev.model = opt.session.motion_model;
  ev.prefilter = prefilter.name();
  ev.seeds = opt.seeds;
  const IdealFilterOptions ideal_opt = ideal_filter_options(opt.session);
  EvaluationSums sums(scenario, opt);
  for (int k = 0; k < opt.seeds; ++k) sums.add_seed(run_seed(scenario, prefilter, opt, ideal_opt, k), ev);
  sums.finish(ev);
  return ev;
}

}  // namespace wikaf::engine
