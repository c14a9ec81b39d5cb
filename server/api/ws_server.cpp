// The WebSocket protocol on the transport's interface (no Beast here).
#include "server/api/ws_server.hpp"

#include <cmath>
#include <cstdio>
#include <list>
#include <unordered_map>
#include <mutex>
#include <vector>

#include "server/app/crypto.hpp"
#include "server/app/keys.hpp"
#include "server/codec/api_json.hpp"
#include "server/codec/json_codec.hpp"

namespace wikaf::app {
namespace {

/// True if the JSON text nests arrays and objects deeper than 64 levels (an epoch needs 3): such a
/// message is refused before it is parsed and re-serialised, which recurses once per level.
bool too_deep(const std::string& text) {
  int depth = 0;
  bool in_string = false;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (in_string) {
      if (c == '\\')
        ++i;
      else if (c == '"')
        in_string = false;
    } else if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      if (++depth > 64) return true;
    } else if (c == ']' || c == '}') {
      --depth;
    }
  }
  return false;
}

std::string error_message(int status, const std::string& code, const std::string& detail) {
  return "{\"type\":\"error\",\"status\":" + std::to_string(status) + ",\"code\":" + json_quote(code) +
         ",\"detail\":" + json_quote(detail) + "}";
}

/// A refusal of the AccessPolicy as an error message; a 429 says when to try again.
std::string error_message(const ApiProblem& p) {
  std::string m = error_message(p.status, p.code, p.detail);
  if (p.retry_after_s) {
    char wait[32];  // milliseconds, rounded up
    std::snprintf(wait, sizeof wait, "%.3f", std::ceil(*p.retry_after_s * 1e3) / 1e3);
    m.insert(m.size() - 1, ",\"retry_after_s\":" + std::string(wait));
  }
  return m;
}

/// A refusal of the upgrade as an HTTP problem.
HttpResponse problem_response(const ApiProblem& p) {
  const char* title = p.status == 401   ? "Unauthorized"
                      : p.status == 403 ? "Forbidden"
                      : p.status == 404 ? "Not Found"
                      : p.status == 409 ? "Conflict"
                      : p.status == 429 ? "Too Many Requests"
                                        : "Bad Request";
  HttpResponse res{p.status, "application/problem+json", encode_problem(p.status, p.code, title, p.detail), {}};
  if (!p.www_authenticate.empty()) res.headers.emplace_back("WWW-Authenticate", p.www_authenticate);
  if (p.retry_after_s)
    res.headers.emplace_back("Retry-After", std::to_string(static_cast<long long>(std::ceil(*p.retry_after_s))));
  return res;
}

/// The close code of a stream whose session moved to another node (RFC 6455's 1012, service restart).
constexpr int kCloseServiceRestart = 1012;
/// The close code of a stream whose open session's data was deleted (DELETE of its data, the
/// erasure of its user, the retention), on whichever node it ran: 4410, like HTTP's 410 Gone.
constexpr int kCloseSessionDeleted = 4410;

std::string ready_message(const Principal& p) { return "{\"type\":\"ready\",\"role\":" + json_quote(p.role) + "}"; }

class Handler;

}  // namespace

struct WsServer::Impl {
  Storage& storage;
  SessionManager& sessions;
  Metrics& metrics;
  AccessPolicy& policy;
  /// An operator's live feed, with the hash of the key it subscribed with (checked at every push,
  /// so a revoked key's feed stops without waiting for its next message).
  /// Only the sessions of org reach it, unless all_orgs (an admin key).
  struct Subscriber {
    std::weak_ptr<Handler> handler;
    std::string key_hash;
    std::string org;
    bool all_orgs = false;
  };
  std::mutex subscribers_mutex;
  std::list<Subscriber> subscribers;
  /// The connections attached to each session (closed when the session moves to another node).
  std::mutex streams_mutex;
  std::unordered_multimap<std::string, std::weak_ptr<Handler>> streams;

  Impl(Storage& st, SessionManager& se, Metrics& m, AccessPolicy& p)
      : storage(st), sessions(se), metrics(m), policy(p) {}
  WsAccept accept(const WsUpgradeRequest& up, const std::shared_ptr<WsConnection>& connection);
  void subscribe(const std::shared_ptr<Handler>& h, const std::string& key_hash, const Principal& p);
  /// Pushes msg to the subscribers that may see the organisation's sessions (with a valid key).
  void push_to_subscribers(const std::string& org, const std::string& msg);
  void unsubscribe(const Handler* h);
  void add_stream(const std::string& session_id, const std::shared_ptr<Handler>& h);
  void remove_stream(const std::string& session_id, const Handler* h);
  /// Closes the connections attached to the session with the code and reason.
  void close_streams(const std::string& session_id, int code, const char* reason);
};

namespace {

/// One connection's protocol state. Messages come one at a time (the transport reads the next one
/// only after on_message returns); publish reads only the atomic flag and the connection.
class Handler : public WsHandler, public std::enable_shared_from_this<Handler> {
 public:
  Handler(WsServer::Impl& server, const std::shared_ptr<WsConnection>& connection, std::string url_session)
      : server_(server),
        connection_(connection),
        remote_addr_(connection->remote_addr()),
        url_session_(std::move(url_session)) {}

  void on_message(const std::string& text) override {
    server_.metrics.add_ws_message();
    reply(handle(text));
  }
  void on_close() override {
    subscribed_ = false;
    server_.unsubscribe(this);
    detach();
  }
  /// Closes the connection with the code and reason (its session moved, or its data was deleted).
  void close_with(int code, const char* reason) {
    if (auto c = connection_.lock()) c->close(code, reason);
  }
  void push(const std::string& message) {
    if (auto c = connection_.lock()) c->send(message);
  }
  bool subscribed() const { return subscribed_; }
  void unsubscribe() { subscribed_ = false; }

  /// The key of the upgrade's Authorization header; on a session's endpoint also the attachment.
  /// The problem refuses the upgrade.
  std::optional<ApiProblem> authenticate_upgrade(const std::string& bearer) {
    if (!authenticate(bearer)) return auth_problem_;  // a wrong key, or too many failures from this address
    if (!url_session_.empty())
      if (auto refused = attach(url_session_, false)) return refused;
    reply(ready_message(*principal_));
    if (!url_session_.empty()) reply(attached_message());
    return std::nullopt;
  }

 private:
  void reply(const std::string& message) { push(message); }

  std::string attached_message() const {
    return "{\"type\":\"attached\",\"session_id\":" + json_quote(session_id_) + "}";
  }

  std::string handle(const std::string& text) {
    if (too_deep(text)) return error_message(400, "malformed", "a message nests deeper than 64 levels");
    ClientMessage m;  // parsed once: members, and the epoch decoded
    if (!decode_client_message(text, m)) return error_message(400, "malformed", "a message is one JSON object");
    if (m.type == "auth") return handle_auth(m);
    if (!principal_)
      return error_message(
          *server_.policy.refuse_unauthenticated(remote_addr(), "send {\"type\":\"auth\",\"key\":...} first"));
    if (!still_valid()) {  // revoked while the connection was open
      reset();
      return error_message(401, "invalid_key", "the key is unknown or revoked");
    }
    // Every message of a key takes a token from the bucket its REST requests use.
    if (auto refused = server_.policy.take_token(*principal_)) return error_message(*refused);
    if (m.type == "subscribe") return handle_subscribe();
    if (m.type == "attach") {
      if (!url_session_.empty())
        return error_message(400, "malformed",
                             "this connection streams session " + url_session_ + "; attach on /v1/ws");
      if (auto refused = attach(m.session_id, m.explain)) return error_message(*refused);
      return attached_message();
    }
    if (m.type != "epoch" && !m.type.empty())
      return error_message(400, "malformed", "unknown message type '" + m.type + "'");
    return handle_epoch(m);
  }

  std::string handle_auth(const ClientMessage& m) {
    // A new key starts afresh: no attachment or feed of the previous key carries over, and an
    // authenticated connection's auth message takes a token like any other.
    if (principal_)
      if (auto refused = server_.policy.take_token(*principal_)) return error_message(*refused);
    reset();
    if (!authenticate(m.key)) return error_message(auth_problem_);
    if (!url_session_.empty()) {
      if (auto refused = attach(url_session_, m.explain)) return error_message(*refused);
      reply(ready_message(*principal_));
      return attached_message();
    }
    return ready_message(*principal_);
  }

  std::string handle_subscribe() {
    if (!url_session_.empty()) return error_message(400, "malformed", "subscribe on /v1/ws");
    if (auto refused =
            AccessPolicy::require(*principal_, Access::operator_, "only operator and admin keys may subscribe"))
      return error_message(*refused);
    if (!subscribed_) {
      subscribed_ = true;
      server_.subscribe(shared_from_this(), key_hash_, *principal_);
    }
    return "{\"type\":\"subscribed\"}";
  }

  std::string handle_epoch(ClientMessage& m) {
    if (session_id_.empty()) return error_message(409, "not_attached", "attach to a session first");
    if (!m.has_epoch) return error_message(400, "malformed", "epoch: missing");
    if (const auto& e = m.epoch_error)
      return error_message(e->out_of_range ? 422 : 400, e->out_of_range ? "out_of_range" : "malformed", e->text());
    std::vector<EpochInput> inputs{EpochInput{std::move(m.epochs.at(0)), std::move(m.epoch_texts.at(0))}};
    SubmitResult r = server_.sessions.submit(session_id_, inputs, explain_);
    if (auto refused = submit_problem(r)) return error_message(*refused);
    server_.metrics.add_epochs_processed(r.processed);
    server_.metrics.add_epochs_replayed(r.replayed);
    return "{\"type\":\"estimate\",\"session_id\":" + json_quote(session_id_) +
           ",\"replayed\":" + (r.replayed ? "true" : "false") + ",\"estimate\":" + r.estimates.at(0) + "}";
  }

  /// Attaches to the session if the principal may write it; the problem otherwise.
  std::optional<ApiProblem> attach(const std::string& id, bool explain) {
    auto rec = server_.storage.session(id);
    if (!rec) return ApiProblem{404, "session_not_found", "no session " + id, "", {}};
    if (auto refused = AccessPolicy::may_use_session(*principal_, *rec, true)) return refused;
    if (rec->state != "open") return ApiProblem{409, "session_closed", "session " + id + " is closed", "", {}};
    detach();
    session_id_ = id;
    explain_ = explain;
    server_.add_stream(id, shared_from_this());
    return std::nullopt;
  }

  void detach() {
    if (!session_id_.empty()) server_.remove_stream(session_id_, this);
  }

  void reset() {
    principal_.reset();
    key_hash_.clear();
    detach();
    session_id_.clear();
    explain_ = false;
    if (subscribed_) {
      subscribed_ = false;
      server_.unsubscribe(this);
    }
  }

  /// Verifies a presented key (failures are limited per source address); keeps its hash so that a
  /// revocation reaches open connections, or in auth_problem_ why it failed.
  bool authenticate(const std::string& presented) {
    std::optional<Principal> p;
    auth_problem_ = ApiProblem{};
    if (auto refused = server_.policy.authenticate_key(presented, remote_addr(), p)) auth_problem_ = *refused;
    principal_ = p;
    key_hash_ = p ? sha256_hex(presented) : std::string();
    if (p)
      if (auto c = connection_.lock()) c->mark_authenticated();
    return p.has_value();
  }
  /// The key is still known and not revoked: looked up again for every message, as HTTP does for
  /// every request.
  bool still_valid() {
    auto rec = server_.storage.key_by_hash(key_hash_);
    return rec && !rec->revoked_unix_s;
  }

  /// The client's address (from PROXY v2 when configured), kept from the upgrade.
  const std::string& remote_addr() const { return remote_addr_; }

  WsServer::Impl& server_;
  std::weak_ptr<WsConnection> connection_;
  std::string remote_addr_;
  ApiProblem auth_problem_;        ///< why the last authenticate() failed
  const std::string url_session_;  ///< the session of /v1/sessions/{id}/ws; "" on /v1/ws
  std::optional<Principal> principal_;
  std::string key_hash_;
  std::string session_id_;
  bool explain_ = false;
  std::atomic<bool> subscribed_{false};
};

}  // namespace

WsAccept WsServer::Impl::accept(const WsUpgradeRequest& up, const std::shared_ptr<WsConnection>& connection) {
  WsAccept out;
  // A key in the URL (it would end up in proxies' and browsers' logs): refused, as over HTTP.
  if (auto refused = AccessPolicy::key_in_target(up.target)) {
    out.refusal = problem_response(*refused);
    return out;
  }
  const auto id = up.params.find("id");
  auto handler = std::make_shared<Handler>(*this, connection, id == up.params.end() ? "" : id->second);
  const std::string auth = up.header("authorization");
  if (auth.starts_with("Bearer ")) {
    if (auto refused = handler->authenticate_upgrade(auth.substr(7))) {
      out.refusal = problem_response(*refused);
      return out;
    }
  }
  out.handler = std::move(handler);
  return out;
}

void WsServer::Impl::subscribe(const std::shared_ptr<Handler>& h, const std::string& key_hash, const Principal& p) {
  std::lock_guard lock(subscribers_mutex);
  subscribers.remove_if([&](const Subscriber& e) {
    const auto c = e.handler.lock();
    return !c || c == h;  // one entry per connection (a feed dropped by a new auth)
  });
  subscribers.push_back({h, key_hash, p.org, p.is("admin")});
}

void WsServer::Impl::add_stream(const std::string& session_id, const std::shared_ptr<Handler>& h) {
  std::lock_guard lock(streams_mutex);
  streams.emplace(session_id, h);
}

void WsServer::Impl::remove_stream(const std::string& session_id, const Handler* h) {
  std::lock_guard lock(streams_mutex);
  const auto [first, last] = streams.equal_range(session_id);
  for (auto it = first; it != last;) {
    const auto c = it->second.lock();
    it = !c || c.get() == h ? streams.erase(it) : std::next(it);
  }
}

void WsServer::Impl::close_streams(const std::string& session_id, int code, const char* reason) {
  std::vector<std::shared_ptr<Handler>> attached;
  {
    std::lock_guard lock(streams_mutex);
    const auto [first, last] = streams.equal_range(session_id);
    for (auto it = first; it != last; ++it)
      if (auto h = it->second.lock()) attached.push_back(h);
  }
  for (const auto& h : attached) h->close_with(code, reason);
}

void WsServer::session_moved(const std::string& session_id) {
  impl_->close_streams(session_id, kCloseServiceRestart, "session moved to another node; reconnect");
}

std::size_t WsServer::subscriber_count() const {
  std::lock_guard lock(impl_->subscribers_mutex);
  return impl_->subscribers.size();
}

void WsServer::Impl::unsubscribe(const Handler* h) {
  std::lock_guard lock(subscribers_mutex);
  subscribers.remove_if([&](const Subscriber& e) {
    const auto c = e.handler.lock();
    return !c || c.get() == h;
  });
}

WsServer::WsServer(Storage& storage, SessionManager& sessions, Metrics& metrics, AccessPolicy& policy)
    : impl_(std::make_shared<Impl>(storage, sessions, metrics, policy)) {}

WsServer::~WsServer() { stop(); }

void WsServer::install(HttpServer& server) {
  auto factory = [impl = impl_](const WsUpgradeRequest& up, const std::shared_ptr<WsConnection>& c) {
    return impl->accept(up, c);
  };
  server.websocket("/v1/ws", factory);
  server.websocket("/v1/sessions/{id}/ws", factory);
}

void WsServer::stop() {
  std::lock_guard lock(impl_->subscribers_mutex);
  impl_->subscribers.clear();
}

void WsServer::Impl::push_to_subscribers(const std::string& org, const std::string& msg) {
  std::lock_guard lock(subscribers_mutex);
  for (auto it = subscribers.begin(); it != subscribers.end();) {
    auto h = it->handler.lock();
    if (h && h->subscribed()) {
      if (!it->all_orgs && it->org != org) {  // another organisation's session: not for this feed
        ++it;
        continue;
      }
      const auto key = storage.key_by_hash(it->key_hash);  // cached
      if (key && !key->revoked_unix_s) {
        h->push(msg);
        ++it;
        continue;
      }
      h->unsubscribe();  // revoked since it subscribed
    }
    it = subscribers.erase(it);
  }
}

void WsServer::publish(const std::string& session_id, const std::string& user, const std::string& org,
                       const std::string& estimate_json) {
  impl_->push_to_subscribers(org, "{\"type\":\"live\",\"session_id\":" + json_quote(session_id) +
                                      ",\"user\":" + json_quote(user) + ",\"estimate\":" + estimate_json + "}");
}

void WsServer::session_ended(const std::string& session_id, const std::string& org, const std::string& reason) {
  impl_->push_to_subscribers(
      org, "{\"type\":\"ended\",\"session_id\":" + json_quote(session_id) + ",\"reason\":" + json_quote(reason) + "}");
  impl_->close_streams(session_id, kCloseSessionDeleted, "session deleted");
}

}  // namespace wikaf::app
