#pragma once
// The service's transport: HTTP/1.1 and WebSocket on one port, optionally TLS only, over
// Boost.Beast/Asio (http_server.cpp is the only file that includes them, with ws_client.cpp).
// A few I/O threads accept, read and write; a complete request (or WebSocket message) is handed to
// a pool of handler threads, which may block (they wait for the storage group commit), and the
// answer is written back on the connection's strand. One request in flight per connection: reading
// pauses meanwhile. Routes are patterns like "/v1/sessions/{id}/epochs"; handlers get our own
// request type and return our own response type.
#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "server/transport/http_client.hpp"
#include "server/transport/http_types.hpp"
#include "server/transport/websocket.hpp"

namespace wikaf::app {

struct HttpServerOptions {
  std::string host = "127.0.0.1";
  int port = 8080;     ///< 0 = any free port
  int io_threads = 2;  ///< threads that accept, read and write
  int threads = 32;    ///< handler threads (each may wait for its commit: more in flight, larger group commits)
  int keep_alive_max_count = 100;     ///< requests per connection
  double keep_alive_timeout_s = 5.0;  ///< an idle keep-alive connection waits this long for its next request
  /// A request head (and, first on a connection, the PROXY header and the TLS handshake) must be
  /// complete within this, from the connection's start or from the first byte after an answer.
  double head_timeout_s = 10.0;
  /// A body of n bytes must be complete within head_timeout_s + n / this, from the head's start.
  double body_min_rate_bytes_per_s = 1000.0;
  double write_timeout_s = 5.0;  ///< an answer must be written within this
  std::size_t max_body_bytes = 8u << 20;
  int listen_backlog = 128;                        ///< pending TCP connections
  std::size_t max_connections = 20000;             ///< open at once (HTTP and WebSocket); more: closed at once
  std::size_t max_connections_per_address = 1000;  ///< open at once per client address
  std::vector<std::string> proxy_protocol_from;    ///< peers whose connections begin with PROXY v2
  std::string tls_cert_file, tls_key_file;         ///< PEM; both set: TLS only (TLS >= 1.2)
  std::size_t max_ws_message_bytes = 1u << 20;     ///< a larger message closes the connection (1009)
  std::size_t max_ws_queue_bytes = 1u << 20;       ///< unsent bytes per WebSocket; beyond: closed 1008 "too slow"
  /// Request bodies read and waiting for, or in, a handler (the handlers wait for the storage
  /// writer): beyond this a request is answered 503 with Retry-After at once instead of queued.
  std::size_t max_pending_bytes = 256u << 20;
  double ws_auth_timeout_s = 5.0;    ///< unauthenticated WebSocket closed (1008) after this
  double ws_idle_timeout_s = 300.0;  ///< a WebSocket with no traffic (pings included) is dropped
  /// Headers added to every answer: routes', refusals' and the WebSocket upgrade's (e.g. Wikaf-Node).
  std::vector<std::pair<std::string, std::string>> response_headers;
  /// Where the transport reports rare events (the fd limit, a bad TLS setup): event name, detail.
  std::function<void(const std::string& event, const std::string& detail)> log;
};

/// The transport's counters (read at any time, from any thread).
struct TransportStats {
  std::uint64_t connections_open = 0;  ///< HTTP and WebSocket
  std::uint64_t websockets_open = 0;
  std::uint64_t refused_max_connections = 0;  ///< closed at once: too many in total
  std::uint64_t refused_per_address = 0;      ///< closed at once: too many from one address
  std::uint64_t head_timeouts = 0;            ///< closed: no complete head (or TLS handshake) in time
  std::uint64_t body_timeouts = 0;            ///< closed: the body slower than the minimum rate
  std::uint64_t keep_alive_timeouts = 0;      ///< idle keep-alive connections closed
  std::uint64_t accept_paused_fd_limit = 0;   ///< accept paused at the open-file limit (EMFILE/ENFILE)
  std::uint64_t tls_handshake_failures = 0;
  std::uint64_t proxy_header_refused = 0;  ///< a configured proxy's connection without a valid PROXY v2 header
  std::uint64_t ws_auth_timeouts = 0;      ///< WebSockets closed unauthenticated
  std::uint64_t ws_too_slow = 0;           ///< WebSockets closed: the outgoing queue over its bound
  std::uint64_t refused_overloaded = 0;    ///< requests answered 503: max_pending_bytes waiting for handlers
  std::uint64_t pending_bytes = 0;         ///< request bodies waiting for or in a handler now
};

class HttpServer {
 public:
  explicit HttpServer(HttpServerOptions options);
  ~HttpServer();
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  /// Registers a route; method "GET", "POST", "PUT", "PATCH" or "DELETE".
  void route(const std::string& method, const std::string& pattern, HttpHandler handler);
  /// Upgrades GET requests on pattern (e.g. "/v1/sessions/{id}/ws") to WebSocket, with the
  /// factory's handler; a GET there without an Upgrade is answered like an unknown route.
  void websocket(const std::string& pattern, WsFactory factory);
  /// Answers what no route handles and the transport's refusals (400, 404, 405 with Allow, 411,
  /// 413, 414, 500, 503): gets the request with route "" and the status; returns the response.
  void set_fallback(std::function<HttpResponse(const HttpRequest&, int status)> fallback);
  /// Serves the files under dir for GET requests below prefix (e.g. "/dashboard/"; the prefix
  /// without its slash redirects to it), see serve_static. generated holds answers for names below
  /// prefix that are not files (e.g. "config.json"). Checked after the routes, before the
  /// fallback; call before start().
  void mount_static(const std::string& prefix, const std::string& dir,
                    std::map<std::string, HttpResponse> generated = {});
  /// Binds the main listener (and sets up TLS); returns the port (the chosen one for port 0) or -1
  /// with error.
  int bind(std::string& error);
  /// A further listener with the same routes, upgrades, TLS and limits (after bind, before
  /// start); returns its port or -1 with error.
  int bind_also(const std::string& host, int port, std::string& error);
  /// Serves on background threads (after bind).
  void start();
  /// Serves on this thread (and the other I/O threads) until stop() (after bind).
  void run();
  void stop();
  int port() const;
  bool tls() const;
  TransportStats stats() const;
  /// (method, pattern) of every registered route.
  std::vector<std::pair<std::string, std::string>> routes() const;

  struct Impl;  ///< the Beast side, defined in http_server.cpp

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace wikaf::app
