#include "server/api/service.hpp"

#include <algorithm>
#include <cstdint>
#include <tuple>
#include <vector>

#include "server/api/dashboard.hpp"
#include "server/transport/http_server.hpp"
#include "server/app/keys.hpp"
#include "server/obs/log.hpp"
#include "server/obs/metrics.hpp"
#include "server/app/prefilters.hpp"
#include "server/app/retention.hpp"
#include "server/api/rest_api.hpp"
#include "server/app/session_manager.hpp"
#include "server/store/storage.hpp"
#include "server/api/ws_server.hpp"
#include "server/api/live_relay.hpp"
#include "server/app/cluster_bus.hpp"

namespace wikaf::app {

struct Service::Impl {
  ServiceConfig config;
  std::unique_ptr<Storage> storage;
  std::unique_ptr<RuleBases> rules;
  std::unique_ptr<SessionManager> sessions;
  std::unique_ptr<Retention> retention;  ///< the background deletion of old sessions (retention_days)
  Metrics metrics;
  std::unique_ptr<AccessPolicy> policy;  ///< shared by the REST API and the WebSocket front end
  std::unique_ptr<RestApi> api;
  std::unique_ptr<HttpServer> http;
  std::unique_ptr<WsServer> ws;
  std::unique_ptr<ClusterBus> bus;           ///< a cluster's (node_id set): messages between the nodes
  std::unique_ptr<LiveRelay> relay;          ///< a cluster's: operators' feeds across the nodes
  std::unique_ptr<HttpServer> metrics_http;  ///< --metrics-listen: /metrics without a key
  int alias_port = -1;                       ///< --ws-port (deprecated alias listener)
  std::string bootstrap_key;
  int resumed = 0;
  std::int64_t resumed_epochs = 0;
  bool stopped = false;
  bool dashboard = false;  ///< the dashboard is served at /dashboard/

  void stop() {
    if (stopped) return;
    stopped = true;
    if (bus) bus->stop();  // no message handler runs from here on
    relay.reset();
    if (ws) ws->stop();
    if (http) http->stop();
    if (metrics_http) metrics_http->stop();
    http.reset();
    metrics_http.reset();
    retention.reset();  // before the sessions it forgets
    sessions.reset();
    ws.reset();  // after the sessions, which publish through it (to no subscriber once stopped)
    rules.reset();
    storage.reset();
    bus.reset();
  }
};

namespace {

HttpServerOptions transport_options(const ServiceConfig& config) {
  HttpServerOptions ho;
  ho.host = config.listen_host;
  ho.port = config.listen_port;
  ho.threads = config.http_threads;
  ho.keep_alive_max_count = config.keep_alive_max_count;
  ho.listen_backlog = config.listen_backlog;
  ho.keep_alive_timeout_s = config.keep_alive_timeout_s;
  ho.write_timeout_s = config.write_timeout_s;
  ho.head_timeout_s = config.head_timeout_s;
  ho.body_min_rate_bytes_per_s = config.body_min_rate_bytes_per_s;
  ho.max_body_bytes = config.max_body_bytes;
  ho.max_ws_message_bytes = config.max_body_bytes;
  ho.max_ws_queue_bytes = config.ws_queue_max_bytes;
  ho.max_pending_bytes = config.max_pending_bytes;
  ho.ws_auth_timeout_s = config.ws_auth_timeout_s;
  ho.max_connections = config.max_connections;
  ho.max_connections_per_address = config.max_connections_per_address;
  ho.proxy_protocol_from = config.proxy_protocol_from;
  ho.tls_cert_file = config.tls_cert;
  ho.tls_key_file = config.tls_key;
  if (!config.node_id.empty()) ho.response_headers.emplace_back("Wikaf-Node", config.node_id);
  ho.log = [](const std::string& event, const std::string& detail) {
    log_event("warn", event, {LogField::str("detail", detail)});
  };
  return ho;
}

/// The transport's counters and gauges in /metrics.
void wire_transport_metrics(Metrics& metrics, HttpServer& http) {
  using Field = std::uint64_t TransportStats::*;
  const auto read = [&http](Field f) { return [&http, f] { return static_cast<double>(http.stats().*f); }; };
  const std::vector<std::tuple<const char*, const char*, Field>> items = {
      {"wikaf_connections_open", "Connections open (HTTP and WebSocket).", &TransportStats::connections_open},
      {"wikaf_ws_connections", "WebSocket connections open.", &TransportStats::websockets_open},
      {"wikaf_connections_refused_max_total", "Connections closed at once: max_connections reached.",
       &TransportStats::refused_max_connections},
      {"wikaf_connections_refused_per_address_total",
       "Connections closed at once: max_connections_per_address reached.", &TransportStats::refused_per_address},
      {"wikaf_head_timeouts_total", "Connections closed: no complete request head (or TLS handshake) in time.",
       &TransportStats::head_timeouts},
      {"wikaf_body_timeouts_total", "Connections closed: a body slower than body_min_rate_bytes_per_s.",
       &TransportStats::body_timeouts},
      {"wikaf_keep_alive_timeouts_total", "Idle keep-alive connections closed.", &TransportStats::keep_alive_timeouts},
      {"wikaf_accept_paused_fd_limit_total", "Accepting paused at the open-file limit.",
       &TransportStats::accept_paused_fd_limit},
      {"wikaf_tls_handshake_failures_total", "TLS handshakes failed.", &TransportStats::tls_handshake_failures},
      {"wikaf_proxy_header_refused_total", "Connections from a configured proxy without a valid PROXY v2 header.",
       &TransportStats::proxy_header_refused},
      {"wikaf_ws_auth_timeouts_total", "WebSockets closed unauthenticated after ws_auth_timeout_s.",
       &TransportStats::ws_auth_timeouts},
      {"wikaf_ws_too_slow_total", "WebSockets closed: outgoing queue over ws_queue_max_bytes.",
       &TransportStats::ws_too_slow},
      {"wikaf_requests_refused_overloaded_total", "Requests answered 503 at once: max_pending_bytes waiting.",
       &TransportStats::refused_overloaded},
      {"wikaf_pending_request_bytes", "Request bodies waiting for or in a handler.", &TransportStats::pending_bytes},
  };
  for (const auto& [name, help, field] : items) metrics.set_gauge(name, help, read(field));
}

}  // namespace

void Service::join_cluster(Impl& impl, const std::string& node_id) {
  impl.bus = std::make_unique<ClusterBus>(*impl.storage);
  RuleBases* rules = impl.rules.get();
  impl.bus->on(kChannelRules, [rules](const std::string&) {
    std::string error;
    rules->follow_stored_activation(error);  // logged there when it fails
  });
  impl.relay = std::make_unique<LiveRelay>(*impl.bus, *impl.ws, node_id);
  impl.sessions->join_cluster(*impl.bus);
  impl.bus->start();
  log_event("info", "cluster_joined",
            {LogField::str("node_id", node_id), LogField::str("backend", impl.storage->backend())});
}

bool Service::start_metrics_listener(Impl& impl, const ServiceConfig& config, std::string& error) {
  HttpServerOptions mo;
  mo.host = config.metrics_host;
  mo.port = config.metrics_port;
  mo.threads = 1;
  mo.io_threads = 1;
  impl.metrics_http = std::make_unique<HttpServer>(mo);
  Metrics* metrics = &impl.metrics;
  impl.metrics_http->route("GET", "/metrics", [metrics](const HttpRequest&) {
    return HttpResponse{200, "text/plain; version=0.0.4", metrics->render(), {}};
  });
  if (impl.metrics_http->bind(error) < 0) return false;
  impl.metrics_http->start();
  return true;
}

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
  if (!config.node_id.empty() && !impl->storage->register_node(config.node_id, error)) return nullptr;
  SessionManagerOptions session_options;
  session_options.idle_timeout_s = config.idle_timeout_s;
  session_options.reap_interval_s = std::min(1.0, config.idle_timeout_s / 2);
  session_options.node_id = config.node_id;
  session_options.lease_s = config.lease_s;
  session_options.checkpoint_every_epochs = config.checkpoint_every_epochs;
  session_options.checkpoint_interval_s = config.checkpoint_interval_s;
  impl->sessions = std::make_unique<SessionManager>(*impl->storage, *impl->rules, session_options);
  impl->resumed = impl->sessions->resume(error, &impl->resumed_epochs);
  if (impl->resumed < 0) return nullptr;
  SessionManager* sessions = impl->sessions.get();
  impl->metrics.set_gauge("wikaf_sessions_open", "Sessions open (in memory).",
                          [sessions] { return static_cast<double>(sessions->open_count()); });
  impl->metrics.set_gauge("wikaf_knowledge_base_environments",
                          "CLIPS environments alive (the rule bases' pools: as many as epochs were judged at once).",
                          [] { return static_cast<double>(knowledge_base_environments()); });
  using Stat = std::uint64_t SessionManager::OwnershipStats::*;
  for (const auto& [name, help, field] : std::vector<std::tuple<const char*, const char*, Stat>>{
           {"wikaf_sessions_taken_total", "A cluster: sessions taken by this node (leases acquired).",
            &SessionManager::OwnershipStats::taken},
           {"wikaf_sessions_taken_over_total", "A cluster: sessions taken from another node (takeovers).",
            &SessionManager::OwnershipStats::taken_from_other_node},
           {"wikaf_sessions_given_up_total", "A cluster: sessions given up (handoff, hand-back, lease lost).",
            &SessionManager::OwnershipStats::given_up},
           {"wikaf_fence_refusals_total", "A cluster: commits refused because this node had lost the lease.",
            &SessionManager::OwnershipStats::fence_lost}})
    impl->metrics.set_gauge(name, help,
                            [sessions, f = field] { return static_cast<double>(sessions->ownership_stats().*f); });
  Storage* storage = impl->storage.get();
  impl->metrics.set_gauge("wikaf_node_liveness_held",
                          "A cluster: 1 while this node's liveness in the store (its advisory lock) is held, else 0.",
                          [storage] { return storage->node_liveness().held ? 1.0 : 0.0; });
  impl->metrics.set_gauge("wikaf_node_liveness_reconnects_total",
                          "A cluster: times this node's liveness connection to the store was lost and taken again.",
                          [storage] { return static_cast<double>(storage->node_liveness().reconnects); });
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
                                        RestApiOptions{config.max_batch_epochs, true, config.pairing_code_ttl_s});
  impl->http = std::make_unique<HttpServer>(transport_options(config));
  impl->api->install(*impl->http);
  impl->ws = std::make_unique<WsServer>(*impl->storage, *impl->sessions, impl->metrics, *impl->policy);
  impl->ws->install(*impl->http);
  if (impl->http->bind(error) < 0) return nullptr;
  if (config.ws_enabled) {  // the deprecated second port: the same routes and upgrades
    impl->alias_port = impl->http->bind_also(config.listen_host, config.ws_port, error);
    if (impl->alias_port < 0) return nullptr;
  }
  WsServer* ws = impl->ws.get();
  if (!config.node_id.empty()) join_cluster(*impl, config.node_id);
  LiveRelay* relay = impl->relay.get();
  impl->sessions->set_listener(
      [ws, relay](const std::string& id, const std::string& user, const std::string& org, const std::string& estimate) {
        ws->publish(id, user, org, estimate);
        if (relay) relay->estimate(id, user, org, estimate);
      });
  impl->sessions->set_end_listener([ws](const std::string& id, const std::string& org, const std::string& reason) {
    ws->session_ended(id, org, reason);
  });
  impl->sessions->set_moved_listener([ws](const std::string& id) { ws->session_moved(id); });
  impl->retention = std::make_unique<Retention>(
      *impl->storage, *impl->sessions, RetentionOptions{config.retention_days, kRetentionSweepInterval_s, {}, true});
  Retention* retention = impl->retention.get();
  impl->metrics.set_gauge("wikaf_retention_sessions_deleted_total",
                          "Sessions deleted by the retention (retention_days).",
                          [retention] { return static_cast<double>(retention->stats().sessions_deleted); });
  impl->metrics.set_gauge("wikaf_retention_epochs_deleted_total", "Epochs deleted by the retention (retention_days).",
                          [retention] { return static_cast<double>(retention->stats().epochs_deleted); });
  impl->metrics.set_gauge("wikaf_retention_errors_total", "Retention sweeps stopped by a storage error.",
                          [retention] { return static_cast<double>(retention->stats().errors); });
  wire_transport_metrics(impl->metrics, *impl->http);
  if (config.metrics_port >= 0 && !start_metrics_listener(*impl, config, error)) return nullptr;
  impl->dashboard =
      mount_dashboard(*impl->http, config.dashboard_dir, impl->alias_port > 0 ? impl->alias_port : impl->http->port());
  mount_phone(*impl->http, config.phone_dir);
  impl->http->start();
  return std::unique_ptr<Service>(new Service(std::move(impl)));
}

int Service::http_port() const { return impl_->http ? impl_->http->port() : -1; }
int Service::ws_port() const { return impl_->alias_port > 0 ? impl_->alias_port : http_port(); }
int Service::metrics_port() const { return impl_->metrics_http ? impl_->metrics_http->port() : -1; }
bool Service::tls() const { return impl_->http && impl_->http->tls(); }
const std::string& Service::bootstrap_key() const { return impl_->bootstrap_key; }
std::vector<std::pair<std::string, std::string>> Service::http_routes() const {
  return impl_->http ? impl_->http->routes() : std::vector<std::pair<std::string, std::string>>{};
}
bool Service::dashboard() const { return impl_->dashboard; }
int Service::resumed_sessions() const { return impl_->resumed; }
long long Service::resumed_epochs() const { return impl_->resumed_epochs; }
void Service::stop() {
  if (impl_) impl_->stop();
}

}  // namespace wikaf::app
