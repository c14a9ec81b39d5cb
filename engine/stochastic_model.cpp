#include "engine/stochastic_model.hpp"

#include <cmath>

#include "engine/units.hpp"

namespace wikaf::engine {

double disturbance_persistence(const MagneticDisturbanceProfile& p, double dt_s, double walked_m) {
  if (p.correlation_length_m > 0) return std::exp(-std::abs(walked_m) / p.correlation_length_m);
  if (p.tau_s > 0) return std::exp(-dt_s / p.tau_s);
  return 0.0;  // no correlation at all: a fresh draw every step
}

MagneticDisturbanceProfile half_sine_disturbances(double rate_per_m, double speed_mps, double amp_min_rad,
                                                  double amp_max_rad, double d_min_s, double d_max_s) {
  // A pulse A sin(pi t / D) on [0, D]: energy A^2 D / 2, area 2 A D / pi. Events per second: r.
  // Variance = r E[A^2] E[D] / 2; integral of the autocovariance = r E[A^2] E[(2 D / pi)^2];
  // a Gauss-Markov process has variance sigma^2 and integral 2 tau sigma^2.
  const double r = rate_per_m * speed_mps;
  // Moments of a uniform distribution on [a, b]: E[X] = (a + b) / 2, E[X^2] = (a^2 + a b + b^2) / 3.
  const double ea2 = (amp_min_rad * amp_min_rad + amp_min_rad * amp_max_rad + amp_max_rad * amp_max_rad) / 3.0;
  const double ed = 0.5 * (d_min_s + d_max_s);
  const double ed2 = (d_min_s * d_min_s + d_min_s * d_max_s + d_max_s * d_max_s) / 3.0;
  MagneticDisturbanceProfile p;
  p.sigma_rad = std::sqrt(r * ea2 * ed / 2.0);
  p.tau_s = ed > 0 ? 4.0 * ed2 / (kPi * kPi * ed) : 0.0;
  return p;
}

StochasticModel paper_table1_model() {
  StochasticModel m;
  // GNSS A: eTrex, r.m.s. 2-3 m absolute, a few dm relative.
  m.gnss[0] = {.default_accuracy_m = 2.5, .min_accuracy_m = 0.5, .white_sigma_m = 0.3, .bias_tau_s = 40.0};
  // GNSS B: DRM III, r.m.s. 5-8 m absolute, about 1 m relative.
  m.gnss[1] = {.default_accuracy_m = 6.5, .min_accuracy_m = 1.0, .white_sigma_m = 1.0, .bias_tau_s = 20.0};
  // Compass A: HMR 3000, 3.5-4.5 gon walking, 0.13-0.22 gon static, reacts at once.
  m.compass[0] = {.sigma_walking_rad = gon_to_rad(4.0),
                  .sigma_static_rad = gon_to_rad(0.2),
                  .lag_s = 0.0,
                  .offset_sigma_rad = gon_to_rad(5.0)};
  // Compass B: DRM III, 2-3.5 gon walking, 0.85 gon static, low-pass.
  m.compass[1] = {.sigma_walking_rad = gon_to_rad(2.8),
                  .sigma_static_rad = gon_to_rad(0.85),
                  .lag_s = 2.0,
                  .offset_sigma_rad = gon_to_rad(5.0)};
  m.barometer[0] = {.sigma_m = 0.25};  // PTB 220: 0.11-0.33 m
  m.barometer[1] = {.sigma_m = 1.0};   // DRM III: 1.0 m
  m.steps = {.step_length_m = 0.72, .step_length_sigma_m = 0.05, .scale_sigma = 0.10, .standstill_after_s = 1.5};
  // Streets of central Vienna (paper: cars, lamp posts, street cabinets): about one disturbance per
  // 100 m, 15-60 gon at its peak, lasting 2-8 s, at 1.3 m/s walking: r.m.s. 7.2 gon, tau 2.3 s.
  m.magnetic = half_sine_disturbances(0.01, 1.3, gon_to_rad(15.0), gon_to_rad(60.0), 2.0, 8.0);
  return m;
}

}  // namespace wikaf::engine
