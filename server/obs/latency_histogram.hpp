#pragma once
// One latency histogram (Prometheus style: cumulative counts per upper bound), kept by whoever
// measures (the HTTP server's metrics, the storage writer) and written out by Metrics.
#include <array>
#include <cstdint>

namespace wikaf::app {

struct LatencyHistogram {
  static constexpr std::array<double, 12> kBounds_s = {0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025,
                                                       0.05,   0.1,   0.25,   0.5,   1.0,  2.5};
  std::array<std::uint64_t, kBounds_s.size()> at_most{};  ///< cumulative: count <= each bound
  std::uint64_t count = 0;
  double sum_s = 0.0;
  double max_s = 0.0;

  void observe(double s) {
    for (std::size_t i = 0; i < kBounds_s.size(); ++i)
      if (s <= kBounds_s[i]) ++at_most[i];
    ++count;
    sum_s += s;
    if (s > max_s) max_s = s;
  }
};

}  // namespace wikaf::app
