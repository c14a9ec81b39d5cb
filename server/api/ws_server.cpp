// Boost.Beast behind WsServer / WsClient: the only file that includes Beast.
#include "server/api/ws_server.hpp"

#include <cmath>
#include <cstdio>
#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/thread_pool.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include <atomic>
#include <deque>
#include <list>
#include <mutex>
#include <thread>
#include <vector>

#include "server/codec/api_json.hpp"
#include "server/app/crypto.hpp"
#include "server/codec/json_codec.hpp"
#include "server/api/access_policy.hpp"
#include "server/app/keys.hpp"
#include "server/obs/log.hpp"

namespace wikaf::app {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;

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

}  // namespace

class WsConnection;

struct WsServer::Impl : std::enable_shared_from_this<WsServer::Impl> {
  WsServerOptions options;
  Storage& storage;
  SessionManager& sessions;
  Metrics& metrics;
  AccessPolicy& policy;
  net::io_context ioc;
  tcp::acceptor acceptor{ioc};
  std::vector<std::thread> threads;
  /// Messages are handled here, off the I/O threads: a message may wait for its commit, and the
  /// group commit then takes many sessions' epochs per fsync.
  std::unique_ptr<net::thread_pool> workers;
  std::atomic<std::size_t> open_connections{0};
  int port = -1;
  /// An operator's live feed, with the hash of the key it subscribed with (checked at every push,
  /// so a revoked key's feed stops without waiting for its next message).
  struct Subscriber {
    std::weak_ptr<WsConnection> connection;
    std::string key_hash;
  };
  std::mutex subscribers_mutex;
  std::list<Subscriber> subscribers;

  Impl(WsServerOptions o, Storage& st, SessionManager& se, Metrics& m, AccessPolicy& p)
      : options(std::move(o)), storage(st), sessions(se), metrics(m), policy(p) {}
  void do_accept();
};

class WsConnection : public std::enable_shared_from_this<WsConnection> {
 public:
  WsConnection(tcp::socket socket, std::shared_ptr<WsServer::Impl> server)
      : remote_addr_(address_of(socket)), ws_(std::move(socket)), server_(std::move(server)) {
    ++server_->open_connections;
  }
  ~WsConnection() { --server_->open_connections; }

  void run() {
    beast::get_lowest_layer(ws_).expires_after(std::chrono::duration_cast<std::chrono::steady_clock::duration>(
        std::chrono::duration<double>(server_->options.handshake_timeout_s)));
    http::async_read(beast::get_lowest_layer(ws_), buffer_, request_,
                     beast::bind_front_handler(&WsConnection::on_upgrade_request, shared_from_this()));
  }

  /// Queues a message; safe from any thread.
  void send(std::string text) {
    net::post(ws_.get_executor(), [self = shared_from_this(), text = std::move(text)]() mutable {
      self->queue_.push_back(std::move(text));
      if (self->queue_.size() == 1) self->do_write();
    });
  }

  bool subscribed() const { return subscribed_; }
  void unsubscribe() { subscribed_ = false; }

 private:
  void on_upgrade_request(beast::error_code ec, std::size_t) {
    if (ec) return;
    if (!websocket::is_upgrade(request_)) {  // plain HTTP on the WebSocket port: say so, then close
      auto res = std::make_shared<http::response<http::string_body>>(http::status::bad_request, request_.version());
      res->set(http::field::content_type, "application/problem+json");
      res->set(http::field::connection, "close");
      res->body() = encode_problem(400, "malformed", "Bad Request",
                                   "this port speaks WebSocket only (GET /v1/ws with an Upgrade)");
      res->prepare_payload();
      http::async_write(beast::get_lowest_layer(ws_), *res,
                        [self = shared_from_this(), res](beast::error_code, std::size_t) {});
      return;
    }
    // A key in the URL (it would end up in proxies' and browsers' logs): refused, as over HTTP.
    if (auto refused = AccessPolicy::key_in_target(std::string(request_.target()))) {
      auto res = std::make_shared<http::response<http::string_body>>(http::status::bad_request, request_.version());
      res->set(http::field::content_type, "application/problem+json");
      res->set(http::field::connection, "close");
      res->body() = encode_problem(refused->status, refused->code, "Bad Request", refused->detail);
      res->prepare_payload();
      http::async_write(beast::get_lowest_layer(ws_), *res,
                        [self = shared_from_this(), res](beast::error_code, std::size_t) {});
      return;
    }
    const auto auth = request_[http::field::authorization];
    if (auth.starts_with("Bearer ")) {
      principal_ = authenticate(std::string(auth.substr(7)));
      if (!principal_) {  // a wrong key in the upgrade (or too many from this address): refuse the handshake
        const ApiProblem& p = auth_problem_;
        auto res = std::make_shared<http::response<http::string_body>>(static_cast<http::status>(p.status),
                                                                       request_.version());
        res->set(http::field::content_type, "application/problem+json");
        if (p.retry_after_s)
          res->set(http::field::retry_after, std::to_string(static_cast<long long>(std::ceil(*p.retry_after_s))));
        res->body() =
            encode_problem(p.status, p.code, p.status == 429 ? "Too Many Requests" : "Unauthorized", p.detail);
        res->prepare_payload();
        http::async_write(beast::get_lowest_layer(ws_), *res,
                          [self = shared_from_this(), res](beast::error_code, std::size_t) {});
        return;
      }
    }
    beast::get_lowest_layer(ws_).expires_never();
    websocket::stream_base::timeout t = websocket::stream_base::timeout::suggested(beast::role_type::server);
    t.idle_timeout = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
        std::chrono::duration<double>(server_->options.idle_timeout_s));
    ws_.set_option(t);
    ws_.read_message_max(server_->options.max_message_bytes);
    ws_.async_accept(request_, beast::bind_front_handler(&WsConnection::on_accept, shared_from_this()));
  }

  void on_accept(beast::error_code ec) {
    if (ec) return;
    if (principal_) send("{\"type\":\"ready\",\"role\":" + json_quote(principal_->role) + "}");
    do_read();
  }

  void do_read() {
    buffer_.clear();
    ws_.async_read(buffer_, beast::bind_front_handler(&WsConnection::on_read, shared_from_this()));
  }

  void on_read(beast::error_code ec, std::size_t) {
    if (ec) return;  // closed, timed out or too large
    server_->metrics.add_ws_message();
    std::string text = beast::buffers_to_string(buffer_.data());
    // Handled on a worker; the next message is read only after the answer is queued, so a
    // connection's messages keep their order.
    net::post(*server_->workers, [self = shared_from_this(), text = std::move(text)] {
      std::string answer = self->handle(text);
      net::post(self->ws_.get_executor(), [self, answer = std::move(answer)]() mutable {
        self->send(std::move(answer));
        self->do_read();
      });
    });
  }

  std::string handle(const std::string& text) {
    if (too_deep(text)) return error_message(400, "malformed", "a message nests deeper than 64 levels");
    ClientMessage m;  // parsed once: members, and the epoch decoded
    if (!decode_client_message(text, m)) return error_message(400, "malformed", "a message is one JSON object");
    const std::string& type = m.type;
    if (type == "auth") {
      // A new key starts afresh: no attachment or feed of the previous key carries over, and an
      // authenticated connection's auth message takes a token like any other.
      if (principal_)
        if (auto refused = server_->policy.take_token(*principal_)) return error_message(*refused);
      session_id_.clear();
      explain_ = false;
      subscribed_ = false;
      principal_ = authenticate(m.key);
      if (!principal_) return error_message(auth_problem_);
      return "{\"type\":\"ready\",\"role\":" + json_quote(principal_->role) + "}";
    }
    if (!principal_)
      return error_message(
          *server_->policy.refuse_unauthenticated(remote_addr(), "send {\"type\":\"auth\",\"key\":...} first"));
    if (!still_valid()) {  // revoked while the connection was open
      principal_.reset();
      session_id_.clear();
      subscribed_ = false;
      return error_message(401, "invalid_key", "the key is unknown or revoked");
    }
    // Every message of a key takes a token from the bucket its REST requests use.
    if (auto refused = server_->policy.take_token(*principal_)) return error_message(*refused);
    if (type == "subscribe") {
      if (auto refused =
              AccessPolicy::require(*principal_, Access::operator_, "only operator and admin keys may subscribe"))
        return error_message(*refused);
      if (!subscribed_) {
        subscribed_ = true;
        std::lock_guard lock(server_->subscribers_mutex);
        server_->subscribers.remove_if([this](const WsServer::Impl::Subscriber& e) {
          const auto c = e.connection.lock();
          return !c || c.get() == this;  // one entry per connection (a feed dropped by a new auth)
        });
        server_->subscribers.push_back({weak_from_this(), key_hash_});
      }
      return "{\"type\":\"subscribed\"}";
    }
    if (type == "attach") {
      const std::string& id = m.session_id;
      auto rec = server_->storage.session(id);
      if (!rec) return error_message(404, "session_not_found", "no session " + id);
      if (auto refused = AccessPolicy::may_use_session(*principal_, *rec, true)) return error_message(*refused);
      if (rec->state != "open") return error_message(409, "session_closed", "session " + id + " is closed");
      session_id_ = id;
      explain_ = m.explain;
      return "{\"type\":\"attached\",\"session_id\":" + json_quote(id) + "}";
    }
    if (type != "epoch" && !type.empty()) return error_message(400, "malformed", "unknown message type '" + type + "'");
    if (session_id_.empty()) return error_message(409, "not_attached", "attach to a session first");
    if (!m.has_epoch) return error_message(400, "malformed", "epoch: missing");
    if (const auto& e = m.epoch_error)
      return error_message(e->out_of_range ? 422 : 400, e->out_of_range ? "out_of_range" : "malformed", e->text());
    std::vector<EpochInput> inputs{EpochInput{std::move(m.epochs.at(0)), std::move(m.epoch_texts.at(0))}};
    SubmitResult r = server_->sessions.submit(session_id_, inputs, explain_);
    if (auto refused = submit_problem(r)) return error_message(*refused);
    server_->metrics.add_epochs_processed(r.processed);
    server_->metrics.add_epochs_replayed(r.replayed);
    return "{\"type\":\"estimate\",\"session_id\":" + json_quote(session_id_) +
           ",\"replayed\":" + (r.replayed ? "true" : "false") + ",\"estimate\":" + r.estimates.at(0) + "}";
  }

  void do_write() {
    ws_.text(true);
    ws_.async_write(net::buffer(queue_.front()),
                    beast::bind_front_handler(&WsConnection::on_write, shared_from_this()));
  }

  void on_write(beast::error_code ec, std::size_t) {
    if (ec) return;
    queue_.pop_front();
    if (!queue_.empty()) do_write();
  }

  /// Verifies a presented key; keeps its hash so that a revocation reaches open connections.
  std::optional<Principal> authenticate(const std::string& presented) {
    std::optional<Principal> p;
    auth_problem_ = ApiProblem{};
    if (auto refused = server_->policy.authenticate_key(presented, remote_addr(), p)) auth_problem_ = *refused;
    key_hash_ = p ? sha256_hex(presented) : std::string();
    return p;
  }
  /// The peer's address (its failed authentications are limited per address); "" if unknown.
  static std::string address_of(const tcp::socket& socket) {
    beast::error_code ec;
    const auto endpoint = socket.remote_endpoint(ec);
    return ec ? std::string() : endpoint.address().to_string();
  }
  const std::string& remote_addr() const { return remote_addr_; }
  /// The key is still known and not revoked: looked up again for every message, as HTTP does for
  /// every request.
  bool still_valid() {
    auto rec = server_->storage.key_by_hash(key_hash_);
    return rec && !rec->revoked_unix_s;
  }

  std::string remote_addr_;
  websocket::stream<beast::tcp_stream> ws_;
  std::shared_ptr<WsServer::Impl> server_;
  std::string key_hash_;
  ApiProblem auth_problem_;  ///< why the last authenticate() failed
  beast::flat_buffer buffer_;
  http::request<http::string_body> request_;
  std::deque<std::string> queue_;
  std::optional<Principal> principal_;
  std::string session_id_;
  bool explain_ = false;
  std::atomic<bool> subscribed_{false};
};

void WsServer::Impl::do_accept() {
  acceptor.async_accept(net::make_strand(ioc), [self = shared_from_this()](beast::error_code ec, tcp::socket socket) {
    if (ec) {
      if (ec == net::error::operation_aborted) return;
    } else {
      // An answer is one small frame: without TCP_NODELAY, Nagle may hold it until the client's
      // delayed ACK of the previous one (40 ms), as with HTTP (http_server.cpp).
      beast::error_code ignored;
      socket.set_option(tcp::no_delay(true), ignored);
      std::make_shared<WsConnection>(std::move(socket), self)->run();
    }
    if (self->acceptor.is_open()) self->do_accept();
  });
}

WsServer::WsServer(WsServerOptions options, Storage& storage, SessionManager& sessions, Metrics& metrics,
                   AccessPolicy& policy)
    : impl_(std::make_shared<Impl>(std::move(options), storage, sessions, metrics, policy)) {}

WsServer::~WsServer() { stop(); }

int WsServer::bind(std::string& error) {
  beast::error_code ec;
  const auto address = net::ip::make_address(impl_->options.host, ec);
  if (ec) {
    error = "WebSocket: bad address '" + impl_->options.host + "'";
    return -1;
  }
  tcp::endpoint endpoint(address, static_cast<unsigned short>(impl_->options.port));
  impl_->acceptor.open(endpoint.protocol(), ec);
  if (!ec) impl_->acceptor.set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) impl_->acceptor.bind(endpoint, ec);
  if (!ec) impl_->acceptor.listen(net::socket_base::max_listen_connections, ec);
  if (ec) {
    error = "cannot listen (WebSocket) on " + impl_->options.host + ":" + std::to_string(impl_->options.port) + ": " +
            ec.message();
    return -1;
  }
  impl_->port = impl_->acceptor.local_endpoint().port();
  return impl_->port;
}

void WsServer::start() {
  impl_->workers =
      std::make_unique<net::thread_pool>(static_cast<std::size_t>(std::max(1, impl_->options.worker_threads)));
  impl_->do_accept();
  for (int i = 0; i < std::max(1, impl_->options.threads); ++i)
    impl_->threads.emplace_back([impl = impl_] { impl->ioc.run(); });
}

void WsServer::stop() {
  if (!impl_) return;
  net::post(impl_->acceptor.get_executor(), [impl = impl_] {
    beast::error_code ignored;
    impl->acceptor.close(ignored);
  });
  impl_->ioc.stop();
  if (impl_->workers) impl_->workers->join();  // what they post back to the stopped I/O context is dropped
  for (auto& t : impl_->threads)
    if (t.joinable()) t.join();
  impl_->threads.clear();
  {
    std::lock_guard lock(impl_->subscribers_mutex);
    impl_->subscribers.clear();
  }
}

int WsServer::port() const { return impl_->port; }
std::size_t WsServer::connections() const { return impl_->open_connections.load(); }

void WsServer::publish(const std::string& session_id, const std::string& user, const std::string& estimate_json) {
  const std::string msg = "{\"type\":\"live\",\"session_id\":" + json_quote(session_id) +
                          ",\"user\":" + json_quote(user) + ",\"estimate\":" + estimate_json + "}";
  std::lock_guard lock(impl_->subscribers_mutex);
  for (auto it = impl_->subscribers.begin(); it != impl_->subscribers.end();) {
    auto c = it->connection.lock();
    if (c && c->subscribed()) {
      const auto key = impl_->storage.key_by_hash(it->key_hash);  // cached
      if (key && !key->revoked_unix_s) {
        c->send(msg);
        ++it;
        continue;
      }
      c->unsubscribe();  // revoked since it subscribed
    }
    it = impl_->subscribers.erase(it);
  }
}

struct WsClient::Impl {
  net::io_context ioc;
  websocket::stream<tcp::socket> ws{ioc};
  bool open = false;
};

WsClient::WsClient() : impl_(std::make_unique<Impl>()) {}
WsClient::~WsClient() { close(); }

bool WsClient::connect(const std::string& host, int port, const std::string& path, const std::string& bearer,
                       std::string& error) {
  try {
    tcp::resolver resolver(impl_->ioc);
    auto results = resolver.resolve(host, std::to_string(port));
    net::connect(impl_->ws.next_layer(), results.begin(), results.end());
    impl_->ws.next_layer().set_option(tcp::no_delay(true));
    if (!bearer.empty())
      impl_->ws.set_option(websocket::stream_base::decorator(
          [bearer](websocket::request_type& req) { req.set(http::field::authorization, "Bearer " + bearer); }));
    impl_->ws.handshake(host + ":" + std::to_string(port), path);
    impl_->open = true;
    return true;
  } catch (const std::exception& e) {
    error = e.what();
    return false;
  }
}

bool WsClient::send(const std::string& text, std::string& error) {
  beast::error_code ec;
  impl_->ws.text(true);
  impl_->ws.write(net::buffer(text), ec);
  if (ec) error = ec.message();
  return !ec;
}

bool WsClient::receive(std::string& text, double timeout_s, std::string& error) {
  // A blocking read with a deadline: run the async read on the client's own io_context.
  beast::flat_buffer buffer;
  beast::error_code result = net::error::would_block;
  impl_->ws.async_read(buffer, [&](beast::error_code ec, std::size_t) { result = ec; });
  impl_->ioc.restart();
  impl_->ioc.run_for(
      std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(timeout_s)));
  if (result == net::error::would_block) {
    beast::error_code ignored;
    impl_->ws.next_layer().cancel(ignored);
    impl_->ioc.restart();
    impl_->ioc.run();
    error = "timeout";
    impl_->open = false;
    return false;
  }
  if (result) {
    error = result.message();
    return false;
  }
  text = beast::buffers_to_string(buffer.data());
  return true;
}

void WsClient::close() {
  if (!impl_ || !impl_->open) return;
  impl_->open = false;
  beast::error_code ec;
  impl_->ws.close(websocket::close_code::normal, ec);
}

}  // namespace wikaf::app
