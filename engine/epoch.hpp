#pragma once
// One sensor epoch as uploaded by a handheld: the paper's sensors (two GNSS receivers, two
// compasses, two barometers, a step counter) plus an optional known-point anchor. Every reading is
// optional: missing readings are normal. Units are SI and radians (converted at the boundary).
#include <cstdint>
#include <optional>
#include <vector>

namespace wikaf::engine {

/// Sensor slots. Slot 0 is the "A" instrument of the paper's Table 1 (eTrex GNSS, HMR 3000 compass,
/// PTB 220 barometer), slot 1 the "B" instrument (the DRM III module's GNSS, compass, barometer).
inline constexpr int kSensorSlots = 2;

struct GnssFix {
  int receiver = 0;                  ///< 0 = receiver A, 1 = receiver B
  double lat_deg = 0.0;              ///< WGS84 latitude, degrees
  double lon_deg = 0.0;              ///< WGS84 longitude, degrees
  std::optional<double> height_m;    ///< ellipsoidal height, metres
  std::optional<double> accuracy_m;  ///< reported horizontal accuracy (1-sigma DRMS), metres
  std::optional<int> satellites;     ///< satellites used in the fix
  std::optional<double> hdop;        ///< horizontal dilution of precision
  std::optional<double> speed_mps;   ///< receiver's speed over ground, m/s
  std::optional<double> course_rad;  ///< receiver's course over ground, radians from north
};

struct CompassReading {
  int sensor = 0;                  ///< 0 = compass A (fast, HMR-like), 1 = compass B (slow)
  double azimuth_rad = 0.0;        ///< magnetic/grid azimuth, radians from north, clockwise
  std::optional<double> field_ut;  ///< total field strength, microtesla, where given
};

struct PressureReading {
  int sensor = 0;                       ///< 0 = barometer A (precise), 1 = barometer B
  double pressure_hpa = 0.0;            ///< static pressure, hPa
  std::optional<double> temperature_c;  ///< air temperature, degrees Celsius
};

struct StepReading {
  std::int64_t count = 0;               ///< cumulative step count since the device started
  std::optional<double> step_length_m;  ///< device's own step-length estimate, metres
};

/// A known point (entrance, landmark): position, optional floor, 1-sigma horizontal radius.
struct Anchor {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  std::optional<int> floor;
  double sigma_m = 1.0;
};

struct Epoch {
  double t_s = 0.0;                       ///< time, seconds (any monotonic base per session)
  std::int64_t seq = -1;                  ///< client sequence number, -1 if not given
  std::vector<GnssFix> gnss;              ///< at most one per receiver
  std::vector<CompassReading> compass;    ///< at most one per compass
  std::vector<PressureReading> pressure;  ///< at most one per barometer
  std::optional<StepReading> steps;
  std::optional<Anchor> anchor;
};

}  // namespace wikaf::engine
