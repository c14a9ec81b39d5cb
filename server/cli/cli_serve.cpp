// wikaf serve: the networked service (REST API v1, WebSocket, SQLite). Configuration: defaults,
// then --config FILE (or $WIKAF_CONFIG, JSON), then WIKAF_* variables, then the flags.
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <pthread.h>
#include <sys/prctl.h>
#include <unistd.h>
#include <set>

#include "server/codec/api_json.hpp"
#include "server/cli/cli_args.hpp"
#include "server/cli/files.hpp"
#include "server/obs/log.hpp"
#include "server/api/service.hpp"
#include "server/config/service_config.hpp"

namespace wikaf::app {

static const char* kServeHelp =
    "usage: wikaf serve [--listen HOST:PORT] [--ws-port PORT|off] [--db FILE] [--prefilter NAME] [--rules DIR]\n"
    "                   [--config FILE] [--synchronous full|normal] [--http-threads N] [--ws-workers N] [--keep-alive-max N]\n"
    "                   [--listen-backlog N] [--keep-alive-timeout-s S] [--read-timeout-s S] [--write-timeout-s S] [--request-deadline-s S] [--max-body-bytes N]\n"
    "                   [--max-batch-epochs N] [--idle-timeout-s S] [--rate-per-s R] [--rate-burst N]\n"
    "                   [--log-level debug|info|warn|error] [--dashboard-dir DIR|off] [--exit-with-parent]\n"
    "Serves the REST API v1 (default 127.0.0.1:8080; port 0 picks a free one) and the WebSocket stream\n"
    "(default port 8081 on the same host). The database defaults to wikaf.db in the current directory\n"
    "or $WIKAF_DB. Every setting also comes from a JSON file (--config, $WIKAF_CONFIG) with the\n"
    "setting's name (listen, ws_port, db, ...), or from WIKAF_<NAME> (e.g. WIKAF_LISTEN, WIKAF_DB).\n"
    "The operator dashboard is served at /dashboard/ from --dashboard-dir (default: the one built\n"
    "next to the binary or installed in share/wikaf/dashboard; off = not served).\n"
    "The first start prints a bootstrap admin key once (or registers $WIKAF_ADMIN_KEY).\n"
    "Stops on SIGINT or SIGTERM; with --exit-with-parent also when the process that started it ends\n"
    "(for test harnesses and supervisors, so that no server outlives them).\n";

int cmd_serve(int argc, char** argv) {
  std::set<std::string> value_options = {"config"};
  for (std::string name : setting_names()) {
    if (name == "admin_key") continue;  // secrets never on the command line
    for (char& c : name)
      if (c == '_') c = '-';
    value_options.insert(name);
  }
  Args args(argc, argv, value_options, {"help", "exit-with-parent"});
  if (args.flag("help")) {
    std::fputs(kServeHelp, stdout);
    return 0;
  }
  if (args.flag("exit-with-parent")) {
    const pid_t parent = getppid();
    prctl(PR_SET_PDEATHSIG, SIGTERM);  // a clean stop when the parent goes...
    if (getppid() != parent) return 1;  // ...including before this line
  }
  if (args.error() || !args.positional().empty()) {
    std::fprintf(stderr, "wikaf serve: %s\n%s", args.error() ? args.error()->c_str() : "unexpected argument",
                 kServeHelp);
    return 2;
  }
  ServiceConfig config;
  std::string error;
  std::string config_file = args.value_or("config", "");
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
  for (const std::string& name : setting_names()) {
    std::string flag = name;
    for (char& c : flag)
      if (c == '_') c = '-';
    if (auto v = args.value(flag); v && !apply_setting(config, name, *v, error)) {
      std::fprintf(stderr, "wikaf serve: --%s: %s\n", flag.c_str(), error.c_str());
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
  std::printf("wikaf serve: listening on http://%s:%d\n", config.listen_host.c_str(), service->http_port());
  if (service->ws_port() >= 0)
    std::printf("wikaf serve: websocket on ws://%s:%d/v1/ws\n", config.listen_host.c_str(), service->ws_port());
  if (!service->bootstrap_key().empty())
    std::printf("wikaf serve: bootstrap admin key (shown once, keep it): %s\n", service->bootstrap_key().c_str());
  std::fflush(stdout);
  log_event("info", "listening",
            {LogField::str("host", config.listen_host), LogField::num("http_port", service->http_port()),
             LogField::num("ws_port", service->ws_port()), LogField::str("db", config.db_path),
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
