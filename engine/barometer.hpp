#pragma once
// Barometric height differences (spec section 5, paper 2.3). Three formulas for the height
// difference between two stations from their pressures:
//  (1) the hypsometric formula with virtual temperature and normal gravity at the latitude,
//  (2) Jordan's full ("endgueltige") barometric formula,
//  (3) Jordan's Central-European approximation.
// Sign convention everywhere: height_difference_*(p_from_hpa, p_to_hpa, ...) is h_to - h_from, in
// metres, positive when p_to < p_from (going up).
//
// Conventions (checked against spec section 8's worked example, 980.00 -> 979.55 hPa, 15 C,
// 50 % relative humidity, latitude 48.2 deg):
//  - vapour pressure e = RH * e_s(t) with the Magnus formula over water, WMO/Sonntag (1990)
//    coefficients: e_s = 6.112 hPa * exp(17.62 t / (243.12 + t)); 15 C, 50 % -> e = 8.51 hPa.
//    (The older Magnus coefficients 6.1078/17.27/237.3 give 8.53 hPa; the heights agree to 0.1 mm.)
//  - e/p and the virtual temperature use the mean pressure (P + p) / 2 of the two stations.
//  - hypsometric: dh = R_d T_v / g ln(P/p), R_d = 287.05 J/(kg K),
//    T_v = T / (1 - (1 - 0.622) e/p), g = WGS84 normal gravity (Somigliana) at the latitude,
//    reduced by the free-air gradient 3.086e-6 s^-2 to the mean height. Worked example: 3.8856 m.
//    The spec's 3.887 m is the same formula with standard gravity 9.80665 m/s^2 (i.e. geopotential
//    metres: 3.8866 m); the two differ by 1.0 mm, within the 1 cm required.
//  - Jordan: h = 18400 m log10(P/p) (1 + 0.003665 t)(1 + 0.377 e/p)(1 + 0.00265 cos 2 phi)(1 +
//  2H/r),
//    r = 6 370 km, H the mean height of the two stations above sea level (default 0). Worked
//    example 3.8835 m with H = 0 (3.8838 m with H = 282 m, the standard-atmosphere height of 980
//    hPa).
//  - Central-European: h = 18464 m (1 + 0.003665 t) log10(P/p). Worked example 3.8854 m.
//  - the paper's building characteristic dp = 0.1148 dh + 0.012 gives (0.45 - 0.012)/0.1148 =
//    3.8153 m (see engine/characteristic.hpp).
namespace wikaf::engine {

/// The air between the two stations, as the exact formulas need it.
struct AirState {
  double temperature_c = 15.0;          ///< mean air temperature, degrees Celsius
  double relative_humidity_pct = 50.0;  ///< mean relative humidity, percent (0..100)
  double latitude_deg = 45.0;           ///< geodetic latitude, degrees
  double mean_height_m = 0.0;           ///< mean height above sea level of the two stations, m
};

inline constexpr double kDryAirGasConstantJPerKgK = 287.05;  ///< R_d
inline constexpr double kStandardGravityMps2 = 9.80665;      ///< g_0
inline constexpr double kZeroCelsiusK = 273.15;
inline constexpr double kJordanEarthRadiusM = 6370000.0;  ///< r in Jordan's formula

/// Saturation vapour pressure over water, hPa (Magnus formula, Sonntag 1990 coefficients).
double saturation_vapour_pressure_hpa(double temperature_c);

/// Vapour pressure from temperature and relative humidity (percent), hPa.
double vapour_pressure_hpa(double temperature_c, double relative_humidity_pct);

/// Virtual temperature, kelvin: T / (1 - 0.378 e/p).
double virtual_temperature_k(double temperature_c, double vapour_pressure_hpa, double pressure_hpa);

/// WGS84 normal gravity (Somigliana) at the latitude, minus the free-air gradient times height,
/// m/s^2.
double normal_gravity_mps2(double latitude_deg, double height_m = 0.0);

/// (1) Hypsometric formula with virtual temperature, h_to - h_from in metres. If
/// standard_gravity is true, g_0 = 9.80665 m/s^2 is used instead of the latitude's normal gravity
/// (the result is then in geopotential metres).
double height_difference_hypsometric_m(double p_from_hpa, double p_to_hpa, const AirState& air,
                                       bool standard_gravity = false);

/// (2) Jordan's full barometric formula (spec 5), h_to - h_from in metres.
double height_difference_jordan_m(double p_from_hpa, double p_to_hpa, const AirState& air);

/// (3) Jordan's Central-European approximation, h_to - h_from in metres.
double height_difference_central_european_m(double p_from_hpa, double p_to_hpa, double temperature_c);

/// Which formula a component should use.
enum class HeightFormula { hypsometric, jordan, central_european };
const char* to_string(HeightFormula f);

/// Dispatches to one of the three formulas (central_european uses only air.temperature_c).
double height_difference_m(HeightFormula formula, double p_from_hpa, double p_to_hpa, const AirState& air);

}  // namespace wikaf::engine
