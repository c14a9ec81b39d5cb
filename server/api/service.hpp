#pragma once
// `wikaf serve` assembled: storage (migrated), bootstrap admin key, prefilter, sessions resumed
// from storage, the REST API and the WebSocket front end on one transport (and its --ws-port alias),
// /metrics on its own listener when --metrics-listen is set. main() and the tests
// start it the same way.
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "server/config/service_config.hpp"

namespace wikaf::app {

class Service {
 public:
  /// Opens everything and starts serving in background threads; null with error on failure.
  static std::unique_ptr<Service> start(const ServiceConfig& config, std::string& error);
  ~Service();
  Service(const Service&) = delete;
  Service& operator=(const Service&) = delete;

  int http_port() const;
  /// The WebSocket's port: the --ws-port alias listener's when there is one, else http_port().
  int ws_port() const;
  int metrics_port() const;  ///< the --metrics-listen port, -1 when off
  bool tls() const;          ///< the listeners speak TLS only
  /// The bootstrap admin key when this start generated one ("" otherwise): print it once.
  const std::string& bootstrap_key() const;
  int resumed_sessions() const;
  bool dashboard() const;  ///< the dashboard is served at /dashboard/
  /// (method, pattern) of every route the HTTP server serves.
  std::vector<std::pair<std::string, std::string>> http_routes() const;
  long long resumed_epochs() const;
  /// Stops serving, waits for the workers, closes the database.
  void stop();

 private:
  struct Impl;
  explicit Service(std::unique_ptr<Impl> impl);
  static bool start_metrics_listener(Impl& impl, const ServiceConfig& config, std::string& error);
  /// A cluster (node_id set): the bus between the nodes, the sessions' leases, the feeds' relay, the
  /// rule bases following activations made on other nodes.
  static void join_cluster(Impl& impl, const std::string& node_id);
  std::unique_ptr<Impl> impl_;
};

}  // namespace wikaf::app
