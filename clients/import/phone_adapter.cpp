#include "clients/import/phone_adapter.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "engine/units.hpp"

namespace wikaf::import {
namespace {

using Vec3 = std::array<double, 3>;

Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
double norm(const Vec3& a) { return std::sqrt(dot(a, a)); }

/// Sampling interval from the SensorTimestamp differences, with the AppTimestamp as fall-back
/// when the sensor clock jumps (reset, gap) and a nominal 20 ms when both are unusable.
template <class Sample>
double sample_dt_s(const Sample& prev, const Sample& cur) {
  double dt = cur.sensor_t_s - prev.sensor_t_s;
  if (dt > 0.0 && dt < 0.5) return dt;
  dt = cur.app_t_s - prev.app_t_s;
  if (dt > 0.0 && dt < 0.5) return dt;
  return 0.02;
}

double lowpass_alpha(double dt_s, double tau_s) { return tau_s <= 0.0 ? 1.0 : dt_s / (tau_s + dt_s); }

/// Low-passed gravity (phone frame) at every accelerometer sample.
std::vector<Vec3> gravity_series(const std::vector<AccelSample>& accel, double tau_s) {
  std::vector<Vec3> g(accel.size());
  for (std::size_t i = 0; i < accel.size(); ++i) {
    if (i == 0) {
      g[i] = accel[i].accel_mps2;
      continue;
    }
    double a = lowpass_alpha(sample_dt_s(accel[i - 1], accel[i]), tau_s);
    for (int k = 0; k < 3; ++k) g[i][k] = g[i - 1][k] + a * (accel[i].accel_mps2[k] - g[i - 1][k]);
  }
  return g;
}

/// Azimuth (clockwise from north) of the phone's forward direction (y - z in the phone frame),
/// given the east and north unit vectors expressed in the phone frame.
double forward_azimuth_rad(const Vec3& east, const Vec3& north) {
  double e = east[1] - east[2];
  double n = north[1] - north[2];
  return engine::wrap_angle_rad(std::atan2(e, n));
}

}  // namespace

std::vector<StepEvent> detect_steps(const std::vector<AccelSample>& accel, const StepOptions& options) {
  std::vector<StepEvent> steps;
  if (accel.size() < 3) return steps;
  const double tau = options.lowpass_hz > 0.0 ? 1.0 / (2.0 * engine::kPi * options.lowpass_hz) : 0.0;
  double f1 = norm(accel[0].accel_mps2);
  double f2 = f1;
  double baseline = f1;
  // Peak search state.
  bool armed = true;     // the signal fell below the baseline since the last peak
  bool in_peak = false;  // above baseline + threshold, tracking the maximum
  double peak_value = 0.0;
  double peak_t_s = 0.0;
  double valley_value = f2;  // lowest value since the last step
  double valley_t_s = accel[0].app_t_s;
  double last_step_t_s = -std::numeric_limits<double>::infinity();
  // Warm-up: the filters start at the first sample; skip peaks during the first 0.5 s.
  const double warmup_end_s = accel[0].app_t_s + 0.5;

  for (std::size_t i = 1; i < accel.size(); ++i) {
    const double dt = sample_dt_s(accel[i - 1], accel[i]);
    const double m = norm(accel[i].accel_mps2);
    const double a = lowpass_alpha(dt, tau);
    f1 += a * (m - f1);
    f2 += a * (f1 - f2);
    baseline += lowpass_alpha(dt, options.baseline_tau_s) * (f2 - baseline);
    const double t = accel[i].app_t_s;
    if (t < warmup_end_s) {
      valley_value = f2;
      valley_t_s = t;
      continue;
    }
    if (f2 < valley_value || t - valley_t_s > options.max_interval_s) {
      if (!in_peak) {
        valley_value = f2;
        valley_t_s = t;
      }
    }
    if (f2 < baseline) armed = true;
    if (!in_peak) {
      if (armed && f2 > baseline + options.peak_threshold_mps2) {
        in_peak = true;
        peak_value = f2;
        peak_t_s = t;
      }
    } else {
      if (f2 > peak_value) {
        peak_value = f2;
        peak_t_s = t;
      }
      if (f2 < peak_value && f2 < baseline + 0.5 * options.peak_threshold_mps2) {
        // The peak is over: accept it as a step if it is far enough from the previous one.
        in_peak = false;
        armed = false;
        if (peak_t_s - last_step_t_s >= options.min_interval_s) {
          StepEvent s;
          s.t_s = peak_t_s;
          s.swing_mps2 = std::max(0.0, peak_value - valley_value);
          double len = options.weinberg_k * std::pow(s.swing_mps2, 0.25);
          s.length_m = std::clamp(len, options.min_step_length_m, options.max_step_length_m);
          steps.push_back(s);
          last_step_t_s = peak_t_s;
        } else if (!steps.empty() && peak_value - valley_value > steps.back().swing_mps2) {
          // A double peak within one step: keep the stronger swing for the length.
          StepEvent& s = steps.back();
          s.swing_mps2 = peak_value - valley_value;
          double len = options.weinberg_k * std::pow(s.swing_mps2, 0.25);
          s.length_m = std::clamp(len, options.min_step_length_m, options.max_step_length_m);
        }
        valley_value = f2;
        valley_t_s = t;
      }
    }
  }
  return steps;
}

std::vector<HeadingSample> magnetometer_headings(const std::vector<AccelSample>& accel,
                                                 const std::vector<MagSample>& mag, const HeadingOptions& options) {
  std::vector<HeadingSample> out;
  if (accel.empty()) return out;
  out.reserve(mag.size());
  const std::vector<Vec3> gravity = gravity_series(accel, options.gravity_tau_s);
  std::size_t j = 0;
  for (const MagSample& m : mag) {
    while (j + 1 < accel.size() && accel[j + 1].app_t_s <= m.app_t_s) ++j;
    if (accel[j].app_t_s > m.app_t_s + 0.1) continue;  // before the first accelerometer sample
    const Vec3& up = gravity[j];                       // the accelerometer measures the reaction to gravity: up
    Vec3 east = cross(m.field_ut, up);
    double east_norm = norm(east);
    double up_norm = norm(up);
    if (east_norm < 1e-6 || up_norm < 1e-6) continue;  // free fall or field along the vertical
    for (double& c : east) c /= east_norm;
    Vec3 up_unit = {up[0] / up_norm, up[1] / up_norm, up[2] / up_norm};
    Vec3 north = cross(up_unit, east);
    HeadingSample h;
    h.t_s = m.app_t_s;
    h.azimuth_rad = engine::wrap_angle_rad(forward_azimuth_rad(east, north) + options.declination_rad);
    h.field_ut = norm(m.field_ut);
    out.push_back(h);
  }
  return out;
}

std::vector<HeadingSample> gyroscope_headings(const std::vector<AccelSample>& accel,
                                              const std::vector<GyroSample>& gyro, const HeadingOptions& options) {
  std::vector<HeadingSample> out;
  if (accel.empty()) return out;
  out.reserve(gyro.size());
  const std::vector<Vec3> gravity = gravity_series(accel, options.gravity_tau_s);
  std::size_t j = 0;
  double azimuth_rad = 0.0;  // unwrapped
  for (std::size_t i = 0; i < gyro.size(); ++i) {
    const GyroSample& w = gyro[i];
    while (j + 1 < accel.size() && accel[j + 1].app_t_s <= w.app_t_s) ++j;
    if (accel[j].app_t_s > w.app_t_s + 0.1) continue;  // before the first accelerometer sample
    const Vec3& up = gravity[j];
    const double up_norm = norm(up);
    if (up_norm < 1e-6) continue;
    if (!out.empty()) {
      // A positive rate about "up" is counter-clockwise seen from above: the azimuth decreases.
      const double rate_up_radps = dot(w.rate_radps, up) / up_norm;
      azimuth_rad -= sample_dt_s(gyro[i - 1], w) * rate_up_radps;
    }
    out.push_back({w.app_t_s, engine::wrap_angle_rad(azimuth_rad), 0.0});
  }
  return out;
}

std::vector<HeadingSample> ahrs_headings(const std::vector<AhrsSample>& ahrs, AhrsHeadingSource source) {
  std::vector<HeadingSample> out;
  out.reserve(ahrs.size());
  for (const AhrsSample& s : ahrs) {
    HeadingSample h;
    h.t_s = s.app_t_s;
    switch (source) {
      case AhrsHeadingSource::yaw: h.azimuth_rad = engine::wrap_angle_rad(engine::deg_to_rad(s.yaw_z_deg)); break;
      case AhrsHeadingSource::yaw_negated:
        h.azimuth_rad = engine::wrap_angle_rad(-engine::deg_to_rad(s.yaw_z_deg));
        break;
      case AhrsHeadingSource::quaternion: {
        const double x = s.quat_xyz[0], y = s.quat_xyz[1], z = s.quat_xyz[2];
        const double w2 = 1.0 - x * x - y * y - z * z;
        const double w = w2 > 0.0 ? std::sqrt(w2) : 0.0;
        // Rotation matrix device -> world (x east, y north, z up); rows 0 and 1 are the east and
        // north unit vectors expressed in the phone frame.
        Vec3 east = {1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)};
        Vec3 north = {2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)};
        if (norm(east) < 1e-9 && norm(north) < 1e-9) continue;
        h.azimuth_rad = forward_azimuth_rad(east, north);
        break;
      }
    }
    out.push_back(h);
  }
  return out;
}

std::optional<double> circular_mean_rad(const std::vector<HeadingSample>& samples, double t0_s, double t1_s) {
  auto it = std::upper_bound(samples.begin(), samples.end(), t0_s,
                             [](double t, const HeadingSample& h) { return t < h.t_s; });
  double s = 0.0, c = 0.0;
  int n = 0;
  for (; it != samples.end() && it->t_s <= t1_s; ++it) {
    s += std::sin(it->azimuth_rad);
    c += std::cos(it->azimuth_rad);
    ++n;
  }
  if (n == 0 || (s == 0.0 && c == 0.0)) return std::nullopt;
  return engine::wrap_angle_rad(std::atan2(s, c));
}

std::vector<bool> stale_gnss_fixes(const std::vector<GnssSample>& gnss, double tolerance_s) {
  std::vector<bool> stale(gnss.size(), false);
  if (gnss.empty()) return stale;
  std::vector<double> offsets;
  offsets.reserve(gnss.size());
  for (const GnssSample& g : gnss) offsets.push_back(g.utc_s - g.app_t_s);
  auto mid = offsets.begin() + static_cast<std::ptrdiff_t>(offsets.size() / 2);
  std::nth_element(offsets.begin(), mid, offsets.end());
  const double median_offset = *mid;
  for (std::size_t i = 0; i < gnss.size(); ++i) {
    stale[i] = (gnss[i].utc_s - gnss[i].app_t_s) < median_offset - tolerance_s;
  }
  return stale;
}

namespace {

/// The fixes an epoch may take, by app time: stale and (optionally) no-satellite fixes left out,
/// counted in out.
std::vector<const GnssSample*> selected_fixes(const SensorLog& log, const AdapterOptions& options, AdaptedLog& out) {
  out.gnss_fixes_in = log.gnss.size();
  const std::vector<bool> stale = stale_gnss_fixes(log.gnss, options.stale_fix_tolerance_s);
  std::vector<const GnssSample*> fixes;
  for (std::size_t i = 0; i < log.gnss.size(); ++i) {
    const GnssSample& g = log.gnss[i];
    if (g.satellites_in_use == 0) ++out.gnss_no_satellite_fixes;
    if (options.drop_no_satellite_fixes && g.satellites_in_use == 0) continue;
    if (options.drop_stale_fixes && stale[i]) {
      ++out.gnss_stale_dropped;
      continue;
    }
    fixes.push_back(&g);
  }
  std::stable_sort(fixes.begin(), fixes.end(),
                   [](const GnssSample* a, const GnssSample* b) { return a->app_t_s < b->app_t_s; });
  return fixes;
}

std::vector<const PressureSample*> sorted_pressures(const SensorLog& log) {
  std::vector<const PressureSample*> pressures;
  pressures.reserve(log.pressure.size());
  for (const PressureSample& p : log.pressure) pressures.push_back(&p);
  std::stable_sort(pressures.begin(), pressures.end(),
                   [](const PressureSample* a, const PressureSample* b) { return a->app_t_s < b->app_t_s; });
  return pressures;
}

/// The start landmark and its anchor into out (when the log has landmarks).
void take_start_landmark(const SensorLog& log, const AdapterOptions& options, AdaptedLog& out) {
  if (log.landmarks.empty()) return;
  const Landmark& first = log.landmarks.front();
  out.start_landmark = first;
  engine::Anchor anchor;
  anchor.lat_deg = first.lat_deg;
  anchor.lon_deg = first.lon_deg;
  anchor.floor = first.floor;
  anchor.sigma_m = options.anchor_sigma_m;
  out.start_anchor = anchor;
}

/// The epoch times: a grid at the rate from the start (the anchor's time, or the log's start) to
/// the end (truncated at max_duration_s), with the anchor's time among them.
std::vector<double> epoch_times(const SensorLog& log, const AdapterOptions& options, double rate, AdaptedLog& out) {
  const bool anchored = options.start_at_anchor && out.start_landmark.has_value();
  double t_first = anchored ? out.start_landmark->t_s : log.first_t_s;
  double t_last = log.last_t_s;
  if (!(t_last - t_first <= options.max_duration_s)) {  // also catches NaN
    t_last = t_first + options.max_duration_s;
    out.truncated = true;
  }
  std::vector<double> times;
  if (anchored) times.push_back(t_first);
  if (std::isfinite(t_first) && std::isfinite(t_last)) {
    // An integer count (a double k += 1 stops moving at large magnitudes).
    const double k0 = std::ceil(t_first * rate - 1e-9);
    const auto count = static_cast<std::int64_t>(std::floor((t_last + 1e-9) * rate - k0)) + 1;
    for (std::int64_t i = 0; i < count; ++i) {
      const double t = (k0 + static_cast<double>(i)) / rate;
      if (!times.empty() && t <= times.back() + 1e-9) continue;
      times.push_back(t);
    }
  }
  // The anchor epoch when epochs start at the log start: insert at the landmark time.
  if (!anchored && out.start_landmark) {
    double ta = out.start_landmark->t_s;
    auto it = std::lower_bound(times.begin(), times.end(), ta - 1e-9);
    if (it == times.end() || std::abs(*it - ta) > 1e-9) times.insert(it, ta);
  }
  return times;
}

/// Builds the epochs window by window (t_prev, t]: cursors into the steps, fixes and pressures,
/// and the gyroscope's alignment.
class EpochAssembler {
 public:
  EpochAssembler(AdaptedLog& out, const std::vector<const GnssSample*>& fixes,
                 const std::vector<const PressureSample*>& pressures, const std::vector<HeadingSample>& gyro_heading,
                 bool gyro_control)
      : out_(out), fixes_(fixes), pressures_(pressures), gyro_heading_(gyro_heading), gyro_control_(gyro_control) {}

  /// Steps, fixes and pressures up to t_prev (before the first window) count (steps) or are skipped.
  void skip_to(double t_prev) {
    while (step_i_ < out_.steps.size() && out_.steps[step_i_].t_s <= t_prev) {
      ++step_i_;
      ++step_count_;
    }
    while (fix_i_ < fixes_.size() && fixes_[fix_i_]->app_t_s <= t_prev) ++fix_i_;
    while (pres_i_ < pressures_.size() && pressures_[pres_i_]->app_t_s <= t_prev) ++pres_i_;
  }

  engine::Epoch epoch(std::size_t k, double t_prev, double t) {
    engine::Epoch e;
    e.t_s = t;
    e.seq = static_cast<std::int64_t>(k);
    add_steps(t, e);
    add_compasses(t_prev, t, e);
    add_pressure(t, e);
    add_fix(t, e);
    if (!anchor_done_ && out_.start_anchor && std::abs(t - out_.start_t_s) < 1e-9) {
      e.anchor = out_.start_anchor;
      anchor_done_ = true;
    }
    return e;
  }

 private:
  /// The cumulative count at t, with the mean length of the window's steps.
  void add_steps(double t, engine::Epoch& e) {
    double len_sum = 0.0;
    int len_n = 0;
    while (step_i_ < out_.steps.size() && out_.steps[step_i_].t_s <= t) {
      len_sum += out_.steps[step_i_].length_m;
      ++len_n;
      ++step_i_;
      ++step_count_;
    }
    engine::StepReading steps;
    steps.count = step_count_;
    if (len_n > 0) steps.step_length_m = len_sum / len_n;
    e.steps = steps;
  }

  void add_compasses(double t_prev, double t, engine::Epoch& e) {
    if (gyro_control_) {
      // Slot 0 carries the gyroscope's turns. Its absolute value is aligned once, at the first
      // epoch with both headings, with slot 1 (the phone's own orientation), so that a reading of
      // slot 0 still reads as a heading of the phone.
      if (auto az = circular_mean_rad(gyro_heading_, t_prev, t)) {
        if (!gyro_aligned_) {
          if (auto ref = circular_mean_rad(out_.ahrs_heading, t_prev, t)) {
            gyro_alignment_rad_ = engine::wrap_angle_rad(*ref - *az);
            gyro_aligned_ = true;
          }
        }
        if (gyro_aligned_) {
          engine::CompassReading c;
          c.sensor = 0;
          c.azimuth_rad = engine::wrap_angle_rad(*az + gyro_alignment_rad_);
          e.compass.push_back(c);
        }
      }
    } else if (auto az = circular_mean_rad(out_.mag_heading, t_prev, t)) {
      engine::CompassReading c;
      c.sensor = 0;
      c.azimuth_rad = *az;
      double f = 0.0;
      int n = 0;
      auto it = std::upper_bound(out_.mag_heading.begin(), out_.mag_heading.end(), t_prev,
                                 [](double tt, const HeadingSample& h) { return tt < h.t_s; });
      for (; it != out_.mag_heading.end() && it->t_s <= t; ++it, ++n) f += it->field_ut;
      if (n > 0) c.field_ut = f / n;
      e.compass.push_back(c);
    }
    if (auto az = circular_mean_rad(out_.ahrs_heading, t_prev, t)) {
      engine::CompassReading c;
      c.sensor = 1;
      c.azimuth_rad = *az;
      e.compass.push_back(c);
    }
  }

  /// The window's mean pressure.
  void add_pressure(double t, engine::Epoch& e) {
    double p_sum = 0.0;
    int p_n = 0;
    while (pres_i_ < pressures_.size() && pressures_[pres_i_]->app_t_s <= t) {
      p_sum += pressures_[pres_i_]->pressure_hpa;
      ++p_n;
      ++pres_i_;
    }
    if (p_n > 0) {
      engine::PressureReading p;
      p.sensor = 0;
      p.pressure_hpa = p_sum / p_n;
      e.pressure.push_back(p);
    }
  }

  /// The window's latest fix (the ones before it are superseded).
  void add_fix(double t, engine::Epoch& e) {
    const GnssSample* latest = nullptr;
    while (fix_i_ < fixes_.size() && fixes_[fix_i_]->app_t_s <= t) {
      if (latest) ++out_.gnss_superseded;
      latest = fixes_[fix_i_];
      ++fix_i_;
    }
    if (!latest) return;
    engine::GnssFix g;
    g.receiver = 0;
    g.lat_deg = latest->lat_deg;
    g.lon_deg = latest->lon_deg;
    g.height_m = latest->altitude_m;
    g.accuracy_m = latest->accuracy_m;
    g.satellites = latest->satellites_in_use;
    g.speed_mps = latest->speed_mps;
    if (latest->speed_mps > 0.0) g.course_rad = engine::wrap_angle_rad(engine::deg_to_rad(latest->bearing_deg));
    e.gnss.push_back(g);
    ++out_.gnss_fixes_used;
  }

  AdaptedLog& out_;
  const std::vector<const GnssSample*>& fixes_;
  const std::vector<const PressureSample*>& pressures_;
  const std::vector<HeadingSample>& gyro_heading_;
  const bool gyro_control_;
  std::size_t step_i_ = 0;  ///< first step with t > previous epoch time
  std::int64_t step_count_ = 0;
  std::size_t fix_i_ = 0;
  std::size_t pres_i_ = 0;
  bool anchor_done_ = false;
  bool gyro_aligned_ = false;
  double gyro_alignment_rad_ = 0.0;  ///< slot 1 minus the gyroscope heading at the first epoch
};

}  // namespace

AdaptedLog adapt_phone_log(const SensorLog& log, const AdapterOptions& options) {
  AdaptedLog out;
  const double rate = options.epoch_rate_hz > 0.0 ? options.epoch_rate_hz : 2.0;
  const double period = 1.0 / rate;

  out.steps = detect_steps(log.accel, options.steps);
  out.mag_heading = magnetometer_headings(log.accel, log.mag, options.heading);
  out.ahrs_heading = ahrs_headings(log.ahrs, options.ahrs_source);
  // Slot 0 from the gyroscope: a log without one has no slot 0 (its turns are then unknown), never
  // the magnetometer under the gyroscope's name.
  const bool gyro_control = options.control_source == ControlHeadingSource::gyroscope;
  std::vector<HeadingSample> gyro_heading;
  if (gyro_control) gyro_heading = gyroscope_headings(log.accel, log.gyro, options.heading);

  const std::vector<const GnssSample*> fixes = selected_fixes(log, options, out);
  const std::vector<const PressureSample*> pressures = sorted_pressures(log);
  take_start_landmark(log, options, out);
  const std::vector<double> times = epoch_times(log, options, rate, out);

  out.start_t_s = out.start_landmark ? out.start_landmark->t_s : (times.empty() ? 0.0 : times.front());
  out.epochs.reserve(times.size());
  EpochAssembler assemble(out, fixes, pressures, gyro_heading, gyro_control);
  double t_prev = times.empty() ? 0.0 : times.front() - period;
  if (!times.empty()) assemble.skip_to(t_prev);
  for (std::size_t k = 0; k < times.size(); ++k) {
    out.epochs.push_back(assemble.epoch(k, t_prev, times[k]));
    t_prev = times[k];
  }
  return out;
}

}  // namespace wikaf::import
