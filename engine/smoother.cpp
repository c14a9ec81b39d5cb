#include "engine/smoother.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <type_traits>
#include <utility>

namespace wikaf::engine {

namespace {

// Eigen's order of evaluation is kept exactly below (the smoothed output must not change by a bit);
// no FMA: a product is rounded, then added. The coefficient-based products of the backward pass
// (lazyProduct) are evaluated by Eigen in one of two ways:
// - a coefficient on its own: the reduction sum_k a(i, k) b(k, j), summed as a balanced tree
//   (a sum of n terms = the sum of the first n / 2 + the sum of the other n - n / 2);
// - packets of 2 along a contiguous destination column, each the running sum over k = 0, 1, ...
//   (k = 0 the first term), from the column's first 16-byte-aligned entry on; the entries before
//   and after the packets are single coefficients (trees).
// Which one depends on the storage orders: E = D G and G = F P_f (column-major left factor,
// row-major destination) are all trees; P = P_f + G' E (column-major) is packets.

/// Two doubles, each lane rounded as a double (GCC and Clang vector extension: SSE2 on x86-64).
typedef double V2 __attribute__((vector_size(16)));

inline V2 load2(const double* p) {
  V2 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

inline void store2(double* p, V2 v) { std::memcpy(p, &v, sizeof v); }

/// Eigen's tree over the terms a[k] b[k * N .. + 2) for k in [Start, Start + Len), two columns at once.
template <int N, int Start, int Len>
inline V2 tree2(const V2* a, const double* b) {
  if constexpr (Len == 1)
    return a[Start] * load2(b + Start * N);
  else
    return tree2<N, Start, Len / 2>(a, b) + tree2<N, Start + Len / 2, Len - Len / 2>(a, b);
}

/// The same for columns [0, 4): two packets.
template <int N, int Start, int Len>
inline void tree4(const V2* a, const double* b, V2& lo, V2& hi) {
  if constexpr (Len == 1) {
    lo = a[Start] * load2(b + Start * N);
    hi = a[Start] * load2(b + Start * N + 2);
  } else {
    V2 l0, h0, l1, h1;
    tree4<N, Start, Len / 2>(a, b, l0, h0);
    tree4<N, Start + Len / 2, Len - Len / 2>(a, b, l1, h1);
    lo = l0 + l1, hi = h0 + h1;
  }
}

/// The same for one column.
template <int N, int Start, int Len>
inline double tree1(const double* a, const double* b) {
  if constexpr (Len == 1)
    return a[Start] * b[Start * N];
  else
    return tree1<N, Start, Len / 2>(a, b) + tree1<N, Start + Len / 2, Len - Len / 2>(a, b);
}

/// out(i, j) = sum_k a(i, k) b(k, j) as Eigen's coefficient reductions, for row-major n x n out and
/// b; a(i, k) = a0(i, k) - a1(i, k) with column-major a0 and a1 (a1 = nullptr: a = a0).
/// `single[i]` (if given) is the one k with a(i, k) != 0, or -1: such a row is a(i, k) b(k, j), the
/// tree's other terms being zeros (x + 0 = x for x != 0), unless a product is 0 (where the sign of
/// a zero term counts) or a zero term is not a number (`b_finite`: none is); those rows are summed
/// over all terms.
template <int N>
inline void tree_product(const double* a0, const double* a1, const double* b, double* out, const int* single = nullptr,
                         bool b_finite = true) {
  for (int i = 0; i < N; ++i) {
    double* o = out + i * N;
    double ai[N];
    for (int k = 0; k < N; ++k) ai[k] = a1 ? a0[k * N + i] - a1[k * N + i] : a0[k * N + i];
    if (single && b_finite && single[i] >= 0) {
      const int k = single[i];
      const double f = ai[k];
      const double* bk = b + k * N;
      bool zero = false;
      for (int j = 0; j < N; ++j) {
        o[j] = f * bk[j];
        zero |= o[j] == 0.0;
      }
      if (!zero) continue;
    }
    V2 a2[N];
    for (int k = 0; k < N; ++k) a2[k] = V2{ai[k], ai[k]};
    int j = 0;
    for (; j + 3 < N; j += 4) {
      V2 lo, hi;
      tree4<N, 0, N>(a2, b + j, lo, hi);
      store2(o + j, lo);
      store2(o + j + 2, hi);
    }
    for (; j + 1 < N; j += 2) store2(o + j, tree2<N, 0, N>(a2, b + j));
    if (j < N) o[j] = tree1<N, 0, N>(ai, b + j);
  }
}

/// Solves L L' X = B in place for row-major n x n B (L lower triangular, column-major) by forward
/// and back substitution over whole rows, each entry in Eigen's order for
/// B.row(i) -= L(i, j) * B.row(j) (j ascending), then B.row(i) /= L(i, i).
template <int N>
inline void cholesky_solve_rows(const double* L, double* B) {
  constexpr int np = N / 2;
  auto step = [&](int i, auto&& js) {
    double* bi = B + i * N;
    V2 r[np > 0 ? np : 1];
    for (int p = 0; p < np; ++p) r[p] = load2(bi + 2 * p);
    double t = N % 2 ? bi[N - 1] : 0.0;
    js([&](int j, double l) {
      const double* bj = B + j * N;
      const V2 l2 = {l, l};
      for (int p = 0; p < np; ++p) r[p] = r[p] - l2 * load2(bj + 2 * p);
      if constexpr (N % 2 != 0) t = t - l * bj[N - 1];
    });
    const double d = L[i * N + i];
    const V2 d2 = {d, d};
    for (int p = 0; p < np; ++p) store2(bi + 2 * p, r[p] / d2);
    if constexpr (N % 2 != 0) bi[N - 1] = t / d;
  };
  for (int i = 0; i < N; ++i)
    step(i, [&](auto&& f) {
      for (int j = 0; j < i; ++j) f(j, L[j * N + i]);  // L(i, j)
    });
  for (int i = N - 1; i >= 0; --i)
    step(i, [&](auto&& f) {
      for (int j = i + 1; j < N; ++j) f(j, L[i * N + j]);  // L(j, i)
    });
}

/// P = P_f + G' E for row-major G and E, column-major P and P_f, as Eigen's lazyProduct into an
/// aligned column-major matrix: the packets of a column from its first 16-byte-aligned entry on,
/// each P_f + the running sum over k of G(k, r) E(k, c); the other entries trees.
template <int N>
inline void covariance_update(const double* Pf, const double* G, const double* E, double* P) {
  for (int c = 0; c < N; ++c) {
    const int s = (c * N) % 2;
    const int e = s + ((N - s) & ~1);
    double ec[N];
    for (int k = 0; k < N; ++k) ec[k] = E[k * N + c];
    const double* pf = Pf + c * N;
    double* pc = P + c * N;
    // Each packet's sum over k in order, all packets of the column at once.
    constexpr int np = N / 2;
    V2 acc[np];
    {
      const V2 e0 = {ec[0], ec[0]};
      for (int p = 0; p < np; ++p) acc[p] = load2(G + s + 2 * p) * e0;
    }
    for (int k = 1; k < N; ++k) {
      const V2 ek = {ec[k], ec[k]};
      const double* gk = G + k * N + s;
      for (int p = 0; p < np; ++p) acc[p] = acc[p] + load2(gk + 2 * p) * ek;
    }
    for (int p = 0; p < np; ++p) store2(pc + s + 2 * p, load2(pf + s + 2 * p) + acc[p]);
    if (s > 0) pc[0] = pf[0] + tree1<N, 0, N>(ec, G);
    if (e < N) pc[N - 1] = pf[N - 1] + tree1<N, 0, N>(ec, G + N - 1);
  }
}

/// Cholesky factor L (P = L L') in the lower triangle of the column-major n x n copy `A` of P, as
/// Eigen's unblocked LLT computes it: column k from A(k, k) - (A(k, 0)^2 + ...), its square root,
/// and A(i, k) - (0 + A(i, 0) A(k, 0) + ...) (a matrix-vector product; a plain sum from the first
/// term when one row is left), over that root. False where Eigen's LLT fails (a pivot <= 0).
template <int N>
inline bool cholesky_lower(double* A) {
  for (int k = 0; k < N; ++k) {
    const int rs = N - k - 1;
    double x = A[k * N + k];
    if (k > 0) {
      double sq = A[k] * A[k];
      for (int j = 1; j < k; ++j) sq = sq + A[j * N + k] * A[j * N + k];
      x = x - sq;
    }
    if (x <= 0.0) return false;
    x = std::sqrt(x);
    A[k * N + k] = x;
    if (k > 0 && rs > 0) {
      if (rs == 1) {
        const int i = k + 1;
        double d = A[i] * A[k];
        for (int j = 1; j < k; ++j) d = d + A[j * N + i] * A[j * N + k];
        A[k * N + i] = A[k * N + i] + -d;
      } else {
        int i = k + 1;
        for (; i + 1 < N; i += 2) {  // two rows at once, each summed as above
          V2 c = {0.0, 0.0};
          for (int j = 0; j < k; ++j) c = c + load2(A + j * N + i) * V2{A[j * N + k], A[j * N + k]};
          store2(A + k * N + i, -c + load2(A + k * N + i));
        }
        for (; i < N; ++i) {
          double c = 0.0;
          for (int j = 0; j < k; ++j) c = c + A[j * N + i] * A[j * N + k];
          A[k * N + i] = -c + A[k * N + i];
        }
      }
    }
    for (int i = k + 1; i < N; ++i) A[k * N + i] = A[k * N + i] / x;
  }
  return true;
}

/// Asks for the parts of a history step the backward pass reads to be brought into the cache.
template <int N>
inline void prefetch_step(const FilterStep& f) {
  __builtin_prefetch(&f.segment);
  for (const StateVector* v : {&f.x_pred, &f.x_filt}) __builtin_prefetch(v->data());
  for (const StateMatrix* m : {&f.P_pred, &f.P_filt, &f.F}) {
    const char* p = reinterpret_cast<const char*>(m->data());
    for (int b = 0; b < N * N * 8; b += 64) __builtin_prefetch(p + b);
    __builtin_prefetch(p + N * N * 8 - 1);
  }
}

double wilson_hilferty_z5(int dof) {
  const double a = 2.0 / (9.0 * dof);
  const double c = 1.0 - a + 5.0 * std::sqrt(a);
  return dof * c * c * c;
}

/// Whether the smoothed next state is out of the linear backward step's reach: d' P^-1 d over
/// the states the motion models are nonlinear in (heading, speed, radial acceleration), P their
/// block of the prediction's covariance, beyond 33.4 (2 states) or 35.9 (3 states): the
/// Wilson-Hilferty chi-square quantile at z = 5, whose tail probabilities there are 5.6e-8 and
/// 8.0e-8 (the approximation is not the 5-sigma tail this far out). In a consistent run d ~ N(0, P_pred - P_s), so the value rarely reaches the
/// dimension. It is reached where the filter ran on a state far from the smoothed one (model (a)
/// spinning through a whole turn for a few epochs): the gain, linearised there, would carry the
/// smoothed state onto that branch and spread it backwards over the walk. Position, GNSS error and
/// offsets are left out: the models are linear in them, so a large correction there (an anchor
/// after a long gap) is one the linear step carries exactly.
bool beyond_reach(const StateLayout& s, const StateMatrix& P_pred, const StateVector& d) {
  int idx[3];
  int m = 0;
  idx[m++] = s.alpha;
  idx[m++] = s.v;
  if (s.ar >= 0) idx[m++] = s.ar;
  double L[3][3] = {};
  for (int i = 0; i < m; ++i) {
    for (int j = 0; j <= i; ++j) {
      double sum = P_pred(idx[i], idx[j]);
      for (int k = 0; k < j; ++k) sum -= L[i][k] * L[j][k];
      if (i == j) {
        if (!(sum > 0.0)) return false;  // not positive: leave it to the step's own checks
        L[i][i] = std::sqrt(sum);
      } else {
        L[i][j] = sum / L[j][j];
      }
    }
  }
  double q = 0.0, y[3];
  for (int i = 0; i < m; ++i) {
    double r = d(idx[i]);
    for (int k = 0; k < i; ++k) r -= L[i][k] * y[k];
    y[i] = r / L[i][i];
    q += y[i] * y[i];
  }
  static const double limit[4] = {0.0, 0.0, wilson_hilferty_z5(2), wilson_hilferty_z5(3)};
  return !(q <= limit[m]);
}

/// Starts a new backward run at step k: its smoothed state is the filtered one.
template <class Emit, class V, class M>
void start_run(const FilterStep& step, int k, Emit& emit, V& xs, M& Ps) {
  emit(k, step.t_s, step.x_filt, step.P_filt);
  xs = step.x_filt;
  Ps = step.P_filt;
}

// The backward pass in Eigen expressions, for any number of states (Eigen::Dynamic).
template <int N, class Emit>
void smooth_eigen(const std::vector<FilterStep>& h, const StateLayout& s, const std::vector<StateBound>& bounds,
                  Emit& emit) {
  using Vec = Eigen::Matrix<double, N, 1>;
  using Mat = Eigen::Matrix<double, N, N>;
  const int n = static_cast<int>(h.size());
  Vec xs;
  Mat Ps;
  start_run(h[n - 1], n - 1, emit, xs, Ps);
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
      start_run(cur, k, emit, xs, Ps);
      continue;
    }
    // The history's matrices (bounded dynamic, column-major, stride = rows) are read in place.
    const Eigen::Map<const Mat> P_pred(next.P_pred.data(), next.P_pred.rows(), next.P_pred.cols());
    const Eigen::LLT<Mat> llt(P_pred);
    if (llt.info() != Eigen::Success) {
      // A broken prediction: this step starts a new backward run too.
      start_run(cur, k, emit, xs, Ps);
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
    if (beyond_reach(s, next.P_pred, dx)) {
      // The smoothed next state is out of this step's reach: a new backward run starts here.
      start_run(cur, k, emit, xs, Ps);
      continue;
    }
    StateVector x = cur.x_filt;
    x += StateVector(G.transpose().lazyProduct(Vec(dx)));
    s.wrap_angles(x);
    for (const StateBound& b : bounds) b.apply(x);
    // P = P_f + C (P_s - P_pred) C' = P_f + G' (D G)
    D = Ps - P_pred;
    E = D.lazyProduct(G);
    P = Pf + G.transpose().lazyProduct(E);
    xs = x;
    Ps = 0.5 * (P + P.transpose());
    emit(k, cur.t_s, x, Ps);
  }
}

// The backward pass with compile-time sizes (the filter's state has 11 to 14 entries): fixed-size
// Eigen matrices are unrolled and vectorised, several times faster than bounded dynamic ones.
template <int N, class Emit>
void smooth_fixed(const std::vector<FilterStep>& h, const StateLayout& s, const std::vector<StateBound>& bounds,
                  Emit& emit) {
  using Vec = Eigen::Matrix<double, N, 1>;
  using Mat = Eigen::Matrix<double, N, N>;
  const int n = static_cast<int>(h.size());
  Vec xs;
  Mat Ps;
  start_run(h[n - 1], n - 1, emit, xs, Ps);
  // The products, the Cholesky factor and the substitutions are written out on the plain arrays
  // (helpers above), each entry the same operations in the same order as the Eigen expressions of
  // smooth_eigen (lazyProduct; LLT).
  using RowMat = Eigen::Matrix<double, N, N, Eigen::RowMajor>;
  Mat P;
  RowMat G, E, Pf_rows;
  for (int k = n - 2; k >= 0; --k) {
    const FilterStep& cur = h[k];
    const FilterStep& next = h[k + 1];
    // The steps before are read next: their matrices fetched into the cache two steps ahead (the
    // history is several times larger than the caches, read backwards).
    if (k > 1) prefetch_step<N>(h[k - 2]);
    if (next.segment != cur.segment) {
      // Re-initialised in between: this step starts a new backward run.
      start_run(cur, k, emit, xs, Ps);
      continue;
    }
    // The history's matrices (bounded dynamic, column-major, stride = rows) are read in place.
    const Eigen::Map<const Mat> P_pred(next.P_pred.data(), next.P_pred.rows(), next.P_pred.cols());
    Mat L = P_pred;  // the Cholesky factor in the lower triangle
    if (!cholesky_lower<N>(L.data())) {
      // A broken prediction: this step starts a new backward run too.
      start_run(cur, k, emit, xs, Ps);
      continue;
    }
    const Eigen::Map<const Mat> Pf(cur.P_filt.data(), cur.P_filt.rows(), cur.P_filt.cols());
    const Eigen::Map<const Mat> F(next.F.data(), next.F.rows(), next.F.cols());
    Pf_rows = Pf;
    // The gain C = P_f F' P_pred^-1 is kept transposed: G = C' = P_pred^-1 F P_f (P_f symmetric),
    // solved with the Cholesky factor L (P_pred = L L') by substitution over G's rows.
    // F is sparse (most states are random walks: one 1 on the diagonal); a row with one non-zero
    // entry is a multiple of a row of P_f.
    int single[N];
    {
      // Two rows at once: a lane of a comparison is -1 where true, 0 where false.
      typedef long long V2i __attribute__((vector_size(16)));
      constexpr int np = N / 2;
      V2i count2[np > 0 ? np : 1], last2[np > 0 ? np : 1];
      for (int p = 0; p < np; ++p) count2[p] = V2i{0, 0}, last2[p] = V2i{-1, -1};
      int count_t = 0, last_t = -1;
      for (int c = 0; c < N; ++c) {
        const double* fc = F.data() + c * N;
        const V2i cc = {c, c};
        for (int p = 0; p < np; ++p) {
          const V2i nz = load2(fc + 2 * p) != V2{0.0, 0.0};
          count2[p] -= nz;
          last2[p] = (nz & cc) | (~nz & last2[p]);
        }
        if constexpr (N % 2 != 0)
          if (fc[N - 1] != 0.0) ++count_t, last_t = c;
      }
      for (int p = 0; p < np; ++p)
        for (int l = 0; l < 2; ++l) single[2 * p + l] = count2[p][l] == 1 ? static_cast<int>(last2[p][l]) : -1;
      if constexpr (N % 2 != 0) single[N - 1] = count_t == 1 ? last_t : -1;
    }
    // A term 0 * x is 0 only for a finite x: x - x is 0 for each finite x, else not a number.
    V2 fin = {0.0, 0.0};
    for (int e = 0; e + 1 < N * N; e += 2) fin = fin + (load2(Pf_rows.data() + e) - load2(Pf_rows.data() + e));
    const double last = Pf_rows.data()[N * N - 1];
    const bool pf_finite = fin[0] == 0.0 && fin[1] == 0.0 && last - last == 0.0;
    tree_product<N>(F.data(), nullptr, Pf_rows.data(), G.data(), single, pf_finite);
    cholesky_solve_rows<N>(L.data(), G.data());
    StateVector dx = StateVector(xs) - next.x_pred;
    s.wrap_angles(dx);
    if (beyond_reach(s, next.P_pred, dx)) {
      // The smoothed next state is out of this step's reach: a new backward run starts here.
      start_run(cur, k, emit, xs, Ps);
      continue;
    }
    StateVector x = cur.x_filt;
    x += StateVector(G.transpose().lazyProduct(Vec(dx)));
    s.wrap_angles(x);
    for (const StateBound& b : bounds) b.apply(x);
    // P = P_f + C (P_s - P_pred) C' = P_f + G' (D G)
    tree_product<N>(Ps.data(), P_pred.data(), G.data(), E.data());  // E = (P_s - P_pred) G
    covariance_update<N>(Pf.data(), G.data(), E.data(), P.data());
    xs = x;
    Ps = 0.5 * (P + P.transpose());
    emit(k, cur.t_s, x, Ps);
  }
}

/// Calls run(std::integral_constant<int, N>{}) with N the layout's size where a fixed-size
/// instantiation exists (11 to 14 states: every layout StateLayout::for_model makes), else with
/// Eigen::Dynamic.
template <class Run>
void with_state_size(int size, Run&& run) {
  switch (size) {
    case 11: run(std::integral_constant<int, 11>{}); break;
    case 12: run(std::integral_constant<int, 12>{}); break;
    case 13: run(std::integral_constant<int, 13>{}); break;
    case 14: run(std::integral_constant<int, 14>{}); break;
    default: run(std::integral_constant<int, Eigen::Dynamic>{}); break;
  }
}

/// Runs the backward pass over h and hands each step's smoothed state to
/// emit(k, t_s, x, P), k from the last step down to 0, each k once (P a bounded dynamic or a
/// fixed-size matrix). reference: the Eigen expressions for every size.
template <class Emit>
void smooth_each(const std::vector<FilterStep>& h, const StateLayout& s, const std::vector<StateBound>& bounds,
                 bool reference, Emit&& emit) {
  if (h.empty()) return;
  with_state_size(s.size, [&](auto n) {
    constexpr int N = decltype(n)::value;
    if constexpr (N == Eigen::Dynamic)
      smooth_eigen<N>(h, s, bounds, emit);
    else if (reference)
      smooth_eigen<N>(h, s, bounds, emit);
    else
      smooth_fixed<N>(h, s, bounds, emit);
  });
}

std::vector<SmoothedState> collect(const std::vector<FilterStep>& h, const StateLayout& s,
                                   const std::vector<StateBound>& bounds, bool reference) {
  std::vector<SmoothedState> out(h.size());
  smooth_each(h, s, bounds, reference, [&](int k, double t_s, const StateVector& x, const auto& P) {
    SmoothedState& o = out[k];
    o.t_s = t_s;
    o.x = x;
    o.P = P;
  });
  return out;
}

}  // namespace

std::vector<SmoothedState> rts_smooth(const std::vector<FilterStep>& h, const StateLayout& s,
                                      const std::vector<StateBound>& bounds) {
  return collect(h, s, bounds, false);
}

std::vector<SmoothedState> rts_smooth_reference(const std::vector<FilterStep>& h, const StateLayout& s,
                                                const std::vector<StateBound>& bounds) {
  return collect(h, s, bounds, true);
}

SmoothedTrack smoothed_estimates(const Session& session, std::vector<Estimate> live) {
  SmoothedTrack out;
  out.smoothed = smooth_in_place(session, live);
  out.estimates = std::move(live);
  return out;
}

std::vector<bool> smooth_in_place(const Session& session, std::vector<Estimate>& live,
                                  const SmoothingProgress& progress) {
  std::vector<bool> smoothed(live.size(), false);
  const std::vector<FilterStep>& history = session.history();
  const StateLayout& L = session.layout();
  // Each valid estimate's history step (the one at its time), found forwards; the backward pass
  // then writes its smoothed state straight into those estimates, without a copy of every step's
  // state and covariance (about 1.9 KB a step, 7 MB an hour).
  std::vector<std::pair<std::size_t, std::size_t>> taken;  // (history step, estimate), both ascending
  if (session.frame()) {
    std::size_t h = 0;
    for (std::size_t i = 0; i < live.size(); ++i) {
      const Estimate& est = live[i];
      while (h < history.size() && history[h].t_s < est.t_s) ++h;
      if (est.valid && h < history.size() && history[h].t_s == est.t_s) taken.emplace_back(h, i);
    }
  }
  // Estimates from index `first` on are final: after the last one to be written, every one.
  const auto final_from = [&](std::size_t next) { return next == 0 ? 0 : taken[next - 1].second + 1; };
  if (taken.empty()) {  // nothing to write: no backward pass
    if (progress) progress(0, live);
    return smoothed;
  }
  std::size_t next = taken.size();  // the pairs not yet written are taken[0, next)
  if (progress) progress(final_from(next), live);
  StateMatrix P_step;
  smooth_each(history, L, session.state_bounds(), false, [&](int k, double, const StateVector& x, const auto& P) {
    const auto step = static_cast<std::size_t>(k);
    if (next == 0 || taken[next - 1].first != step) return;
    P_step = P;
    for (; next > 0 && taken[next - 1].first == step; --next) {
      set_estimate_state(live[taken[next - 1].second], x, P_step, L, *session.frame());
      smoothed[taken[next - 1].second] = true;
    }
    if (progress) progress(final_from(next), live);
  });
  if (progress && next > 0) progress(0, live);  // steps the pass did not reach (none in practice)
  return smoothed;
}

}  // namespace wikaf::engine
