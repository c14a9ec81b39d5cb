#include "engine/ekf.hpp"

#include <cmath>

#include <Eigen/Cholesky>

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
  covariance_checked_ = false;
  initialised_ = true;
}

namespace {

/// Whether Eigen's LLT (lower, unblocked: every matrix here is below its blocking size of 32)
/// succeeds on P, decided with the same arithmetic: column k is P(k:, k) minus, per row, the
/// products with the finished columns summed over them in increasing order (Eigen's
/// matrix-vector kernel; its pivot, a squared norm, likewise), then divided by the square root of
/// the pivot; the factorisation fails where a pivot is <= 0 (a NaN pivot passes, as in Eigen).
/// The same numbers, so the same verdict, without what Eigen's LLT adds around it for a filter
/// that only wants the verdict: its L1 norm (for rcond) and the dynamic block expressions and
/// matrix-vector calls of each column step. Only the lower triangle's values are used.
/// N > 0: the size known at compile time (the loops unroll and vectorise); N = 0: size n.
template <int N>
bool cholesky_succeeds(const double* p, int n_runtime) {
  const int n = N > 0 ? N : n_runtime;
  double L[kMaxStates * kMaxStates];  // column-major, leading dimension n; the lower triangle is used
  for (int i = 0; i < n * n; ++i) L[i] = p[i];
  for (int k = 0; k < n; ++k) {
    double* lk = L + k * n;
    double pivot = lk[k];
    if (k > 0) {
      double norm2 = L[k] * L[k];  // L(k, 0)^2
      for (int j = 1; j < k; ++j) norm2 += L[j * n + k] * L[j * n + k];
      pivot -= norm2;
    }
    if (pivot <= 0.0) return false;
    pivot = std::sqrt(pivot);
    lk[k] = pivot;
    // The column below the pivot, two rows at a time (their sums stay separate, each over j in
    // increasing order); for k = 0 the sums are +0, and x - (+0) is x.
    int i = k + 1;
    for (; i + 1 < n; i += 2) {
      double acc0 = 0.0, acc1 = 0.0;
      for (int j = 0; j < k; ++j) {
        const double* lj = L + j * n;
        acc0 += lj[i] * lj[k];
        acc1 += lj[i + 1] * lj[k];
      }
      lk[i] = (lk[i] - acc0) / pivot;
      lk[i + 1] = (lk[i + 1] - acc1) / pivot;
    }
    if (i < n) {
      double acc = 0.0;
      for (int j = 0; j < k; ++j) acc += L[j * n + i] * L[j * n + k];
      lk[i] = (lk[i] - acc) / pivot;
    }
  }
  return true;
}

/// Every element finite (Eigen's allFinite): v * 0 is a zero for a finite v and NaN for inf or
/// NaN, so the sums of those products are zero exactly when all are finite (no early exit, two
/// sums so that the loop vectorises).
bool all_finite(const double* v, int count) {
  double probe0 = 0.0, probe1 = 0.0;
  int i = 0;
  for (; i + 1 < count; i += 2) {
    probe0 += v[i] * 0.0;
    probe1 += v[i + 1] * 0.0;
  }
  if (i < count) probe0 += v[i] * 0.0;
  return probe0 + probe1 == 0.0;
}

/// The sizes the layouts produce (StateLayout::for_model: 11 to 15) at compile time.
bool positive_definite(const StateMatrix& P) {
  const int n = static_cast<int>(P.rows());
  switch (n) {
    case 11: return cholesky_succeeds<11>(P.data(), n);
    case 12: return cholesky_succeeds<12>(P.data(), n);
    case 13: return cholesky_succeeds<13>(P.data(), n);
    case 14: return cholesky_succeeds<14>(P.data(), n);
    case 15: return cholesky_succeeds<15>(P.data(), n);
    default: return cholesky_succeeds<0>(P.data(), n);
  }
}

}  // namespace

bool Ekf::check(const StateVector& x, const StateMatrix& P) const {
  if (!all_finite(x.data(), static_cast<int>(x.size())) || !all_finite(P.data(), static_cast<int>(P.size())))
    return false;
  if (!positive_definite(P)) return false;
  for (int i = 0; i < P.rows(); ++i) {
    if (!(P(i, i) > 0.0)) return false;
  }
  if (P(layout_.y, layout_.y) > opt_.max_position_variance_m2 ||
      P(layout_.x, layout_.x) > opt_.max_position_variance_m2)
    return false;
  return true;
}

bool Ekf::healthy() const {
  if (!initialised_) return false;
  // P has not changed since an update's check passed on it (the bounds only move x): that part of
  // the verdict stands, and the factorisation need not run again.
  if (covariance_checked_) return all_finite(x_.data(), static_cast<int>(x_.size()));
  return check(x_, P_);
}

bool Ekf::predict(const StateVector& x_pred, const StateMatrix& F, const StateMatrix& Q) {
  const StateMatrix G = sandwich_product(F, P_);
  // P = G + Q, made symmetric: 0.5 (P + P') element by element, both triangles from one sum
  // (the two orders of a + b are the same number), finite or not as it is formed.
  const int n = static_cast<int>(G.rows());
  StateMatrix P(n, n);
  bool finite = true;
  for (int j = 0; j < n; ++j) {
    for (int i = j; i < n; ++i) {
      const double v = 0.5 * ((G(i, j) + Q(i, j)) + (G(j, i) + Q(j, i)));
      finite &= std::isfinite(v);
      P(i, j) = v;
      P(j, i) = v;
    }
  }
  if (!finite || !x_pred.allFinite()) return false;
  x_ = x_pred;
  layout_.wrap_angles(x_);
  P_ = P;
  covariance_checked_ = false;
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

namespace {

/// The gain, the updated state and the updated covariance of an M-dimensional measurement, on
/// plain arrays with M known at compile time. The numbers are those of the Eigen expressions this
/// replaced, operation for operation: products summed over their inner index in increasing order
/// from 0 (Eigen's coefficient-based and packet paths alike), S factorised as Eigen's LLT does it,
/// d solved as its vector kernel does (division, zeros skipped) and H P as its matrix kernel does
/// (multiplication by the reciprocal of the diagonal). Results stay bit-identical; what goes is
/// the overhead of Eigen's dynamic-size machinery, which at m = 1..2 and n = 15 cost several
/// times the arithmetic. P is symmetric (the filter keeps it so), so P's column k is its row k.
/// N > 0: the number of states known at compile time (the loops unroll and vectorise); N = 0: any.
template <int M, int N>
struct UpdateKernel {
  int n_runtime = 0;
  int size() const { return N > 0 ? N : n_runtime; }
  double HP[M][kMaxStates];  ///< H P
  double S[M][M];            ///< H P H' + R
  double L[M][M];            ///< lower Cholesky factor of S
  double Kt[M][kMaxStates];  ///< K' = S^-1 H P

  /// H P, S and its factor L. Returns false if S is not positive definite (a pivot <= 0).
  bool innovation_covariance(const MeasurementJacobian& H, const StateMatrix& P, const MeasurementMatrix& R) {
    n_runtime = static_cast<int>(P.rows());
    const int n = size();
    const double* p = P.data();
    for (int i = 0; i < M; ++i) {
      double* hp = HP[i];
      for (int j = 0; j < n; ++j) hp[j] = 0.0;
      for (int k = 0; k < n; ++k) {
        const double h = H(i, k);
        const double* pk = p + k * n;
        for (int j = 0; j < n; ++j) hp[j] += h * pk[j];
      }
    }
    for (int j = 0; j < M; ++j)
      for (int i = 0; i < M; ++i) {
        double s = 0.0;
        for (int k = 0; k < n; ++k) s += HP[i][k] * H(j, k);
        S[i][j] = s + R(i, j);
      }
    // Eigen's unblocked LLT: pivot minus the squared norm of the row so far, then the column below.
    for (int k = 0; k < M; ++k) {
      double pivot = S[k][k];
      if (k > 0) {
        double norm2 = L[k][0] * L[k][0];
        for (int j = 1; j < k; ++j) norm2 += L[k][j] * L[k][j];
        pivot -= norm2;
      }
      if (pivot <= 0.0) return false;
      pivot = std::sqrt(pivot);
      L[k][k] = pivot;
      for (int i = k + 1; i < M; ++i) {
        double v = S[i][k];
        if (k > 0) {
          double acc = 0.0;
          for (int j = 0; j < k; ++j) acc += L[i][j] * L[k][j];
          v -= acc;
        }
        L[i][k] = v / pivot;
      }
    }
    return true;
  }

  /// d' S^-1 d: L w = d, then L' w' = w, by Eigen's vector kernels (division, zeros skipped).
  double test_statistic(const MeasurementVector& d) const {
    double w[M];
    for (int i = 0; i < M; ++i) w[i] = d(i);
    for (int i = 0; i < M; ++i) {
      if (w[i] != 0.0) {
        w[i] /= L[i][i];
        for (int r = i + 1; r < M; ++r) w[r] -= w[i] * L[r][i];
      }
    }
    for (int i = M - 1; i >= 0; --i) {
      if (i + 1 < M) {
        double s = L[i + 1][i] * w[i + 1];
        for (int j = i + 2; j < M; ++j) s += L[j][i] * w[j];
        w[i] -= s;
      }
      if (w[i] != 0.0) w[i] /= L[i][i];
    }
    // Eigen's vectorised dot: the first pair, then the rest in order.
    double t = d(0) * w[0];
    if constexpr (M > 1) t += d(1) * w[1];
    for (int i = 2; i < M; ++i) t += d(i) * w[i];
    return t;
  }

  /// K' = S^-1 (H P): L Y = H P, then L' K' = Y, by Eigen's matrix kernel (reciprocals).
  void gain() {
    const int n = size();
    for (int i = 0; i < M; ++i)
      for (int j = 0; j < n; ++j) Kt[i][j] = HP[i][j];
    for (int i = 0; i < M; ++i) {
      const double a = 1.0 / L[i][i];
      for (int j = 0; j < n; ++j) {
        Kt[i][j] *= a;
        for (int r = i + 1; r < M; ++r) Kt[r][j] -= Kt[i][j] * L[r][i];
      }
    }
    for (int i = M - 1; i >= 0; --i) {
      const double a = 1.0 / L[i][i];
      for (int j = 0; j < n; ++j) {
        double b = 0.0;
        for (int q = i + 1; q < M; ++q) b += L[q][i] * Kt[q][j];
        Kt[i][j] = (Kt[i][j] - b) * a;
      }
    }
  }

  /// x + K d. Eigen forms K d two rows at a time from +0 and the last row of an odd count on its
  /// own, from its first product: the same numbers, and for a -0 state plus a -0 correction the
  /// same sign of the zero.
  void updated_state(const StateVector& x, const MeasurementVector& d, StateVector& out) const {
    const int n = size();
    out.resize(n);
    const int paired = n - n % 2;
    for (int j = 0; j < paired; ++j) {
      double kd = 0.0;
      for (int i = 0; i < M; ++i) kd += Kt[i][j] * d(i);
      out(j) = x(j) + kd;
    }
    if (paired < n) {
      const int j = paired;
      double kd = Kt[0][j] * d(0);
      for (int i = 1; i < M; ++i) kd += Kt[i][j] * d(i);
      out(j) = x(j) + kd;
    }
  }

  /// The Joseph form, expanded: P - K(HP) - (K(HP))' + K S K', then 0.5 (P + P').
  void updated_covariance(const StateMatrix& P, StateMatrix& out) const {
    const int n = size();
    double KS[M][kMaxStates];  // (K S)', column q of K S as row q
    for (int q = 0; q < M; ++q)
      for (int i = 0; i < n; ++i) {
        double s = 0.0;
        for (int l = 0; l < M; ++l) s += Kt[l][i] * S[l][q];
        KS[q][i] = s;
      }
    double U[kMaxStates * kMaxStates];  // before symmetrisation, column-major
    const double* p = P.data();
    for (int j = 0; j < n; ++j) {
      double* u = U + j * n;
      const double* pj = p + j * n;
      for (int i = 0; i < n; ++i) {
        double khp_ij = 0.0, khp_ji = 0.0, ksk = 0.0;
        for (int l = 0; l < M; ++l) {
          khp_ij += Kt[l][i] * HP[l][j];
          khp_ji += Kt[l][j] * HP[l][i];
          ksk += KS[l][i] * Kt[l][j];
        }
        u[i] = ((pj[i] - khp_ij) - khp_ji) + ksk;
      }
    }
    out.resize(n, n);
    for (int j = 0; j < n; ++j)
      for (int i = j; i < n; ++i) {
        const double v = 0.5 * (U[j * n + i] + U[i * n + j]);
        out(i, j) = v;
        out(j, i) = v;
      }
  }
};

/// The candidate of an M-dimensional update with N states (N = 0: any number): the innovation
/// test, then (when it passes the gate) x + K d and the updated covariance. Returns false, with
/// res.status set, when the update stops before a candidate.
template <int M, int N>
bool form_candidate(const StateVector& x_in, const StateMatrix& P_in, const MeasurementJacobian& H,
                    const MeasurementVector& d, const MeasurementMatrix& R, double gate_chi2, UpdateResult& res,
                    StateVector& x, StateMatrix& P) {
  UpdateKernel<M, N> k;
  if (!k.innovation_covariance(H, P_in, R)) {
    res.status = UpdateStatus::unhealthy;
    return false;
  }
  res.test_statistic = k.test_statistic(d);
  res.gate = gate_chi2;
  if (!std::isfinite(res.test_statistic)) {
    res.status = UpdateStatus::unhealthy;
    return false;
  }
  if (gate_chi2 > 0.0 && res.test_statistic > gate_chi2) {
    res.status = UpdateStatus::gated;
    return false;
  }
  k.gain();
  k.updated_state(x_in, d, x);
  k.updated_covariance(P_in, P);
  return true;
}

/// The state sizes of the layouts (StateLayout::for_model: 11 to 15) at compile time.
template <int M>
bool form_candidate(const StateVector& x_in, const StateMatrix& P_in, const MeasurementJacobian& H,
                    const MeasurementVector& d, const MeasurementMatrix& R, double gate_chi2, UpdateResult& res,
                    StateVector& x, StateMatrix& P) {
  switch (P_in.rows()) {
    case 11: return form_candidate<M, 11>(x_in, P_in, H, d, R, gate_chi2, res, x, P);
    case 12: return form_candidate<M, 12>(x_in, P_in, H, d, R, gate_chi2, res, x, P);
    case 13: return form_candidate<M, 13>(x_in, P_in, H, d, R, gate_chi2, res, x, P);
    case 14: return form_candidate<M, 14>(x_in, P_in, H, d, R, gate_chi2, res, x, P);
    case 15: return form_candidate<M, 15>(x_in, P_in, H, d, R, gate_chi2, res, x, P);
    default: return form_candidate<M, 0>(x_in, P_in, H, d, R, gate_chi2, res, x, P);
  }
}

}  // namespace

bool Ekf::prepare_update(const MeasurementModel& model, const MeasurementVector& z, const MeasurementMatrix& R_in,
                         MeasurementMatrix& R, MeasurementJacobian& H, MeasurementVector& d, UpdateResult& res) const {
  const int m = model.dim();
  if (z.size() != m || R_in.rows() != m || R_in.cols() != m || !z.allFinite() || !R_in.allFinite()) return false;
  R = 0.5 * (R_in + R_in.transpose());
  for (int i = 0; i < m; ++i) {
    if (R(i, i) < 0.0) return false;
    if (R(i, i) < opt_.min_variance) R(i, i) = opt_.min_variance;
  }
  H = model.jacobian(x_);
  d = z - model.h(x_);
  for (int i = 0; i < m; ++i) {
    if (model.is_angle(i)) d(i) = wrap_angle_rad(d(i));
  }
  res.innovation = d;
  return true;
}

UpdateResult Ekf::commit_update(StateVector& x, StateMatrix& P, UpdateResult res) {
  layout_.wrap_angles(x);
  if (!check(x, P)) {
    res.status = UpdateStatus::unhealthy;
    return res;
  }
  x_ = x;
  P_ = P;
  covariance_checked_ = true;
  res.status = UpdateStatus::applied;
  return res;
}

UpdateResult Ekf::update(const MeasurementModel& model, const MeasurementVector& z, const MeasurementMatrix& R_in,
                         double gate_chi2) {
  UpdateResult res;
  MeasurementMatrix R;
  MeasurementJacobian H;
  MeasurementVector d;
  if (!prepare_update(model, z, R_in, R, H, d, res)) return res;
  StateVector x;
  StateMatrix P;
  bool formed = false;
  switch (model.dim()) {
    case 1: formed = form_candidate<1>(x_, P_, H, d, R, gate_chi2, res, x, P); break;
    case 2: formed = form_candidate<2>(x_, P_, H, d, R, gate_chi2, res, x, P); break;
    case 3: formed = form_candidate<3>(x_, P_, H, d, R, gate_chi2, res, x, P); break;
    default: return res;  // no model has another dimension (z is at most 3 long)
  }
  if (!formed) return res;
  return commit_update(x, P, res);
}

UpdateResult Ekf::update_holding(const MeasurementModel& model, const MeasurementVector& z,
                                 const MeasurementMatrix& R_in, double gate_chi2, int held) {
  if (held < 0 || held >= x_.size()) return update(model, z, R_in, gate_chi2);
  UpdateResult res;
  MeasurementMatrix R;
  MeasurementJacobian H;
  MeasurementVector d;
  if (!prepare_update(model, z, R_in, R, H, d, res)) return res;
  using Gain = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxStates, kMaxMeasurementDim>;
  const Gain PHt = P_ * H.transpose();
  const MeasurementMatrix S = H * PHt + R;
  const Eigen::LLT<MeasurementMatrix> llt(S);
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
  Gain K = llt.solve(PHt.transpose()).transpose();
  K.row(held).setZero();
  StateVector x = x_ + K * d;
  const int n = static_cast<int>(x_.size());
  const StateMatrix A = StateMatrix::Identity(n, n) - K * H;
  StateMatrix P = A * P_ * A.transpose() + K * R * K.transpose();
  P = 0.5 * (P + P.transpose()).eval();
  return commit_update(x, P, res);
}

bool Ekf::constrain(const StateBound& bound) { return bound.apply(x_); }

void Ekf::inflate(int index, double add_variance) {
  if (index >= 0 && index < P_.rows() && std::isfinite(add_variance) && add_variance > 0.0) {
    P_(index, index) += add_variance;
    covariance_checked_ = false;
  }
}

}  // namespace wikaf::engine
