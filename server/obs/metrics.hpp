#pragma once
// The service's metrics in Prometheus text format (base units, counters end in _total, durations in
// _seconds; no per-user labels: routes are patterns, statuses are classes).
#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>

#include "server/obs/latency_histogram.hpp"

namespace wikaf::app {

class Metrics {
 public:
  /// One finished HTTP request: route pattern ("unmatched" if none), method, status, duration.
  void observe_request(const std::string& route, const std::string& method, int status, double duration_s);
  void add_epochs_processed(std::uint64_t n) { epochs_processed_ += n; }
  void add_epochs_replayed(std::uint64_t n) { epochs_replayed_ += n; }
  void add_rate_limited() { ++rate_limited_; }
  void add_ws_message() { ++ws_messages_; }
  /// Gauges read at render time (sessions open, WebSocket connections, ...); a name ending in
  /// _total is rendered as a counter (a count kept elsewhere, e.g. the transport's).
  void set_gauge(const std::string& name, const std::string& help, std::function<double()> read);
  /// A histogram kept elsewhere (the storage writer's), read at render time.
  void set_histogram(const std::string& name, const std::string& help, std::function<LatencyHistogram()> read);
  std::string render() const;

 private:
  mutable std::mutex mutex_;
  std::map<std::string, std::uint64_t> requests_;    ///< key: label set text
  std::map<std::string, LatencyHistogram> latency_;  ///< key: route label text
  struct Gauge {
    std::string help;
    std::function<double()> read;
  };
  std::map<std::string, Gauge> gauges_;
  struct ExternalHistogram {
    std::string help;
    std::function<LatencyHistogram()> read;
  };
  std::map<std::string, ExternalHistogram> histograms_;
  std::atomic<std::uint64_t> epochs_processed_{0}, epochs_replayed_{0}, rate_limited_{0}, ws_messages_{0};
};

}  // namespace wikaf::app
