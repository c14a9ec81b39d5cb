#include "engine/update_steps.hpp"

#include "engine/measurement_models.hpp"

namespace wikaf::engine {

ReadingOutcome update_steps(Ekf& ekf, const StateLayout& layout, const StepsReading& reading, const ReadingDecision& d,
                            bool standstill, const StepsUpdateOptions& o) {
  ReadingOutcome out{"steps", d.verdict, d.sigma, false, std::nullopt, 0.0};
  if (d.verdict == Verdict::reject) return out;
  UpdateResult r;
  if (standstill) {
    const double sv = o.standstill_speed_sigma_mps;
    if (layout.ar >= 0)
      r = ekf.update(StandstillMeasurement(layout), measurement_vector({0.0, 0.0}),
                     diagonal_noise({sv * sv, 0.05 * 0.05}), 0.0);
    else
      r = ekf.update(StandstillMeasurement(layout), measurement_vector({0.0}), diagonal_noise({sv * sv}), 0.0);
  } else if (d.sigma > 0) {
    // The count difference spans the time since the last epoch that carried a count (the
    // prefilter's sigma is the speed's over that span too).
    const double n = static_cast<double>(reading.steps);
    const double len =
        reading.step_length_m && *reading.step_length_m > 0 ? *reading.step_length_m : o.default_step_length_m;
    r = ekf.update(StepSpeedMeasurement(layout), measurement_vector({n * len / reading.span_s}),
                   diagonal_noise({d.sigma * d.sigma}),
                   o.gate_probability > 0 ? chi2_quantile(1, o.gate_probability) : 0.0);
  }
  out.update = r.status;
  out.test_statistic = r.test_statistic;
  out.used = r.status == UpdateStatus::applied;
  return out;
}

}  // namespace wikaf::engine
