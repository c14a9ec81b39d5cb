#pragma once
// Angle and unit helpers. The engine works in SI units and radians; human units (degrees, gon,
// hPa) are converted once at the boundary with these functions.
#include <cmath>
#include <numbers>

namespace wikaf::engine {

inline constexpr double kPi = std::numbers::pi;
inline constexpr double kRadPerDeg = kPi / 180.0;
inline constexpr double kRadPerGon = kPi / 200.0;

constexpr double deg_to_rad(double angle_deg) { return angle_deg * kRadPerDeg; }
constexpr double rad_to_deg(double angle_rad) { return angle_rad / kRadPerDeg; }
constexpr double gon_to_rad(double angle_gon) { return angle_gon * kRadPerGon; }
constexpr double rad_to_gon(double angle_rad) { return angle_rad / kRadPerGon; }

/// Wraps an angle to (-pi, pi].
inline double wrap_angle_rad(double angle_rad) {
  double a = std::remainder(angle_rad, 2.0 * kPi);  // [-pi, pi]
  if (a <= -kPi) a += 2.0 * kPi;
  return a;
}

/// sin(x)/x, with its series near zero (numerically safe for the causal circular model).
inline double sinc(double x) {
  if (std::abs(x) < 1e-4) return 1.0 - x * x / 6.0;
  return std::sin(x) / x;
}

/// d/dx of sinc(x).
inline double sinc_derivative(double x) {
  if (std::abs(x) < 1e-4) return -x / 3.0;
  return (x * std::cos(x) - std::sin(x)) / (x * x);
}

}  // namespace wikaf::engine
