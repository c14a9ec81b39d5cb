#include "engine/state.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "engine/units.hpp"

namespace wikaf::engine {

namespace {

/// sandwich_product for N states (N = 0: any number, n): with N known at compile time the column
/// loops unroll and vectorise.
template <int N>
void sandwich_product_n(const StateMatrix& F, const StateMatrix& P, StateMatrix& out) {
  const int n = N > 0 ? N : static_cast<int>(F.rows());
  int nz[kMaxStates][kMaxStates];
  int count[kMaxStates];
  for (int i = 0; i < n; ++i) {
    count[i] = 0;
    for (int k = 0; k < n; ++k)
      if (F(i, k) != 0.0) nz[i][count[i]++] = k;
  }
  // On plain column-major arrays (Eigen's column expressions of a bounded dynamic size cost more
  // than the few products here); every element is the same sum, in the same order, from 0.
  // A = P F' column by column (P symmetric): A(:, i) = sum_k F(i, k) P(:, k).
  const double* p = P.data();
  double A[kMaxStates * kMaxStates];
  for (int i = 0; i < n; ++i) {
    double* a = A + i * n;
    for (int r = 0; r < n; ++r) a[r] = 0.0;
    for (int t = 0; t < count[i]; ++t) {
      const int k = nz[i][t];
      const double f = F(i, k);
      const double* pk = p + k * n;
      for (int r = 0; r < n; ++r) a[r] += f * pk[r];
    }
  }
  // F P F' = F A = (A' F')': out(:, i) = sum_k F(i, k) A'(:, k), A' formed explicitly so that the
  // sums run down contiguous columns.
  double At[kMaxStates * kMaxStates];
  for (int i = 0; i < n; ++i)
    for (int r = 0; r < n; ++r) At[r * n + i] = A[i * n + r];
  out.resize(n, n);
  double* o = out.data();
  for (int i = 0; i < n; ++i) {
    double* oi = o + i * n;
    for (int r = 0; r < n; ++r) oi[r] = 0.0;
    for (int t = 0; t < count[i]; ++t) {
      const int k = nz[i][t];
      const double f = F(i, k);
      const double* ak = At + k * n;
      for (int r = 0; r < n; ++r) oi[r] += f * ak[r];
    }
  }
}

}  // namespace

StateMatrix sandwich_product(const StateMatrix& F, const StateMatrix& P) {
  StateMatrix out;
  // The sizes the layouts produce (for_model: 11 to 15) at compile time.
  switch (F.rows()) {
    case 11: sandwich_product_n<11>(F, P, out); break;
    case 12: sandwich_product_n<12>(F, P, out); break;
    case 13: sandwich_product_n<13>(F, P, out); break;
    case 14: sandwich_product_n<14>(F, P, out); break;
    case 15: sandwich_product_n<15>(F, P, out); break;
    default: sandwich_product_n<0>(F, P, out); break;
  }
  return out;
}

bool StateBound::apply(StateVector& x) const {
  if (index < 0 || index >= x.size()) return false;
  const double k = times_index >= 0 && times_index < x.size() && x(times_index) > 0.0 ? x(times_index) : 1.0;
  const double v = x(index), lo = low / k, hi = high / k;
  if (v < lo) return x(index) = lo, true;
  if (v > hi) return x(index) = hi, true;
  return false;
}

double walked_speed_mps(const StateVector& x, const StateLayout& s) { return x(s.scale) * x(s.v); }

double walked_speed_sigma_mps(const StateVector& x, const StateMatrix& P, const StateLayout& s) {
  const double k = x(s.scale), w = x(s.v);
  const double var = k * k * P(s.v, s.v) + 2.0 * k * w * P(s.v, s.scale) + w * w * P(s.scale, s.scale);
  return std::sqrt(std::max(var, 0.0));
}

void StateLayout::wrap_angles(StateVector& x) const {
  x(alpha) = wrap_angle_rad(x(alpha));
  for (int c = 0; c < 2; ++c)
    if (lowpass[c] >= 0) x(lowpass[c]) = wrap_angle_rad(x(lowpass[c]));
}

const char* to_string(MotionModelKind k) { return k == MotionModelKind::circular ? "circular" : "causal"; }

StateLayout StateLayout::for_model(MotionModelKind kind, std::array<bool, 2> compass_lowpass, bool magnetic_disturbance,
                                   bool control_rate_bias) {
  StateLayout s;
  int next = 4;
  if (kind == MotionModelKind::circular) s.ar = next++;
  s.kinematic_size = next;
  for (int r = 0; r < 2; ++r) {
    s.bias_e[r] = next++;
    s.bias_n[r] = next++;
  }
  for (int c = 0; c < 2; ++c) s.offset[c] = next++;
  s.scale = next++;
  for (int c = 0; c < 2; ++c)
    if (compass_lowpass[c]) s.lowpass[c] = next++;
  if (magnetic_disturbance) s.disturbance = next++;
  if (control_rate_bias && kind == MotionModelKind::causal) s.rate_bias = next++;
  s.size = next;
  // Causal: 4 + 4 + 2 + 1 + 2 + 1 + 1 = 15; circular: 5 + 4 + 2 + 1 + 2 + 1 = 15 (no rate bias).
  if (s.size > kMaxStates) throw std::logic_error("StateLayout: more states than kMaxStates");
  return s;
}

}  // namespace wikaf::engine
