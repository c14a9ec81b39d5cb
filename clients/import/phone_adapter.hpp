#pragma once
// The phone adapter: turns a parsed GetSensorData log (raw smartphone sensors) into the paper's
// epochs (engine::Epoch) at a fixed rate, with the competition's start anchor.
//
// What goes where (one epoch at time t_k covers the readings with AppTimestamp in (t_{k-1}, t_k]):
// - steps: detected from the accelerometer (detect_steps below); StepReading::count is the
//   cumulative number of steps since the start of the log (present in every epoch),
//   StepReading::step_length_m the mean Weinberg length of the steps inside the epoch (absent if
//   the epoch has no step).
// - compass slot 0 ("A", fast; the causal model's control input, of which only the turns are used):
//   by default (AdapterOptions::control_source) the gyroscope's heading, i.e. its rate about the
//   vertical integrated, aligned once with slot 1 at the first epoch, no field_ut; its turns are
//   free of the building's magnetic field, which indoors bends both magnetic headings by 10-40
//   degrees differently from corridor to corridor. A log without a gyroscope has no slot 0.
//   Alternatively the tilt-compensated magnetometer heading, with field_ut = mean total field
//   strength (a disturbance indicator). Circular mean over the epoch in both cases.
// - compass slot 1 ("B", fused): the phone's own AHRS orientation (Android rotation vector).
//   Both are azimuths of the phone's forward direction, clockwise from (magnetic) north, radians,
//   wrapped to (-pi, pi]. The forward direction is the horizontal projection of (y - z) in the
//   phone frame (y = towards the top edge, z = out of the screen): for a phone held in front of the
//   walker, anywhere from flat (y forward) to upright (-z forward), both point along the walk, and
//   their sum never degenerates in between. The walking direction then agrees with both compasses
//   up to a constant (mounting offset, magnetic declination) that the engine learns per compass.
//   AHRS sign convention (checked on the six IPIN 2023 dev logs, against the ground-truth segment
//   azimuths: circular mean of each compass over each landmark-to-landmark segment, 1 s trimmed at
//   both ends, constant offset removed): GetSensorData's YawZ is the Android azimuth *negated*
//   (counter-clockwise about the up axis), i.e. azimuth = -YawZ. With -YawZ the residuals are
//   4-22 deg (median per log) and the offsets agree with the magnetometer's; +YawZ gives residuals
//   of 13-85 deg and offsets scattered over +-150 deg. The default source is the rotation-vector
//   quaternion (no Euler convention involved; same residuals as -YawZ within 1-3 deg), with the
//   forward direction above. The two compasses are not independent (the rotation vector fuses the
//   same magnetometer), so they agree closely except for short magnetic disturbances.
// - barometer slot 0: mean pressure over the epoch.
// - GNSS receiver 0: the latest (deduplicated) fix in the epoch, with accuracy_m, satellites =
//   SatInUse (0 for network/fused fixes: kept, so the prefilter can treat them as low quality,
//   unless AdapterOptions::drop_no_satellite_fixes), speed, course (only when speed > 0), height.
//   A stale fix (UTC minus AppTimestamp far below the log's median) is dropped.
// - anchor: the first POSI landmark (position, floor, time) is the start anchor, in an epoch at
//   exactly the landmark's time. No later landmark goes into any epoch: everything after the first
//   landmark comes from the sensors only.
#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

#include "clients/import/getsensordata.hpp"
#include "engine/epoch.hpp"

namespace wikaf::import {

struct StepOptions {
  double lowpass_hz = 3.0;           ///< cut-off of the two cascaded first-order low-passes of |a|
  double baseline_tau_s = 2.0;       ///< time constant of the slow |a| baseline (gravity + bias)
  double peak_threshold_mps2 = 0.5;  ///< a peak must rise this far above the baseline (handheld
                                     ///< slow walking swings only 1-2 m/s^2 after the low-pass)
  double min_interval_s = 0.30;      ///< minimum time between two steps
  double max_interval_s = 2.0;       ///< a valley older than this does not count for Weinberg
  double weinberg_k = 0.5;           ///< L = K (a_max - a_min)^(1/4): 0.71 m for a 4 m/s^2 swing
                                     ///< (normal handheld walk), 0.58 m for the 1.8 m/s^2 of a
                                     ///< slow museum walk. The engine calibrates the scale online.
  double min_step_length_m = 0.3;    ///< clamp of the Weinberg length
  double max_step_length_m = 1.2;
};

struct StepEvent {
  double t_s = 0.0;         ///< AppTimestamp of the peak sample
  double length_m = 0.0;    ///< Weinberg step length
  double swing_mps2 = 0.0;  ///< a_max - a_min of the low-passed magnitude
};

/// Step detection on the accelerometer: the magnitude |a| is low-passed (two cascaded first-order
/// filters integrated with the SensorTimestamp differences), a step is a local maximum that rises
/// peak_threshold_mps2 above a slow baseline, after the signal fell back below the baseline, and at
/// least min_interval_s after the previous step. a_min is the lowest low-passed value since the
/// previous step.
std::vector<StepEvent> detect_steps(const std::vector<AccelSample>& accel, const StepOptions& options = {});

/// One heading sample (per sensor sample).
struct HeadingSample {
  double t_s = 0.0;          ///< AppTimestamp
  double azimuth_rad = 0.0;  ///< phone forward direction, clockwise from north, (-pi, pi]
  double field_ut = 0.0;     ///< total magnetic field (magnetometer heading only, else 0)
};

struct HeadingOptions {
  double gravity_tau_s = 1.0;    ///< low-pass time constant for gravity from the accelerometer
  double declination_rad = 0.0;  ///< added to the magnetometer heading (0: magnetic azimuth)
};

/// Tilt-compensated magnetometer heading at every magnetometer sample, gravity from the low-passed
/// accelerometer (the latest accelerometer sample at or before the magnetometer sample).
std::vector<HeadingSample> magnetometer_headings(const std::vector<AccelSample>& accel,
                                                 const std::vector<MagSample>& mag, const HeadingOptions& options = {});

/// Heading of the phone's forward direction from the gyroscope alone, at every gyroscope sample:
/// the angular rate about the vertical (the low-passed accelerometer's gravity direction) integrated
/// with the SensorTimestamp differences, clockwise positive, starting at 0 at the first sample. Only
/// its changes mean something (a turn), and they are free of the magnetic field. field_ut = 0.
std::vector<HeadingSample> gyroscope_headings(const std::vector<AccelSample>& accel,
                                              const std::vector<GyroSample>& gyro, const HeadingOptions& options = {});

/// What compass slot 0 (the control input of the causal model: only its turns are used) carries.
enum class ControlHeadingSource {
  magnetometer,  ///< the tilt-compensated magnetometer heading, with its field strength
  gyroscope,     ///< the gyroscope's integrated heading, aligned with slot 1 at the start epoch
};

enum class AhrsHeadingSource {
  quaternion,   ///< forward direction (y - z) rotated by the rotation vector (default)
  yaw_negated,  ///< azimuth = -YawZ (the convention found in the data)
  yaw,          ///< azimuth = +YawZ (kept for other app versions)
};

/// The phone's own fused heading at every AHRS sample.
std::vector<HeadingSample> ahrs_headings(const std::vector<AhrsSample>& ahrs,
                                         AhrsHeadingSource source = AhrsHeadingSource::quaternion);

/// Stale GNSS fixes: the fix's UTC time minus its AppTimestamp is below the log's median by more
/// than tolerance_s (the fix was computed long before the app received it). Found in the IPIN 2023
/// A5 logs: besides a stale first fix, a single (not duplicated) fix every 20 s that is ~19 s old,
/// with a different accuracy and altitude (another location provider). One flag per fix.
std::vector<bool> stale_gnss_fixes(const std::vector<GnssSample>& gnss, double tolerance_s = 2.0);

struct AdapterOptions {
  double epoch_rate_hz = 2.0;   ///< epochs at t = k / rate (AppTimestamp seconds)
  bool start_at_anchor = true;  ///< first epoch at the first landmark (else at log start)
  double anchor_sigma_m = 0.5;  ///< 1-sigma of the start anchor
  /// Epochs cover at most this much of the log (a log's AppTimestamp counts from the recording's
  /// start; a span beyond this is a corrupt timestamp, not a walk), s.
  double max_duration_s = 86400.0;
  bool drop_no_satellite_fixes = false;  ///< drop GNSS fixes with SatInUse = 0 (default: keep, marked)
  bool drop_stale_fixes = true;          ///< drop fixes whose UTC - AppTs is below the median by...
  double stale_fix_tolerance_s = 2.0;    ///< ...more than this
  AhrsHeadingSource ahrs_source = AhrsHeadingSource::quaternion;
  ControlHeadingSource control_source = ControlHeadingSource::gyroscope;
  StepOptions steps;
  HeadingOptions heading;
};

struct AdaptedLog {
  std::vector<engine::Epoch> epochs;
  std::optional<engine::Anchor> start_anchor;  ///< from the first landmark, if there is one
  double start_t_s = 0.0;                      ///< the first landmark's time (or first epoch's)
  std::optional<Landmark> start_landmark;
  std::vector<StepEvent> steps;             ///< all detected steps (whole log)
  std::vector<HeadingSample> mag_heading;   ///< compass slot 0 samples
  std::vector<HeadingSample> ahrs_heading;  ///< compass slot 1 samples
  std::size_t gnss_fixes_in = 0;            ///< deduplicated fixes in the log
  std::size_t gnss_fixes_used = 0;          ///< put into epochs
  std::size_t gnss_no_satellite_fixes = 0;  ///< of the fixes in the log, SatInUse = 0
  std::size_t gnss_stale_dropped = 0;
  std::size_t gnss_superseded = 0;  ///< a later fix in the same epoch won
  bool truncated = false;           ///< the log spanned more than max_duration_s
};

/// Builds the epochs of a log (see the file comment for what goes where).
AdaptedLog adapt_phone_log(const SensorLog& log, const AdapterOptions& options = {});

/// Circular mean of the samples (sorted by time) with t in (t0_s, t1_s]; nullopt if none.
std::optional<double> circular_mean_rad(const std::vector<HeadingSample>& samples, double t0_s, double t1_s);

}  // namespace wikaf::import
