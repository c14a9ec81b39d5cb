#include "server/obs/metrics.hpp"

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
/// A histogram's _bucket, _sum and _count lines; labels ("route=\"/x\"") may be empty.
void write_histogram(std::ostream& o, const std::string& name, const std::string& labels, const LatencyHistogram& h) {
  const std::string first = labels.empty() ? "{" : "{" + labels + ",";
  const std::string only = labels.empty() ? "" : "{" + labels + "}";
  for (std::size_t i = 0; i < h.kBounds_s.size(); ++i)
    o << name << "_bucket" << first << "le=\"" << number_text(h.kBounds_s[i]) << "\"} " << h.at_most[i] << "\n";
  o << name << "_bucket" << first << "le=\"+Inf\"} " << h.count << "\n";
  o << name << "_sum" << only << " " << number_text(h.sum_s) << "\n";
  o << name << "_count" << only << " " << h.count << "\n";
}
}  // namespace

void Metrics::observe_request(const std::string& route, const std::string& method, int status, double duration_s) {
  const std::string status_class = std::to_string(status / 100) + "xx";
  const std::string labels = "route=\"" + route + "\",method=\"" + method + "\",status_class=\"" + status_class + "\"";
  std::lock_guard lock(mutex_);
  ++requests_[labels];
  latency_["route=\"" + route + "\""].observe(duration_s);
}

void Metrics::set_histogram(const std::string& name, const std::string& help, std::function<LatencyHistogram()> read) {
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
    << "# HELP wikaf_rate_limited_total Requests and WebSocket messages refused with 429 (the key's rate limit).\n"
    << "# TYPE wikaf_rate_limited_total counter\nwikaf_rate_limited_total " << rate_limited_.load() << "\n"
    << "# HELP wikaf_ws_messages_total WebSocket messages received.\n"
    << "# TYPE wikaf_ws_messages_total counter\nwikaf_ws_messages_total " << ws_messages_.load() << "\n";
  std::lock_guard lock(mutex_);
  for (const auto& [name, g] : gauges_)
    o << "# HELP " << name << " " << g.help << "\n# TYPE " << name
      << (name.ends_with("_total") ? " counter\n" : " gauge\n") << name << " " << number_text(g.read()) << "\n";
  for (const auto& [name, h] : histograms_) {
    o << "# HELP " << name << " " << h.help << "\n# TYPE " << name << " histogram\n";
    write_histogram(o, name, "", h.read());
  }
  o << "# HELP wikaf_http_requests_total HTTP requests by route, method and status class.\n"
    << "# TYPE wikaf_http_requests_total counter\n";
  for (const auto& [labels, n] : requests_) o << "wikaf_http_requests_total{" << labels << "} " << n << "\n";
  o << "# HELP wikaf_http_request_duration_seconds HTTP request latency by route.\n"
    << "# TYPE wikaf_http_request_duration_seconds histogram\n";
  for (const auto& [labels, h] : latency_) write_histogram(o, "wikaf_http_request_duration_seconds", labels, h);
  return o.str();
}

}  // namespace wikaf::app
