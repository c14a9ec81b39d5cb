// wikaf serve: the networked service (REST API v1, WebSocket, SQLite). Configuration: defaults,
// then --config FILE (or $WIKAF_CONFIG, JSON), then WIKAF_* variables, then the flags.
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <pthread.h>
#include <sys/prctl.h>
#include <unistd.h>
#include <filesystem>
#include <map>
#include <system_error>

#include "server/codec/api_json.hpp"
#include "server/cli/cli_parse.hpp"
#include "server/cli/files.hpp"
#include "server/obs/log.hpp"
#include "server/api/service.hpp"
#include "server/config/service_config.hpp"
#include "server/store/storage.hpp"

namespace wikaf::app {

static const char* kServeDescription =
    "Serves the REST API v1 (port 0 picks a free one) and the WebSocket stream on the same host. Every\n"
    "setting also comes from a JSON file (--config, $WIKAF_CONFIG) with the setting's name (listen,\n"
    "ws_port, db, ...), or from WIKAF_<NAME> (e.g. WIKAF_LISTEN, WIKAF_DB); the flags come last.\n"
    "The operator dashboard is served at /dashboard/ from --dashboard-dir.\n"
    "The first start prints a bootstrap admin key once (or registers $WIKAF_ADMIN_KEY).\n"
    "Stops on SIGINT or SIGTERM; with --exit-with-parent also when the process that started it ends\n"
    "(for test harnesses and supervisors, so that no server outlives them).";

namespace {

/// What each setting of setting_names() means on the command line (admin_key never is one).
const std::map<std::string, const char*>& setting_help() {
  static const std::map<std::string, const char*> help = {
      {"listen", "HOST:PORT of the REST API and the WebSocket endpoints"},
      {"ws_port", "deprecated (one release): a second port on the same host with the same routes, or off"},
      {"db",
       "the SQLite database file, or a PostgreSQL URL postgresql://USER:PASSWORD@HOST:PORT/DB (shared by the "
       "nodes of a cluster; the password is masked in logs and printouts)"},
      {"prefilter", "prefilter: clips or pass-through (default: clips when built in)"},
      {"rules", "knowledge base directory for clips (default: the built-in rules)"},
      {"synchronous", "SQLite synchronous: full or normal"},
      {"http_threads", "handler threads for requests and WebSocket messages"},
      {"keep_alive_max", "requests per keep-alive connection"},
      {"listen_backlog", "pending TCP connections"},
      {"keep_alive_timeout_s", "an idle keep-alive connection is closed after this, s"},
      {"write_timeout_s", "an answer must be written within this, s"},
      {"head_timeout_s", "a request head (and TLS handshake) within this, s, else the connection is closed"},
      {"request_deadline_s", "deprecated alias of head_timeout_s, one release (default: head_timeout_s)"},
      {"body_min_rate_bytes_per_s", "a body of n bytes within head_timeout_s + n / this, else closed"},
      {"max_connections", "connections open at once; more are closed at once"},
      {"max_connections_per_address", "connections open at once per client address"},
      {"proxy_protocol_from", "ADDR[,ADDR...] whose connections begin with a PROXY v2 header, or none"},
      {"tls_cert", "PEM certificate (chain): with tls_key the listeners speak TLS only (default: none, plain)"},
      {"tls_key", "PEM private key of tls_cert (default: none)"},
      {"metrics_listen", "[HOST:]PORT serving /metrics without a key (host 127.0.0.1), or off"},
      {"ws_auth_timeout_s", "a WebSocket not authenticated within this, s, is closed"},
      {"ws_queue_max_bytes", "unsent bytes per WebSocket; more: closed as too slow"},
      {"max_pending_bytes", "request bodies waiting for the handlers (which wait for storage); more: 503 at once"},
      {"max_body_bytes", "largest request body, bytes"},
      {"max_batch_epochs", "most epochs in one batch"},
      {"idle_timeout_s", "open sessions with no epoch for this long are closed, s"},
      {"lease_s", "a cluster's session lease, s: a node that cannot renew for this long loses its sessions"},
      {"checkpoint_every_epochs",
       "a session stores a checkpoint of its state after this many epochs since its last one; 0 = not by count"},
      {"checkpoint_interval_s",
       "...or at its first epoch this long after its last one, s; 0 = not by time (both 0: no checkpoints)"},
      {"retention_days",
       "sessions closed (or last updated) more than this many days ago are deleted with their epochs, hourly; "
       "0 = off"},
      {"rate_per_s", "requests per second and key (token bucket refill)"},
      {"rate_burst", "token bucket capacity per key"},
      {"auth_failures_per_s", "failed authentications per second and source address (bucket refill; then 429)"},
      {"auth_failure_burst", "failed authentications per source address before 429 (bucket capacity)"},
      {"pairing_code_ttl_s", "a pairing code (POST /v1/pairing-codes) can be claimed for this long, s"},
      {"log_level", "debug, info, warn or error"},
      {"dashboard_dir", "the dashboard's files, or off (default: built next to the binary or installed)"},
      {"phone_dir", "the phone page's files (/phone/), or off (default: built next to the binary or installed)"},
      {"node_id",
       "this node's name in a cluster on one PostgreSQL store: it holds its sessions' leases under it and sends "
       "it as the Wikaf-Node header of every answer (default: none, the only node)"},
  };
  return help;
}

/// The dashboard's address and how to make the keys an operator and a phone need.
void print_next_steps(const ServiceConfig& config, const Service& service) {
  const std::string host = config.listen_host == "0.0.0.0" || config.listen_host == "::" ? "127.0.0.1"
                           : config.listen_host.find(':') != std::string::npos ? "[" + config.listen_host + "]"
                                                                               : config.listen_host;
  if (service.dashboard())
    std::printf("wikaf serve: dashboard on %s://%s:%d/dashboard/\n", service.tls() ? "https" : "http", host.c_str(),
                service.http_port());
  else
    std::printf("wikaf serve: no dashboard (dashboard_dir is off, or the dashboard was not built)\n");
  std::error_code ec;
  std::string binary = std::filesystem::read_symlink("/proc/self/exe", ec).string();
  if (ec || binary.empty()) binary = "wikaf";
  std::string db = std::filesystem::absolute(config.db_path, ec).string();
  if (ec) db = config.db_path;
  if (is_postgresql_url(config.db_path)) db = "'" + mask_database_password(config.db_path) + "'";  // *** = its password
  std::printf(
      "wikaf serve: next, in another shell: an operator key for the dashboard, and a device key for each phone\n"
      "  (add --org NAME to both to scope them to one organisation):\n"
      "    %s keys create --db %s --role operator --user OPERATOR_NAME\n"
      "    %s keys create --db %s --role device --user WALKER_NAME\n",
      binary.c_str(), db.c_str(), binary.c_str(), db.c_str());
}

}  // namespace

int cmd_serve(int argc, char** argv) {
  CLI::App app{kServeDescription, "wikaf serve"};
  configure_parser(app);
  const ServiceConfig defaults;
  std::string config_file;
  bool exit_with_parent = false;
  app.add_option("--config", config_file, "a JSON configuration file (or $WIKAF_CONFIG; default: none)");
  std::map<std::string, std::string> values;  // by setting name, the flags given
  std::map<std::string, CLI::Option*> flags;
  for (const std::string& name : setting_names()) {
    if (name == "admin_key") continue;  // secrets never on the command line
    std::string flag = name;
    for (char& c : flag)
      if (c == '_') c = '-';
    const auto help = setting_help().find(name);
    flags[name] = app.add_option("--" + flag, values[name], help == setting_help().end() ? "" : help->second)
                      ->default_str(setting_text(defaults, name));
  }
  app.add_flag("--exit-with-parent", exit_with_parent,
               "stop when the process that started this one ends (default: off, run until a signal)");
  if (const auto status = parse_arguments(app, argc, argv)) return *status;
  if (exit_with_parent) {
    const pid_t parent = getppid();
    prctl(PR_SET_PDEATHSIG, SIGTERM);   // a clean stop when the parent goes...
    if (getppid() != parent) return 1;  // ...including before this line
  }
  ServiceConfig config;
  std::string error;
  if (config_file.empty())
    if (const char* env = std::getenv("WIKAF_CONFIG"); env && *env) config_file = env;
  if (!config_file.empty()) {
    const auto text = read_file(config_file);
    if (!text) {
      std::fprintf(stderr, "wikaf serve: cannot read configuration '%s'\n", config_file.c_str());
      return 2;
    }
    if (!apply_config_file(config, *text, error)) {
      std::fprintf(stderr, "wikaf serve: %s: %s\n", config_file.c_str(), error.c_str());
      return 2;
    }
  }
  if (!apply_environment(config, error)) {
    std::fprintf(stderr, "wikaf serve: %s\n", error.c_str());
    return 2;
  }
  for (const std::string& name : setting_names()) {  // in the order of setting_names(), as before
    const auto flag = flags.find(name);
    if (flag == flags.end() || flag->second->count() == 0) continue;
    if (!apply_setting(config, name, values[name], error)) {
      std::fprintf(stderr, "wikaf serve: %s: %s\n", flag->second->get_name().c_str(), error.c_str());
      return 2;
    }
  }
  set_log_level(config.log_level);
  log_event("info", "config", {LogField::raw("config", encode_config_masked(config))});

  // Block the stop signals in every thread; this one waits for them.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  std::signal(SIGPIPE, SIG_IGN);

  auto service = Service::start(config, error);
  if (!service) {
    log_event("error", "start_failed", {LogField::str("error", error)});
    std::fprintf(stderr, "wikaf serve: %s\n", error.c_str());
    return 1;
  }
  const bool tls = service->tls();
  std::printf("wikaf serve: listening on %s://%s:%d\n", tls ? "https" : "http", config.listen_host.c_str(),
              service->http_port());
  std::printf("wikaf serve: websocket on %s://%s:%d/v1/ws\n", tls ? "wss" : "ws", config.listen_host.c_str(),
              service->ws_port());
  if (service->metrics_port() >= 0)
    std::printf("wikaf serve: metrics on http://%s:%d/metrics\n", config.metrics_host.c_str(), service->metrics_port());
  if (!service->bootstrap_key().empty())
    std::printf("wikaf serve: bootstrap admin key (shown once, keep it): %s\n", service->bootstrap_key().c_str());
  print_next_steps(config, *service);
  std::fflush(stdout);
  log_event("info", "listening",
            {LogField::str("host", config.listen_host), LogField::num("http_port", service->http_port()),
             LogField::num("ws_port", service->ws_port()), LogField::str("db", mask_database_password(config.db_path)),
             LogField::num("resumed_sessions", service->resumed_sessions()),
             LogField::num("resumed_epochs", static_cast<double>(service->resumed_epochs()))});
  int sig = 0;
  sigwait(&stop_signals, &sig);
  log_event("info", "stopping", {LogField::num("signal", sig)});
  service->stop();
  log_event("info", "stopped");
  return 0;
}

}  // namespace wikaf::app
