#include "engine/update_gnss.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "engine/measurement_models.hpp"

namespace wikaf::engine {

bool GapEscape::refused(int r, double t_s, double innovation_east_m, double innovation_north_m,
                        double white_variance_m2) {
  // Compared by innovation: a filter that has drifted sees the same offset again and again.
  const double gap_s = t_s - last_t_s_[r];
  const double tolerance_m = 3.0 * std::sqrt(2.0) * std::sqrt(white_variance_m2) + 0.3 * gap_s + 1.0;
  const bool agrees = consistent_[r] > 0 && gap_s <= kGapEscapeMaxGapS &&
                      std::hypot(innovation_east_m - last_innovation_m_[r][0],
                                 innovation_north_m - last_innovation_m_[r][1]) <= tolerance_m;
  consistent_[r] = agrees ? consistent_[r] + 1 : 1;
  last_innovation_m_[r] = {innovation_east_m, innovation_north_m};
  last_t_s_[r] = t_s;
  return consistent_[r] >= rejections_;
}

GnssUpdate GnssUpdater::update(Ekf& ekf, const StateLayout& layout, const LocalFix& fix, const ReadingDecision& d,
                               const GnssReceiverProfile& prof, double t_s, double gate_probability,
                               SessionKnowledge& know, Estimate& est) {
  const int rcv = fix.receiver;
  GnssUpdate g;
  ReadingOutcome& out = g.outcome;
  out = {slot_name("gnss", rcv), d.verdict, d.sigma, false, std::nullopt, 0.0};
  if (d.verdict != Verdict::reject && d.sigma > 0) {
    // The prefilter's sigma scales the profile's: the white part grows with it, the slowly varying
    // part (the error state) keeps the class's size.
    const double sigma0 = std::max(fix.accuracy_m * prof.accuracy_scale, prof.min_accuracy_m) / std::sqrt(2.0);
    const double k = std::max(d.sigma / sigma0, 1e-3);
    const double white2 = (k * prof.white_sigma_m) * (k * prof.white_sigma_m);
    g.bias_sigma_m = std::sqrt(std::max(sigma0 * sigma0 - prof.white_sigma_m * prof.white_sigma_m, 0.01));
    const GnssPositionMeasurement model(layout, rcv);
    const MeasurementVector z = measurement_vector({fix.y_east_m, fix.x_north_m});
    const MeasurementMatrix R = diagonal_noise({white2, white2});
    const double gate_chi2 = gate_probability > 0 ? chi2_quantile(2, gate_probability) : 0.0;
    UpdateResult r = ekf.update(model, z, R, gate_chi2);
    if (r.status == UpdateStatus::gated && escape_.refused(rcv, t_s, r.innovation(0), r.innovation(1), white2)) {
      const double add = r.innovation.squaredNorm();
      ekf.inflate(layout.y, add);
      ekf.inflate(layout.x, add);
      g.escape_inflation_m2 = add;
      r = ekf.update(model, z, R, gate_chi2);
      add_flag(est, "GNSS_GATE_ESCAPE");
      est.reasons.push_back({"GNSS_GATE_ESCAPE", "filter.gap_escape", out.reading,
                             "the filter had refused this receiver's fixes several times in a row; the position "
                             "was re-opened so that the walk follows the fixes again"});
    }
    out.update = r.status;
    out.test_statistic = r.test_statistic;
    out.used = r.status == UpdateStatus::applied;
    if (out.used) {
      escape_.applied(rcv);
      know.consecutive_gnss_rejections[rcv] = 0;
      know.last_accepted_fix[rcv] = {true, t_s, fix.y_east_m, fix.x_north_m};
    } else {
      ++know.consecutive_gnss_rejections[rcv];
      if (r.status == UpdateStatus::gated) {
        add_flag(est, "GNSS_GATED");
        // The test statistic is a squared Mahalanobis distance (no unit), printed with 3 significant
        // digits: 5.19e+12 stays 5.19e+12 (its first 6 characters in fixed notation once read 519215).
        char test[96];
        std::snprintf(test, sizeof test, "innovation test %.3g > %.3g, the gate", r.test_statistic, gate_chi2);
        est.reasons.push_back({"GNSS_GATED", "filter.innovation_gate", out.reading,
                               "the fix lies too far from where the walk predicts us (" + std::string(test) + ")"});
      }
    }
  } else {
    ++know.consecutive_gnss_rejections[rcv];
  }
  know.last_fix[rcv] = {true, t_s, fix.y_east_m, fix.x_north_m};
  return g;
}

}  // namespace wikaf::engine
