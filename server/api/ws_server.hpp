#pragma once
// WebSocket front end on its own port, with Boost.Beast hidden behind it (ws_server.cpp is the only
// Beast user). Same sessions and keys as the REST API.
//
// Protocol (text messages, JSON):
//   key: the upgrade request's Authorization: Bearer header, or a first message
//        {"type":"auth","key":"wk_..."}                       -> {"type":"ready","role":...}
//   {"type":"attach","session_id":"s_...","explain":false}     -> {"type":"attached",...}
//   then each epoch, one per message: a plain epoch object, or {"type":"epoch","epoch":{...}}
//                                                              -> {"type":"estimate","session_id":...,"estimate":{...}}
//   {"type":"subscribe"} (operator, admin): every new estimate of every session is pushed as
//                                                                 {"type":"live","session_id":...,"estimate":{...}}
//   errors: {"type":"error","status":409,"code":"time_backwards","detail":"..."}; the connection stays.
//   Each message of an authenticated connection takes a token from its key's bucket, the one its
//   REST requests use (--rate-per-s, --rate-burst): when it is empty the message is not handled and
//   the answer is {"type":"error","status":429,"code":"rate_limited",...,"retry_after_s":0.01}.
#include <cstddef>
#include <memory>
#include <string>

#include "server/api/access_policy.hpp"
#include "server/obs/metrics.hpp"
#include "server/app/session_manager.hpp"
#include "server/store/storage.hpp"

namespace wikaf::app {

struct WsServerOptions {
  std::string host = "127.0.0.1";
  int port = 8081;  ///< 0 = any free port
  int threads = 2;  ///< I/O threads
  int worker_threads =
      32;  ///< threads that handle messages (each waits for its commit; more in flight, larger group commits)
  std::size_t max_message_bytes = 1u << 20;
  double handshake_timeout_s = 10.0;
  double idle_timeout_s = 300.0;  ///< a connection with no traffic (pings included) is dropped
};

class WsServer {
 public:
  /// policy: the key checks, roles and rate limit, shared with the REST API.
  WsServer(WsServerOptions options, Storage& storage, SessionManager& sessions, Metrics& metrics, AccessPolicy& policy);
  ~WsServer();
  WsServer(const WsServer&) = delete;
  WsServer& operator=(const WsServer&) = delete;
  /// Binds; returns the port (the chosen one for port 0) or -1 with error.
  int bind(std::string& error);
  void start();
  void stop();
  int port() const;
  std::size_t connections() const;
  /// Pushes a new estimate to the subscribed operators (thread-safe, does not block).
  void publish(const std::string& session_id, const std::string& user, const std::string& estimate_json);

  struct Impl;  ///< the Beast side (shared with the connections), defined in ws_server.cpp

 private:
  std::shared_ptr<Impl> impl_;
};

/// A blocking WebSocket client for the tests and tools.
class WsClient {
 public:
  WsClient();
  ~WsClient();
  /// Connects to ws://host:port/path; bearer (optional) goes in the upgrade's Authorization header.
  bool connect(const std::string& host, int port, const std::string& path, const std::string& bearer,
               std::string& error);
  bool send(const std::string& text, std::string& error);
  /// Waits for one message; false on timeout or error.
  bool receive(std::string& text, double timeout_s, std::string& error);
  void close();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace wikaf::app
