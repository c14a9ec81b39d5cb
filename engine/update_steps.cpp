#include "engine/update_steps.hpp"

#include <cmath>

#include "engine/measurement_models.hpp"

namespace wikaf::engine {

ReadingOutcome update_steps(Ekf& ekf, const StateLayout& layout, const StepsReading& reading, const ReadingDecision& d,
                            const Situation& situation, const StepsUpdateOptions& o) {
  const bool standstill = situation.standstill;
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
    const double gate = o.gate_probability > 0 ? chi2_quantile(1, o.gate_probability) : 0.0;
    if (situation.vertical == Vertical::stairs && len > 0) {
      // On stairs a step covers one going, whatever the walker's step length: the count measures
      // the walked speed, and the scale (the walker's own, which nothing observes on stairs) is
      // held, its uncertainty considered. The prefilter's sigma is for the step length; scaled
      // to the going, with the goings' spread between stairways.
      const double going_m = o.stair_going_m;
      const double v_mps = n * going_m / reading.span_s;
      const double sigma = std::hypot(d.sigma * going_m / len, n * o.stair_going_sigma_m / reading.span_s);
      r = ekf.update_holding(WalkedSpeedMeasurement(layout), measurement_vector({v_mps}),
                             diagonal_noise({sigma * sigma}), gate, layout.scale);
    } else {
      r = ekf.update(StepSpeedMeasurement(layout), measurement_vector({n * len / reading.span_s}),
                     diagonal_noise({d.sigma * d.sigma}), gate);
    }
  }
  out.update = r.status;
  out.test_statistic = r.test_statistic;
  out.used = r.status == UpdateStatus::applied;
  return out;
}

}  // namespace wikaf::engine
