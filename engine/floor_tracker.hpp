#pragma once
// Floor tracker, one per session (spec section 5): the height against a reference pressure set at
// an anchor / known floor, both barometers fused by their sigmas in a small Kalman filter
// (state: height, vertical speed), the floor from the building's level heights (or a default
// floor height) with hysteresis and a dwell time against noise, floor transitions as events with
// their time, re-zeroing against slow weather drift while the floor is known and stable, and the
// floor's probability.
//
// Floors follow Apple's and IMDF's sense: ordinal 0 = ground, negative below; a logical level.
// Heights: height_m is relative to the datum of the level heights (floor 0 at 0 m when the default
// floor height applies). Before any known floor the height is relative to the first reading.
//
// Pressure -> height: each barometer keeps its own reference pressure (absolute pressure differs
// between devices); its height is reference height + dh(reference pressure, pressure) + a per-
// sensor offset, dh from the chosen standard formula or from the building's characteristic.
//
// Robustness rules:
//  - the floor only changes when a "floor-capable" reading (sigma <= max_transition_sigma_m; the
//    paper's PTB 220, a phone barometer) was fused within capable_timeout_s: the poor barometer
//    (DRM III, sigma 1 m) moves the height but never a floor by itself;
//  - a change needs the height beyond the current floor's band (midpoints between level heights)
//    by hysteresis_m for min_dwell_s without interruption;
//  - re-zeroing: while the floor is known, the height within rezero_gate_m of the floor's level
//    height, the vertical speed small, and no transition for rezero_settle_s, the height is pulled
//    to the level height with time constant rezero_tau_standing_s / rezero_tau_walking_s. This
//    absorbs weather drift (0.5 hPa/h = 4 m/h) and small errors of assumed floor heights.
//  - a poor barometer's offset is aligned to the fused height while a capable one is present, so
//    it continues without a jump if the good one drops out.
#include <array>
#include <optional>
#include <span>
#include <vector>

#include "engine/barometer.hpp"
#include "engine/characteristic.hpp"
#include "engine/epoch.hpp"
#include "engine/prefilter.hpp"

namespace wikaf::engine {

/// One level of a building: its ordinal (0 = ground, negative below) and its height, m.
struct LevelHeight {
  int ordinal = 0;
  double height_m = 0.0;  ///< height of the walking surface above the building's datum, m
};

struct FloorTrackerOptions {
  /// Floor height where the building's levels are unknown, m. 3.0 m is the common assumption
  /// for an unknown building (OpenStreetMap's "about 3 m per level"). Because a change is only
  /// committed hysteresis_m beyond a band edge, an uninterrupted climb of k floors of real height
  /// H ends on floor k for (k - 1/2) D + hyst < k H < (k + 1/2) D + hyst; simulated with 0.15 m
  /// noise: k = 1 for H = 2.1-4.9 m, k = 2 for 2.6-3.9 m, k = 3 for 2.7-3.6 m, k = 5 for
  /// 2.9-3.3 m. Re-zeroing on each floor (within rezero_gate_m) removes the accumulated mismatch
  /// whenever the walker stays on a floor. Give the building's levels where the heights differ.
  double default_floor_height_m = 3.0;
  /// The building's level heights, where known (any order; unknown ordinals in between are
  /// interpolated, beyond the table extrapolated with default_floor_height_m).
  std::vector<LevelHeight> levels;
  /// A fitted building characteristic to use instead of the standard formula (its heights are in
  /// the datum of `levels`).
  std::optional<Characteristic> characteristic;
  HeightFormula formula = HeightFormula::central_european;  ///< standard formula otherwise
  AirState air{};                                           ///< air for the formula (temperature, humidity, latitude)
  bool use_reading_temperature = false;                     ///< use PressureReading::temperature_c when present
                                                            ///< (a phone's is the device's, not the air's)

  double hysteresis_m = 0.6;            ///< beyond the floor's band by this much to change floor, m
  double min_dwell_s = 2.0;             ///< ... continuously for this long, s
  double max_transition_sigma_m = 0.6;  ///< readings with a larger sigma cannot move a floor, m
  double capable_timeout_s = 5.0;       ///< a capable reading must be this recent to change floor, s
  /// Default 1-sigma per barometer slot when the decision's sigma is not positive, m.
  std::array<double, kSensorSlots> default_sigma_m{0.3, 1.0};

  double vertical_accel_psd_m2ps3 = 0.05;  ///< process noise of the vertical speed, m^2/s^3
  double initial_height_sigma_m = 0.3;     ///< height sigma at the first reading / an anchor, m
  double initial_speed_sigma_mps = 0.3;    ///< vertical speed sigma at the start, m/s
  double max_gap_s = 60.0;                 ///< longer gaps restart the speed estimate, s
  /// Time constant of the vertical speed's average (FloorEstimate::vertical_speed_average_mps), s.
  /// The filter's own speed follows the pressure's ripple: on flat walks it reads up to 0.23 m/s
  /// in single epochs (a phone, IPIN 2023 dev walks) and 0.49 m/s (the simulated PTB 220 and
  /// DRM III, vienna-tg2). Averaged over 2 s, once 4 s have passed since the start, it stays
  /// below 0.13 and 0.18 m/s, while stairs keep 0.2-0.4 m/s (a longer average lags a flight of
  /// 10-20 s by too much: it still reads stairs at the landing).
  double vertical_speed_average_tau_s = 2.0;

  double rezero_gate_m = 1.0;           ///< re-zero only within this of the level height, m
  double rezero_max_speed_mps = 0.15;   ///< ... and below this vertical speed, m/s
  double rezero_settle_s = 10.0;        ///< ... and this long after the last transition, s
  double rezero_tau_standing_s = 30.0;  ///< time constant when standing still, s
  double rezero_tau_walking_s = 120.0;  ///< time constant when walking, s
  double align_tau_s = 60.0;            ///< poor barometer's alignment to the fused height, s

  /// Model part of the floor probability: drift since the last re-zero or anchor, m per s, and
  /// per floor away from the anchor when default floor heights are assumed, m.
  double drift_sigma_mps = 1.2e-3;  ///< about 0.5 hPa/h
  double default_level_sigma_m = 0.3;

  std::optional<int> initial_floor;  ///< floor at the first reading if no anchor comes
};

/// A floor change.
struct FloorTransition {
  double t_s = 0.0;               ///< when the height crossed the boundary between the floors, s
  double detected_t_s = 0.0;      ///< when the change was confirmed (after the dwell), s
  std::optional<int> from_floor;  ///< nullopt when the floor was unknown before an anchor
  int to_floor = 0;
  bool by_anchor = false;  ///< set by a known floor rather than detected from pressure
};

/// One update's input. `pressure` is not owned (e.g. an Epoch's pressure vector).
struct FloorTrackerInput {
  double t_s = 0.0;                           ///< time, s (monotonic per session)
  std::span<const PressureReading> pressure;  ///< at most one per barometer
  /// The prefilter's decisions, indexed by barometer slot (PressureReading::sensor): rejected
  /// readings are skipped, sigma (metres of height) weights the rest.
  std::array<ReadingDecision, kSensorSlots> decisions{};
  bool standstill = false;         ///< the walker stands still (faster re-zeroing)
  std::optional<int> known_floor;  ///< an anchor / known floor at this time
};

struct FloorEstimate {
  bool valid = false;               ///< false until a barometer reading has been fused
  std::optional<int> floor;         ///< nullopt while no floor is known
  double probability = 0.0;         ///< probability of being on `floor` (0 if unknown)
  double height_m = 0.0;            ///< fused height (see the header comment for the datum), m
  double height_sigma_m = 0.0;      ///< its 1-sigma (filter only, without the model part), m
  double vertical_speed_mps = 0.0;  ///< fused vertical speed, m/s
  /// Its first-order average over vertical_speed_average_tau_s, m/s; unset for twice that time
  /// after the start or a gap (while the average still holds the start's transient), and when no
  /// reading was fused for twice that time.
  std::optional<double> vertical_speed_average_mps;
  std::optional<FloorTransition> transition;  ///< a floor change in this update
};

class FloorTracker {
 public:
  explicit FloorTracker(FloorTrackerOptions options = {});

  /// Fuses one epoch's pressure readings and returns the estimate.
  FloorEstimate update(const FloorTrackerInput& input);

  /// The last estimate (without a transition).
  FloorEstimate estimate() const;

  /// Height of a level in this building (table, interpolation or default floor height), m.
  double level_height_m(int ordinal) const;
  /// The floor whose band (between the midpoints to its neighbours) contains the height.
  int floor_at_height(double height_m) const;

  /// Reference pressure of a barometer slot: the pressure this barometer reads on the current
  /// floor's level (or at the current height while no floor is known), with its reference and
  /// re-zeroing applied, hPa; nullopt before its first reading. For the prefilter's context
  /// (SessionKnowledge::reference_pressure_hpa).
  std::optional<double> reference_pressure_hpa(int sensor) const;
  /// The pressure at which a barometer slot reads the given height, hPa; nullopt before its first
  /// reading.
  std::optional<double> pressure_for_height_hpa(int sensor, double height_m) const;

  const FloorTrackerOptions& options() const { return options_; }

 private:
  friend class SessionStateCodec;  ///< engine/session_state.cpp reads and restores every member
  struct SensorState {
    bool initialised = false;
    double reference_pressure_hpa = 0.0;
    double reference_height_m = 0.0;
    double offset_m = 0.0;
  };

  /// A reading the update fuses: not rejected, a valid slot, the first of its barometer.
  struct Accepted {
    int sensor;
    const PressureReading* reading;
    double sigma_m;
  };
  /// The update's steps: the readings to fuse; the start at the first of them (a transition when
  /// a known floor sets it); fusing them (and aligning the poor barometers to a capable one); a
  /// floor change after the dwell; re-zeroing on a stable floor.
  int select_readings(const FloorTrackerInput& input, std::array<Accepted, kSensorSlots>& accepted) const;
  std::optional<FloorTransition> start(const FloorTrackerInput& input);
  void fuse(std::span<const Accepted> accepted, double t_s, double dt_s);
  std::optional<FloorTransition> detect_change(double t_s);
  void rezero(double t_s, double dt_s, bool standstill);

  double sensor_height_m(int sensor, const PressureReading& r) const;
  double band_low_m(int floor) const;
  double band_high_m(int floor) const;
  void predict(double t_s);
  void measure(double height_m, double sigma_m);
  void apply_anchor(int floor, double t_s);
  double floor_probability(int floor) const;

  FloorTrackerOptions options_;
  std::vector<LevelHeight> sorted_levels_;
  std::array<SensorState, kSensorSlots> sensors_{};

  bool initialised_ = false;
  double t_s_ = 0.0;
  double h_m_ = 0.0, v_mps_ = 0.0;
  double v_average_mps_ = 0.0;  ///< vertical_speed_average_mps, as of t_s_
  double started_t_s_ = 0.0;    ///< the start's (or a gap's restart's) time, s
  double p_hh_ = 0.0, p_hv_ = 0.0, p_vv_ = 0.0;

  std::optional<int> floor_;
  std::optional<int> pending_floor_;  ///< a known floor that came before the first reading
  int anchor_floor_ = 0;
  double last_zero_t_s_ = 0.0;
  double stable_since_t_s_ = 0.0;
  std::optional<double> last_capable_t_s_;
  std::optional<double> candidate_since_t_s_;
  std::optional<double> exit_t_s_;  ///< when the height left the current floor's band
  double previous_h_m_ = 0.0;
  double previous_t_s_ = 0.0;
};

}  // namespace wikaf::engine
