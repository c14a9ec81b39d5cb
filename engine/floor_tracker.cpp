#include "engine/floor_tracker.hpp"

#include <algorithm>
#include <cmath>

#include "engine/statistics.hpp"

namespace wikaf::engine {

FloorTracker::FloorTracker(FloorTrackerOptions options) : options_(std::move(options)) {
  if (!(options_.default_floor_height_m > 0.0)) options_.default_floor_height_m = 3.0;
  sorted_levels_ = options_.levels;
  std::sort(sorted_levels_.begin(), sorted_levels_.end(),
            [](const LevelHeight& a, const LevelHeight& b) { return a.ordinal < b.ordinal; });
  sorted_levels_.erase(std::unique(sorted_levels_.begin(), sorted_levels_.end(),
                                   [](const LevelHeight& a, const LevelHeight& b) { return a.ordinal == b.ordinal; }),
                       sorted_levels_.end());
  // Level heights must increase with the ordinal; drop entries that would fold the table.
  std::vector<LevelHeight> monotonic;
  for (const auto& l : sorted_levels_) {
    if (!std::isfinite(l.height_m)) continue;
    if (monotonic.empty() || l.height_m > monotonic.back().height_m) monotonic.push_back(l);
  }
  sorted_levels_ = std::move(monotonic);
}

double FloorTracker::level_height_m(int ordinal) const {
  const double d = options_.default_floor_height_m;
  if (sorted_levels_.empty()) return ordinal * d;
  const LevelHeight& first = sorted_levels_.front();
  const LevelHeight& last = sorted_levels_.back();
  if (ordinal <= first.ordinal) return first.height_m - (first.ordinal - ordinal) * d;
  if (ordinal >= last.ordinal) return last.height_m + (ordinal - last.ordinal) * d;
  auto hi = std::lower_bound(sorted_levels_.begin(), sorted_levels_.end(), ordinal,
                             [](const LevelHeight& l, int o) { return l.ordinal < o; });
  if (hi->ordinal == ordinal) return hi->height_m;
  auto lo = hi - 1;
  const double f = static_cast<double>(ordinal - lo->ordinal) / (hi->ordinal - lo->ordinal);
  return lo->height_m + f * (hi->height_m - lo->height_m);
}

double FloorTracker::band_low_m(int floor) const { return 0.5 * (level_height_m(floor - 1) + level_height_m(floor)); }

double FloorTracker::band_high_m(int floor) const { return 0.5 * (level_height_m(floor) + level_height_m(floor + 1)); }

int FloorTracker::floor_at_height(double height_m) const {
  if (!std::isfinite(height_m)) return 0;
  const double guess = std::round((height_m - level_height_m(0)) / options_.default_floor_height_m);
  int n = static_cast<int>(std::clamp(guess, -1000.0, 1000.0));
  for (int i = 0; i < 2000 && height_m >= band_high_m(n); ++i) ++n;
  for (int i = 0; i < 2000 && height_m < band_low_m(n); ++i) --n;
  return n;
}

std::optional<double> FloorTracker::pressure_for_height_hpa(int sensor, double height_m) const {
  if (sensor < 0 || sensor >= kSensorSlots || !sensors_[sensor].initialised) return std::nullopt;
  if (!std::isfinite(height_m)) return std::nullopt;
  // Newton on the (monotonic, nearly linear) pressure -> height relation of this barometer.
  PressureReading r;
  r.sensor = sensor;
  r.pressure_hpa = sensors_[sensor].reference_pressure_hpa;
  constexpr double kStepHpa = 0.01;
  for (int i = 0; i < 30; ++i) {
    const double f = sensor_height_m(sensor, r) - height_m;
    if (std::abs(f) < 1e-6) break;
    PressureReading r2 = r;
    r2.pressure_hpa += kStepHpa;
    const double slope = (sensor_height_m(sensor, r2) - sensor_height_m(sensor, r)) / kStepHpa;
    if (!(slope < 0.0) || !std::isfinite(slope)) return std::nullopt;
    r.pressure_hpa -= f / slope;
    if (!(r.pressure_hpa > 0.0)) return std::nullopt;
  }
  return r.pressure_hpa;
}

std::optional<double> FloorTracker::reference_pressure_hpa(int sensor) const {
  return pressure_for_height_hpa(sensor, floor_ ? level_height_m(*floor_) : h_m_);
}

double FloorTracker::sensor_height_m(int sensor, const PressureReading& r) const {
  const SensorState& s = sensors_[sensor];
  AirState air = options_.air;
  if (options_.use_reading_temperature && r.temperature_c) air.temperature_c = *r.temperature_c;
  if (options_.characteristic) {
    const Characteristic& c = *options_.characteristic;
    // Pressure drop from the characteristic's reference to this reading: the drop down to the
    // sensor's reference height plus the measured change since then.
    const double dp_ref_hpa = pressure_change_hpa(c, s.reference_height_m - c.reference_height_m);
    const double dp_hpa = dp_ref_hpa + (s.reference_pressure_hpa - r.pressure_hpa);
    if (const auto dh = height_change_m(c, dp_hpa)) return c.reference_height_m + *dh + s.offset_m;
  }
  return s.reference_height_m + height_difference_m(options_.formula, s.reference_pressure_hpa, r.pressure_hpa, air) +
         s.offset_m;
}

void FloorTracker::predict(double t_s) {
  double dt = t_s - t_s_;
  if (!(dt > 0.0)) return;
  if (dt > options_.max_gap_s) {
    v_mps_ = 0.0;
    started_t_s_ = t_s;  // the speed starts again: so does the average's settling
    p_hv_ = 0.0;
    p_vv_ = options_.initial_speed_sigma_mps * options_.initial_speed_sigma_mps;
  }
  const double q = options_.vertical_accel_psd_m2ps3;
  h_m_ += v_mps_ * dt;
  p_hh_ += 2.0 * dt * p_hv_ + dt * dt * p_vv_ + q * dt * dt * dt / 3.0;
  p_hv_ += dt * p_vv_ + q * dt * dt / 2.0;
  p_vv_ += q * dt;
  t_s_ = t_s;
}

void FloorTracker::measure(double height_m, double sigma_m) {
  const double s = p_hh_ + sigma_m * sigma_m;
  if (!(s > 0.0)) return;
  const double k_h = p_hh_ / s, k_v = p_hv_ / s;
  const double innovation = height_m - h_m_;
  h_m_ += k_h * innovation;
  v_mps_ += k_v * innovation;
  const double p_hh = p_hh_, p_hv = p_hv_;
  p_hh_ = (1.0 - k_h) * p_hh;
  p_hv_ = (1.0 - k_h) * p_hv;
  p_vv_ -= k_v * p_hv;
  if (p_vv_ < 1e-12) p_vv_ = 1e-12;
}

void FloorTracker::apply_anchor(int floor, double t_s) {
  const double shift = level_height_m(floor) - h_m_;
  h_m_ += shift;
  for (auto& s : sensors_) {
    if (s.initialised) s.offset_m += shift;
  }
  const double s0 = options_.initial_height_sigma_m;
  p_hh_ = std::min(p_hh_, s0 * s0);
  floor_ = floor;
  anchor_floor_ = floor;
  stable_since_t_s_ = t_s;
  last_zero_t_s_ = t_s;
  candidate_since_t_s_.reset();
  exit_t_s_.reset();
}

double FloorTracker::floor_probability(int floor) const {
  double var = p_hh_;
  const double drift_m = options_.drift_sigma_mps * std::max(0.0, t_s_ - last_zero_t_s_);
  var += drift_m * drift_m;
  if (sorted_levels_.empty()) {
    const double l = options_.default_level_sigma_m * std::abs(floor - anchor_floor_);
    var += l * l;
  }
  const double sigma = std::sqrt(std::max(var, 1e-12));
  return normal_cdf((band_high_m(floor) - h_m_) / sigma) - normal_cdf((band_low_m(floor) - h_m_) / sigma);
}

FloorEstimate FloorTracker::estimate() const {
  FloorEstimate e;
  e.valid = initialised_;
  e.height_m = h_m_;
  e.height_sigma_m = std::sqrt(std::max(p_hh_, 0.0));
  e.vertical_speed_mps = v_mps_;
  // After the start's transient, and while readings come (without them the speed only runs on).
  const double settle_s = 2.0 * options_.vertical_speed_average_tau_s;
  if (initialised_ && t_s_ - started_t_s_ >= settle_s && t_s_ - previous_t_s_ <= settle_s)
    e.vertical_speed_average_mps = v_average_mps_;
  e.floor = floor_;
  if (floor_ && initialised_) e.probability = floor_probability(*floor_);
  return e;
}

int FloorTracker::select_readings(const FloorTrackerInput& input, std::array<Accepted, kSensorSlots>& accepted) const {
  int n_accepted = 0;
  for (const PressureReading& r : input.pressure) {
    if (r.sensor < 0 || r.sensor >= kSensorSlots) continue;
    if (!std::isfinite(r.pressure_hpa) || r.pressure_hpa <= 0.0) continue;
    const ReadingDecision& d = input.decisions[r.sensor];
    if (d.verdict == Verdict::reject) continue;
    bool duplicate = false;
    for (int i = 0; i < n_accepted; ++i) duplicate |= accepted[i].sensor == r.sensor;
    if (duplicate || n_accepted >= kSensorSlots) continue;
    const double sigma = d.sigma > 0.0 && std::isfinite(d.sigma) ? d.sigma : options_.default_sigma_m[r.sensor];
    accepted[n_accepted++] = {r.sensor, &r, sigma};
  }
  return n_accepted;
}

std::optional<FloorTransition> FloorTracker::start(const FloorTrackerInput& input) {
  const double t_s = input.t_s;
  std::optional<FloorTransition> transition;
  const std::optional<int> known = input.known_floor ? input.known_floor : pending_floor_;
  pending_floor_.reset();
  const std::optional<int> start_floor = known ? known : options_.initial_floor;
  h_m_ = start_floor ? level_height_m(*start_floor) : 0.0;
  v_mps_ = 0.0;
  v_average_mps_ = 0.0;
  started_t_s_ = t_s;
  p_hh_ = options_.initial_height_sigma_m * options_.initial_height_sigma_m;
  p_hv_ = 0.0;
  p_vv_ = options_.initial_speed_sigma_mps * options_.initial_speed_sigma_mps;
  t_s_ = t_s;
  previous_t_s_ = t_s;
  previous_h_m_ = h_m_;
  initialised_ = true;
  stable_since_t_s_ = t_s;
  last_zero_t_s_ = t_s;
  if (start_floor) {
    floor_ = start_floor;
    anchor_floor_ = *start_floor;
    if (known) transition = FloorTransition{t_s, t_s, std::nullopt, *start_floor, true};
  }
  return transition;
}

void FloorTracker::fuse(std::span<const Accepted> accepted, double t_s, double dt_s) {
  // A barometer seen for the first time is referenced to the current height.
  bool capable_now = false;
  std::array<double, kSensorSlots> reading_height_m{};
  for (std::size_t i = 0; i < accepted.size(); ++i) {
    const Accepted& a = accepted[i];
    SensorState& s = sensors_[a.sensor];
    if (!s.initialised) {
      s.initialised = true;
      s.reference_pressure_hpa = a.reading->pressure_hpa;
      s.reference_height_m = h_m_;
      s.offset_m = 0.0;
    }
    reading_height_m[i] = sensor_height_m(a.sensor, *a.reading);
    if (!std::isfinite(reading_height_m[i])) continue;
    measure(reading_height_m[i], a.sigma_m);
    if (a.sigma_m <= options_.max_transition_sigma_m) capable_now = true;
  }
  if (capable_now) last_capable_t_s_ = t_s;

  // Align poor barometers to the fused height while a capable one is present.
  if (capable_now && dt_s > 0.0) {
    const double k = std::min(1.0, dt_s / std::max(options_.align_tau_s, 1e-9));
    for (std::size_t i = 0; i < accepted.size(); ++i) {
      const Accepted& a = accepted[i];
      if (a.sigma_m > options_.max_transition_sigma_m && std::isfinite(reading_height_m[i])) {
        sensors_[a.sensor].offset_m += k * (h_m_ - reading_height_m[i]);
      }
    }
  }
}

std::optional<FloorTransition> FloorTracker::detect_change(double t_s) {
  const int n = *floor_;
  const double lo = band_low_m(n), hi = band_high_m(n);
  const bool inside = h_m_ >= lo && h_m_ < hi;
  if (inside) {
    exit_t_s_.reset();
  } else if (!exit_t_s_) {
    // Interpolate the crossing of the band boundary between the previous and this update.
    const double boundary = h_m_ < lo ? lo : hi;
    double t_cross = t_s;
    const bool prev_inside = previous_h_m_ >= lo && previous_h_m_ < hi;
    if (prev_inside && previous_h_m_ != h_m_) {
      const double f = std::clamp((boundary - previous_h_m_) / (h_m_ - previous_h_m_), 0.0, 1.0);
      t_cross = previous_t_s_ + f * (t_s - previous_t_s_);
    }
    exit_t_s_ = t_cross;
  }
  const double hyst = options_.hysteresis_m;
  const bool beyond = h_m_ < lo - hyst || h_m_ >= hi + hyst;
  const bool capable = last_capable_t_s_ && t_s - *last_capable_t_s_ <= options_.capable_timeout_s;
  if (!(beyond && capable)) {
    candidate_since_t_s_.reset();
    return std::nullopt;
  }
  if (!candidate_since_t_s_) candidate_since_t_s_ = t_s;
  if (!(t_s - *candidate_since_t_s_ >= options_.min_dwell_s)) return std::nullopt;
  const int m = floor_at_height(h_m_);
  const FloorTransition transition{exit_t_s_.value_or(t_s), t_s, n, m, false};
  floor_ = m;
  stable_since_t_s_ = t_s;
  candidate_since_t_s_.reset();
  exit_t_s_.reset();
  return transition;
}

void FloorTracker::rezero(double t_s, double dt_s, bool standstill) {
  // Re-zero against weather drift while the floor is known and stable.
  const double target_m = level_height_m(*floor_);
  if (!candidate_since_t_s_ && dt_s > 0.0 && t_s - stable_since_t_s_ >= options_.rezero_settle_s &&
      std::abs(h_m_ - target_m) < options_.rezero_gate_m && std::abs(v_mps_) < options_.rezero_max_speed_mps) {
    const double tau = standstill ? options_.rezero_tau_standing_s : options_.rezero_tau_walking_s;
    const double k = std::min(1.0, dt_s / std::max(tau, 1e-9));
    const double delta = k * (target_m - h_m_);
    h_m_ += delta;
    for (auto& s : sensors_) {
      if (s.initialised) s.offset_m += delta;
    }
    // The drift the re-zeroing has not caught up with is about one time constant's worth.
    last_zero_t_s_ = std::max(last_zero_t_s_, t_s - tau);
  }
}

FloorEstimate FloorTracker::update(const FloorTrackerInput& input) {
  const double t_s = input.t_s;
  std::array<Accepted, kSensorSlots> accepted{};
  const int n_accepted = select_readings(input, accepted);
  if (initialised_ && t_s < t_s_) return estimate();  // time went backwards: ignore the readings
  const double dt_s = initialised_ ? t_s - previous_t_s_ : 0.0;

  std::optional<FloorTransition> transition;
  double average_dt_s = 0.0;  // 0 at the start: the average starts at the speed
  if (!initialised_) {
    if (n_accepted == 0) {
      if (input.known_floor) pending_floor_ = input.known_floor;
      return estimate();
    }
    transition = start(input);
  } else {
    average_dt_s = std::max(t_s - t_s_, 0.0);
    predict(t_s);
  }
  fuse(std::span<const Accepted>(accepted.data(), n_accepted), t_s, dt_s);
  const double tau_s = options_.vertical_speed_average_tau_s;
  const double alpha = tau_s > 0.0 ? -std::expm1(-average_dt_s / tau_s) : 1.0;
  v_average_mps_ += alpha * (v_mps_ - v_average_mps_);

  if (input.known_floor && initialised_ && !transition) {
    const std::optional<int> before = floor_;
    apply_anchor(*input.known_floor, t_s);
    if (before != floor_) transition = FloorTransition{t_s, t_s, before, *floor_, true};
  } else if (floor_ && n_accepted > 0 && !input.known_floor) {
    // (A start on a floor remembered from before the first reading is this update's transition.)
    if (std::optional<FloorTransition> change = detect_change(t_s))
      transition = change;
    else if (!transition)
      rezero(t_s, dt_s, input.standstill);
  }

  if (n_accepted > 0) {
    previous_h_m_ = h_m_;
    previous_t_s_ = t_s;
  }
  FloorEstimate e = estimate();
  e.transition = transition;
  return e;
}

}  // namespace wikaf::engine
