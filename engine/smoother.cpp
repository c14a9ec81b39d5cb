#include "engine/smoother.hpp"

#include <Eigen/Cholesky>
#include <algorithm>

namespace wikaf::engine {

std::vector<SmoothedState> rts_smooth(const std::vector<FilterStep>& h, const StateLayout& s,
                                      const std::vector<StateBound>& bounds) {
  std::vector<SmoothedState> out(h.size());
  if (h.empty()) return out;
  const int n = static_cast<int>(h.size());
  out[n - 1] = {h[n - 1].t_s, h[n - 1].x_filt, h[n - 1].P_filt};
  for (int k = n - 2; k >= 0; --k) {
    const FilterStep& cur = h[k];
    const FilterStep& next = h[k + 1];
    if (next.segment != cur.segment) {  // the filter was re-initialised in between
      out[k] = {cur.t_s, cur.x_filt, cur.P_filt};
      continue;
    }
    // C = P_f F' P_pred^-1, computed as (P_pred^-1 F P_f)'.
    const Eigen::LLT<StateMatrix> llt(next.P_pred);
    if (llt.info() != Eigen::Success) {
      out[k] = {cur.t_s, cur.x_filt, cur.P_filt};
      continue;
    }
    const StateMatrix C = llt.solve(next.F.lazyProduct(cur.P_filt)).transpose();
    StateVector dx = out[k + 1].x - next.x_pred;
    s.wrap_angles(dx);
    StateVector x = cur.x_filt + C * dx;
    s.wrap_angles(x);
    for (const StateBound& b : bounds) x(b.index) = std::clamp(x(b.index), b.low, b.high);
    const StateMatrix dP = out[k + 1].P - next.P_pred;
    StateMatrix P = cur.P_filt + C.lazyProduct(dP).lazyProduct(C.transpose());
    P = 0.5 * (P + P.transpose());
    out[k] = {cur.t_s, x, P};
  }
  return out;
}

}  // namespace wikaf::engine
