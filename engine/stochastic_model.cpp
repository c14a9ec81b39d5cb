#include "engine/stochastic_model.hpp"

#include "engine/units.hpp"

namespace wikaf::engine {

StochasticModel paper_table1_model() {
  StochasticModel m;
  // GNSS A: eTrex, r.m.s. 2-3 m absolute, a few dm relative.
  m.gnss[0] = {.default_accuracy_m = 2.5, .min_accuracy_m = 0.5, .white_sigma_m = 0.3, .bias_tau_s = 40.0};
  // GNSS B: DRM III, r.m.s. 5-8 m absolute, about 1 m relative.
  m.gnss[1] = {.default_accuracy_m = 6.5, .min_accuracy_m = 1.0, .white_sigma_m = 1.0, .bias_tau_s = 20.0};
  // Compass A: HMR 3000, 3.5-4.5 gon walking, 0.13-0.22 gon static, reacts at once.
  m.compass[0] = {.sigma_walking_rad = gon_to_rad(4.0), .sigma_static_rad = gon_to_rad(0.2),
                  .lag_s = 0.0, .offset_sigma_rad = gon_to_rad(5.0)};
  // Compass B: DRM III, 2-3.5 gon walking, 0.85 gon static, low-pass.
  m.compass[1] = {.sigma_walking_rad = gon_to_rad(2.8), .sigma_static_rad = gon_to_rad(0.85),
                  .lag_s = 2.0, .offset_sigma_rad = gon_to_rad(5.0)};
  m.barometer[0] = {.sigma_m = 0.25};  // PTB 220: 0.11-0.33 m
  m.barometer[1] = {.sigma_m = 1.0};   // DRM III: 1.0 m
  m.steps = {.step_length_m = 0.72, .step_length_sigma_m = 0.05, .scale_sigma = 0.10, .standstill_after_s = 1.5};
  return m;
}

}  // namespace wikaf::engine
