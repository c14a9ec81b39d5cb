#pragma once
// The walk simulator: a scenario (route, GNSS availability per stretch, sensor behaviour per the
// paper's Table 1) becomes epochs with the truth beside them. Seedable and deterministic.
// Conventions of the scenario (vienna-tg2 and scenarios of the same form):
// - GNSS sigma_m is the 1-sigma *horizontal* error (DRMS): per axis sigma_m / sqrt(2); of that,
//   a white part (relative accuracy: white_sigma_m) and a first-order Gauss-Markov part with
//   correlation time tau_s. availability = probability that a 1 Hz fix is delivered;
//   outlier_rate = probability that a fix starts a multipath jump of outlier_m (lasting 1-3 s).
// - compass: white noise sigma, mounting offset, first-order low-pass with time constant lag_s;
//   magnetic disturbances arrive per distance walked, rise and fall as a half sine over their
//   duration; the fast compass follows at once, the slow one through its low-pass.
// - barometers: height noise sigma_m on a pressure that drifts with the weather.
// - steps: true step lengths ~ N(step_length_m, step_length_sd_m); each step is missed or counted
//   twice with the given rates.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "engine/epoch.hpp"
#include "engine/local_frame.hpp"
#include "engine/prefilter.hpp"

namespace wikaf::engine {

struct GnssBehaviour {
  double sigma_m = 0.0;  ///< horizontal 1-sigma (DRMS), m
  double tau_s = 30.0;
  double availability = 0.0;
  double outlier_rate = 0.0;
  double outlier_m = 0.0;
  double white_sigma_m = 0.3;  ///< per-axis white part, m
};

/// How the simulator splits a behaviour's sigma per axis into its white part and its first-order
/// Gauss-Markov part (the white part capped at the axis sigma; tau floored at 1 ms).
struct GnssErrorSplit {
  double white_sigma_m = 0.0;  ///< per axis
  double gm_sigma_m = 0.0;     ///< per axis, stationary
  double tau_s = 0.0;
};
GnssErrorSplit gnss_error_split(const GnssBehaviour& b);

struct ScenarioLeg {
  std::string section;
  double to_y_east_m = 0.0, to_x_north_m = 0.0;
  struct Stretch {
    double until_m;
    GnssClass gnss_class;
  };
  std::vector<Stretch> gnss;  ///< class up to each distance along the leg
};

struct ReportSection {
  std::string name;
  double from_m = 0.0, to_m = 0.0;
  std::string paper_gnss;
  double paper_rms_m = 0.0;
};

struct CompassBehaviour {
  double sigma_rad = 0.0;
  double lag_s = 0.0;
  double mounting_offset_rad = 0.0;
};

struct Scenario {
  std::string name;
  GeoPoint origin;
  double speed_mps = 1.3;
  double step_length_m = 0.72;
  double step_length_sd_m = 0.04;
  double cadence_hz = 1.8;
  double start_y_east_m = 0.0, start_x_north_m = 0.0;
  std::vector<ScenarioLeg> route;
  /// [class][receiver], class index = GnssClass (very_good, good, little, none).
  std::array<std::array<GnssBehaviour, kSensorSlots>, 4> gnss{};
  std::array<CompassBehaviour, kSensorSlots> compass{};
  double disturbance_rate_per_100m = 0.0;
  double disturbance_bias_min_rad = 0.0, disturbance_bias_max_rad = 0.0;
  double disturbance_duration_min_s = 2.0, disturbance_duration_max_s = 8.0;
  std::array<double, kSensorSlots> barometer_sigma_m{0.2, 1.0};
  double weather_drift_hpa_per_h = 0.0;
  double step_miss_rate = 0.0, step_extra_rate = 0.0;
  double epoch_rate_hz = 1.0;
  std::vector<ReportSection> sections;
};

struct SimulationOptions {
  std::uint64_t seed = 1;
  double sea_level_pressure_hpa = 1013.25;
  double temperature_c = 15.0;
  bool gnss_outliers = true;          ///< inject multipath jumps
  bool magnetic_disturbances = true;  ///< inject compass disturbances
};

struct SimTruth {
  double t_s = 0.0;
  double y_east_m = 0.0, x_north_m = 0.0;
  double heading_rad = 0.0;
  double distance_m = 0.0;  ///< along the walk
  double height_m = 0.0;
  int leg = 0;
  GnssClass gnss_class = GnssClass::none;
  std::array<bool, kSensorSlots> gnss_delivered{};
  std::array<double, kSensorSlots> gnss_outlier_m{};           ///< injected jump size (0 = none)
  std::array<double, kSensorSlots> compass_disturbance_rad{};  ///< disturbance in each reading
};

struct SimEpoch {
  Epoch epoch;
  SimTruth truth;
};

/// Total length of the route, m.
double route_length_m(const Scenario& s);
/// Distances along the walk where the route turns (the inner vertices), m.
std::vector<double> corner_distances_m(const Scenario& s);
/// True position and heading at a distance along the walk.
void route_point(const Scenario& s, double distance_m, double& y_east_m, double& x_north_m, double& heading_rad,
                 int& leg);

std::vector<SimEpoch> simulate(const Scenario& s, const SimulationOptions& options);

}  // namespace wikaf::engine
