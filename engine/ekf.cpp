#include "engine/ekf.hpp"

#include <Eigen/Cholesky>
#include <cmath>

#include "engine/units.hpp"

namespace wikaf::engine {

double chi2_quantile(int dof, double probability) {
  static const double table[3][3] = {{3.841, 6.635, 10.828}, {5.991, 9.210, 13.816}, {7.815, 11.345, 16.266}};
  const int d = dof < 1 ? 1 : (dof > 3 ? 3 : dof);
  const int p = probability < 0.97 ? 0 : (probability < 0.995 ? 1 : 2);
  return table[d - 1][p];
}

const char* to_string(UpdateStatus s) {
  switch (s) {
    case UpdateStatus::applied: return "applied";
    case UpdateStatus::gated: return "gated";
    case UpdateStatus::invalid_input: return "invalid_input";
    case UpdateStatus::unhealthy: return "unhealthy";
  }
  return "?";
}

void Ekf::reset(const StateLayout& layout, const StateVector& x0, const StateMatrix& P0) {
  layout_ = layout;
  x_ = x0;
  P_ = 0.5 * (P0 + P0.transpose());
  initialised_ = true;
}

bool Ekf::check(const StateVector& x, const StateMatrix& P) const {
  if (!x.allFinite() || !P.allFinite()) return false;
  if (Eigen::LLT<StateMatrix>(P).info() != Eigen::Success) return false;  // positive definite
  for (int i = 0; i < P.rows(); ++i) {
    if (!(P(i, i) > 0.0)) return false;
  }
  if (P(layout_.y, layout_.y) > opt_.max_position_variance_m2 || P(layout_.x, layout_.x) > opt_.max_position_variance_m2)
    return false;
  return true;
}

bool Ekf::healthy() const { return initialised_ && check(x_, P_); }

bool Ekf::predict(const StateVector& x_pred, const StateMatrix& F, const StateMatrix& Q) {
  StateMatrix P = sandwich_product(F, P_) + Q;
  P = (0.5 * (P + P.transpose())).eval();  // .eval(): the transpose aliases P
  if (!x_pred.allFinite() || !P.allFinite()) return false;
  x_ = x_pred;
  layout_.wrap_angles(x_);
  P_ = P;
  return true;
}

void Ekf::innovation(const MeasurementModel& model, const MeasurementVector& z, const MeasurementMatrix& R,
                     MeasurementVector& d, MeasurementMatrix& S) const {
  const MeasurementJacobian H = model.jacobian(x_);
  d = z - model.h(x_);
  for (int i = 0; i < d.size(); ++i) {
    if (model.is_angle(i)) d(i) = wrap_angle_rad(d(i));
  }
  S = H * P_ * H.transpose() + R;
}

UpdateResult Ekf::update(const MeasurementModel& model, const MeasurementVector& z, const MeasurementMatrix& R_in,
                         double gate_chi2) {
  UpdateResult res;
  const int m = model.dim();
  if (z.size() != m || R_in.rows() != m || R_in.cols() != m || !z.allFinite() || !R_in.allFinite()) return res;
  MeasurementMatrix R = 0.5 * (R_in + R_in.transpose());
  for (int i = 0; i < m; ++i) {
    if (R(i, i) < 0.0) return res;
    if (R(i, i) < opt_.min_variance) R(i, i) = opt_.min_variance;
  }
  const MeasurementJacobian H = model.jacobian(x_);
  MeasurementVector d = z - model.h(x_);
  for (int i = 0; i < m; ++i) {
    if (model.is_angle(i)) d(i) = wrap_angle_rad(d(i));
  }
  const MeasurementJacobian HP = H.lazyProduct(P_);
  const MeasurementMatrix S = HP.lazyProduct(H.transpose()) + R;
  const Eigen::LLT<MeasurementMatrix> llt(S);
  res.innovation = d;
  if (llt.info() != Eigen::Success) {
    res.status = UpdateStatus::unhealthy;
    return res;
  }
  res.test_statistic = d.dot(llt.solve(d));
  res.gate = gate_chi2;
  if (!std::isfinite(res.test_statistic)) {
    res.status = UpdateStatus::unhealthy;
    return res;
  }
  if (gate_chi2 > 0.0 && res.test_statistic > gate_chi2) {
    res.status = UpdateStatus::gated;
    return res;
  }
  // K = P H' S^-1, computed as (S^-1 H P)'.
  using GainMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxStates, kMaxMeasurementDim>;
  const GainMatrix K = llt.solve(HP).transpose();
  StateVector x = x_ + K * d;
  layout_.wrap_angles(x);
  // Joseph form (I - KH) P (I - KH)' + K R K', expanded: P - K(HP) - (K(HP))' + K S K' with
  // S = HPH' + R. Algebraically identical and valid for any gain, at O(m n^2) instead of O(n^3).
  const StateMatrix KHP = K.lazyProduct(HP);
  const GainMatrix KS = K.lazyProduct(S);
  StateMatrix P = P_ - KHP - KHP.transpose() + KS.lazyProduct(K.transpose());
  P = (0.5 * (P + P.transpose())).eval();  // .eval(): the transpose aliases P
  if (!check(x, P)) {
    res.status = UpdateStatus::unhealthy;
    return res;
  }
  x_ = x;
  P_ = P;
  res.status = UpdateStatus::applied;
  return res;
}

bool Ekf::constrain(int index, double lo, double hi) {
  if (index < 0 || index >= x_.size()) return false;
  if (x_(index) < lo) return x_(index) = lo, true;
  if (x_(index) > hi) return x_(index) = hi, true;
  return false;
}

void Ekf::inflate(int index, double add_variance) {
  if (index >= 0 && index < P_.rows() && std::isfinite(add_variance) && add_variance > 0.0) P_(index, index) += add_variance;
}

}  // namespace wikaf::engine
