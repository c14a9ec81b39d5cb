#pragma once
// Writes small synthetic GetSensorData logs for the tests: a phone held in front of a walker,
// pitched about its x axis, its top edge towards a known azimuth, walking with a sinusoidal
// vertical acceleration (one period per step), in a known magnetic field (magnetic north = grid
// north), with GNSS fixes written twice (as the app does), and POSI landmarks.
#include <array>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <string>
#include <vector>

namespace wikaf::test {

inline constexpr double kPiT = 3.14159265358979323846;

struct SyntheticWalk {
  double duration_s = 30.0;   ///< total length of the log
  double walk_start_s = 5.0;  ///< standing before, walking from here...
  double walk_end_s = 25.0;   ///< ...to here, standing after
  double step_hz = 1.8;       ///< one acceleration period per step
  double bounce_mps2 = 2.0;   ///< amplitude of the vertical acceleration
  double azimuth_deg = 30.0;  ///< phone top edge / walking direction, clockwise from north
  double pitch_deg = 40.0;    ///< top edge raised by this angle (0 = flat, 90 = upright)
  double rate_hz = 50.0;      ///< ACCE / MAGN / AHRS rate
  double pressure_hpa = 980.0;
  double speed_mps = 1.2;
  double lat0_deg = 49.4612;
  double lon0_deg = 11.1110;
  double sensor_clock_offset_s = 65000.0;  ///< SensorTimestamp = AppTs + this (+ jitter in AppTs)
  bool app_time_jitter = true;             ///< AppTs arrives in 40 ms batches (SensorTs is exact)
  bool crlf = false;
  bool write_gyro = true;      ///< GYRO lines (the phone does not turn: only the bias below)
  double gyro_bias_dps = 0.0;  ///< gyroscope rate bias about the vertical, clockwise positive
};

using M3 = std::array<std::array<double, 3>, 3>;

/// Device -> world (east, north, up) rotation: columns are the device axes in the world frame.
inline M3 device_to_world(double azimuth_rad, double pitch_rad) {
  const double s = std::sin(azimuth_rad), c = std::cos(azimuth_rad);
  const std::array<double, 3> x = {c, -s, 0.0};
  const std::array<double, 3> yh = {s, c, 0.0};
  const std::array<double, 3> up = {0.0, 0.0, 1.0};
  std::array<double, 3> y{}, z{};
  for (int i = 0; i < 3; ++i) {
    y[i] = std::cos(pitch_rad) * yh[i] + std::sin(pitch_rad) * up[i];
    z[i] = -std::sin(pitch_rad) * yh[i] + std::cos(pitch_rad) * up[i];
  }
  M3 r{};
  for (int i = 0; i < 3; ++i) {
    r[i][0] = x[i];
    r[i][1] = y[i];
    r[i][2] = z[i];
  }
  return r;
}

inline std::array<double, 3> to_device(const M3& r, const std::array<double, 3>& w) {
  std::array<double, 3> d{};
  for (int j = 0; j < 3; ++j) d[j] = r[0][j] * w[0] + r[1][j] * w[1] + r[2][j] * w[2];
  return d;
}

/// Unit quaternion (w, x, y, z) of a rotation matrix.
inline std::array<double, 4> quaternion(const M3& m) {
  std::array<double, 4> q{};
  const double tr = m[0][0] + m[1][1] + m[2][2];
  if (tr > 0) {
    double s = std::sqrt(tr + 1.0) * 2;
    q = {0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s};
  } else if (m[0][0] > m[1][1] && m[0][0] > m[2][2]) {
    double s = std::sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2;
    q = {(m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s};
  } else if (m[1][1] > m[2][2]) {
    double s = std::sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2;
    q = {(m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s};
  } else {
    double s = std::sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2;
    q = {(m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s};
  }
  if (q[0] < 0)
    for (double& v : q) v = -v;  // Android's rotation vector keeps w >= 0
  return q;
}

inline std::string fmt(const char* f, ...) __attribute__((format(printf, 1, 2)));
inline std::string fmt(const char* f, ...) {
  char buf[512];
  va_list ap;
  va_start(ap, f);
  std::vsnprintf(buf, sizeof buf, f, ap);
  va_end(ap);
  return buf;
}

/// Number of steps the walk contains (whole periods of the bounce).
inline int expected_steps(const SyntheticWalk& w) {
  return static_cast<int>(std::floor((w.walk_end_s - w.walk_start_s) * w.step_hz + 1e-9));
}

/// Position (lat, lon) at time t of the straight walk from (lat0, lon0).
inline void walk_position(const SyntheticWalk& w, double t_s, double& lat_deg, double& lon_deg) {
  double d = 0.0;
  if (t_s > w.walk_start_s) d = (std::min(t_s, w.walk_end_s) - w.walk_start_s) * w.speed_mps;
  const double az = w.azimuth_deg * kPiT / 180.0;
  lat_deg = w.lat0_deg + d * std::cos(az) / 111220.0;
  lon_deg = w.lon0_deg + d * std::sin(az) / (111220.0 * std::cos(w.lat0_deg * kPiT / 180.0));
}

/// The log text. Landmarks at the walk's start and end (and at t = 2 s standing).
inline std::string make_log(const SyntheticWalk& w) {
  const char* nl = w.crlf ? "\r\n" : "\n";
  std::string s;
  s += std::string("% LogFile created by the 'GetSensorData' App for Android.") + nl;
  s += std::string("% Manufacturer:            \tsynthetic") + nl;
  s += std::string("% Model:                   \tTEST-1") + nl;
  const double az = w.azimuth_deg * kPiT / 180.0;
  const double pitch = w.pitch_deg * kPiT / 180.0;
  const M3 r = device_to_world(az, pitch);
  const std::array<double, 4> q = quaternion(r);
  const std::array<double, 3> field_world = {0.0, 20.0, -44.0};  // uT: north and down
  const std::array<double, 3> field_dev = to_device(r, field_world);
  const int n = static_cast<int>(w.duration_s * w.rate_hz);
  double next_gnss_s = 1.0;
  double next_pres_s = 0.0;
  int gnss_k = 0;
  for (int i = 0; i < n; ++i) {
    const double t = i / w.rate_hz;
    const double app = w.app_time_jitter ? std::ceil(t / 0.04) * 0.04 + 0.001 : t;
    const double sens = t + w.sensor_clock_offset_s;
    double bounce = 0.0;
    if (t >= w.walk_start_s && t < w.walk_start_s + expected_steps(w) / w.step_hz) {
      // One peak per period, in the middle of it.
      bounce = -w.bounce_mps2 * std::cos(2.0 * kPiT * w.step_hz * (t - w.walk_start_s));
    }
    const std::array<double, 3> f = to_device(r, {0.0, 0.0, 9.81 + bounce});
    s += fmt("ACCE;%.4f;%.4f;%.5f;%.5f;%.5f;3%s", app, sens, f[0], f[1], f[2], nl);
    s += fmt("MAGN;%.4f;%.4f;%.5f;%.5f;%.5f;3%s", app, sens, field_dev[0], field_dev[1], field_dev[2], nl);
    if (w.write_gyro) {
      // Clockwise seen from above is a negative rotation about "up".
      const std::array<double, 3> g = to_device(r, {0.0, 0.0, -w.gyro_bias_dps * kPiT / 180.0});
      s += fmt("GYRO;%.4f;%.4f;%.6f;%.6f;%.6f;3%s", app, sens, g[0], g[1], g[2], nl);
    }
    // GetSensorData's YawZ is the negated azimuth (see phone_adapter.hpp).
    s += fmt("AHRS;%.4f;%.4f;%.6f;%.6f;%.6f;%.8f;%.8f;%.8f;3%s", app, sens, w.pitch_deg, 0.0, -w.azimuth_deg, q[1],
             q[2], q[3], nl);
    if (t >= next_pres_s) {
      s += fmt("PRES;%.4f;%.4f;%.4f;3%s", app, sens, w.pressure_hpa, nl);
      next_pres_s += 0.1;
    }
    if (t >= next_gnss_s) {
      double lat, lon;
      walk_position(w, t, lat, lon);
      const double utc = 1686729600.0 + t;
      std::string line = fmt(";%.4f;%.8f;%.8f;346.0;%.1f;5.0;%.2f;20;%d%s", utc, lat, lon, w.azimuth_deg,
                             (t > w.walk_start_s && t < w.walk_end_s) ? w.speed_mps : 0.0, gnss_k == 3 ? 0 : 15,
                             nl);  // the 4th fix has SatInUse = 0
      s += fmt("GNSS;%.4f", app + 0.002) + line;
      s += fmt("GNSS;%.4f", app + 0.009) + line;  // every fix twice
      if (gnss_k == 5) {                          // a stale fix, 19 s old, written once
        s += fmt("GNSS;%.4f;%.4f;%.8f;%.8f;366.0;0.0;12.0;0.0;20;15%s", app + 0.012, utc - 19.0, w.lat0_deg + 0.0003,
                 w.lon0_deg, nl);
      }
      ++gnss_k;
      next_gnss_s += 1.0;
    }
  }
  auto posi = [&](double t, int counter) {
    double lat, lon;
    walk_position(w, t, lat, lon);
    s += fmt("POSI;%.4f;%d;%.12f;%.12f;0;100%s", t, counter, lat, lon, nl);
  };
  posi(2.0, 1);
  posi(w.walk_start_s, 2);
  posi(w.walk_end_s, 3);
  return s;
}

}  // namespace wikaf::test
