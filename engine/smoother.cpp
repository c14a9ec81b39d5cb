#include "engine/smoother.hpp"

#include <Eigen/Cholesky>
#include <algorithm>

namespace wikaf::engine {

namespace {

// The backward pass with compile-time sizes (the filter's state has 10 to 14 entries): fixed-size
// Eigen matrices are unrolled and vectorised, several times faster than bounded dynamic ones.
template <int N>
void smooth_fixed(const std::vector<FilterStep>& h, const StateLayout& s, const std::vector<StateBound>& bounds,
                  std::vector<SmoothedState>& out) {
  using Vec = Eigen::Matrix<double, N, 1>;
  using Mat = Eigen::Matrix<double, N, N>;
  const int n = static_cast<int>(h.size());
  Vec xs = h[n - 1].x_filt;
  Mat Ps = h[n - 1].P_filt;
  out[n - 1] = {h[n - 1].t_s, h[n - 1].x_filt, h[n - 1].P_filt};
  for (int k = n - 2; k >= 0; --k) {
    const FilterStep& cur = h[k];
    const FilterStep& next = h[k + 1];
    const Mat P_pred = next.P_pred;
    const Eigen::LLT<Mat> llt(P_pred);
    if (next.segment != cur.segment || llt.info() != Eigen::Success) {
      // Re-initialised in between (or a broken prediction): this step starts a new backward run.
      out[k] = {cur.t_s, cur.x_filt, cur.P_filt};
      xs = cur.x_filt;
      Ps = cur.P_filt;
      continue;
    }
    const Mat Pf = cur.P_filt;
    const Mat F = next.F;
    // C = P_f F' P_pred^-1, computed as (P_pred^-1 F P_f)'.
    const Mat C = llt.solve(F * Pf).transpose();
    StateVector dx = StateVector(xs) - next.x_pred;
    s.wrap_angles(dx);
    StateVector x = cur.x_filt + StateVector(C * Vec(dx));
    s.wrap_angles(x);
    for (const StateBound& b : bounds) x(b.index) = std::clamp(x(b.index), b.low, b.high);
    Mat P = Pf + C * (Ps - P_pred) * C.transpose();
    P = 0.5 * (P + P.transpose());
    xs = x;
    Ps = P;
    out[k] = {cur.t_s, x, StateMatrix(P)};
  }
}

}  // namespace

std::vector<SmoothedState> rts_smooth(const std::vector<FilterStep>& h, const StateLayout& s,
                                      const std::vector<StateBound>& bounds) {
  std::vector<SmoothedState> out(h.size());
  if (h.empty()) return out;
  switch (s.size) {
    case 10: smooth_fixed<10>(h, s, bounds, out); break;
    case 11: smooth_fixed<11>(h, s, bounds, out); break;
    case 12: smooth_fixed<12>(h, s, bounds, out); break;
    case 13: smooth_fixed<13>(h, s, bounds, out); break;
    case 14: smooth_fixed<14>(h, s, bounds, out); break;
    default: smooth_fixed<Eigen::Dynamic>(h, s, bounds, out); break;
  }
  return out;
}

}  // namespace wikaf::engine
