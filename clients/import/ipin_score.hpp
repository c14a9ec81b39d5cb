#pragma once
// The IPIN competition metric (smartphone off-site track) and two baselines.
//
// Metric: for every landmark after the first (the first is the given start), error = horizontal
// distance between the estimate and the landmark + 15 m x |floor error|. The estimate's position is
// interpolated linearly in time between the two estimate rows around the landmark's time (held at
// the first / last row outside the rows' span, flagged `extrapolated`); its floor is that of the
// row nearest in time. The score is the 75th percentile of the errors.
//
// Percentile definition: linear interpolation between order statistics, h = (n - 1) p, value =
// x[floor h] + (h - floor h) (x[floor h + 1] - x[floor h]) with x sorted ascending (numpy's
// default, Hyndman-Fan type 7). Median = the 50th percentile by the same rule.
//
// Horizontal distance: both points are projected into a local tangent plane (north, east) at the
// landmark with the WGS84 meridional and prime-vertical radii of curvature at its latitude
// (LocalPlane). At the scale of a building (< 1 km) the difference to the geodesic is below 1 mm
// per 100 m (relative 1e-5), far below the metric's resolution.
#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "clients/import/getsensordata.hpp"
#include "clients/import/phone_adapter.hpp"

namespace wikaf::import {

inline constexpr double kFloorPenaltyM = 15.0;

/// Local east/north plane around an origin (ellipsoidal radii of curvature at the origin).
class LocalPlane {
 public:
  LocalPlane(double lat0_deg, double lon0_deg);
  void to_local(double lat_deg, double lon_deg, double& east_m, double& north_m) const;
  void to_geodetic(double east_m, double north_m, double& lat_deg, double& lon_deg) const;
  double lat0_deg() const { return lat0_deg_; }
  double lon0_deg() const { return lon0_deg_; }

 private:
  double lat0_deg_, lon0_deg_;
  double m_per_rad_north_, m_per_rad_east_;
};

/// Horizontal distance between two WGS84 points, metres (local tangent plane at the first point).
double horizontal_distance_m(double lat1_deg, double lon1_deg, double lat2_deg, double lon2_deg);

/// One row of an estimated track (the CLI's estimates.csv: t,lat,lon,floor).
struct EstimateRow {
  double t_s = 0.0;
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  int floor = 0;
};

/// Reads an estimates CSV (header line starting "t,lat,lon,floor", further columns ignored; an
/// empty floor field counts as floor 0). Bad rows are skipped and counted in *bad_rows. Returns
/// nullopt (and *error) if the file cannot be read or the header is wrong.
std::optional<std::vector<EstimateRow>> read_estimates_csv(const std::filesystem::path& path,
                                                           std::string* error = nullptr,
                                                           std::size_t* bad_rows = nullptr);

struct LandmarkError {
  int counter = 0;  ///< the landmark's POSI counter
  double t_s = 0.0;
  double horizontal_m = 0.0;
  int floor_true = 0;
  int floor_estimated = 0;
  double error_m = 0.0;       ///< horizontal_m + 15 |floor error|
  bool extrapolated = false;  ///< the landmark's time lies outside the rows' time span
  double est_lat_deg = 0.0;   ///< the interpolated estimate
  double est_lon_deg = 0.0;
};

struct ScoreSummary {
  std::size_t count = 0;    ///< landmarks scored
  std::size_t missing = 0;  ///< landmarks not scored (no estimate rows)
  double p75_m = 0.0;       ///< the competition score
  double median_m = 0.0;
  double rms_m = 0.0;
  double mean_m = 0.0;
  double max_m = 0.0;
  double floor_hit_rate = 0.0;    ///< fraction of landmarks with the right floor
  double horizontal_p75_m = 0.0;  ///< 75th percentile of the horizontal part alone
};

struct WalkScore {
  std::string name;
  std::vector<LandmarkError> errors;
  ScoreSummary summary;
};

/// Percentile p in [0, 1] with linear interpolation between order statistics (see above).
/// Returns 0 for an empty input.
double percentile(std::vector<double> values, double p);

/// Errors at every landmark after the first. Rows must be sorted by time (they are sorted here
/// if not). With no rows, every landmark counts as missing (no errors returned).
std::vector<LandmarkError> landmark_errors(std::vector<EstimateRow> rows, const std::vector<Landmark>& landmarks);

ScoreSummary summarize(const std::vector<LandmarkError>& errors, std::size_t missing = 0);

/// Scores one walk: landmark_errors + summarize (missing = landmarks after the first not scored).
WalkScore score_walk(const std::string& name, const std::vector<EstimateRow>& rows,
                     const std::vector<Landmark>& landmarks);

/// Pools the landmark errors of several walks (the headline figure) into one summary.
ScoreSummary pool(const std::vector<WalkScore>& walks);

// ---- Baselines ------------------------------------------------------------------------------

struct GnssBaselineOptions {
  bool use_no_satellite_fixes = false;  ///< SatInUse = 0 fixes count as fixes (default: not; they
                                        ///< are not satellite fixes, SOURCE.md)
  bool drop_stale_fixes = true;         ///< skip stale fixes (stale_gnss_fixes), as the adapter does
  double stale_fix_tolerance_s = 2.0;
};

/// Raw GNSS baseline: at every landmark time the latest fix at or before it (the start landmark's
/// position while there is none yet), floor = the start landmark's floor. Rows at the landmark
/// times (so interpolation reproduces "the latest fix" exactly).
std::vector<EstimateRow> raw_gnss_baseline(const SensorLog& log, const GnssBaselineOptions& options = {});

struct PdrBaselineOptions {
  int compass = 1;                  ///< heading source: 0 = magnetometer, 1 = AHRS
  double heading_offset_rad = 0.0;  ///< added to the compass (mounting offset, declination)
  double heading_window_s = 0.25;   ///< heading = circular mean over +-window around each step
  double step_length_scale = 1.0;   ///< multiplies the Weinberg lengths
};

/// Steps-and-heading baseline (pedestrian dead reckoning, no GNSS): from the first landmark, every
/// later detected step advances by its length along the compass heading. Floor = start floor.
/// Rows at the start time and at every step, plus one at the end of the log.
std::vector<EstimateRow> pdr_baseline(const SensorLog& log, const AdaptedLog& adapted,
                                      const PdrBaselineOptions& options = {});

}  // namespace wikaf::import
