#include "clients/import/ipin_score.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <string_view>

#include "engine/units.hpp"

namespace wikaf::import {
namespace {

constexpr double kWgs84A = 6378137.0;
constexpr double kWgs84F = 1.0 / 298.257223563;
constexpr double kWgs84E2 = kWgs84F * (2.0 - kWgs84F);

}  // namespace

LocalPlane::LocalPlane(double lat0_deg, double lon0_deg) : lat0_deg_(lat0_deg), lon0_deg_(lon0_deg) {
  const double s = std::sin(engine::deg_to_rad(lat0_deg));
  const double w = std::sqrt(1.0 - kWgs84E2 * s * s);
  m_per_rad_north_ = kWgs84A * (1.0 - kWgs84E2) / (w * w * w);             // meridional M
  m_per_rad_east_ = kWgs84A / w * std::cos(engine::deg_to_rad(lat0_deg));  // N cos(phi)
}

void LocalPlane::to_local(double lat_deg, double lon_deg, double& east_m, double& north_m) const {
  north_m = engine::deg_to_rad(lat_deg - lat0_deg_) * m_per_rad_north_;
  east_m = engine::deg_to_rad(lon_deg - lon0_deg_) * m_per_rad_east_;
}

void LocalPlane::to_geodetic(double east_m, double north_m, double& lat_deg, double& lon_deg) const {
  lat_deg = lat0_deg_ + engine::rad_to_deg(north_m / m_per_rad_north_);
  lon_deg = lon0_deg_ + engine::rad_to_deg(east_m / m_per_rad_east_);
}

double horizontal_distance_m(double lat1_deg, double lon1_deg, double lat2_deg, double lon2_deg) {
  LocalPlane plane(lat1_deg, lon1_deg);
  double e = 0.0, n = 0.0;
  plane.to_local(lat2_deg, lon2_deg, e, n);
  return std::hypot(e, n);
}

std::optional<std::vector<EstimateRow>> read_estimates_csv(const std::filesystem::path& path, std::string* error,
                                                           std::size_t* bad_rows) {
  std::ifstream in(path);
  if (!in) {
    if (error) *error = "cannot open " + path.string();
    return std::nullopt;
  }
  std::string line;
  if (!std::getline(in, line)) {
    if (error) *error = "empty file " + path.string();
    return std::nullopt;
  }
  if (!line.empty() && line.back() == '\r') line.pop_back();
  if (line.rfind("t,lat,lon,floor", 0) != 0) {
    if (error) *error = "header must start with t,lat,lon,floor: " + path.string();
    return std::nullopt;
  }
  std::vector<EstimateRow> rows;
  std::size_t bad = 0;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    std::string_view rest(line);
    std::string_view f[4];
    int n = 0;
    while (n < 4) {
      std::size_t pos = rest.find(',');
      f[n++] = rest.substr(0, pos);
      if (pos == std::string_view::npos) {
        rest = {};
        break;
      }
      rest.remove_prefix(pos + 1);
    }
    auto t = n >= 3 ? parse_double(f[0]) : std::nullopt;
    auto lat = n >= 3 ? parse_double(f[1]) : std::nullopt;
    auto lon = n >= 3 ? parse_double(f[2]) : std::nullopt;
    std::optional<long long> floor = 0;
    if (n >= 4 && !f[3].empty()) floor = parse_integer(f[3]);
    if (!t || !lat || !lon || !floor) {
      ++bad;
      continue;
    }
    rows.push_back(EstimateRow{*t, *lat, *lon, static_cast<int>(*floor)});
  }
  if (bad_rows) *bad_rows = bad;
  return rows;
}

double percentile(std::vector<double> values, double p) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  p = std::clamp(p, 0.0, 1.0);
  const double h = static_cast<double>(values.size() - 1) * p;
  const std::size_t lo = static_cast<std::size_t>(std::floor(h));
  const std::size_t hi = std::min(lo + 1, values.size() - 1);
  return values[lo] + (h - static_cast<double>(lo)) * (values[hi] - values[lo]);
}

std::vector<LandmarkError> landmark_errors(std::vector<EstimateRow> rows, const std::vector<Landmark>& landmarks) {
  std::vector<LandmarkError> out;
  if (rows.empty() || landmarks.size() < 2) return out;
  std::stable_sort(rows.begin(), rows.end(), [](const EstimateRow& a, const EstimateRow& b) { return a.t_s < b.t_s; });
  for (std::size_t i = 1; i < landmarks.size(); ++i) {
    const Landmark& m = landmarks[i];
    LandmarkError e;
    e.counter = m.counter;
    e.t_s = m.t_s;
    e.floor_true = m.floor;
    auto it =
        std::lower_bound(rows.begin(), rows.end(), m.t_s, [](const EstimateRow& r, double t) { return r.t_s < t; });
    if (it == rows.begin()) {
      e.est_lat_deg = rows.front().lat_deg;
      e.est_lon_deg = rows.front().lon_deg;
      e.floor_estimated = rows.front().floor;
      e.extrapolated = m.t_s < rows.front().t_s;
    } else if (it == rows.end()) {
      e.est_lat_deg = rows.back().lat_deg;
      e.est_lon_deg = rows.back().lon_deg;
      e.floor_estimated = rows.back().floor;
      e.extrapolated = true;
    } else {
      const EstimateRow& b = *it;        // b.t_s >= m.t_s
      const EstimateRow& a = *(it - 1);  // a.t_s < m.t_s
      const double span = b.t_s - a.t_s;
      const double w = span > 0.0 ? (m.t_s - a.t_s) / span : 1.0;
      e.est_lat_deg = a.lat_deg + w * (b.lat_deg - a.lat_deg);
      e.est_lon_deg = a.lon_deg + w * (b.lon_deg - a.lon_deg);
      e.floor_estimated = (m.t_s - a.t_s) < (b.t_s - m.t_s) ? a.floor : b.floor;
    }
    e.horizontal_m = horizontal_distance_m(m.lat_deg, m.lon_deg, e.est_lat_deg, e.est_lon_deg);
    e.error_m = e.horizontal_m + kFloorPenaltyM * std::abs(e.floor_estimated - e.floor_true);
    out.push_back(e);
  }
  return out;
}

ScoreSummary summarize(const std::vector<LandmarkError>& errors, std::size_t missing) {
  ScoreSummary s;
  s.count = errors.size();
  s.missing = missing;
  if (errors.empty()) return s;
  std::vector<double> e, h;
  e.reserve(errors.size());
  h.reserve(errors.size());
  double sq = 0.0, sum = 0.0;
  std::size_t hits = 0;
  for (const LandmarkError& x : errors) {
    e.push_back(x.error_m);
    h.push_back(x.horizontal_m);
    sq += x.error_m * x.error_m;
    sum += x.error_m;
    s.max_m = std::max(s.max_m, x.error_m);
    if (x.floor_estimated == x.floor_true) ++hits;
  }
  const double n = static_cast<double>(errors.size());
  s.p75_m = percentile(e, 0.75);
  s.median_m = percentile(e, 0.5);
  s.rms_m = std::sqrt(sq / n);
  s.mean_m = sum / n;
  s.floor_hit_rate = static_cast<double>(hits) / n;
  s.horizontal_p75_m = percentile(h, 0.75);
  return s;
}

WalkScore score_walk(const std::string& name, const std::vector<EstimateRow>& rows,
                     const std::vector<Landmark>& landmarks) {
  WalkScore w;
  w.name = name;
  w.errors = landmark_errors(rows, landmarks);
  const std::size_t expected = landmarks.size() > 1 ? landmarks.size() - 1 : 0;
  w.summary = summarize(w.errors, expected - w.errors.size());
  return w;
}

ScoreSummary pool(const std::vector<WalkScore>& walks) {
  std::vector<LandmarkError> all;
  std::size_t missing = 0;
  for (const WalkScore& w : walks) {
    all.insert(all.end(), w.errors.begin(), w.errors.end());
    missing += w.summary.missing;
  }
  return summarize(all, missing);
}

std::vector<EstimateRow> raw_gnss_baseline(const SensorLog& log, const GnssBaselineOptions& options) {
  std::vector<EstimateRow> rows;
  if (log.landmarks.empty()) return rows;
  const Landmark& start = log.landmarks.front();
  std::vector<const GnssSample*> fixes;
  const std::vector<bool> stale = stale_gnss_fixes(log.gnss, options.stale_fix_tolerance_s);
  for (std::size_t i = 0; i < log.gnss.size(); ++i) {
    const GnssSample& g = log.gnss[i];
    if (!options.use_no_satellite_fixes && g.satellites_in_use == 0) continue;
    if (options.drop_stale_fixes && stale[i]) continue;
    fixes.push_back(&g);
  }
  std::stable_sort(fixes.begin(), fixes.end(),
                   [](const GnssSample* a, const GnssSample* b) { return a->app_t_s < b->app_t_s; });
  for (const Landmark& m : log.landmarks) {
    EstimateRow r;
    r.t_s = m.t_s;
    r.floor = start.floor;
    r.lat_deg = start.lat_deg;
    r.lon_deg = start.lon_deg;
    auto it = std::upper_bound(fixes.begin(), fixes.end(), m.t_s,
                               [](double t, const GnssSample* g) { return t < g->app_t_s; });
    if (it != fixes.begin()) {
      r.lat_deg = (*(it - 1))->lat_deg;
      r.lon_deg = (*(it - 1))->lon_deg;
    }
    rows.push_back(r);
  }
  return rows;
}

std::vector<EstimateRow> pdr_baseline(const SensorLog& log, const AdaptedLog& adapted,
                                      const PdrBaselineOptions& options) {
  std::vector<EstimateRow> rows;
  if (log.landmarks.empty()) return rows;
  const Landmark& start = log.landmarks.front();
  const std::vector<HeadingSample>& heading = options.compass == 0 ? adapted.mag_heading : adapted.ahrs_heading;
  LocalPlane plane(start.lat_deg, start.lon_deg);
  double east = 0.0, north = 0.0;
  rows.push_back(EstimateRow{start.t_s, start.lat_deg, start.lon_deg, start.floor});
  std::optional<double> last_az;
  for (const StepEvent& s : adapted.steps) {
    if (s.t_s <= start.t_s) continue;
    std::optional<double> az =
        circular_mean_rad(heading, s.t_s - options.heading_window_s, s.t_s + options.heading_window_s);
    if (!az) az = last_az;
    if (!az) continue;
    last_az = az;
    const double a = *az + options.heading_offset_rad;
    const double len = s.length_m * options.step_length_scale;
    east += len * std::sin(a);
    north += len * std::cos(a);
    EstimateRow r;
    r.t_s = s.t_s;
    r.floor = start.floor;
    plane.to_geodetic(east, north, r.lat_deg, r.lon_deg);
    rows.push_back(r);
  }
  if (log.last_t_s > rows.back().t_s) {
    EstimateRow r = rows.back();
    r.t_s = log.last_t_s;
    rows.push_back(r);
  }
  return rows;
}

}  // namespace wikaf::import
