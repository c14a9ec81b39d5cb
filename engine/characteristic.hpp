#pragma once
// Building-specific characteristic ("Kennlinie", spec section 5, paper 2.3): the functional
// relation between pressure change and height change in one building, fitted by least-squares
// adjustment (Gauss-Markov model, equal weights) from calibration readings on several known
// levels. Every coefficient is t-tested; only significant terms are kept.
//
// Sign convention: dh = h - h_ref (metres, positive up), dp = p_ref - p (hPa, the pressure DROP,
// positive up), so that the paper's building reads dp = 0.1148 dh + 0.012.
//
// Candidate models (coefficients b = offset, a = slope, c = curvature):
//   linear      dp = b + a dh
//   parabolic   dp = b + a dh + c dh^2                  (c in hPa/m^2)
//   hyperbolic  dp = b + a dh / (1 + c dh)              (c in 1/m)
// The hyperbolic form is the (1,1) Pade approximant of the barometric law
// dp = p_ref (1 - exp(-dh/H)) = p_ref (dh/H) / (1 + dh/(2H)) + O(dh^3), a rectangular hyperbola
// that contains the linear model (c = 0), stays monotonic, and has a closed-form inverse
// dh = (dp - b) / (a - c (dp - b)). For air c is about 1/(2H) = 6e-5 1/m (H about 8 km), far below
// what a building's campaign can resolve, so it is only kept where some other effect (a stack
// effect, a pressurised stairwell) bends the curve. It is fitted by Gauss-Newton from the linear
// solution.
//
// Selection: fit linear; reject when the slope a is not significant. Fit each extended candidate
// (needs at least 3 levels); keep it only if its c passes the two-sided t-test at alpha; among the
// kept ones take the smaller residual r.m.s. Then, unless Options::keep_offset, drop an
// insignificant offset b and refit.
#include <array>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Dense>

namespace wikaf::engine {

enum class CharacteristicModel { linear, parabolic, hyperbolic };
const char* to_string(CharacteristicModel m);

/// One calibration reading: the known height of the level it was taken on and the pressure.
struct CalibrationReading {
  double height_m = 0.0;      ///< known height of the level (any common datum), m
  double pressure_hpa = 0.0;  ///< pressure read there, hPa
};

/// One observation of the characteristic: height change and pressure drop against the reference.
struct CharacteristicPoint {
  double height_change_m = 0.0;      ///< dh = h - h_ref, m
  double pressure_change_hpa = 0.0;  ///< dp = p_ref - p, hPa
};

/// Coefficient indices in Characteristic::coefficients, covariance and t_values.
enum CharacteristicCoefficient : int { kOffset = 0, kSlope = 1, kCurvature = 2 };

/// A fitted characteristic (one model) and its statistics.
struct Characteristic {
  CharacteristicModel model = CharacteristicModel::linear;
  bool has_offset = true;  ///< false: b was insignificant and fixed to 0
  /// [b hPa, a hPa/m, c (hPa/m^2 parabolic, 1/m hyperbolic)]; absent terms are 0.
  Eigen::Vector3d coefficients = Eigen::Vector3d::Zero();
  /// Covariance of the coefficients (a posteriori, s0^2 Qxx), same order; rows/columns of absent
  /// terms are 0.
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  /// t = coefficient / its standard deviation; 0 for absent terms, +-inf if the residuals vanish.
  Eigen::Vector3d t_values = Eigen::Vector3d::Zero();
  double t_critical = 0.0;        ///< two-sided Student-t quantile at alpha with dof
  double residual_rms_hpa = 0.0;  ///< sqrt(sum v^2 / n), hPa
  double sigma0_hpa = 0.0;        ///< a posteriori standard deviation of one reading, sqrt(v'v / dof)
  int degrees_of_freedom = 0;     ///< n - number of estimated coefficients
  int readings = 0;
  int levels = 0;
  double reference_height_m = 0.0;      ///< h_ref of the campaign (when fitted from readings)
  double reference_pressure_hpa = 0.0;  ///< p_ref of the campaign (0 when fitted from points)

  double offset_hpa() const { return coefficients[kOffset]; }
  double slope_hpa_per_m() const { return coefficients[kSlope]; }
  double curvature() const { return coefficients[kCurvature]; }
};

/// The paper's building (TU Wien, floor height 3.70 m): dp = 0.1148 dh + 0.012.
Characteristic paper_building_characteristic();

/// Pressure drop predicted by the characteristic for a height change: dp(dh), hPa.
double pressure_change_hpa(const Characteristic& c, double height_change_m);

/// The inverse: height change for a pressure drop, m. nullopt where the model has no (monotonic)
/// inverse (parabola's discriminant < 0, hyperbola beyond its asymptote).
std::optional<double> height_change_m(const Characteristic& c, double pressure_change_hpa);

enum class CharacteristicError {
  none,
  invalid_reading,        ///< NaN/inf height or pressure, non-positive pressure
  too_few_readings,       ///< fewer than Options::min_readings, or no degree of freedom left
  one_level_only,         ///< fewer than Options::min_levels distinct levels
  non_monotonic,          ///< mean pressure drop does not increase strictly with level height
  slope_not_significant,  ///< the slope a fails the t-test: pressure does not follow height
  singular                ///< normal equations singular (degenerate geometry)
};
const char* to_string(CharacteristicError e);

struct CharacteristicOptions {
  double alpha = 0.05;              ///< significance level of the two-sided t-tests
  int min_readings = 4;             ///< minimum number of readings in total
  int min_levels = 2;               ///< minimum number of distinct levels
  double level_tolerance_m = 0.10;  ///< readings within this of each other belong to one level, m
  bool try_parabolic = true;        ///< test the parabolic candidate (needs >= 3 levels)
  bool try_hyperbolic = true;       ///< test the hyperbolic candidate (needs >= 3 levels)
  bool keep_offset = false;         ///< keep b even if insignificant
  /// Reference for readings -> points: the lowest level's height and, unless given, the mean
  /// pressure of the readings on that level.
  std::optional<double> reference_height_m;
  std::optional<double> reference_pressure_hpa;
  int max_gauss_newton_iterations = 50;
};

/// Fit statistics of one candidate model (for reporting why a model was or was not chosen).
struct CandidateFit {
  Characteristic characteristic;
  bool fitted = false;    ///< false when the candidate could not be fitted (too few levels...)
  bool accepted = false;  ///< its highest-order term passed the t-test
  std::string note;       ///< why not fitted / not accepted
};

struct CharacteristicFit {
  Characteristic characteristic;         ///< the chosen model
  std::vector<CandidateFit> candidates;  ///< linear, parabolic, hyperbolic, in that order
};

/// Result of a fit: error == none and the fit, or an error code and a message for a person.
struct CharacteristicResult {
  CharacteristicError error = CharacteristicError::none;
  std::string message;
  CharacteristicFit fit;
  bool ok() const { return error == CharacteristicError::none; }
};

/// Turns readings on known levels into points against the reference (see Options).
std::vector<CharacteristicPoint> characteristic_points(std::span<const CalibrationReading> readings,
                                                       const CharacteristicOptions& options,
                                                       double* reference_height_m = nullptr,
                                                       double* reference_pressure_hpa = nullptr);

/// Fits the characteristic from points (dh, dp) and chooses the model by test.
CharacteristicResult fit_characteristic(std::span<const CharacteristicPoint> points,
                                        const CharacteristicOptions& options = {});

/// Fits from raw readings on known levels (reference per Options).
CharacteristicResult fit_characteristic(std::span<const CalibrationReading> readings,
                                        const CharacteristicOptions& options = {});

}  // namespace wikaf::engine
