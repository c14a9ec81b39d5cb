#include "engine/update_compass.hpp"

#include "engine/measurement_models.hpp"

namespace wikaf::engine {

ReadingOutcome update_compass(Ekf& ekf, const StateLayout& layout, const CompassReading& c, const ReadingDecision& d,
                              double gate_probability, Estimate& est) {
  ReadingOutcome out{slot_name("compass", c.sensor), d.verdict, d.sigma, false, std::nullopt, 0.0};
  if (d.verdict != Verdict::reject && d.sigma > 0) {
    const double gate_chi2 = gate_probability > 0 ? chi2_quantile(1, gate_probability) : 0.0;
    const UpdateResult r = ekf.update(CompassMeasurement(layout, c.sensor), measurement_vector({c.azimuth_rad}),
                                      diagonal_noise({d.sigma * d.sigma}), gate_chi2);
    out.update = r.status;
    out.test_statistic = r.test_statistic;
    out.used = r.status == UpdateStatus::applied;
    if (r.status == UpdateStatus::gated) add_flag(est, "COMPASS_GATED");
  }
  return out;
}

}  // namespace wikaf::engine
