#include "sim/simulator.hpp"

#include <algorithm>
#include <cmath>

#include "sim/random.hpp"
#include "engine/units.hpp"

namespace wikaf::engine {

namespace {

struct LegGeometry {
  double y0, x0, y1, x1, length_m, start_m, heading_rad;
};

std::vector<LegGeometry> legs(const Scenario& s) {
  std::vector<LegGeometry> out;
  double y = s.start_y_east_m, x = s.start_x_north_m, d = 0.0;
  for (const ScenarioLeg& l : s.route) {
    const double dy = l.to_y_east_m - y, dx = l.to_x_north_m - x;
    const double len = std::hypot(dy, dx);
    out.push_back({y, x, l.to_y_east_m, l.to_x_north_m, len, d, std::atan2(dy, dx)});
    d += len;
    y = l.to_y_east_m, x = l.to_x_north_m;
  }
  return out;
}

GnssClass class_at(const Scenario& s, int leg, double along_m) {
  const ScenarioLeg& l = s.route[leg];
  for (const ScenarioLeg::Stretch& st : l.gnss)
    if (along_m <= st.until_m) return st.gnss_class;
  return l.gnss.empty() ? GnssClass::none : l.gnss.back().gnss_class;
}

// Pressure at height h (standard atmosphere near the ground, isothermal layer).
double pressure_at_hpa(double p0_hpa, double height_m, double temperature_c) {
  const double T = temperature_c + 273.15;
  return p0_hpa * std::exp(-9.80665 * 0.0289644 * height_m / (8.31446 * T));
}

}  // namespace

double route_length_m(const Scenario& s) {
  double total = 0.0;
  for (const LegGeometry& g : legs(s)) total += g.length_m;
  return total;
}

std::vector<double> corner_distances_m(const Scenario& s) {
  std::vector<double> out;
  const auto g = legs(s);
  for (size_t i = 1; i < g.size(); ++i) out.push_back(g[i].start_m);
  return out;
}

void route_point(const Scenario& s, double distance_m, double& y, double& x, double& heading, int& leg) {
  const auto g = legs(s);
  leg = 0;
  for (size_t i = 0; i < g.size(); ++i) {
    leg = static_cast<int>(i);
    if (distance_m <= g[i].start_m + g[i].length_m) break;
  }
  const LegGeometry& l = g[leg];
  const double f = l.length_m > 0 ? std::clamp((distance_m - l.start_m) / l.length_m, 0.0, 1.0) : 0.0;
  y = l.y0 + f * (l.y1 - l.y0);
  x = l.x0 + f * (l.x1 - l.x0);
  heading = l.heading_rad;
}

GnssErrorSplit gnss_error_split(const GnssBehaviour& b) {
  const double sigma_axis = b.sigma_m / std::sqrt(2.0);
  const double white = std::min(b.white_sigma_m, sigma_axis);
  return {white, std::sqrt(std::max(sigma_axis * sigma_axis - white * white, 0.0)), std::max(b.tau_s, 1e-3)};
}

namespace {

/// One simulated walk, epoch by epoch. The random draws come in a fixed order (the disturbance
/// schedule first, then per epoch: each receiver, each compass, each barometer, the steps), so a
/// seed gives the same walk whichever errors are simulated.
class WalkSimulator {
 public:
  WalkSimulator(const Scenario& s, const SimulationOptions& opt)
      : s_(s),
        opt_(opt),
        rng_(opt.seed),
        geometry_(legs(s)),
        total_m_(route_length_m(s)),
        dt_(1.0 / s.epoch_rate_hz),
        frame_(s.origin.lat_deg, s.origin.lon_deg, s.origin.height_m) {
    draw_disturbances();
    next_step_at_m_ = std::max(0.2, rng_.normal(s.step_length_m, s.step_length_sd_m));
    p_surface_hpa_ = pressure_at_hpa(opt.sea_level_pressure_hpa, s.origin.height_m, opt.temperature_c);
    dp_dh_hpa_per_m_ = p_surface_hpa_ * 9.80665 * 0.0289644 / (8.31446 * (opt.temperature_c + 273.15));
  }

  std::vector<SimEpoch> run() {
    std::vector<SimEpoch> out;
    const int n = static_cast<int>(std::floor(total_m_ / s_.speed_mps / dt_)) + 1;
    out.reserve(n);
    for (int k = 0; k < n; ++k) out.push_back(epoch(k));
    return out;
  }

 private:
  struct Disturbance {
    double start_t_s, duration_s, bias_rad;
  };

  /// Magnetic disturbance events along the walk. They (and the jumps) are drawn whether or not they
  /// are simulated, so that a walk without them has the same GNSS noise and steps as the walk with
  /// them.
  void draw_disturbances() {
    if (!(s_.disturbance_rate_per_100m > 0)) return;
    double d = 0.0;
    while (true) {
      d += -std::log(1.0 - rng_.uniform()) * 100.0 / s_.disturbance_rate_per_100m;
      if (d >= total_m_) break;
      const double sign = rng_.bernoulli(0.5) ? 1.0 : -1.0;
      disturbances_.push_back({d / s_.speed_mps,
                               rng_.uniform(s_.disturbance_duration_min_s, s_.disturbance_duration_max_s),
                               sign * rng_.uniform(s_.disturbance_bias_min_rad, s_.disturbance_bias_max_rad)});
    }
    if (!opt_.magnetic_disturbances) disturbances_.clear();
  }

  double disturbance_at(double t) const {
    double b = 0.0;
    for (const Disturbance& e : disturbances_)
      if (t >= e.start_t_s && t <= e.start_t_s + e.duration_s)
        b += e.bias_rad * std::sin(kPi * (t - e.start_t_s) / e.duration_s);
    return b;
  }

  SimEpoch epoch(int k) {
    SimEpoch se;
    const double t = k * dt_;
    const double d = std::min(t * s_.speed_mps, total_m_);
    SimTruth& tr = se.truth;
    tr.t_s = t;
    tr.distance_m = d;
    route_point(s_, d, tr.y_east_m, tr.x_north_m, tr.heading_rad, tr.leg);
    tr.gnss_class = class_at(s_, tr.leg, d - geometry_[tr.leg].start_m);
    Epoch& e = se.epoch;
    e.t_s = t;
    e.seq = k;
    for (int r = 0; r < kSensorSlots; ++r) gnss_fix(r, tr, e);
    const double bias = disturbance_at(t);
    for (int c = 0; c < kSensorSlots; ++c) compass_reading(c, bias, tr, e);
    const double drift_hpa = s_.weather_drift_hpa_per_h * t / 3600.0;
    for (int b = 0; b < kSensorSlots; ++b) {
      const double p =
          pressure_at_hpa(opt_.sea_level_pressure_hpa, s_.origin.height_m + tr.height_m, opt_.temperature_c) +
          drift_hpa + dp_dh_hpa_per_m_ * rng_.normal(0.0, s_.barometer_sigma_m[b]);
      e.pressure.push_back({b, p, opt_.temperature_c});
    }
    while (d >= next_step_at_m_) {
      if (!rng_.bernoulli(s_.step_miss_rate)) ++step_count_;
      if (rng_.bernoulli(s_.step_extra_rate)) ++step_count_;
      next_step_at_m_ += std::max(0.2, rng_.normal(s_.step_length_m, s_.step_length_sd_m));
    }
    e.steps = StepReading{step_count_, std::nullopt};
    return se;
  }

  /// Receiver r: its Gauss-Markov error moves on; if it delivers a fix this epoch, the fix (with a
  /// jump of several epochs at the outlier rate) goes into e.
  void gnss_fix(int r, SimTruth& tr, Epoch& e) {
    const GnssBehaviour& b = s_.gnss[static_cast<int>(tr.gnss_class)][r];
    const GnssErrorSplit split = gnss_error_split(b);
    const double white = split.white_sigma_m, gm_sigma = split.gm_sigma_m;
    const double phi = std::exp(-dt_ / split.tau_s);
    for (int a = 0; a < 2; ++a) {
      if (!gm_started_[r])
        gm_[r][a] = rng_.normal(0.0, gm_sigma);
      else
        gm_[r][a] = phi * gm_[r][a] + std::sqrt(1.0 - phi * phi) * gm_sigma * rng_.normal();
    }
    gm_started_[r] = true;
    if (b.availability <= 0 || !rng_.bernoulli(b.availability)) {
      if (jump_left_[r] > 0) --jump_left_[r];
      return;
    }
    if (jump_left_[r] == 0 && b.outlier_m > 0 && rng_.bernoulli(b.outlier_rate)) {
      const double dir = rng_.uniform(-kPi, kPi);
      jump_[r] = {b.outlier_m * std::sin(dir), b.outlier_m * std::cos(dir)};
      jump_left_[r] = 1 + static_cast<int>(rng_.uniform() * 3.0);
    }
    double ey = gm_[r][0] + white * rng_.normal(), ex = gm_[r][1] + white * rng_.normal();
    if (jump_left_[r] > 0) {
      if (opt_.gnss_outliers) {
        ey += jump_[r][0];
        ex += jump_[r][1];
        tr.gnss_outlier_m[r] = std::hypot(jump_[r][0], jump_[r][1]);
      }
      --jump_left_[r];
    }
    tr.gnss_delivered[r] = true;
    const GeoPoint g = frame_.to_geo(tr.y_east_m + ey, tr.x_north_m + ex, 0.0);
    GnssFix f;
    f.receiver = r;
    f.lat_deg = g.lat_deg;
    f.lon_deg = g.lon_deg;
    f.height_m = g.height_m;  // to_geo gives the ellipsoidal height itself, origin included
    f.accuracy_m = b.sigma_m;
    const int cls = static_cast<int>(tr.gnss_class);
    f.satellites = cls == 0 ? 9 : cls == 1 ? 7 : 5;
    f.hdop = cls == 0 ? 1.0 : cls == 1 ? 1.7 : 3.2;
    e.gnss.push_back(f);
  }

  /// Compass c: the disturbed heading through the compass's low-pass (its lag), its mounting
  /// offset and noise.
  void compass_reading(int c, double bias_rad, SimTruth& tr, Epoch& e) {
    const CompassBehaviour& cb = s_.compass[c];
    const double target = tr.heading_rad + bias_rad;
    double reading_rad, disturbance_rad;
    if (cb.lag_s > 0) {
      const double g = 1.0 - std::exp(-dt_ / cb.lag_s);
      if (!lp_started_[c])
        lp_heading_[c] = target, lp_disturbance_[c] = bias_rad;
      else {
        lp_heading_[c] = wrap_angle_rad(lp_heading_[c] + g * wrap_angle_rad(target - lp_heading_[c]));
        lp_disturbance_[c] += g * (bias_rad - lp_disturbance_[c]);
      }
      lp_started_[c] = true;
      reading_rad = lp_heading_[c];
      disturbance_rad = lp_disturbance_[c];
    } else {
      reading_rad = target;
      disturbance_rad = bias_rad;
    }
    tr.compass_disturbance_rad[c] = disturbance_rad;
    e.compass.push_back({c, wrap_angle_rad(reading_rad + cb.mounting_offset_rad + rng_.normal(0.0, cb.sigma_rad)), {}});
  }

  const Scenario& s_;
  const SimulationOptions& opt_;
  Rng rng_;
  const std::vector<LegGeometry> geometry_;
  const double total_m_;
  const double dt_;
  const LocalFrame frame_;
  std::vector<Disturbance> disturbances_;
  // Receiver error states (per axis), outlier state.
  std::array<std::array<double, 2>, kSensorSlots> gm_{};
  std::array<bool, kSensorSlots> gm_started_{};
  std::array<int, kSensorSlots> jump_left_{};
  std::array<std::array<double, 2>, kSensorSlots> jump_{};
  // Compass low-pass states: of the disturbed heading, and of the disturbance alone.
  std::array<double, kSensorSlots> lp_heading_{}, lp_disturbance_{};
  std::array<bool, kSensorSlots> lp_started_{};
  double next_step_at_m_ = 0.0;
  std::int64_t step_count_ = 0;
  double p_surface_hpa_ = 0.0, dp_dh_hpa_per_m_ = 0.0;  // hPa, hPa per m
};

}  // namespace

std::vector<SimEpoch> simulate(const Scenario& s, const SimulationOptions& opt) {
  if (s.route.empty() || !(s.speed_mps > 0) || !(s.epoch_rate_hz > 0)) return {};
  return WalkSimulator(s, opt).run();
}

}  // namespace wikaf::engine
