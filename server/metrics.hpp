#pragma once
// The service's metrics in Prometheus text format (base units, counters end in _total, durations in
// _seconds; no per-user labels: routes are patterns, statuses are classes).
#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <vector>

namespace wikaf::app {

class Metrics {
 public:
  static constexpr std::array<double, 12> kLatencyBuckets_s = {0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025,
                                                                0.05,   0.1,   0.25,   0.5,   1.0,  2.5};
  /// One finished HTTP request: route pattern ("unmatched" if none), method, status, duration.
  void observe_request(const std::string& route, const std::string& method, int status, double duration_s);
  void add_epochs_processed(std::uint64_t n) { epochs_processed_ += n; }
  void add_epochs_replayed(std::uint64_t n) { epochs_replayed_ += n; }
  void add_rate_limited() { ++rate_limited_; }
  void add_ws_message() { ++ws_messages_; }
  /// Gauges read at render time (sessions open, WebSocket connections, ...).
  void set_gauge(const std::string& name, const std::string& help, std::function<double()> read);
  /// A histogram kept elsewhere (the storage writer's), read at render time.
  struct HistogramReading {
    std::vector<double> bounds_s;          ///< upper bounds
    std::vector<std::uint64_t> at_most;    ///< cumulative counts, one per bound
    std::uint64_t count = 0;
    double sum_s = 0.0;
  };
  void set_histogram(const std::string& name, const std::string& help, std::function<HistogramReading()> read);
  std::string render() const;

 private:
  struct Histogram {
    std::array<std::uint64_t, kLatencyBuckets_s.size()> buckets{};
    std::uint64_t count = 0;
    double sum_s = 0.0;
  };
  mutable std::mutex mutex_;
  std::map<std::string, std::uint64_t> requests_;  ///< key: label set text
  std::map<std::string, Histogram> latency_;       ///< key: route label text
  struct Gauge {
    std::string help;
    std::function<double()> read;
  };
  std::map<std::string, Gauge> gauges_;
  struct ExternalHistogram {
    std::string help;
    std::function<HistogramReading()> read;
  };
  std::map<std::string, ExternalHistogram> histograms_;
  std::atomic<std::uint64_t> epochs_processed_{0}, epochs_replayed_{0}, rate_limited_{0}, ws_messages_{0};
};

}  // namespace wikaf::app
