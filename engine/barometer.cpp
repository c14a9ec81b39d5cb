#include "engine/barometer.hpp"

#include <cmath>
#include <limits>

#include "engine/units.hpp"

namespace wikaf::engine {
namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
bool valid_pressures(double a_hpa, double b_hpa) { return a_hpa > 0.0 && b_hpa > 0.0; }
}  // namespace

double saturation_vapour_pressure_hpa(double temperature_c) {
  return 6.112 * std::exp(17.62 * temperature_c / (243.12 + temperature_c));
}

double vapour_pressure_hpa(double temperature_c, double relative_humidity_pct) {
  return relative_humidity_pct / 100.0 * saturation_vapour_pressure_hpa(temperature_c);
}

double virtual_temperature_k(double temperature_c, double vapour_pressure_hpa, double pressure_hpa) {
  constexpr double kOneMinusEpsilon = 1.0 - 0.622;  // 1 - M_water / M_dry air
  return (temperature_c + kZeroCelsiusK) / (1.0 - kOneMinusEpsilon * vapour_pressure_hpa / pressure_hpa);
}

double normal_gravity_mps2(double latitude_deg, double height_m) {
  // WGS84: gamma_e, k = (b gamma_p)/(a gamma_e) - 1, e^2.
  constexpr double kGammaEquator = 9.7803253359;
  constexpr double kSomiglianaK = 0.00193185265241;
  constexpr double kE2 = 0.00669437999013;
  constexpr double kFreeAirGradient = 3.086e-6;  // s^-2
  const double s = std::sin(deg_to_rad(latitude_deg));
  const double s2 = s * s;
  return kGammaEquator * (1.0 + kSomiglianaK * s2) / std::sqrt(1.0 - kE2 * s2) - kFreeAirGradient * height_m;
}

double height_difference_hypsometric_m(double p_from_hpa, double p_to_hpa, const AirState& air, bool standard_gravity) {
  if (!valid_pressures(p_from_hpa, p_to_hpa)) return kNaN;
  const double p_mean_hpa = 0.5 * (p_from_hpa + p_to_hpa);
  const double e_hpa = vapour_pressure_hpa(air.temperature_c, air.relative_humidity_pct);
  const double tv_k = virtual_temperature_k(air.temperature_c, e_hpa, p_mean_hpa);
  const double g_mps2 =
      standard_gravity ? kStandardGravityMps2 : normal_gravity_mps2(air.latitude_deg, air.mean_height_m);
  return kDryAirGasConstantJPerKgK * tv_k / g_mps2 * std::log(p_from_hpa / p_to_hpa);
}

double height_difference_jordan_m(double p_from_hpa, double p_to_hpa, const AirState& air) {
  if (!valid_pressures(p_from_hpa, p_to_hpa)) return kNaN;
  const double p_mean_hpa = 0.5 * (p_from_hpa + p_to_hpa);
  const double e_hpa = vapour_pressure_hpa(air.temperature_c, air.relative_humidity_pct);
  const double t = air.temperature_c;
  return 18400.0 * std::log10(p_from_hpa / p_to_hpa) * (1.0 + 0.003665 * t) * (1.0 + 0.377 * e_hpa / p_mean_hpa) *
         (1.0 + 0.00265 * std::cos(2.0 * deg_to_rad(air.latitude_deg))) *
         (1.0 + 2.0 * air.mean_height_m / kJordanEarthRadiusM);
}

double height_difference_central_european_m(double p_from_hpa, double p_to_hpa, double temperature_c) {
  if (!valid_pressures(p_from_hpa, p_to_hpa)) return kNaN;
  return 18464.0 * (1.0 + 0.003665 * temperature_c) * std::log10(p_from_hpa / p_to_hpa);
}

const char* to_string(HeightFormula f) {
  switch (f) {
    case HeightFormula::hypsometric: return "hypsometric";
    case HeightFormula::jordan: return "jordan";
    case HeightFormula::central_european: return "central_european";
  }
  return "unknown";
}

double height_difference_m(HeightFormula formula, double p_from_hpa, double p_to_hpa, const AirState& air) {
  switch (formula) {
    case HeightFormula::hypsometric: return height_difference_hypsometric_m(p_from_hpa, p_to_hpa, air);
    case HeightFormula::jordan: return height_difference_jordan_m(p_from_hpa, p_to_hpa, air);
    case HeightFormula::central_european:
      return height_difference_central_european_m(p_from_hpa, p_to_hpa, air.temperature_c);
  }
  return kNaN;
}

}  // namespace wikaf::engine
