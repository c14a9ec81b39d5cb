#include "server/metrics.hpp"

#include <charconv>

#include <sstream>

namespace wikaf::app {

namespace {
/// A double in its shortest exact form: the stream's default 6 digits would print a sum that grew
/// past 1e6 seconds in steps of seconds (1.23457e+06), and its rate with them.
std::string number_text(double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}
}  // namespace

void Metrics::observe_request(const std::string& route, const std::string& method, int status, double duration_s) {
  const std::string status_class = std::to_string(status / 100) + "xx";
  const std::string labels = "route=\"" + route + "\",method=\"" + method + "\",status_class=\"" + status_class + "\"";
  std::lock_guard lock(mutex_);
  ++requests_[labels];
  Histogram& h = latency_["route=\"" + route + "\""];
  for (std::size_t i = 0; i < kLatencyBuckets_s.size(); ++i)
    if (duration_s <= kLatencyBuckets_s[i]) ++h.buckets[i];
  ++h.count;
  h.sum_s += duration_s;
}

void Metrics::set_histogram(const std::string& name, const std::string& help, std::function<HistogramReading()> read) {
  std::lock_guard lock(mutex_);
  histograms_[name] = ExternalHistogram{help, std::move(read)};
}

void Metrics::set_gauge(const std::string& name, const std::string& help, std::function<double()> read) {
  std::lock_guard lock(mutex_);
  gauges_[name] = Gauge{help, std::move(read)};
}

std::string Metrics::render() const {
  std::ostringstream o;
  o << "# HELP wikaf_epochs_processed_total Epochs run through the engine and stored.\n"
    << "# TYPE wikaf_epochs_processed_total counter\nwikaf_epochs_processed_total " << epochs_processed_.load() << "\n"
    << "# HELP wikaf_epochs_replayed_total Resent epochs answered from storage.\n"
    << "# TYPE wikaf_epochs_replayed_total counter\nwikaf_epochs_replayed_total " << epochs_replayed_.load() << "\n"
    << "# HELP wikaf_rate_limited_total Requests refused with 429.\n"
    << "# TYPE wikaf_rate_limited_total counter\nwikaf_rate_limited_total " << rate_limited_.load() << "\n"
    << "# HELP wikaf_ws_messages_total WebSocket messages received.\n"
    << "# TYPE wikaf_ws_messages_total counter\nwikaf_ws_messages_total " << ws_messages_.load() << "\n";
  std::lock_guard lock(mutex_);
  for (const auto& [name, g] : gauges_)
    o << "# HELP " << name << " " << g.help << "\n# TYPE " << name << " gauge\n" << name << " " << number_text(g.read()) << "\n";
  for (const auto& [name, h] : histograms_) {
    const HistogramReading r = h.read();
    o << "# HELP " << name << " " << h.help << "\n# TYPE " << name << " histogram\n";
    for (std::size_t i = 0; i < r.bounds_s.size() && i < r.at_most.size(); ++i)
      o << name << "_bucket{le=\"" << number_text(r.bounds_s[i]) << "\"} " << r.at_most[i] << "\n";
    o << name << "_bucket{le=\"+Inf\"} " << r.count << "\n" << name << "_sum " << number_text(r.sum_s) << "\n"
      << name << "_count " << r.count << "\n";
  }
  o << "# HELP wikaf_http_requests_total HTTP requests by route, method and status class.\n"
    << "# TYPE wikaf_http_requests_total counter\n";
  for (const auto& [labels, n] : requests_) o << "wikaf_http_requests_total{" << labels << "} " << n << "\n";
  o << "# HELP wikaf_http_request_duration_seconds HTTP request latency by route.\n"
    << "# TYPE wikaf_http_request_duration_seconds histogram\n";
  for (const auto& [labels, h] : latency_) {
    for (std::size_t i = 0; i < kLatencyBuckets_s.size(); ++i)
      o << "wikaf_http_request_duration_seconds_bucket{" << labels << ",le=\"" << number_text(kLatencyBuckets_s[i]) << "\"} "
        << h.buckets[i] << "\n";
    o << "wikaf_http_request_duration_seconds_bucket{" << labels << ",le=\"+Inf\"} " << h.count << "\n";
    o << "wikaf_http_request_duration_seconds_sum{" << labels << "} " << number_text(h.sum_s) << "\n";
    o << "wikaf_http_request_duration_seconds_count{" << labels << "} " << h.count << "\n";
  }
  return o.str();
}

}  // namespace wikaf::app
