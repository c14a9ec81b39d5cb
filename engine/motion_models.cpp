#include "engine/motion_models.hpp"

#include <algorithm>
#include <cmath>

#include "engine/units.hpp"

namespace wikaf::engine {

namespace {
StateMatrix identity(int n) { return StateMatrix::Identity(n, n); }
}  // namespace

double CircularMotionModel::turn_rate_rad_s(double v_mps, double ar_mps2) const {
  const double v0 = n_.standstill_speed_mps;
  return ar_mps2 * v_mps / (v_mps * v_mps + v0 * v0);
}

StateVector CircularMotionModel::f(const StateVector& x, double dt) const {
  StateVector out = x;
  const double a = x(s_.alpha), v = x(s_.v), ar = x(s_.ar);
  const double sa = std::sin(a), ca = std::cos(a);
  out(s_.y) = x(s_.y) + v * sa * dt + 0.5 * ar * ca * dt * dt;
  out(s_.x) = x(s_.x) + v * ca * dt - 0.5 * ar * sa * dt * dt;
  out(s_.alpha) = wrap_angle_rad(a + turn_rate_rad_s(v, ar) * dt);
  return out;
}

StateMatrix CircularMotionModel::jacobian(const StateVector& x, double dt) const {
  StateMatrix F = identity(s_.size);
  const double a = x(s_.alpha), v = x(s_.v), ar = x(s_.ar);
  const double sa = std::sin(a), ca = std::cos(a);
  const double v0sq = n_.standstill_speed_mps * n_.standstill_speed_mps;
  const double den = v * v + v0sq;
  F(s_.y, s_.alpha) = v * ca * dt - 0.5 * ar * sa * dt * dt;
  F(s_.y, s_.v) = sa * dt;
  F(s_.y, s_.ar) = 0.5 * ca * dt * dt;
  F(s_.x, s_.alpha) = -v * sa * dt - 0.5 * ar * ca * dt * dt;
  F(s_.x, s_.v) = ca * dt;
  F(s_.x, s_.ar) = -0.5 * sa * dt * dt;
  F(s_.alpha, s_.v) = ar * (v0sq - v * v) / (den * den) * dt;
  F(s_.alpha, s_.ar) = v / den * dt;
  return F;
}

StateMatrix CircularMotionModel::process_noise(const StateVector& x, double dt) const {
  StateMatrix Q = StateMatrix::Zero(s_.size, s_.size);
  const double a = x(s_.alpha), v = x(s_.v);
  const double sa = std::sin(a), ca = std::cos(a);
  const double v0 = n_.standstill_speed_mps;
  StateVector gt = StateVector::Zero(s_.size);  // tangential acceleration
  gt(s_.y) = 0.5 * dt * dt * sa;
  gt(s_.x) = 0.5 * dt * dt * ca;
  gt(s_.v) = dt;
  StateVector gj = StateVector::Zero(s_.size);  // radial jerk
  gj(s_.y) = dt * dt * dt / 6.0 * ca;
  gj(s_.x) = -dt * dt * dt / 6.0 * sa;
  gj(s_.alpha) = 0.5 * dt * dt * v / (v * v + v0 * v0);
  gj(s_.ar) = dt;
  const double qt = n_.tangential_accel_sigma_mps2 * n_.tangential_accel_sigma_mps2;
  const double qj = n_.radial_jerk_sigma_mps3 * n_.radial_jerk_sigma_mps3;
  Q.noalias() += qt * gt * gt.transpose();
  Q.noalias() += qj * gj * gj.transpose();
  return Q;
}

StateVector CausalMotionModel::f(const StateVector& x, double dt, double u) const {
  StateVector out = x;
  const double L = x(s_.v) * dt * sinc(0.5 * u);
  const double psi = x(s_.alpha) + 0.5 * u;
  out(s_.y) = x(s_.y) + L * std::sin(psi);
  out(s_.x) = x(s_.x) + L * std::cos(psi);
  out(s_.alpha) = wrap_angle_rad(x(s_.alpha) + u);
  return out;
}

StateMatrix CausalMotionModel::jacobian(const StateVector& x, double dt, double u) const {
  StateMatrix F = identity(s_.size);
  const double sc = sinc(0.5 * u);
  const double L = x(s_.v) * dt * sc;
  const double psi = x(s_.alpha) + 0.5 * u;
  const double sp = std::sin(psi), cp = std::cos(psi);
  F(s_.y, s_.alpha) = L * cp;
  F(s_.y, s_.v) = dt * sc * sp;
  F(s_.x, s_.alpha) = -L * sp;
  F(s_.x, s_.v) = dt * sc * cp;
  return F;
}

StateVector CausalMotionModel::control_jacobian(const StateVector& x, double dt, double u) const {
  StateVector g = StateVector::Zero(s_.size);
  const double L = x(s_.v) * dt * sinc(0.5 * u);
  const double dL_du = x(s_.v) * dt * 0.5 * sinc_derivative(0.5 * u);
  const double psi = x(s_.alpha) + 0.5 * u;
  const double sp = std::sin(psi), cp = std::cos(psi);
  g(s_.y) = dL_du * sp + 0.5 * L * cp;
  g(s_.x) = dL_du * cp - 0.5 * L * sp;
  g(s_.alpha) = 1.0;
  return g;
}

StateMatrix CausalMotionModel::process_noise(const StateVector& x, double dt, double u, double u_sigma) const {
  StateMatrix Q = StateMatrix::Zero(s_.size, s_.size);
  const double psi = x(s_.alpha) + 0.5 * u;
  StateVector gt = StateVector::Zero(s_.size);
  gt(s_.y) = 0.5 * dt * dt * std::sin(psi);
  gt(s_.x) = 0.5 * dt * dt * std::cos(psi);
  gt(s_.v) = dt;
  const double qt = n_.tangential_accel_sigma_mps2 * n_.tangential_accel_sigma_mps2;
  Q.noalias() += qt * gt * gt.transpose();
  const StateVector gu = control_jacobian(x, dt, u);
  Q.noalias() += u_sigma * u_sigma * gu * gu.transpose();
  Q(s_.alpha, s_.alpha) += n_.heading_rate_sigma_rad_s * n_.heading_rate_sigma_rad_s * dt;
  return Q;
}

void lowpass_transition(const StateLayout& s, const std::array<double, 2>& lag_s, double dt, StateVector& x,
                        StateMatrix& F, StateMatrix& Q) {
  for (int c = 0; c < 2; ++c) {
    const int l = s.lowpass[c];
    if (l < 0) continue;
    const double g = lag_s[c] > 0 ? 1.0 - std::exp(-dt / lag_s[c]) : 1.0;
    // The instrument low-passes the heading it senses: the heading plus the magnetic disturbance.
    const int d = s.disturbance;
    const double sensed = x(s.alpha) + (d >= 0 ? x(d) : 0.0);
    x(l) = wrap_angle_rad(x(l) + g * wrap_angle_rad(sensed - x(l)));
    StateVector f_row = F.row(s.alpha).transpose();
    StateVector q_row = Q.row(s.alpha).transpose();
    double q_ss = Q(s.alpha, s.alpha);
    if (d >= 0) {
      f_row += F.row(d).transpose();
      q_row += Q.row(d).transpose();
      q_ss += 2.0 * Q(s.alpha, d) + Q(d, d);
    }
    F.row(l) = g * f_row.transpose();
    F(l, l) += 1.0 - g;
    Q.row(l) = g * q_row.transpose();
    Q.col(l) = g * q_row;
    // Plus a little of its own: the instrument is not exactly a first-order low-pass (this also
    // keeps P well conditioned for the smoother).
    Q(l, l) = g * g * q_ss + 2.5e-5 * dt;
  }
}

void augmented_transition(const StateLayout& s, const AugmentedNoise& noise, double dt, StateVector& x, StateMatrix& F,
                          StateMatrix& Q) {
  for (int r = 0; r < 2; ++r) {
    const double tau = std::max(noise.gnss_bias_tau_s[r], 1e-3);
    const double phi = std::exp(-dt / tau);
    const double var = noise.gnss_bias_sigma_m[r] * noise.gnss_bias_sigma_m[r];
    const double var_before = noise.previous_gnss_bias_sigma_m[r] * noise.previous_gnss_bias_sigma_m[r];
    for (int idx : {s.bias_e[r], s.bias_n[r]}) {
      x(idx) *= phi;
      F(idx, idx) = phi;
      Q(idx, idx) += (1.0 - phi * phi) * var + std::max(var - var_before, 0.0);
    }
  }
  for (int c = 0; c < 2; ++c) Q(s.offset[c], s.offset[c]) += noise.offset_drift_rad2_per_s * dt;
  Q(s.scale, s.scale) += noise.scale_drift_per_s * dt;
}

StateVector to_walked_speed(const StateLayout& s, const StateVector& x) {
  StateVector xm = x;
  xm(s.v) = x(s.scale) * x(s.v);
  return xm;
}

void from_walked_speed(const StateLayout& s, const StateVector& x, StateVector& x_pred, StateMatrix& F, StateMatrix& Q,
                       bool scale_coupled) {
  const int v = s.v, k = s.scale;
  // F J_T: J_T is the identity but for d(k w)/dw = k and d(k w)/dk = w (0 when k is held).
  if (scale_coupled) F.col(k) += x(v) * F.col(v);
  F.col(v) *= x(k);
  // J_T^-1 at the prediction: dw/dv_m = 1 / k, dw/dk = -v_m / k^2 (0 when k is held).
  const double k1 = x_pred(k), vm1 = x_pred(v);
  const double a = 1.0 / k1, b = scale_coupled ? -vm1 / (k1 * k1) : 0.0;
  F.row(v) = a * F.row(v) + b * F.row(k);
  Q.row(v) = a * Q.row(v) + b * Q.row(k);
  Q.col(v) = a * Q.col(v) + b * Q.col(k);
  x_pred(v) = vm1 / k1;
}

}  // namespace wikaf::engine
