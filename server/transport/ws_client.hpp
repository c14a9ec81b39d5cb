#pragma once
// A blocking WebSocket client for the tests and tools (`wikaf replay`), ws:// or wss://.
#include <memory>
#include <string>

namespace wikaf::app {

class WsClient {
 public:
  WsClient();
  ~WsClient();
  WsClient(const WsClient&) = delete;
  WsClient& operator=(const WsClient&) = delete;
  /// Connects to ws://host:port/path; bearer (optional) goes in the upgrade's Authorization header.
  /// With ca_file (a PEM certificate to trust) the connection is wss:// (TLS, host name not checked).
  /// On a refused upgrade, status() is the HTTP status of the refusal (e.g. 401).
  bool connect(const std::string& host, int port, const std::string& path, const std::string& bearer,
               std::string& error, const std::string& ca_file = "");
  bool send(const std::string& text, std::string& error);
  /// Waits for one message; false on timeout or error (error "closed: CODE REASON" after a close frame).
  bool receive(std::string& text, double timeout_s, std::string& error);
  void close();
  int status() const;  ///< the upgrade's HTTP status (101 once connected, 0 before an answer)
  /// A header of the upgrade's answer (e.g. Wikaf-Node; case-insensitive), "" if it had none.
  std::string header(const std::string& name) const;
  /// The close code the server sent (0 if none yet).
  int close_code() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace wikaf::app
