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
    if (r->verdict == Verdict::reject || gated) ++c.clean_rejected;
    else if (r->verdict == Verdict::downweight) ++c.clean_downweighted;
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

ScenarioEvaluation evaluate_scenario(const Scenario& scenario, const Prefilter& prefilter, const ScenarioEvalOptions& opt) {
  ScenarioEvaluation ev;
  ev.model = opt.session.motion_model;
  ev.prefilter = prefilter.name();
  ev.seeds = opt.seeds;
  const size_t nsec = scenario.sections.size();
  std::vector<double> sec_sum(nsec, 0.0), sec_sum_s(nsec, 0.0);
  std::vector<int> sec_n(nsec, 0);
  std::vector<double> raw_sum(nsec, 0.0), ideal_sum(nsec, 0.0);
  std::vector<int> raw_n(nsec, 0), ideal_n(nsec, 0);
  const IdealFilterOptions ideal_opt = ideal_filter_options(opt.session);
  auto in_section = [&](const SimTruth& t, size_t s) {
    return t.distance_m >= scenario.sections[s].from_m && t.distance_m <= scenario.sections[s].to_m;
  };
  const LocalFrame frame(scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.height_m);
  std::vector<double> nees_sum;
  std::vector<int> nees_n;
  double walk_sum = 0, walk_sum_s = 0, sigma_sum = 0;
  long walk_n = 0;
  const std::vector<double> corners = corner_distances_m(scenario);
  double corner_sum = 0;
  int corner_n = 0;

  for (int k = 0; k < opt.seeds; ++k) {
    SimulationOptions so = opt.simulation;
    so.seed = opt.first_seed + static_cast<std::uint64_t>(k);
    const std::vector<SimEpoch> walk = simulate(scenario, so);
    SessionOptions sopt = opt.session;
    sopt.keep_history = true;
    sopt.origin = scenario.origin;
    Session session(sopt, prefilter);
    std::vector<Estimate> est;
    est.reserve(walk.size());
    const auto* oracle = dynamic_cast<const OraclePrefilter*>(&prefilter);
    struct Unshow {
      const OraclePrefilter* o;
      ~Unshow() {
        if (o) o->show(nullptr);
      }
    } unshow{oracle};
    for (const SimEpoch& se : walk) {
      if (oracle) oracle->show(&se.truth);
      est.push_back(session.process(se.epoch));
    }
    ev.resets += session.resets();
    const SmoothedTrack smoothed = smoothed_estimates(session, est);
    if (nees_sum.size() < walk.size()) nees_sum.resize(walk.size(), 0.0), nees_n.resize(walk.size(), 0);
    std::vector<double> corner_max(corners.size(), 0.0);
    const std::vector<IdealFilterEpoch> ideal =
        opt.reference_columns ? run_ideal_filter(scenario, walk, ideal_opt) : std::vector<IdealFilterEpoch>(walk.size());

    for (size_t i = 0; i < walk.size(); ++i) {
      const Estimate& e = est[i];
      const SimTruth& t = walk[i].truth;
      for (const GnssFix& g : walk[i].epoch.gnss) {
        if (g.receiver != 0 || !opt.reference_columns) continue;
        const LocalPoint p = frame.to_local(g.lat_deg, g.lon_deg);
        const double e2 = std::pow(p.y_east_m - t.y_east_m, 2) + std::pow(p.x_north_m - t.x_north_m, 2);
        for (size_t s = 0; s < nsec; ++s) {
          if (in_section(t, s)) raw_sum[s] += e2, ++raw_n[s];
        }
      }
      if (const double ie = ideal[i].error_m(); std::isfinite(ie)) {
        for (size_t s = 0; s < nsec; ++s) {
          if (in_section(t, s)) ideal_sum[s] += ie * ie, ++ideal_n[s];
        }
      }
      if (!e.valid) continue;
      const double err = horizontal_error_m(e, t);
      const double err_s = smoothed.smoothed[i] ? horizontal_error_m(smoothed.estimates[i], t) : err;
      walk_sum += err * err;
      walk_sum_s += err_s * err_s;
      sigma_sum += e.sigma_m;
      ++walk_n;
      for (size_t s = 0; s < nsec; ++s) {
        if (in_section(t, s)) {
          sec_sum[s] += err * err;
          sec_sum_s[s] += err_s * err_s;
          ++sec_n[s];
        }
      }
      // NEES of the horizontal position (2 dof).
      const double dy = e.y_east_m - t.y_east_m, dx = e.x_north_m - t.x_north_m;
      const double det = e.cov_yy_m2 * e.cov_xx_m2 - e.cov_yx_m2 * e.cov_yx_m2;
      if (det > 0) {
        nees_sum[i] += (e.cov_xx_m2 * dy * dy - 2 * e.cov_yx_m2 * dy * dx + e.cov_yy_m2 * dx * dx) / det;
        ++nees_n[i];
      }
      for (size_t c = 0; c < corners.size(); ++c) {
        if (t.distance_m < corners[c] || t.distance_m > corners[c] + opt.corner_window_m) continue;
        double y0, x0, h;
        int leg;
        route_point(scenario, corners[c] + 1e-6, y0, x0, h, leg);
        const double cross = std::abs((e.y_east_m - y0) * std::cos(h) - (e.x_north_m - x0) * std::sin(h));
        corner_max[c] = std::max(corner_max[c], cross);
      }
      for (int r = 0; r < kSensorSlots; ++r) {
        if (!t.gnss_delivered[r]) continue;
        count(ev.gnss, injected_jump(t, r, opt.gnss_jump_threshold_m),
              find_reading(e, "gnss[" + std::to_string(r) + "]"));
      }
      for (int c = 0; c < kSensorSlots; ++c) {
        count(ev.compass, injected_disturbance(t, c, opt.compass_disturbance_threshold_rad),
              find_reading(e, "compass[" + std::to_string(c) + "]"));
      }
    }
    for (double m : corner_max) {
      corner_sum += m;
      ev.corner_cross_track_max_m = std::max(ev.corner_cross_track_max_m, m);
      ++corner_n;
    }
  }
  for (size_t s = 0; s < nsec; ++s) {
    SectionResult r;
    r.name = scenario.sections[s].name;
    r.paper_gnss = scenario.sections[s].paper_gnss;
    r.paper_rms_m = scenario.sections[s].paper_rms_m;
    r.samples = sec_n[s];
    r.rms_m = sec_n[s] ? std::sqrt(sec_sum[s] / sec_n[s]) : NAN;
    r.smoothed_rms_m = sec_n[s] ? std::sqrt(sec_sum_s[s] / sec_n[s]) : NAN;
    r.raw_gnss_a_rms_m = raw_n[s] ? std::sqrt(raw_sum[s] / raw_n[s]) : NAN;
    r.ideal_rms_m = ideal_n[s] ? std::sqrt(ideal_sum[s] / ideal_n[s]) : NAN;
    ev.sections.push_back(r);
  }
  ev.walk_rms_m = walk_n ? std::sqrt(walk_sum / walk_n) : NAN;
  ev.walk_smoothed_rms_m = walk_n ? std::sqrt(walk_sum_s / walk_n) : NAN;
  ev.mean_sigma_m = walk_n ? sigma_sum / walk_n : NAN;
  const double dof = 2.0 * opt.seeds;
  ev.nees_band_low = chi2_quantile_wh(dof, -1.959964) / opt.seeds;
  ev.nees_band_high = chi2_quantile_wh(dof, 1.959964) / opt.seeds;
  double anees_sum = 0;
  int anees_n = 0, in_band = 0;
  for (size_t i = 0; i < nees_sum.size(); ++i) {
    if (nees_n[i] != opt.seeds) continue;
    const double a = nees_sum[i] / nees_n[i];
    anees_sum += a;
    ++anees_n;
    if (a >= ev.nees_band_low && a <= ev.nees_band_high) ++in_band;
  }
  ev.anees = anees_n ? anees_sum / anees_n : NAN;
  ev.fraction_epochs_in_band = anees_n ? static_cast<double>(in_band) / anees_n : NAN;
  ev.corner_cross_track_mean_m = corner_n ? corner_sum / corner_n : NAN;
  return ev;
}

}  // namespace wikaf::engine
