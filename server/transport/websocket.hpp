#pragma once
// The transport's WebSocket interface (no Beast types): the HTTP server upgrades a registered path
// and hands the connection to a handler that a factory makes from the upgrade request.
#include <cstddef>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include "server/transport/http_types.hpp"

namespace wikaf::app {

/// The upgrade request as the factory sees it.
struct WsUpgradeRequest {
  std::string path;
  std::string route;                                ///< the matched pattern, e.g. "/v1/sessions/{id}/ws"
  std::map<std::string, std::string> params;        ///< path parameters by name
  std::multimap<std::string, std::string> query;    ///< decoded
  std::multimap<std::string, std::string> headers;  ///< names in lower case
  std::string remote_addr;                          ///< the client's (from PROXY v2 when configured)
  std::string target;                               ///< the raw request target (path and query)
  std::string header(const std::string& lower_name) const;
};

/// One upgraded connection, as its handler sees it. Every member is thread-safe.
class WsConnection {
 public:
  virtual ~WsConnection() = default;
  /// Queues a text message. A connection whose queue holds more than the bound (bytes not yet
  /// written) is closed with 1008 "too slow" instead.
  virtual void send(std::string text) = 0;
  /// Closes with the code (1000 normal, 1008 policy) and reason; later sends are dropped.
  virtual void close(int code, const std::string& reason) = 0;
  virtual const std::string& remote_addr() const = 0;
  /// Stops the authentication deadline (ws_auth_timeout_s): an unauthenticated connection is
  /// closed with 1008 when it runs out, pings notwithstanding.
  virtual void mark_authenticated() = 0;
};

/// What an upgraded connection does with its messages.
class WsHandler {
 public:
  virtual ~WsHandler() = default;
  /// One text message, on a handler thread; the next message is read only after this returns.
  virtual void on_message(const std::string& text) = 0;
  /// The connection has ended (once, after the last on_message).
  virtual void on_close() {}
};

/// The factory's answer: a handler, or the HTTP answer that refuses the upgrade (e.g. a 401).
struct WsAccept {
  std::shared_ptr<WsHandler> handler;
  std::optional<HttpResponse> refusal;
};

/// Called on a handler thread with the upgrade request and the connection (which queues sends
/// until the handshake is done).
using WsFactory = std::function<WsAccept(const WsUpgradeRequest&, const std::shared_ptr<WsConnection>&)>;

}  // namespace wikaf::app
