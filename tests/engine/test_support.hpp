#pragma once
// Shared helpers for the engine tests: numeric Jacobians and a small scenario built in code
// (tests never read shared data).
#include <functional>

#include "sim/simulator.hpp"
#include "engine/ekf.hpp"
#include "engine/state.hpp"
#include "engine/units.hpp"

namespace wikaf::engine::testing {

/// A filter at the origin, heading 0, step speed 0, scale 1: variance 0.01 everywhere but the
/// position's, which is position_variance_m2.
inline Ekf filter_at_origin(const StateLayout& s, double position_variance_m2) {
  StateVector x = StateVector::Zero(s.size);
  x(s.scale) = 1.0;
  StateMatrix P = StateMatrix::Identity(s.size, s.size) * 0.01;
  P(s.y, s.y) = P(s.x, s.x) = position_variance_m2;
  Ekf f;
  f.reset(s, x, P);
  return f;
}

/// Central-difference Jacobian of f at x (angles in `angle_rows` differenced with wrapping).
inline StateMatrix numeric_jacobian(const std::function<StateVector(const StateVector&)>& f, const StateVector& x,
                                    int angle_row, double h = 1e-6) {
  const int n = static_cast<int>(x.size());
  StateMatrix J(n, n);
  for (int j = 0; j < n; ++j) {
    StateVector a = x, b = x;
    a(j) += h;
    b(j) -= h;
    StateVector d = f(a) - f(b);
    if (angle_row >= 0) d(angle_row) = wrap_angle_rad(d(angle_row));
    J.col(j) = d / (2 * h);
  }
  return J;
}

/// An L-shaped walk: 120 m north with good GNSS, a right turn, 80 m east of which the middle
/// 40 m have no GNSS, then a left turn and 60 m north with good GNSS.
inline Scenario l_walk() {
  Scenario s;
  s.name = "l-walk";
  s.origin = {48.2, 16.37, 180.0};
  s.start_y_east_m = 0, s.start_x_north_m = 0;
  s.route = {{"north", 0, 120, {{120, GnssClass::good}}},
             {"east", 80, 120, {{20, GnssClass::good}, {60, GnssClass::none}, {80, GnssClass::good}}},
             {"north again", 80, 180, {{60, GnssClass::good}}}};
  for (int c = 0; c < 4; ++c) {
    s.gnss[c][0] = {2.0, 40, 0.95, 0.0, 0.0, 0.3};
    s.gnss[c][1] = {6.0, 20, 0.7, 0.0, 0.0, 1.0};
  }
  s.gnss[3][0].availability = s.gnss[3][1].availability = 0;
  s.compass[0] = {gon_to_rad(4.0), 0.0, gon_to_rad(1.5)};
  s.compass[1] = {gon_to_rad(2.8), 2.0, gon_to_rad(-2.0)};
  s.weather_drift_hpa_per_h = 0.5;
  s.step_miss_rate = 0.02, s.step_extra_rate = 0.01;
  s.sections = {{"gap", 140, 180, "none", 10.0}};
  return s;
}

}  // namespace wikaf::engine::testing
