#include "server/api/service.hpp"

#include <algorithm>

#include "server/api/dashboard.hpp"
#include "server/transport/http_server.hpp"
#include "server/app/keys.hpp"
#include "server/obs/log.hpp"
#include "server/obs/metrics.hpp"
#include "server/app/prefilters.hpp"
#include "server/api/rest_api.hpp"
#include "server/app/session_manager.hpp"
#include "server/store/storage.hpp"
#include "server/api/ws_server.hpp"

namespace wikaf::app {

struct Service::Impl {
  ServiceConfig config;
  std::unique_ptr<Storage> storage;
  std::unique_ptr<RuleBases> rules;
  std::unique_ptr<SessionManager> sessions;
  Metrics metrics;
  std::unique_ptr<AccessPolicy> policy;  ///< shared by the REST API and the WebSocket front end
  std::unique_ptr<RestApi> api;
  std::unique_ptr<HttpServer> http;
  std::unique_ptr<WsServer> ws;
  std::string bootstrap_key;
  int resumed = 0;
  std::int64_t resumed_epochs = 0;
  bool stopped = false;

  void stop() {
    if (stopped) return;
    stopped = true;
    if (ws) ws->stop();
    if (http) http->stop();
    ws.reset();
    http.reset();
    sessions.reset();
    rules.reset();
    storage.reset();
  }
};

Service::Service(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Service::~Service() { stop(); }

std::unique_ptr<Service> Service::start(const ServiceConfig& config, std::string& error) {
  auto impl = std::make_unique<Impl>();
  impl->config = config;
  set_log_level(config.log_level);
  impl->storage = Storage::open({config.db_path, config.synchronous_full, 256}, error);
  if (!impl->storage) return nullptr;
  impl->bootstrap_key = ensure_bootstrap_admin(*impl->storage, config.admin_key, error);
  if (!error.empty()) return nullptr;
  const std::string prefilter_name = config.prefilter.empty() ? default_prefilter_name() : config.prefilter;
  impl->rules = RuleBases::open(*impl->storage, prefilter_name, config.rules_dir, error);
  if (!impl->rules) return nullptr;
  impl->sessions = std::make_unique<SessionManager>(
      *impl->storage, *impl->rules,
      SessionManagerOptions{config.idle_timeout_s, std::min(1.0, config.idle_timeout_s / 2)});
  impl->resumed = impl->sessions->resume(error, &impl->resumed_epochs);
  if (impl->resumed < 0) return nullptr;
  SessionManager* sessions = impl->sessions.get();
  impl->metrics.set_gauge("wikaf_sessions_open", "Sessions open (in memory).",
                          [sessions] { return static_cast<double>(sessions->open_count()); });
  Storage* storage = impl->storage.get();
  const auto writer_histogram = [storage](LatencyHistogram WriterStats::*which) {
    return [storage, which] { return storage->writer_stats().*which; };
  };
  impl->metrics.set_histogram("wikaf_storage_commit_duration_seconds",
                              "Group commits of the storage writer, BEGIN to COMMIT done (fsync included).",
                              writer_histogram(&WriterStats::commit));
  impl->metrics.set_histogram("wikaf_storage_write_wait_seconds",
                              "Writes (one per request or message), queued to committed.",
                              writer_histogram(&WriterStats::wait));
  impl->policy = std::make_unique<AccessPolicy>(
      *impl->storage, impl->metrics,
      AccessLimits{config.rate_per_s, config.rate_burst, config.auth_failures_per_s, config.auth_failure_burst});
  impl->api = std::make_unique<RestApi>(*impl->storage, *impl->sessions, impl->metrics, *impl->policy,
                                        RestApiOptions{config.max_batch_epochs, true});
  HttpServerOptions ho;
  ho.host = config.listen_host;
  ho.port = config.listen_port;
  ho.threads = config.http_threads;
  ho.keep_alive_max_count = config.keep_alive_max_count;
  ho.listen_backlog = config.listen_backlog;
  ho.keep_alive_timeout_s = config.keep_alive_timeout_s;
  ho.read_timeout_s = config.read_timeout_s;
  ho.write_timeout_s = config.write_timeout_s;
  ho.request_deadline_s = config.request_deadline_s;
  ho.max_body_bytes = config.max_body_bytes;
  impl->http = std::make_unique<HttpServer>(ho);
  impl->api->install(*impl->http);
  if (impl->http->bind(error) < 0) return nullptr;
  if (config.ws_enabled) {
    WsServerOptions wo;
    wo.host = config.listen_host;
    wo.port = config.ws_port;
    wo.threads = 2;
    wo.worker_threads = config.ws_workers;
    wo.max_message_bytes = config.max_body_bytes;
    impl->ws = std::make_unique<WsServer>(wo, *impl->storage, *impl->sessions, impl->metrics, *impl->policy);
    if (impl->ws->bind(error) < 0) return nullptr;
    WsServer* ws = impl->ws.get();
    impl->sessions->set_listener([ws](const std::string& id, const std::string& user, const std::string& estimate) {
      ws->publish(id, user, estimate);
    });
    impl->metrics.set_gauge("wikaf_ws_connections", "WebSocket connections open.",
                            [ws] { return static_cast<double>(ws->connections()); });
    impl->ws->start();
  }
  mount_dashboard(*impl->http, config.dashboard_dir, impl->ws ? impl->ws->port() : -1);
  impl->http->start();
  return std::unique_ptr<Service>(new Service(std::move(impl)));
}

int Service::http_port() const { return impl_->http ? impl_->http->port() : -1; }
int Service::ws_port() const { return impl_->ws ? impl_->ws->port() : -1; }
const std::string& Service::bootstrap_key() const { return impl_->bootstrap_key; }
std::vector<std::pair<std::string, std::string>> Service::http_routes() const {
  return impl_->http ? impl_->http->routes() : std::vector<std::pair<std::string, std::string>>{};
}
int Service::resumed_sessions() const { return impl_->resumed; }
long long Service::resumed_epochs() const { return impl_->resumed_epochs; }
void Service::stop() {
  if (impl_) impl_->stop();
}

}  // namespace wikaf::app
