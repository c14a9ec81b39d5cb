#include "engine/state.hpp"

#include <stdexcept>

#include "engine/units.hpp"

namespace wikaf::engine {

StateMatrix sandwich_product(const StateMatrix& F, const StateMatrix& P) {
  const int n = static_cast<int>(F.rows());
  int nz[kMaxStates][kMaxStates];
  int count[kMaxStates];
  for (int i = 0; i < n; ++i) {
    count[i] = 0;
    for (int k = 0; k < n; ++k)
      if (F(i, k) != 0.0) nz[i][count[i]++] = k;
  }
  // A = P F' column by column (P symmetric): A(:, i) = sum_k F(i, k) P(:, k).
  StateMatrix A = StateMatrix::Zero(n, n);
  for (int i = 0; i < n; ++i)
    for (int t = 0; t < count[i]; ++t) A.col(i) += F(i, nz[i][t]) * P.col(nz[i][t]);
  // F P F' = F A = (A' F')', and it is symmetric: out(:, i) = sum_k F(i, k) A'(:, k).
  const StateMatrix At = A.transpose();
  StateMatrix out = StateMatrix::Zero(n, n);
  for (int i = 0; i < n; ++i)
    for (int t = 0; t < count[i]; ++t) out.col(i) += F(i, nz[i][t]) * At.col(nz[i][t]);
  return out;
}

void StateLayout::wrap_angles(StateVector& x) const {
  x(alpha) = wrap_angle_rad(x(alpha));
  for (int c = 0; c < 2; ++c)
    if (lowpass[c] >= 0) x(lowpass[c]) = wrap_angle_rad(x(lowpass[c]));
}

const char* to_string(MotionModelKind k) {
  return k == MotionModelKind::circular ? "circular" : "causal";
}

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
