#pragma once
// The stochastic model: a priori sigmas per sensor slot, defaults from the paper's Table 1
// (spec section 2). The prefilter picks the sigmas used for each epoch from this model and the
// situation; device profiles override it.
#include <array>
#include <string>

#include "engine/epoch.hpp"

namespace wikaf::engine {

struct GnssReceiverProfile {
  double default_accuracy_m = 3.0;  ///< horizontal 1-sigma (DRMS) when the fix reports none, m
  double min_accuracy_m = 0.5;      ///< floor on the horizontal 1-sigma, m
  double white_sigma_m = 0.3;       ///< per-axis white part of the error (relative accuracy), m
  double bias_tau_s = 40.0;         ///< correlation time of the slowly varying part, s
  double accuracy_scale = 1.0;      ///< reported accuracy x this = the 1-sigma used (a device whose
                                    ///< reports are optimistic, e.g. a phone indoors, gets > 1)
};

struct CompassProfile {
  double sigma_walking_rad = 0.0;  ///< 1-sigma azimuth noise while walking, rad
  double sigma_static_rad = 0.0;   ///< 1-sigma azimuth noise standing still, rad
  double lag_s = 0.0;              ///< low-pass time constant of the instrument, s
  double offset_sigma_rad = 0.0;   ///< a priori 1-sigma of the mounting offset, rad
  /// Random walk of the offset per metre walked, rad^2/m (0: only the slow drift in time). Indoors
  /// the field a compass measures is bent by the building, differently from place to place: the
  /// offset between compass and walking direction then changes with the distance walked, and not
  /// while standing still.
  double offset_drift_rad2_per_m = 0.0;
  /// The reading is the integrated heading of a gyroscope, not a magnetic compass: its turns are
  /// free of magnetic disturbances, and they carry the gyroscope's rate bias.
  bool gyroscope = false;
  /// Gyroscope only: a priori 1-sigma of its rate bias about the vertical, rad/s. Above 0 the
  /// causal model estimates the bias of its control turns (StateLayout::rate_bias).
  double rate_bias_sigma_radps = 0.0;
};

/// External magnetic disturbances (cars, lamp posts, street cabinets; a building's steel) bend both
/// compasses alike. Modelled as one first-order Gauss-Markov angle (sigma 0 = not modelled): for
/// the street, its r.m.s. and correlation time follow from how often, how strong and how long the
/// disturbances are (half_sine_disturbances); for a building's field (the phone profile, measured)
/// it decorrelates with the distance walked instead of with time: the field belongs to the place,
/// so it stays while the walker stands.
struct MagneticDisturbanceProfile {
  double sigma_rad = 0.0;             ///< r.m.s. over the walk, rad
  double tau_s = 0.0;                 ///< correlation time, s (used without a correlation length)
  double correlation_length_m = 0.0;  ///< > 0: correlation length in distance walked, m (tau_s unused)
  /// Whether there is a disturbance to model: an r.m.s. and a correlation length or time. A session
  /// gives the disturbance a state only then (and only then asks disturbance_persistence).
  bool modelled() const { return sigma_rad > 0 && (correlation_length_m > 0 || tau_s > 0); }
};

/// The disturbance's persistence over one step, phi in d+ = phi d + w: exp(-|walked_m| / length)
/// with a correlation length, else exp(-dt_s / tau_s) with a correlation time, else 0 (a profile
/// that is not modelled(): a fresh draw every step).
double disturbance_persistence(const MagneticDisturbanceProfile& p, double dt_s, double walked_m);

/// sigma and tau of the Gauss-Markov process with the same variance and the same integral of the
/// autocorrelation as a train of half-sine disturbances: rate_per_m events per metre walked at
/// speed_mps, peak amplitude uniform in [amp_min, amp_max] rad, duration uniform in [d_min, d_max] s.
MagneticDisturbanceProfile half_sine_disturbances(double rate_per_m, double speed_mps, double amp_min_rad,
                                                  double amp_max_rad, double d_min_s, double d_max_s);

struct BarometerProfile {
  double sigma_m = 0.3;  ///< 1-sigma height noise of one reading, m
};

struct StepProfile {
  double step_length_m = 0.72;        ///< default step length when the device gives none, m
  double step_length_sigma_m = 0.05;  ///< 1-sigma of a single step's length, m
  double scale_sigma = 0.10;          ///< a priori 1-sigma of the step-length scale factor
  double standstill_after_s = 1.5;    ///< no step for this long means standing still, s
  /// The going of a stair step (its horizontal depth), the horizontal distance of a step on stairs
  /// whatever the walker's step length, m: the step rule of building codes (two risers and one
  /// going make 0.59-0.65 m, with risers of 0.16-0.19 m) gives 0.25-0.31 m.
  double stair_going_m = 0.28;
  double stair_going_sigma_m = 0.03;  ///< its spread between stairways, m
};

struct StochasticModel {
  /// The device profile this model is (engine/device_profile.hpp: "paper-table1", "phone"): the
  /// knowledge base chooses its sigma table's rows by it.
  std::string profile = "paper-table1";
  std::array<GnssReceiverProfile, kSensorSlots> gnss{};
  std::array<CompassProfile, kSensorSlots> compass{};
  std::array<BarometerProfile, kSensorSlots> barometer{};
  StepProfile steps{};
  MagneticDisturbanceProfile magnetic{};
};

/// The paper's instruments (Table 1): eTrex + DRM III GNSS, HMR 3000 + DRM III compass,
/// PTB 220 + DRM III barometer, DRM III step counter.
StochasticModel paper_table1_model();

}  // namespace wikaf::engine
