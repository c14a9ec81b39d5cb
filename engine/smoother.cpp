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
  // Products of these small matrices are coefficient-based (lazyProduct): Eigen's default for
  // sizes above 20 (rows + cols + depth) is its blocked GEMM, whose packing dominates at 10..14.
  // Storage orders are chosen so that every product runs on contiguous packets.
  using RowMat = Eigen::Matrix<double, N, N, Eigen::RowMajor>;
  Mat D, P;
  RowMat G, E, Pf_rows;
  for (int k = n - 2; k >= 0; --k) {
    const FilterStep& cur = h[k];
    const FilterStep& next = h[k + 1];
    if (next.segment != cur.segment) {
      // Re-initialised in between: this step starts a new backward run.
      out[k] = {cur.t_s, cur.x_filt, cur.P_filt};
      xs = cur.x_filt;
      Ps = cur.P_filt;
      continue;
    }
    // The history's matrices (bounded dynamic, column-major, stride = rows) are read in place.
    const Eigen::Map<const Mat> P_pred(next.P_pred.data(), next.P_pred.rows(), next.P_pred.cols());
    const Eigen::LLT<Mat> llt(P_pred);
    if (llt.info() != Eigen::Success) {
      // A broken prediction: this step starts a new backward run too.
      out[k] = {cur.t_s, cur.x_filt, cur.P_filt};
      xs = cur.x_filt;
      Ps = cur.P_filt;
      continue;
    }
    const Eigen::Map<const Mat> Pf(cur.P_filt.data(), cur.P_filt.rows(), cur.P_filt.cols());
    const Eigen::Map<const Mat> F(next.F.data(), next.F.rows(), next.F.cols());
    Pf_rows = Pf;
    // The gain C = P_f F' P_pred^-1 is kept transposed: G = C' = P_pred^-1 F P_f (P_f symmetric),
    // solved with the Cholesky factor L (P_pred = L L') by substitution over G's rows.
    G = F.lazyProduct(Pf_rows);
    const Mat& L = llt.matrixLLT();  // L in the lower triangle
    const int m = static_cast<int>(G.rows());
    for (int i = 0; i < m; ++i) {
      for (int j = 0; j < i; ++j) G.row(i) -= L(i, j) * G.row(j);
      G.row(i) /= L(i, i);
    }
    for (int i = m - 1; i >= 0; --i) {
      for (int j = i + 1; j < m; ++j) G.row(i) -= L(j, i) * G.row(j);
      G.row(i) /= L(i, i);
    }
    StateVector dx = StateVector(xs) - next.x_pred;
    s.wrap_angles(dx);
    StateVector x = cur.x_filt;
    x += StateVector(G.transpose().lazyProduct(Vec(dx)));
    s.wrap_angles(x);
    for (const StateBound& b : bounds) x(b.index) = std::clamp(x(b.index), b.low, b.high);
    // P = P_f + C (P_s - P_pred) C' = P_f + G' (D G)
    D = Ps - P_pred;
    E = D.lazyProduct(G);
    P = Pf + G.transpose().lazyProduct(E);
    xs = x;
    Ps = 0.5 * (P + P.transpose());
    SmoothedState& o = out[k];
    o.t_s = cur.t_s;
    o.x = x;
    o.P = Ps;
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
