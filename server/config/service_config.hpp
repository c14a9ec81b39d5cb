#pragma once
// Configuration of `wikaf serve`: defaults, then an optional JSON file (--config or $WIKAF_CONFIG),
// then the environment (WIKAF_*), then the command line; the loaded configuration is printed at
// start with the secrets masked.
#include <cstddef>
#include <string>
#include <vector>

namespace wikaf::app {

struct ServiceConfig {
  std::string listen_host = "127.0.0.1";
  int listen_port = 8080;  ///< 0 = any free port (printed at start)
  bool ws_enabled = true;
  int ws_port = 8081;  ///< WebSocket port on listen_host; 0 = any free port
  std::string db_path = "wikaf.db";
  std::string prefilter;           ///< "" = default_prefilter_name()
  std::string rules_dir;           ///< "" = the built-in rules
  bool synchronous_full = true;    ///< SQLite synchronous=FULL (else NORMAL)
  int http_threads = 8;            ///< worker threads (one per keep-alive connection)
  int ws_workers = 32;             ///< threads that handle WebSocket messages (each waits for its commit)
  int keep_alive_max_count = 100;  ///< requests per keep-alive connection
  int listen_backlog = 128;        ///< pending TCP connections
  double keep_alive_timeout_s = 5.0;
  double read_timeout_s = 5.0;
  double write_timeout_s = 5.0;
  double request_deadline_s = 30.0;  ///< a complete request within this, else the connection is cut (0 = off)
  std::size_t max_body_bytes = 8u << 20;
  std::size_t max_batch_epochs = 10000;
  double idle_timeout_s = 3600.0;    ///< open sessions with no epoch for this long are closed
  double rate_per_s = 100.0;         ///< token bucket per key: refill rate, requests/s
  double rate_burst = 200.0;         ///< token bucket per key: capacity
  double auth_failures_per_s = 1.0;  ///< failed authentications per source address: refill, per s
  double auth_failure_burst = 20.0;  ///< failed authentications per source address: capacity
  std::string admin_key;             ///< $WIKAF_ADMIN_KEY: bootstrap admin key (secret)
  std::string log_level = "info";    ///< "debug" | "info" | "warn" | "error"
  /// The operator dashboard's built files, served at /dashboard/: "" = the one built next to the
  /// binary (build tree) or installed beside it (share/wikaf/dashboard); "off" = not served.
  std::string dashboard_dir;
};

/// Reads the environment's WIKAF_* variables into config; false with error on a bad value.
bool apply_environment(ServiceConfig& config, std::string& error);
/// Applies one "name=value" setting (names as in the JSON file, e.g. "listen", "db", "ws_port");
/// false with error if unknown or bad.
bool apply_setting(ServiceConfig& config, const std::string& name, const std::string& value, std::string& error);
/// Parses "host:port" (or ":port", "port").
bool parse_listen(const std::string& text, std::string& host, int& port, std::string& error);
/// The names apply_setting accepts.
const std::vector<std::string>& setting_names();

/// The optional JSON configuration file: an object with setting_names() members.
bool apply_config_file(ServiceConfig& config, const std::string& text, std::string& error);
/// The configuration as one JSON object, secrets masked.
std::string encode_config_masked(const ServiceConfig& config);
/// One setting's value as text, as a file or WIKAF_<NAME> would give it (secrets masked), e.g.
/// "127.0.0.1:8080" for listen, "8081" for ws_port; "" for an empty or unknown setting.
std::string setting_text(const ServiceConfig& config, const std::string& name);

}  // namespace wikaf::app
