#include "server/config/service_config.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <cstring>

namespace wikaf::app {
namespace {

bool to_int(const std::string& v, long long lo, long long hi, long long& out) {
  char* end = nullptr;
  out = std::strtoll(v.c_str(), &end, 10);
  return !v.empty() && !*end && out >= lo && out <= hi;
}

bool to_double(const std::string& v, double lo, double hi, double& out) {
  char* end = nullptr;
  out = std::strtod(v.c_str(), &end);
  return !v.empty() && !*end && out >= lo && out <= hi;
}

}  // namespace

bool parse_address_list(const std::string& text, std::vector<std::string>& out, std::string& error) {
  std::vector<std::string> list;
  if (text != "none" && text != "off") {
    std::size_t start = 0;
    while (start <= text.size()) {
      const std::size_t end = std::min(text.find(',', start), text.size());
      std::string a = text.substr(start, end - start);
      a.erase(0, a.find_first_not_of(' '));
      a.erase(a.find_last_not_of(' ') + 1);
      unsigned char buf[sizeof(in6_addr)];
      if (::inet_pton(AF_INET, a.c_str(), buf) != 1 && ::inet_pton(AF_INET6, a.c_str(), buf) != 1) {
        if (!a.empty() || text.empty()) {
          error = "'" + a + "' is not an IPv4 or IPv6 address";
          return false;
        }
      } else {
        list.push_back(a);
      }
      start = end + 1;
    }
  }
  out = std::move(list);
  return true;
}

std::string address_list_text(const std::vector<std::string>& list) {
  std::string text;
  for (const auto& a : list) text += (text.empty() ? "" : ",") + a;
  return text.empty() ? "none" : text;
}

bool parse_listen(const std::string& text, std::string& host, int& port, std::string& error) {
  const auto colon = text.rfind(':');
  std::string h = colon == std::string::npos ? host : text.substr(0, colon);
  const std::string p = colon == std::string::npos ? text : text.substr(colon + 1);
  long long n = 0;
  if (!to_int(p, 0, 65535, n)) {
    error = "listen address '" + text + "': the port must be 0..65535";
    return false;
  }
  if (!h.empty()) host = h;
  port = static_cast<int>(n);
  return true;
}

const std::vector<std::string>& setting_names() {
  static const std::vector<std::string> names = {"listen",
                                                 "ws_port",
                                                 "db",
                                                 "prefilter",
                                                 "rules",
                                                 "synchronous",
                                                 "http_threads",
                                                 "keep_alive_max",
                                                 "listen_backlog",
                                                 "keep_alive_timeout_s",
                                                 "write_timeout_s",
                                                 "head_timeout_s",
                                                 "request_deadline_s",
                                                 "body_min_rate_bytes_per_s",
                                                 "max_connections",
                                                 "max_connections_per_address",
                                                 "proxy_protocol_from",
                                                 "tls_cert",
                                                 "tls_key",
                                                 "metrics_listen",
                                                 "ws_auth_timeout_s",
                                                 "ws_queue_max_bytes",
                                                 "max_pending_bytes",
                                                 "max_body_bytes",
                                                 "max_batch_epochs",
                                                 "idle_timeout_s",
                                                 "lease_s",
                                                 "checkpoint_every_epochs",
                                                 "checkpoint_interval_s",
                                                 "retention_days",
                                                 "rate_per_s",
                                                 "rate_burst",
                                                 "auth_failures_per_s",
                                                 "auth_failure_burst",
                                                 "pairing_code_ttl_s",
                                                 "admin_key",
                                                 "log_level",
                                                 "dashboard_dir",
                                                 "phone_dir",
                                                 "node_id"};
  return names;
}

bool apply_setting(ServiceConfig& c, const std::string& name, const std::string& value, std::string& error) {
  long long n = 0;
  double d = 0;
  auto bad = [&](const char* what) {
    error = name + ": " + what + " (got '" + value + "')";
    return false;
  };
  if (name == "listen") return parse_listen(value, c.listen_host, c.listen_port, error);
  if (name == "ws_port") {
    if (value == "off" || value == "none" || value == "-1") return c.ws_enabled = false, true;
    if (!to_int(value, 0, 65535, n)) return bad("must be 0..65535 or off");
    c.ws_enabled = true;
    c.ws_port = static_cast<int>(n);
    return true;
  }
  if (name == "db") return value.empty() ? bad("must not be empty") : (c.db_path = value, true);
  if (name == "prefilter") return c.prefilter = value, true;
  if (name == "rules") return c.rules_dir = value, true;
  if (name == "synchronous") {
    if (value == "full" || value == "FULL") return c.synchronous_full = true, true;
    if (value == "normal" || value == "NORMAL") return c.synchronous_full = false, true;
    return bad("must be full or normal");
  }
  if (name == "http_threads")
    return to_int(value, 1, 1024, n) ? (c.http_threads = int(n), true) : bad("must be 1..1024");
  if (name == "keep_alive_max")
    return to_int(value, 1, 100000, n) ? (c.keep_alive_max_count = int(n), true) : bad("must be 1..100000");
  if (name == "listen_backlog")
    return to_int(value, 1, 65535, n) ? (c.listen_backlog = int(n), true) : bad("must be 1..65535");
  if (name == "keep_alive_timeout_s")
    return to_double(value, 0.001, 3600, d) ? (c.keep_alive_timeout_s = d, true) : bad("must be 0.001..3600");
  if (name == "head_timeout_s" || name == "request_deadline_s")  // the latter: deprecated alias, one release
    return to_double(value, 0.001, 3600, d) ? (c.head_timeout_s = d, true) : bad("must be 0.001..3600");
  if (name == "body_min_rate_bytes_per_s")
    return to_double(value, 1, 1e12, d) ? (c.body_min_rate_bytes_per_s = d, true) : bad("must be >= 1");
  if (name == "max_connections")
    return to_int(value, 1, 10000000, n) ? (c.max_connections = std::size_t(n), true) : bad("must be 1..1e7");
  if (name == "max_connections_per_address")
    return to_int(value, 1, 10000000, n) ? (c.max_connections_per_address = std::size_t(n), true)
                                         : bad("must be 1..1e7");
  if (name == "proxy_protocol_from") return parse_address_list(value, c.proxy_protocol_from, error);
  if (name == "tls_cert") return c.tls_cert = value, true;
  if (name == "tls_key") return c.tls_key = value, true;
  if (name == "metrics_listen") {
    if (value == "off" || value == "none" || value.empty()) return c.metrics_port = -1, true;
    c.metrics_host = "127.0.0.1";
    return parse_listen(value, c.metrics_host, c.metrics_port, error);
  }
  if (name == "ws_auth_timeout_s")
    return to_double(value, 0.001, 3600, d) ? (c.ws_auth_timeout_s = d, true) : bad("must be 0.001..3600");
  if (name == "max_pending_bytes")
    return to_int(value, 1024, 1LL << 40, n) ? (c.max_pending_bytes = std::size_t(n), true)
                                             : bad("must be 1024..1 TiB");
  if (name == "ws_queue_max_bytes")
    return to_int(value, 1024, 1LL << 32, n) ? (c.ws_queue_max_bytes = std::size_t(n), true)
                                             : bad("must be 1024..4 GiB");
  if (name == "write_timeout_s")
    return to_double(value, 0.001, 3600, d) ? (c.write_timeout_s = d, true) : bad("must be 0.001..3600");
  if (name == "max_body_bytes")
    return to_int(value, 1024, 1LL << 32, n) ? (c.max_body_bytes = std::size_t(n), true) : bad("must be 1024..4 GiB");
  if (name == "max_batch_epochs")
    return to_int(value, 1, 10000000, n) ? (c.max_batch_epochs = std::size_t(n), true) : bad("must be 1..1e7");
  if (name == "retention_days")
    return to_double(value, 0, 36500, d) ? (c.retention_days = d, true) : bad("must be 0 (off) or up to 36500 days");
  if (name == "idle_timeout_s")
    return to_double(value, 0.01, 1e9, d) ? (c.idle_timeout_s = d, true) : bad("must be 0.01..1e9");
  if (name == "lease_s") return to_double(value, 1, 3600, d) ? (c.lease_s = d, true) : bad("must be 1..3600");
  if (name == "checkpoint_every_epochs")
    return to_int(value, 0, 1000000000, n) ? (c.checkpoint_every_epochs = n, true)
                                           : bad("must be 0 (off) or up to 1e9");
  if (name == "checkpoint_interval_s")
    return to_double(value, 0, 1e9, d) ? (c.checkpoint_interval_s = d, true) : bad("must be 0 (off) or up to 1e9 s");
  if (name == "rate_per_s") return to_double(value, 0.001, 1e9, d) ? (c.rate_per_s = d, true) : bad("must be > 0");
  if (name == "rate_burst") return to_double(value, 1, 1e9, d) ? (c.rate_burst = d, true) : bad("must be >= 1");
  if (name == "auth_failures_per_s")
    return to_double(value, 0.001, 1e9, d) ? (c.auth_failures_per_s = d, true) : bad("must be > 0");
  if (name == "auth_failure_burst")
    return to_double(value, 1, 1e9, d) ? (c.auth_failure_burst = d, true) : bad("must be >= 1");
  if (name == "pairing_code_ttl_s")
    return to_double(value, 10, 86400, d) ? (c.pairing_code_ttl_s = d, true) : bad("must be 10..86400");
  if (name == "admin_key")
    return value.size() < 16 ? bad("must have at least 16 characters") : (c.admin_key = value, true);
  if (name == "log_level") {
    if (value == "debug" || value == "info" || value == "warn" || value == "error") return c.log_level = value, true;
    return bad("must be debug, info, warn or error");
  }
  if (name == "dashboard_dir") return c.dashboard_dir = value, true;
  if (name == "phone_dir") return c.phone_dir = value, true;
  if (name == "node_id") {  // goes into a response header: a short token only
    const bool ok = value.size() <= 64 && std::all_of(value.begin(), value.end(), [](char ch) {
                      return std::isalnum(static_cast<unsigned char>(ch)) || ch == '.' || ch == '_' || ch == '-';
                    });
    return ok ? (c.node_id = value, true) : bad("must be at most 64 of A-Z a-z 0-9 . _ -");
  }
  error = "unknown setting '" + name + "'";
  return false;
}

bool apply_environment(ServiceConfig& c, std::string& error) {
  for (const std::string& name : setting_names()) {
    std::string env = "WIKAF_";
    for (char ch : name) env.push_back(static_cast<char>(std::toupper(static_cast<unsigned char>(ch))));
    const char* v = std::getenv(env.c_str());
    if (!v || !*v) continue;
    if (!apply_setting(c, name, v, error)) {
      error = env + ": " + error;
      return false;
    }
  }
  return true;
}

std::string mask_database_password(const std::string& db) {
  if (db.rfind("postgresql://", 0) != 0 && db.rfind("postgres://", 0) != 0) return db;
  std::string out = db;
  // postgresql://user:PASSWORD@host/...: the userinfo ends at the last '@' before the path.
  const std::size_t scheme_end = out.find("://") + 3;
  const std::size_t path_start = std::min(out.find('/', scheme_end), out.find('?', scheme_end));
  const std::size_t at = out.rfind('@', path_start);
  if (at != std::string::npos && at > scheme_end) {
    const std::size_t colon = out.find(':', scheme_end);
    if (colon != std::string::npos && colon < at) out.replace(colon + 1, at - colon - 1, "***");
  }
  // ...?password=PASSWORD&...
  for (std::size_t p = out.find("password=", scheme_end); p != std::string::npos; p = out.find("password=", p + 1)) {
    if (out[p - 1] != '?' && out[p - 1] != '&') continue;
    const std::size_t value = p + 9;
    const std::size_t value_end = std::min(out.find('&', value), out.size());
    out.replace(value, value_end - value, "***");
  }
  return out;
}

}  // namespace wikaf::app
