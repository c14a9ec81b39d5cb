#include "engine/prefilter.hpp"

#include <algorithm>
#include <cmath>

namespace wikaf::engine {

const char* to_string(Verdict v) {
  switch (v) {
    case Verdict::accept: return "accept";
    case Verdict::downweight: return "downweight";
    case Verdict::reject: return "reject";
  }
  return "?";
}

const char* to_string(GnssClass c) {
  switch (c) {
    case GnssClass::very_good: return "very_good";
    case GnssClass::good: return "good";
    case GnssClass::little: return "little";
    case GnssClass::none: return "none";
  }
  return "?";
}

const char* to_string(Gait g) {
  switch (g) {
    case Gait::standing: return "standing";
    case Gait::walking: return "walking";
    case Gait::running: return "running";
  }
  return "?";
}

const char* to_string(Vertical v) {
  switch (v) {
    case Vertical::level: return "level";
    case Vertical::stairs: return "stairs";
    case Vertical::elevator: return "elevator";
    case Vertical::escalator: return "escalator";
  }
  return "?";
}

PrefilterOutput default_decisions(const PrefilterInput& in) {
  PrefilterOutput out;
  const StochasticModel& m = in.model;
  for (auto& d : out.gnss) d.verdict = Verdict::reject;  // slots without a fix
  double best_accuracy_m = INFINITY;
  for (const LocalFix& f : in.gnss_local) {
    if (f.receiver < 0 || f.receiver >= kSensorSlots) continue;
    const GnssReceiverProfile& p = m.gnss[f.receiver];
    const double accuracy_m = std::max(f.accuracy_m * p.accuracy_scale, p.min_accuracy_m);
    out.gnss[f.receiver] = {Verdict::accept, accuracy_m / std::sqrt(2.0)};
    best_accuracy_m = std::min(best_accuracy_m, accuracy_m);
  }
  if (!std::isfinite(best_accuracy_m))
    out.situation.gnss_class = GnssClass::none;
  else if (best_accuracy_m <= 1.8)
    out.situation.gnss_class = GnssClass::very_good;
  else if (best_accuracy_m <= 3.5)
    out.situation.gnss_class = GnssClass::good;
  else
    out.situation.gnss_class = GnssClass::little;

  // Steps: standstill when the count has not moved since the previous epoch.
  double steps_in_epoch = 0.0;
  if (in.epoch.steps && in.context.last_step_count) {
    steps_in_epoch = static_cast<double>(in.epoch.steps->count - *in.context.last_step_count);
    // Standing still: no step for standstill_after_s (at 2 Hz a walker's epoch often has no step).
    out.situation.standstill =
        steps_in_epoch == 0.0 && in.dt_s > 0.0 && in.epoch.t_s - in.context.last_step_t_s >= m.steps.standstill_after_s;
  }
  out.situation.gait = out.situation.standstill ? Gait::standing : Gait::walking;
  if (in.dt_s > 0.0) {
    const double step_length_m =
        in.epoch.steps && in.epoch.steps->step_length_m ? *in.epoch.steps->step_length_m : m.steps.step_length_m;
    // The count difference spans the time since the last count (dt, or longer).
    const double span_s = step_count_span_s(in.epoch.t_s, in.dt_s, in.context);
    if (steps_in_epoch / span_s > 2.6) out.situation.gait = Gait::running;
    // Count quantisation (about 0.41 step) plus the spread of single step lengths: the sigma of
    // the speed the count difference gives over its span.
    const double sigma_dist_m =
        std::hypot(0.41 * step_length_m, std::sqrt(std::max(steps_in_epoch, 0.0)) * m.steps.step_length_sigma_m);
    out.steps = {Verdict::accept, out.situation.standstill ? 0.02 : sigma_dist_m / span_s};
  } else {
    out.steps = {Verdict::reject, 0.0};  // first epoch: no difference yet
  }
  for (auto& d : out.compass) d.verdict = Verdict::reject;
  for (const CompassReading& c : in.epoch.compass) {
    if (c.sensor < 0 || c.sensor >= kSensorSlots) continue;
    const CompassProfile& p = m.compass[c.sensor];
    const double base = out.situation.standstill ? p.sigma_static_rad : p.sigma_walking_rad;
    out.compass[c.sensor] = {Verdict::accept, std::hypot(base, in.context.compass_lag_error_rad[c.sensor])};
  }
  for (auto& d : out.pressure) d.verdict = Verdict::reject;
  for (const PressureReading& p : in.epoch.pressure) {
    if (p.sensor < 0 || p.sensor >= kSensorSlots) continue;
    out.pressure[p.sensor] = {Verdict::accept, m.barometer[p.sensor].sigma_m};
  }
  return out;
}

}  // namespace wikaf::engine
