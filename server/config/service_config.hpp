#pragma once
// Configuration of `wikaf serve`: defaults, then an optional JSON file (--config or $WIKAF_CONFIG),
// then the environment (WIKAF_*), then the command line; the loaded configuration is printed at
// start with the secrets masked.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace wikaf::app {

struct ServiceConfig {
  std::string listen_host = "127.0.0.1";
  int listen_port = 8080;  ///< 0 = any free port (printed at start)
  /// A second listener on listen_host (deprecated alias, one release) serving the same routes and
  /// WebSocket upgrades as listen; off by default (WebSocket is on the listen port).
  bool ws_enabled = false;
  int ws_port = 0;  ///< the alias listener's port when ws_enabled; 0 = any free port
  std::string db_path = "wikaf.db";
  std::string prefilter;           ///< "" = default_prefilter_name()
  std::string rules_dir;           ///< "" = the built-in rules
  bool synchronous_full = true;    ///< SQLite synchronous=FULL (else NORMAL)
  int http_threads = 32;           ///< handler threads for requests and WebSocket messages (each waits for its commit)
  int keep_alive_max_count = 100;  ///< requests per keep-alive connection
  int listen_backlog = 128;        ///< pending TCP connections
  double keep_alive_timeout_s = 5.0;  ///< an idle keep-alive connection waits this long for its next request
  double write_timeout_s = 5.0;       ///< an answer must be written within this
  /// A request head (and first the PROXY header and TLS handshake) within this, else the connection
  /// is closed ("request_deadline_s" is its deprecated alias for one release).
  double head_timeout_s = 10.0;
  double body_min_rate_bytes_per_s = 1000.0;       ///< a body of n bytes within head_timeout_s + n / this
  std::size_t max_connections = 20000;             ///< open at once in total; more are closed at once
  std::size_t max_connections_per_address = 1000;  ///< open at once per client address
  std::vector<std::string> proxy_protocol_from;    ///< addresses whose connections begin with PROXY v2
  std::string tls_cert, tls_key;                   ///< PEM files; both set: TLS only (HTTPS and WSS)
  std::string metrics_host = "127.0.0.1";          ///< metrics_listen's host
  int metrics_port = -1;                           ///< /metrics without a key on metrics_host:port; -1 = off
  double ws_auth_timeout_s = 5.0;                  ///< an unauthenticated WebSocket is closed after this
  std::size_t max_pending_bytes = 256u << 20;      ///< request bodies waiting for handlers; more: 503 + Retry-After
  std::size_t ws_queue_max_bytes = 1u << 20;       ///< unsent bytes per WebSocket; more: closed 1008 "too slow"
  std::size_t max_body_bytes = 8u << 20;
  std::size_t max_batch_epochs = 10000;
  double idle_timeout_s = 3600.0;  ///< open sessions with no epoch for this long are closed
  double lease_s = 10.0;           ///< a cluster's session lease, s (a node paused longer loses its sessions)
  /// A session stores a checkpoint of its state after this many epochs since its last one (0: not by count)...
  std::int64_t checkpoint_every_epochs = 100;
  double checkpoint_interval_s = 60.0;  ///< ...or at its first epoch this long after it, s (0: not by time)
  /// Sessions closed (or last updated) more than this many days ago are deleted with their epochs,
  /// in the background (swept at start and hourly); 0 = off, kept for ever.
  double retention_days = 0.0;
  double rate_per_s = 100.0;         ///< token bucket per key: refill rate, requests/s
  double rate_burst = 200.0;         ///< token bucket per key: capacity
  double auth_failures_per_s = 1.0;  ///< failed authentications per source address: refill, per s
  double auth_failure_burst = 20.0;  ///< failed authentications per source address: capacity
  std::string admin_key;             ///< $WIKAF_ADMIN_KEY: bootstrap admin key (secret)
  std::string log_level = "info";    ///< "debug" | "info" | "warn" | "error"
  /// A pairing code (POST /v1/pairing-codes) can be claimed for this long after it was made, s.
  double pairing_code_ttl_s = 600.0;
  /// The operator dashboard's built files, served at /dashboard/: "" = the one built next to the
  /// binary (build tree) or installed beside it (share/wikaf/dashboard); "off" = not served.
  std::string dashboard_dir;
  /// The browser phone client's built files, served at /phone/: "" = built next to the binary or
  /// installed beside it (share/wikaf/phone); "off" = not served.
  std::string phone_dir;
  /// This node's name in a cluster on one PostgreSQL store ([A-Za-z0-9._-], at most 64): its
  /// sessions' leases are held under it, and it is sent as the Wikaf-Node header of every answer;
  /// "" = a single node: no leases, no header.
  std::string node_id;
};

/// Reads the environment's WIKAF_* variables into config; false with error on a bad value.
bool apply_environment(ServiceConfig& config, std::string& error);
/// Applies one "name=value" setting (names as in the JSON file, e.g. "listen", "db", "ws_port");
/// false with error if unknown or bad.
bool apply_setting(ServiceConfig& config, const std::string& name, const std::string& value, std::string& error);
/// Parses "host:port" (or ":port", "port").
bool parse_listen(const std::string& text, std::string& host, int& port, std::string& error);
/// Parses "ADDR[,ADDR...]" (IPv4 or IPv6 addresses; "none" = empty).
bool parse_address_list(const std::string& text, std::vector<std::string>& out, std::string& error);
/// The list as parse_address_list reads it ("none" when empty).
std::string address_list_text(const std::vector<std::string>& list);
/// The names apply_setting accepts.
const std::vector<std::string>& setting_names();
/// The database setting with a PostgreSQL URL's password (postgresql://USER:PASSWORD@... or
/// ...?password=...) replaced by "***", for logs and printouts; a SQLite path as it is.
std::string mask_database_password(const std::string& db);

/// The optional JSON configuration file: an object with setting_names() members.
bool apply_config_file(ServiceConfig& config, const std::string& text, std::string& error);
/// The configuration as one JSON object, secrets masked.
std::string encode_config_masked(const ServiceConfig& config);
/// One setting's value as text, as a file or WIKAF_<NAME> would give it (secrets masked), e.g.
/// "127.0.0.1:8080" for listen, "off" for ws_port; "" for an empty or unknown setting.
std::string setting_text(const ServiceConfig& config, const std::string& name);

}  // namespace wikaf::app
