#pragma once
// The WebSocket protocol over the transport's WebSocket interface (server/transport/websocket.hpp):
// same sessions, keys and rate limits as the REST API. Two endpoints on the HTTP port:
//   GET /v1/sessions/{id}/ws   a device streams the session in the URL;
//   GET /v1/ws                 operators subscribe (and, for one release, devices `attach`).
//
// The contract is schema/asyncapi.yaml (tests/contract/test_asyncapi_server.mjs holds this file to
// it: a message type written here must be documented there). Protocol (text messages, JSON):
//   key: the upgrade request's Authorization: Bearer header (a wrong key refuses the upgrade with
//        401), or a first message {"type":"auth","key":"wk_..."}  -> {"type":"ready","role":...}
//        A connection that has not authenticated within ws_auth_timeout_s is closed (1008).
//   on /v1/sessions/{id}/ws, once authenticated, the connection is attached to the session
//        (ownership checked as attach does; refused on the upgrade with 404/403/409 when the key
//        came in the header, else answered with an error message)
//                                                              -> {"type":"attached","session_id":...}
//   on /v1/ws (deprecated for devices, for one release):
//        {"type":"attach","session_id":"s_...","explain":false} -> {"type":"attached",...}
//   then each epoch (seq required), one per message: a plain epoch object, or {"type":"epoch","epoch":{...}}
//                                                              -> {"type":"estimate","session_id":...,"estimate":{...}}
//   {"type":"subscribe"} (operator, admin; /v1/ws only): every new estimate of a session the key
//        may read (an operator: its organisation's sessions; an admin: every session) is pushed as
//        {"type":"live","session_id":...,"user":...,"estimate":{...}}; an open session whose data is
//        deleted (DELETE /v1/sessions/{id}/data, DELETE /v1/users/{user}, retention) is announced as
//        {"type":"ended","session_id":...,"reason":"deleted"|"erased"|"expired"}
//   attach and the session's endpoint answer another organisation's session as unknown (404).
//   {"type":"auth"} on an authenticated connection starts afresh: the attachment and the feed of
//        the previous key are dropped (on a session's endpoint the new key is attached again if it
//        may use the session).
//   errors: {"type":"error","status":409,"code":"time_backwards","detail":"..."}; the connection stays.
//   A cluster: an epoch for a session another node serves is answered 503 session_moving with
//   retry_after_s (resend it then); when the session moves away from this node (a handoff, a node
//   coming back), the connections attached to it are closed with 1012: reconnect, and HAProxy
//   routes the new connection to the session's node.
//   An open session whose data is deleted (on any node of a cluster: the deleting node tells the
//   session's node on the bus) has its connections closed with 4410 "session deleted": do not
//   reconnect.
//   Each message of an authenticated connection takes a token from its key's bucket, the one its
//   REST requests use (--rate-per-s, --rate-burst): when it is empty the message is not handled and
//   the answer is {"type":"error","status":429,"code":"rate_limited",...,"retry_after_s":0.01}.
//   The key is looked up again for every message and for every estimate pushed to a subscriber.
#include <memory>
#include <string>

#include "server/api/access_policy.hpp"
#include "server/app/session_manager.hpp"
#include "server/obs/metrics.hpp"
#include "server/store/storage.hpp"
#include "server/transport/http_server.hpp"

namespace wikaf::app {

class WsServer {
 public:
  /// policy: the key checks, roles and rate limit, shared with the REST API.
  WsServer(Storage& storage, SessionManager& sessions, Metrics& metrics, AccessPolicy& policy);
  ~WsServer();
  WsServer(const WsServer&) = delete;
  WsServer& operator=(const WsServer&) = delete;
  /// Registers both WebSocket endpoints on the transport.
  void install(HttpServer& server);
  /// Pushes a new estimate of a session of organisation org to the subscribers of that organisation
  /// and to admins (thread-safe, does not block).
  void publish(const std::string& session_id, const std::string& user, const std::string& org,
               const std::string& estimate_json);
  /// Tells the same subscribers that an open session ended without a close (deleted, erased,
  /// expired), and closes the connections attached to it with 4410 ("session deleted").
  void session_ended(const std::string& session_id, const std::string& org, const std::string& reason);
  /// Closes the connections attached to the session with 1012 (service restart): it moved to
  /// another node of the cluster, where the client's reconnect is routed.
  void session_moved(const std::string& session_id);
  /// Operators' live feeds open on this node.
  std::size_t subscriber_count() const;
  /// Drops every subscriber (before the transport stops).
  void stop();

  struct Impl;  ///< the protocol's state, defined in ws_server.cpp

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace wikaf::app
