#include "sim/ideal_filter.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>

namespace wikaf::engine {

namespace {

// States: the offset of the true position from the path the estimator is given (east, north), the
// scale and heading errors of that path, receiver A's and B's slowly varying error (east, north).
// A fix measures the offset plus its receiver's error: fix - path = offset + bias + white.
constexpr int kP = 0, kScale = 2, kHeading = 3, kBias = 4;
constexpr int kN = kBias + 2 * kSensorSlots;
using Vec = Eigen::Matrix<double, kN, 1>;
using Mat = Eigen::Matrix<double, kN, kN>;

struct ReceiverNoise {
  double gm_var_m2 = 0.0;     ///< per-axis variance of the Gauss-Markov part
  double white_var_m2 = 0.0;  ///< per-axis variance of the white part
  double tau_s = 1.0;
};

ReceiverNoise receiver_noise(const GnssBehaviour& b) {
  const GnssErrorSplit e = gnss_error_split(b);
  return {e.gm_sigma_m * e.gm_sigma_m, e.white_sigma_m * e.white_sigma_m, e.tau_s};
}

}  // namespace

std::vector<IdealFilterEpoch> run_ideal_filter(const Scenario& scenario, const std::vector<SimEpoch>& walk,
                                               const IdealFilterOptions& opt) {
  std::vector<IdealFilterEpoch> out(walk.size());
  if (walk.empty()) return out;
  const LocalFrame frame(scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.height_m);
  Vec x = Vec::Zero();
  Mat P = Mat::Zero();
  P(kP, kP) = P(kP + 1, kP + 1) = 1e6;  // the start is unknown until the first fix
  P(kScale, kScale) = opt.scale_sigma * opt.scale_sigma;
  P(kHeading, kHeading) = opt.heading_sigma_rad * opt.heading_sigma_rad;
  bool fixed = false;
  double path_e = walk.front().truth.y_east_m, path_n = walk.front().truth.x_north_m;
  const double cs = std::cos(opt.heading_error_rad), sn = std::sin(opt.heading_error_rad);
  for (size_t k = 0; k < walk.size(); ++k) {
    const SimTruth& t = walk[k].truth;
    const int cls = static_cast<int>(t.gnss_class);
    if (k == 0) {
      for (int r = 0; r < kSensorSlots; ++r) {
        const ReceiverNoise n = receiver_noise(scenario.gnss[cls][r]);
        P(kBias + 2 * r, kBias + 2 * r) = P(kBias + 2 * r + 1, kBias + 2 * r + 1) = n.gm_var_m2;
      }
    } else {
      const SimTruth& t0 = walk[k - 1].truth;
      const double dt = t.t_s - t0.t_s;
      // The step of the path: the true one stretched and turned by the path's errors.
      const double te = t.y_east_m - t0.y_east_m, tn = t.x_north_m - t0.x_north_m;
      const double de = (1.0 + opt.scale_error) * (te * cs + tn * sn);
      const double dn = (1.0 + opt.scale_error) * (tn * cs - te * sn);
      path_e += de, path_n += dn;
      Mat F = Mat::Identity();
      Mat Q = Mat::Zero();
      // The true step is the path's step less its stretch s (s de, s dn) and its turn h (h dn, -h de).
      F(kP, kScale) = -de, F(kP + 1, kScale) = -dn;
      F(kP, kHeading) = -dn, F(kP + 1, kHeading) = de;
      for (int r = 0; r < kSensorSlots; ++r) {
        const ReceiverNoise n = receiver_noise(scenario.gnss[cls][r]);
        const double phi = std::exp(-dt / n.tau_s);
        for (int a = 0; a < 2; ++a) {
          const int i = kBias + 2 * r + a;
          F(i, i) = phi;
          Q(i, i) = (1.0 - phi * phi) * n.gm_var_m2;
        }
      }
      x = F * x;
      P = F * P * F.transpose() + Q;
    }
    for (const GnssFix& g : walk[k].epoch.gnss) {
      const int r = g.receiver;
      if (r < 0 || r >= kSensorSlots || t.gnss_outlier_m[r] != 0.0) continue;
      const LocalPoint p = frame.to_local(g.lat_deg, g.lon_deg);
      const double z[2] = {p.y_east_m - path_e, p.x_north_m - path_n};
      const ReceiverNoise n = receiver_noise(scenario.gnss[cls][r]);
      for (int a = 0; a < 2; ++a) {
        Eigen::Matrix<double, 1, kN> H = Eigen::Matrix<double, 1, kN>::Zero();
        H(kP + a) = 1.0;
        H(kBias + 2 * r + a) = 1.0;
        const double S = (H * P * H.transpose())(0) + n.white_var_m2;
        if (!(S > 0)) continue;
        const Vec K = P * H.transpose() / S;
        x += K * (z[a] - (H * x)(0));
        const Mat IKH = Mat::Identity() - K * H;
        P = IKH * P * IKH.transpose() + K * n.white_var_m2 * K.transpose();  // Joseph form
      }
      fixed = true;
    }
    if (fixed) {
      IdealFilterEpoch& o = out[k];
      o.error_east_m = path_e + x(kP) - t.y_east_m;
      o.error_north_m = path_n + x(kP + 1) - t.x_north_m;
      o.cov_ee_m2 = P(kP, kP), o.cov_en_m2 = P(kP, kP + 1), o.cov_nn_m2 = P(kP + 1, kP + 1);
    }
  }
  return out;
}

}  // namespace wikaf::engine
