// Boost.Beast/Asio behind HttpServer, TLS through tls_stream.hpp (OpenSSL on the socket; asio::ssl
// only for the context's set-up): with ws_client.cpp and tls_stream.cpp the only files that include
// them. See http_server.hpp for the threading model.
#include "server/transport/http_server.hpp"

#include <openssl/ssl.h>

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/write.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/thread_pool.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <list>
#include <limits>
#include <mutex>
#include <optional>
#include <regex>
#include <set>
#include <thread>
#include <type_traits>
#include <unordered_map>

#include "server/transport/proxy_protocol.hpp"
#include "server/transport/static_files.hpp"
#include "server/transport/tls_stream.hpp"

namespace wikaf::app {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
namespace ssl = net::ssl;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;

constexpr std::size_t kHeaderLimitBytes = 8192;    ///< request line and header fields together
constexpr std::size_t kReadChunkBytes = 4096;      ///< the first read after an idle keep-alive wait
constexpr std::size_t kDiscardChunkBytes = 16384;  ///< an over-limit body is read through this and dropped
constexpr double kCloseGraceS = 2.0;               ///< a closing WebSocket's peer gets this long, then the cut
constexpr auto kAcceptPause = std::chrono::milliseconds(100);

Clock::duration seconds(double s) {
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

/// The address as text, IPv4-mapped IPv6 addresses as IPv4.
std::string address_text(const net::ip::address& a) {
  if (a.is_v6() && a.to_v6().is_v4_mapped()) return a.to_v6().to_v4().to_string();
  return a.to_string();
}

struct CompiledRoute {
  std::string method, pattern;
  std::regex regex;
  std::vector<std::string> names;
  HttpHandler handler;
};

struct WsRoute {
  CompiledRoute match;  ///< method "GET", no handler
  WsFactory factory;
};

CompiledRoute compile(const std::string& method, const std::string& pattern, HttpHandler handler) {
  CompiledRoute r{method, pattern, {}, {}, std::move(handler)};
  std::string re;
  for (std::size_t i = 0; i < pattern.size(); ++i) {
    if (pattern[i] == '{') {
      const std::size_t end = pattern.find('}', i);
      r.names.push_back(pattern.substr(i + 1, end - i - 1));
      re += "([^/]+)";
      i = end;
    } else if (std::isalnum(static_cast<unsigned char>(pattern[i])) || pattern[i] == '/' || pattern[i] == '_' ||
               pattern[i] == '-') {
      re.push_back(pattern[i]);
    } else {
      re += std::string("\\") + pattern[i];
    }
  }
  r.regex = std::regex(re);
  return r;
}

/// The answer to a connection over a limit, written before it is closed (plaintext only).
const std::string& overload_answer() {
  static const std::string body =
      "{\"type\":\"about:blank\",\"title\":\"Service Unavailable\",\"status\":503,\"code\":\"too_many_connections\","
      "\"detail\":\"too many connections; try again later\"}";
  static const std::string text =
      "HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/problem+json\r\n"
      "Retry-After: 1\r\nConnection: close\r\nContent-Length: " +
      std::to_string(body.size()) + "\r\n\r\n" + body;
  return text;
}

template <bool Tls>
using StreamOf = std::conditional_t<Tls, tls::TlsStream, beast::tcp_stream>;

}  // namespace

struct HttpServer::Impl {
  HttpServerOptions options;
  std::vector<CompiledRoute> routes;
  std::vector<WsRoute> ws_routes;
  std::function<HttpResponse(const HttpRequest&, int)> fallback;
  std::vector<StaticMount> mounts;
  std::set<std::string> proxy_from;
  std::optional<ssl::context> tls;
  std::unique_ptr<net::thread_pool> pool;
  std::vector<std::thread> threads;
  int port = -1;
  bool started = false, stopped = false;

  std::mutex address_mutex;
  std::unordered_map<std::string, std::size_t> per_address;
  struct Counters {
    std::atomic<std::uint64_t> open{0}, ws_open{0}, refused_max{0}, refused_address{0}, head_timeouts{0},
        body_timeouts{0}, keep_alive_timeouts{0}, accept_paused{0}, tls_failures{0}, proxy_refused{0},
        ws_auth_timeouts{0}, ws_too_slow{0}, refused_overloaded{0};
    std::atomic<std::int64_t> last_fd_log_ns{0};
  } counters;
  std::atomic<std::size_t> pending_bytes{0};  ///< request bodies waiting for or in a handler

  std::unique_ptr<net::io_context> ioc = std::make_unique<net::io_context>();
  struct Listener {
    tcp::acceptor acceptor;
    net::steady_timer pause;
    explicit Listener(net::io_context& ioc) : acceptor(ioc), pause(ioc) {}
  };
  std::vector<std::unique_ptr<Listener>> listeners;

  ~Impl() {
    listeners.clear();
    ioc.reset();  // destroys what still waits in it (connections) while the members above live
  }

  /// A connection's place in the limits: counted in total from the accept, per address once the
  /// address is known (after a PROXY header).
  class Ticket {
   public:
    explicit Ticket(Impl& core) : core_(core) { ++core_.counters.open; }
    ~Ticket() {
      if (!address_.empty()) {
        std::lock_guard lock(core_.address_mutex);
        if (auto it = core_.per_address.find(address_); it != core_.per_address.end() && --it->second == 0)
          core_.per_address.erase(it);
      }
      --core_.counters.open;
    }
    Ticket(const Ticket&) = delete;
    Ticket& operator=(const Ticket&) = delete;
    /// False if the address already has its limit of connections.
    bool admit(const std::string& address) {
      std::lock_guard lock(core_.address_mutex);
      std::size_t& n = core_.per_address[address];
      if (n >= core_.options.max_connections_per_address) {
        if (n == 0) core_.per_address.erase(address);
        return false;
      }
      ++n;
      address_ = address;
      return true;
    }

   private:
    Impl& core_;
    std::string address_;
  };

  HttpResponse refusal(const HttpRequest& req, int status) const {
    if (fallback) return fallback(req, status);
    return HttpResponse{status, "text/plain", "error " + std::to_string(status), {}};
  }
  HttpResponse respond(HttpRequest& req) const;
  const WsRoute* ws_route(const std::string& path, std::map<std::string, std::string>& params) const;
  void log(const std::string& event, const std::string& detail) const {
    if (options.log) options.log(event, detail);
  }
  void accept(Listener& l);
  void on_accepted(tcp::socket socket);
  void note_fd_limit(const beast::error_code& ec);
  std::string setup_tls();
  int listen_on(const std::string& host, int port, std::string& error);
};

HttpResponse HttpServer::Impl::respond(HttpRequest& req) const {
  std::smatch m;
  std::vector<std::string> allowed;
  for (const CompiledRoute& r : routes) {
    if (!std::regex_match(req.path, m, r.regex)) continue;
    if (r.method != req.method && !(r.method == "GET" && req.method == "HEAD")) {
      allowed.push_back(r.method);
      continue;
    }
    req.route = r.pattern;
    for (std::size_t i = 0; i < r.names.size(); ++i) req.params[r.names[i]] = m[i + 1].str();
    return r.handler(req);
  }
  if (allowed.empty() && (req.method == "GET" || req.method == "HEAD")) {
    for (const StaticMount& mount : mounts) {
      if (req.path + "/" == mount.prefix) return HttpResponse{301, "text/plain", "moved", {{"Location", mount.prefix}}};
      if (req.path.rfind(mount.prefix, 0) != 0) continue;
      if (auto res = serve_static(mount, req.path)) return *res;
    }
  }
  if (allowed.empty()) return refusal(req, 404);
  std::string allow;
  for (const auto& a : allowed) allow += (allow.empty() ? "" : ", ") + a;
  HttpResponse res = refusal(req, 405);
  res.headers.emplace_back("Allow", allow);
  return res;
}

const WsRoute* HttpServer::Impl::ws_route(const std::string& path, std::map<std::string, std::string>& params) const {
  std::smatch m;
  for (const WsRoute& r : ws_routes) {
    if (!std::regex_match(path, m, r.match.regex)) continue;
    for (std::size_t i = 0; i < r.match.names.size(); ++i) params[r.match.names[i]] = m[i + 1].str();
    return &r;
  }
  return nullptr;
}

namespace {

using Impl = HttpServer::Impl;
using Ticket = HttpServer::Impl::Ticket;

/// The request target split into the decoded path and the query.
void split_target(std::string_view target, HttpRequest& out) {
  const std::size_t q = target.find('?');
  out.path = url_decode(std::string(target.substr(0, q)), false);
  if (q != std::string_view::npos) out.query = parse_query(std::string(target.substr(q + 1)));
}

template <bool Tls>
class WsSession : public WsConnection, public std::enable_shared_from_this<WsSession<Tls>> {
 public:
  WsSession(Impl& core, StreamOf<Tls>&& stream, http::request<http::string_body> request,
            std::unique_ptr<Ticket> ticket, std::string remote)
      : core_(core),
        ws_(std::move(stream)),
        request_(std::move(request)),
        ticket_(std::move(ticket)),
        remote_(std::move(remote)),
        auth_timer_(ws_.get_executor()),
        kill_timer_(ws_.get_executor()) {
    ++core_.counters.ws_open;
  }
  ~WsSession() override { --core_.counters.ws_open; }

  /// Asks the factory (on a handler thread), then accepts or refuses.
  void start(WsUpgradeRequest upgrade, const WsFactory* factory) {
    auto self = this->shared_from_this();
    net::post(*core_.pool, [self, upgrade = std::move(upgrade), factory] {
      WsAccept accepted;
      try {
        accepted = (*factory)(upgrade, self);
      } catch (const std::exception&) {
        accepted.refusal = self->core_.refusal(HttpRequest{}, 500);
      }
      net::post(self->ws_.get_executor(),
                [self, accepted = std::move(accepted)]() mutable { self->on_factory(std::move(accepted)); });
    });
  }

  void send(std::string text) override {
    net::post(ws_.get_executor(), [self = this->shared_from_this(), text = std::move(text)]() mutable {
      if (self->closing_ || self->ended_) return;
      self->queued_bytes_ += text.size();
      if (self->queued_bytes_ > self->core_.options.max_ws_queue_bytes) {
        ++self->core_.counters.ws_too_slow;
        self->start_close(static_cast<int>(websocket::close_code::policy_error), "too slow");
        return;
      }
      self->queue_.push_back(std::move(text));
      if (self->accepted_ && !self->writing_) self->do_write();
    });
  }
  void close(int code, const std::string& reason) override {
    net::post(ws_.get_executor(), [self = this->shared_from_this(), code, reason] { self->start_close(code, reason); });
  }
  const std::string& remote_addr() const override { return remote_; }
  void mark_authenticated() override {
    authenticated_ = true;
    net::post(ws_.get_executor(), [self = this->shared_from_this()] { self->auth_timer_.cancel(); });
  }

 private:
  void on_factory(WsAccept accepted) {
    if (accepted.refusal) return refuse(std::move(*accepted.refusal));
    handler_ = std::move(accepted.handler);
    websocket::stream_base::timeout t = websocket::stream_base::timeout::suggested(beast::role_type::server);
    t.handshake_timeout = seconds(core_.options.head_timeout_s);
    t.idle_timeout = seconds(core_.options.ws_idle_timeout_s);
    ws_.set_option(t);
    ws_.read_message_max(core_.options.max_ws_message_bytes);
    if (!core_.options.response_headers.empty())
      ws_.set_option(
          websocket::stream_base::decorator([h = core_.options.response_headers](websocket::response_type& r) {
            for (const auto& [k, v] : h) r.insert(k, v);
          }));
    ws_.async_accept(request_, [self = this->shared_from_this()](beast::error_code ec) { self->on_accept(ec); });
  }

  void refuse(HttpResponse answer) {
    auto res = std::make_shared<http::response<http::string_body>>(static_cast<http::status>(answer.status), 11);
    res->set(http::field::content_type, answer.content_type);
    for (const auto& [k, v] : answer.headers) res->insert(k, v);
    for (const auto& [k, v] : core_.options.response_headers) res->insert(k, v);
    res->body() = std::move(answer.body);
    res->keep_alive(false);
    res->prepare_payload();
    beast::get_lowest_layer(ws_).expires_after(seconds(core_.options.write_timeout_s));
    http::async_write(ws_.next_layer(), *res, [self = this->shared_from_this(), res](beast::error_code, std::size_t) {
      beast::error_code ignored;
      beast::get_lowest_layer(self->ws_).socket().shutdown(tcp::socket::shutdown_send, ignored);
      self->end();
    });
  }

  void on_accept(beast::error_code ec) {
    // The upgrade request is not read again: its fields go now, not with the connection.
    request_ = {};
    if (ec) return end();
    accepted_ = true;
    if (!authenticated_) {
      auth_timer_.expires_after(seconds(core_.options.ws_auth_timeout_s));
      auth_timer_.async_wait([self = this->shared_from_this()](beast::error_code ec) {
        if (ec || self->authenticated_ || self->closing_ || self->ended_) return;
        ++self->core_.counters.ws_auth_timeouts;
        self->start_close(static_cast<int>(websocket::close_code::policy_error), "authentication timeout");
      });
    }
    if (!queue_.empty() && !closing_) do_write();
    do_read();
  }

  void do_read() {
    ws_.async_read(buffer_, [self = this->shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) return self->end();
      std::string text = beast::buffers_to_string(self->buffer_.data());
      // An idle connection keeps no message buffer (a message's worth, 1-2 KB, per session).
      self->buffer_.clear();
      self->buffer_.shrink_to_fit();
      // Handled on a handler thread; the next message is read only after it returns, so a
      // connection's messages keep their order.
      net::post(*self->core_.pool, [self, text = std::move(text)] {
        try {
          self->handler_->on_message(text);
        } catch (const std::exception&) {
          self->close(static_cast<int>(websocket::close_code::internal_error), "internal error");
        }
        net::post(self->ws_.get_executor(), [self] { self->do_read(); });
      });
    });
  }

  void do_write() {
    writing_ = true;
    ws_.text(true);
    ws_.async_write(net::buffer(queue_.front()), [self = this->shared_from_this()](beast::error_code ec, std::size_t) {
      self->writing_ = false;
      self->queued_bytes_ -= self->queue_.front().size();  // start_close keeps the message being written
      self->queue_.pop_front();
      if (ec) return;  // the read fails too and ends the connection
      if (!self->queue_.empty() && !self->closing_) self->do_write();
    });
  }

  void start_close(int code, const std::string& reason) {
    if (closing_ || ended_) return;
    closing_ = true;
    // What is not sent yet is dropped, but not the message being written: the write in flight
    // still reads its buffer, and its completion pops it.
    queue_.erase(writing_ ? std::next(queue_.begin()) : queue_.begin(), queue_.end());
    queued_bytes_ = queue_.empty() ? 0 : queue_.front().size();
    // A peer that reads nothing never lets the close frame out: cut the TCP connection after a grace.
    kill_timer_.expires_after(seconds(kCloseGraceS));
    kill_timer_.async_wait([self = this->shared_from_this()](beast::error_code ec) {
      if (ec) return;
      beast::error_code ignored;
      beast::get_lowest_layer(self->ws_).socket().close(ignored);
    });
    if (!accepted_) return;
    ws_.async_close(websocket::close_reason(static_cast<websocket::close_code>(code), reason),
                    [self = this->shared_from_this()](beast::error_code) {
                      // Closed both ways (with TLS, close_notify sent): the socket goes now, not
                      // at the grace's end.
                      self->kill_timer_.cancel();
                      beast::error_code ignored;
                      beast::get_lowest_layer(self->ws_).socket().close(ignored);
                    });
  }

  void end() {
    if (ended_) return;
    ended_ = true;
    auth_timer_.cancel();
    if (auto h = std::move(handler_)) h->on_close();
  }

  Impl& core_;
  websocket::stream<StreamOf<Tls>> ws_;
  http::request<http::string_body> request_;
  std::unique_ptr<Ticket> ticket_;
  std::string remote_;
  net::steady_timer auth_timer_, kill_timer_;
  std::shared_ptr<WsHandler> handler_;
  beast::flat_buffer buffer_;
  std::list<std::string> queue_;  ///< not a deque: an empty deque holds a 512-byte block
  std::size_t queued_bytes_ = 0;
  bool writing_ = false, accepted_ = false, closing_ = false, ended_ = false;
  std::atomic<bool> authenticated_{false};
};

template <bool Tls>
class HttpConnection : public std::enable_shared_from_this<HttpConnection<Tls>> {
 public:
  using Stream = StreamOf<Tls>;
  HttpConnection(Impl& core, tcp::socket socket, std::unique_ptr<Ticket> ticket, std::string remote, bool proxied)
      : core_(core),
        stream_(make_stream(std::move(socket), core)),
        ticket_(std::move(ticket)),
        remote_(std::move(remote)),
        expect_proxy_(proxied) {}

  void run() {
    head_start_ = Clock::now();
    expire_at(head_start_ + seconds(core_.options.head_timeout_s));
    if (expect_proxy_)
      read_proxy();
    else
      admitted();
  }

 private:
  static Stream make_stream(tcp::socket socket, Impl& core) {
    if constexpr (Tls)
      return Stream(std::move(socket), core.tls->native_handle());
    else
      return Stream(std::move(socket));
  }
  beast::tcp_stream& tcp() { return beast::get_lowest_layer(stream_); }
  std::shared_ptr<HttpConnection> self() { return this->shared_from_this(); }

  void cut() {
    beast::error_code ignored;
    tcp().socket().shutdown(tcp::socket::shutdown_both, ignored);
    tcp().close();
  }
  /// Counts a read that ended at its deadline (Beast reports it as a timeout, or as the error of
  /// the operation the expiry cancelled).
  void count_timeout(const beast::error_code& ec, std::atomic<std::uint64_t>& counter) {
    if (ec == beast::error::timeout || Clock::now() >= deadline_) ++counter;
  }
  void expire_at(Clock::time_point t) {
    deadline_ = t;
    tcp().expires_at(t);
  }

  // PROXY v2: the fixed 16 bytes, then the address block, read exactly (nothing after them).
  void read_proxy() {
    proxy_.resize(kProxyV2FixedBytes);
    net::async_read(tcp(), net::buffer(proxy_), [s = self()](beast::error_code ec, std::size_t) {
      if (ec) return s->count_timeout(ec, s->core_.counters.head_timeouts), s->cut();
      const std::size_t total = proxy_v2_length(s->proxy_);
      if (total == 0) return ++s->core_.counters.proxy_refused, s->cut();
      s->proxy_.resize(total);
      net::async_read(s->tcp(), net::buffer(s->proxy_.data() + kProxyV2FixedBytes, total - kProxyV2FixedBytes),
                      [s](beast::error_code ec, std::size_t) { s->on_proxy_block(ec); });
    });
  }
  void on_proxy_block(beast::error_code ec) {
    if (ec) return count_timeout(ec, core_.counters.head_timeouts), cut();
    ProxyHeader header;
    std::size_t consumed = 0;
    if (parse_proxy_v2(proxy_, header, consumed) != ProxyParse::ok) return ++core_.counters.proxy_refused, cut();
    if (!header.local) remote_ = header.source_addr;
    proxy_.clear();
    proxy_.shrink_to_fit();
    admitted();
  }

  void admitted() {
    if (!ticket_->admit(remote_)) {
      ++core_.counters.refused_address;
      if constexpr (!Tls) {
        beast::error_code ignored;
        tcp().socket().non_blocking(true, ignored);
        tcp().socket().send(net::buffer(overload_answer()), 0, ignored);
      }
      return cut();
    }
    if constexpr (Tls) {
      stream_.async_handshake([s = self()](beast::error_code ec) {
        if (ec) {
          ++s->core_.counters.tls_failures;
          s->count_timeout(ec, s->core_.counters.head_timeouts);
          return s->cut();
        }
        s->read_head();
      });
    } else {
      read_head();
    }
  }

  /// After an answer: the keep-alive wait for the first byte, then the head's own deadline.
  void wait_next() {
    if (buffer_.size() > 0) return start_head();
    expire_at(Clock::now() + seconds(core_.options.keep_alive_timeout_s));
    stream_.async_read_some(buffer_.prepare(kReadChunkBytes), [s = self()](beast::error_code ec, std::size_t n) {
      if (ec) return s->count_timeout(ec, s->core_.counters.keep_alive_timeouts), s->cut();
      s->buffer_.commit(n);
      s->start_head();
    });
  }
  void start_head() {
    head_start_ = Clock::now();
    expire_at(head_start_ + seconds(core_.options.head_timeout_s));
    read_head();
  }
  void read_head() {
    parser_.emplace();
    parser_->header_limit(kHeaderLimitBytes);
    // The Content-Length is judged after the head (413, or read and dropped). Not boost::none: Boost
    // 1.74 compares the length with the optional, and any length is greater than none.
    parser_->body_limit(std::numeric_limits<std::uint64_t>::max());
    http::async_read_header(stream_, buffer_, *parser_,
                            [s = self()](beast::error_code ec, std::size_t) { s->on_head(ec); });
  }

  /// The status for a head the parser refused: 414 if the request line alone is over the limit.
  /// The parser consumes a complete request line, so the buffer then begins with a header field
  /// ("Name: ..."); a request line has its first space before any colon.
  int parse_error_status(const beast::error_code& ec) const {
    if (ec != http::error::header_limit) return 400;
    const std::string_view seen(static_cast<const char*>(buffer_.data().data()), buffer_.size());
    const std::size_t space = seen.find(' '), colon = seen.find(':');
    const bool request_line = space != std::string_view::npos && (colon == std::string_view::npos || space < colon);
    return request_line && seen.find("\r\n") == std::string_view::npos ? 414 : 400;
  }

  void on_head(beast::error_code ec) {
    if (ec) {
      if (ec.category() != http::make_error_code(http::error::end_of_stream).category() ||
          ec == http::error::end_of_stream || ec == http::error::partial_message)
        return count_timeout(ec, core_.counters.head_timeouts), cut();
      return answer_and_close(parse_error_status(ec));
    }
    auto& req = parser_->get();
    if (req.version() != 10 && req.version() != 11) return answer_and_close(400);
    if (req.method() == http::verb::unknown) return answer_and_close(400);
    const auto lengths = req.count(http::field::content_length);
    if (lengths > 1 || (lengths == 1 && req[http::field::content_length].find(',') != beast::string_view::npos))
      return answer_and_close(400);  // a duplicate Content-Length, even with the same value
    if (req.count(http::field::transfer_encoding) > 0) return answer_and_close(411);
    if (websocket::is_upgrade(req) ? upgrade() : ws_path()) return;
    const std::uint64_t n = parser_->content_length().value_or(0);
    if (n > core_.options.max_body_bytes) {
      if (n / 2 > core_.options.max_body_bytes) return answer_and_close(413);
      return discard_body(n);  // read and dropped, so that a client still writing reads its 413
    }
    if (parser_->is_done()) return dispatch();
    expire_at(head_start_ +
              seconds(core_.options.head_timeout_s + static_cast<double>(n) / core_.options.body_min_rate_bytes_per_s));
    if (lower(std::string(req[http::field::expect])) == "100-continue") return send_continue();
    read_body();
  }

  void read_body() {
    http::async_read(stream_, buffer_, *parser_, [s = self()](beast::error_code ec, std::size_t) {
      if (ec) return s->count_timeout(ec, s->core_.counters.body_timeouts), s->cut();
      s->dispatch();
    });
  }

  /// "100 Continue", then the body. Written asynchronously under the body's deadline: a client that
  /// reads nothing (its socket buffer full of earlier answers) must not block an I/O thread.
  void send_continue() {
    static const std::string kContinue = "HTTP/1.1 100 Continue\r\n\r\n";
    net::async_write(stream_, net::buffer(kContinue), [s = self()](beast::error_code ec, std::size_t) {
      if (ec) return s->count_timeout(ec, s->core_.counters.body_timeouts), s->cut();
      s->read_body();
    });
  }

  void discard_body(std::uint64_t n) {
    expire_at(head_start_ +
              seconds(core_.options.head_timeout_s + static_cast<double>(n) / core_.options.body_min_rate_bytes_per_s));
    discard_.emplace(std::move(*parser_));
    discard_->body_limit(n);
    scratch_.resize(kDiscardChunkBytes);
    read_discarded();
  }
  void read_discarded() {
    discard_->get().body().data = scratch_.data();
    discard_->get().body().size = scratch_.size();
    http::async_read_some(stream_, buffer_, *discard_, [s = self()](beast::error_code ec, std::size_t) {
      if (ec == http::error::need_buffer) ec = {};
      if (ec) return s->count_timeout(ec, s->core_.counters.body_timeouts), s->cut();
      if (!s->discard_->is_done()) return s->read_discarded();
      s->answer_and_close(413);
    });
  }

  HttpRequest request_head() const {
    HttpRequest r;
    if (!parser_ || !parser_->is_header_done()) return r;
    const auto& in = parser_->get();
    r.method = std::string(in.method_string());
    split_target(std::string_view(in.target().data(), in.target().size()), r);
    for (const auto& f : in) r.headers.emplace(lower(std::string(f.name_string())), std::string(f.value()));
    r.remote_addr = remote_;
    return r;
  }

  void dispatch() {
    tcp().expires_never();
    HttpRequest req = request_head();
    req.body = std::move(parser_->get().body());
    keep_alive_ = parser_->get().keep_alive();
    head_only_ = parser_->get().method() == http::verb::head;
    parser_.reset();
    // Backpressure: when the handlers are behind (they wait for the storage writer), bodies pile
    // up here; past the bound a request is refused at once, and its client retries later.
    const std::size_t cost = req.body.size() + 1024;  // a head's worth for every request
    if (core_.pending_bytes.fetch_add(cost) + cost > core_.options.max_pending_bytes) {
      core_.pending_bytes -= cost;
      ++core_.counters.refused_overloaded;
      HttpResponse res = core_.refusal(req, 503);
      res.headers.emplace_back("Retry-After", "1");
      write(std::move(res), false);
      return;
    }
    net::post(*core_.pool, [s = self(), req = std::move(req), cost]() mutable {
      HttpResponse res;
      try {
        res = s->core_.respond(req);
      } catch (const std::exception&) {
        res = s->core_.refusal(req, 500);
      }
      s->core_.pending_bytes -= cost;
      net::post(s->stream_.get_executor(), [s, res = std::move(res)]() mutable { s->write(std::move(res), false); });
    });
  }

  void answer_and_close(int status) {
    HttpRequest req = request_head();
    parser_.reset();
    discard_.reset();
    head_only_ = false;
    write(core_.refusal(req, status), true);
  }

  void write(HttpResponse res, bool close) {
    ++requests_;
    response_.emplace(static_cast<http::status>(res.status), 11);
    // A 204 (and a 304) has no body, hence no content type; neither has an answer that names none.
    const bool bodiless = res.status == 204 || res.status == 304;
    if (bodiless) res.body.clear();
    if (!bodiless && !res.content_type.empty()) response_->set(http::field::content_type, res.content_type);
    for (const auto& [k, v] : res.headers) response_->insert(k, v);
    for (const auto& [k, v] : core_.options.response_headers) response_->insert(k, v);
    const bool keep = !close && keep_alive_ && requests_ < core_.options.keep_alive_max_count;
    response_->keep_alive(keep);
    if (head_only_) {
      response_->content_length(res.body.size());
    } else {
      response_->body() = std::move(res.body);
      response_->prepare_payload();
    }
    tcp().expires_after(seconds(core_.options.write_timeout_s));
    http::async_write(stream_, *response_, [s = self(), keep](beast::error_code ec, std::size_t) {
      s->response_.reset();
      if (ec) return s->cut();
      if (!keep) return s->finish();
      s->wait_next();
    });
  }

  /// The last answer is out: TLS says close_notify, TCP shuts its sending side down.
  void finish() {
    if constexpr (Tls) {
      tcp().expires_after(seconds(kCloseGraceS));
      stream_.async_shutdown([s = self()](beast::error_code) { s->cut(); });
    } else {
      beast::error_code ignored;
      tcp().socket().shutdown(tcp::socket::shutdown_send, ignored);
    }
  }

  /// A WebSocket route's path without an Upgrade: refused (400); false for any other path.
  bool ws_path() {
    std::map<std::string, std::string> params;
    if (!core_.ws_route(request_head().path, params)) return false;
    answer_and_close(400);
    return true;
  }

  /// Hands the connection to a WebSocket route's session; false if no route matches the path.
  bool upgrade() {
    WsUpgradeRequest up;
    HttpRequest head = request_head();
    const WsRoute* route = core_.ws_route(head.path, up.params);
    if (!route) return false;
    up.path = std::move(head.path);
    up.route = route->match.pattern;
    up.query = std::move(head.query);
    up.headers = std::move(head.headers);
    up.remote_addr = remote_;
    up.target = std::string(parser_->get().target());
    tcp().expires_never();
    auto session =
        std::make_shared<WsSession<Tls>>(core_, std::move(stream_), parser_->release(), std::move(ticket_), remote_);
    session->start(std::move(up), &route->factory);
    return true;
  }

  Impl& core_;
  Stream stream_;
  std::unique_ptr<Ticket> ticket_;
  std::string remote_;
  bool expect_proxy_ = false;
  std::string proxy_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  std::optional<http::request_parser<http::buffer_body>> discard_;
  std::string scratch_;
  std::optional<http::response<http::string_body>> response_;
  Clock::time_point head_start_, deadline_ = Clock::time_point::max();
  int requests_ = 0;
  bool keep_alive_ = false, head_only_ = false;
};

}  // namespace

void HttpServer::Impl::note_fd_limit(const beast::error_code& ec) {
  ++counters.accept_paused;
  const std::int64_t now_ns =
      std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count();
  std::int64_t last = counters.last_fd_log_ns.load();
  if (now_ns - last >= 1'000'000'000 && counters.last_fd_log_ns.compare_exchange_strong(last, now_ns))
    log("accept_paused", "open-file limit reached (" + ec.message() + "): accepting paused for 100 ms");
}

void HttpServer::Impl::accept(Listener& l) {
  l.acceptor.async_accept(net::make_strand(*ioc), [this, &l](beast::error_code ec, tcp::socket socket) {
    if (ec == net::error::operation_aborted || !l.acceptor.is_open()) return;
    if (ec == net::error::no_descriptors || ec == boost::system::errc::too_many_files_open_in_system ||
        ec == net::error::no_buffer_space || ec == net::error::no_memory) {
      // The pending connection stays in the backlog and the listener stays readable: accepting
      // again at once would spin. Pause instead.
      note_fd_limit(ec);
      l.pause.expires_after(kAcceptPause);
      l.pause.async_wait([this, &l](beast::error_code ec) {
        if (!ec) accept(l);
      });
      return;
    }
    if (!ec) on_accepted(std::move(socket));
    accept(l);
  });
}

void HttpServer::Impl::on_accepted(tcp::socket socket) {
  beast::error_code ec;
  // An answer's head and body may go out in separate writes: without TCP_NODELAY the second waits
  // for the client's delayed ACK (40 ms on Linux).
  socket.set_option(tcp::no_delay(true), ec);
  const auto peer = socket.remote_endpoint(ec);
  if (ec) return;
  if (counters.open.load() >= options.max_connections) {
    ++counters.refused_max;
    if (!tls) {
      socket.non_blocking(true, ec);
      socket.send(net::buffer(overload_answer()), 0, ec);
    }
    socket.close(ec);
    return;
  }
  std::string remote = address_text(peer.address());
  const bool proxied = proxy_from.count(remote) > 0;
  auto ticket = std::make_unique<Ticket>(*this);
  if (tls)
    std::make_shared<HttpConnection<true>>(*this, std::move(socket), std::move(ticket), std::move(remote), proxied)
        ->run();
  else
    std::make_shared<HttpConnection<false>>(*this, std::move(socket), std::move(ticket), std::move(remote), proxied)
        ->run();
}

std::string HttpServer::Impl::setup_tls() {
  if (options.tls_cert_file.empty() && options.tls_key_file.empty()) return "";
  if (options.tls_cert_file.empty() || options.tls_key_file.empty()) return "TLS needs both a certificate and a key";
  try {
    tls.emplace(ssl::context::tls_server);
    tls->set_options(ssl::context::default_workarounds | ssl::context::no_sslv2 | ssl::context::no_sslv3 |
                     ssl::context::no_tlsv1 | ssl::context::no_tlsv1_1 | ssl::context::single_dh_use);
    SSL_CTX* ctx = tls->native_handle();
    SSL_CTX_set_min_proto_version(ctx, TLS1_2_VERSION);
    // Without it OpenSSL keeps about 2 x 17 KB of record buffers per idle connection.
    SSL_CTX_set_mode(ctx, SSL_MODE_RELEASE_BUFFERS);
    // No renegotiation (TLS 1.2; TLS 1.3 has none): tls_stream.hpp waits for the peer's records
    // in reads and handshakes only, and a peer asking for one gets OpenSSL's refusal.
    SSL_CTX_set_options(ctx, SSL_OP_NO_RENEGOTIATION);
    tls->use_certificate_chain_file(options.tls_cert_file);
    tls->use_private_key_file(options.tls_key_file, ssl::context::pem);
    if (SSL_CTX_check_private_key(ctx) != 1) throw std::runtime_error("the key does not match the certificate");
  } catch (const std::exception& e) {
    tls.reset();
    return "TLS: " + options.tls_cert_file + ", " + options.tls_key_file + ": " + e.what();
  }
  return "";
}

int HttpServer::Impl::listen_on(const std::string& host, int listen_port, std::string& error) {
  beast::error_code ec;
  tcp::resolver resolver(*ioc);
  const auto results = resolver.resolve(host, std::to_string(listen_port), tcp::resolver::passive, ec);
  if (ec || results.empty()) {
    error = "cannot listen on " + host + ":" + std::to_string(listen_port) + ": bad address";
    return -1;
  }
  const tcp::endpoint endpoint = results.begin()->endpoint();
  auto l = std::make_unique<Listener>(*ioc);
  l->acceptor.open(endpoint.protocol(), ec);
  if (!ec) l->acceptor.set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) l->acceptor.bind(endpoint, ec);
  if (!ec) l->acceptor.listen(std::max(1, options.listen_backlog), ec);
  if (ec) {
    error = "cannot listen on " + host + ":" + std::to_string(listen_port) + ": " + ec.message();
    return -1;
  }
  const int bound = l->acceptor.local_endpoint().port();
  listeners.push_back(std::move(l));
  return bound;
}

HttpServer::HttpServer(HttpServerOptions options) : impl_(std::make_shared<Impl>()) {
  impl_->options = std::move(options);
  for (const std::string& a : impl_->options.proxy_protocol_from) {
    beast::error_code ec;
    const auto address = net::ip::make_address(a, ec);
    impl_->proxy_from.insert(ec ? a : address_text(address));
  }
}

HttpServer::~HttpServer() { stop(); }

void HttpServer::route(const std::string& method, const std::string& pattern, HttpHandler handler) {
  impl_->routes.push_back(compile(method, pattern, std::move(handler)));
}

void HttpServer::websocket(const std::string& pattern, WsFactory factory) {
  impl_->ws_routes.push_back(WsRoute{compile("GET", pattern, nullptr), std::move(factory)});
}

void HttpServer::set_fallback(std::function<HttpResponse(const HttpRequest&, int)> fallback) {
  impl_->fallback = std::move(fallback);
}

void HttpServer::mount_static(const std::string& prefix, const std::string& dir,
                              std::map<std::string, HttpResponse> generated) {
  std::error_code ec;
  auto root = std::filesystem::canonical(dir, ec);
  if (ec) root = std::filesystem::path(dir);
  impl_->mounts.push_back(
      StaticMount{prefix.empty() || prefix.back() != '/' ? prefix + "/" : prefix, root, std::move(generated)});
}

int HttpServer::bind(std::string& error) {
  if (const std::string e = impl_->setup_tls(); !e.empty()) {
    error = e;
    return -1;
  }
  impl_->port = impl_->listen_on(impl_->options.host, impl_->options.port, error);
  return impl_->port;
}

int HttpServer::bind_also(const std::string& host, int port, std::string& error) {
  return impl_->listen_on(host, port, error);
}

void HttpServer::start() {
  if (impl_->started || impl_->listeners.empty()) return;
  impl_->started = true;
  impl_->pool = std::make_unique<net::thread_pool>(static_cast<std::size_t>(std::max(1, impl_->options.threads)));
  for (auto& l : impl_->listeners) impl_->accept(*l);
  for (int i = 0; i < std::max(1, impl_->options.io_threads); ++i)
    impl_->threads.emplace_back([impl = impl_] { impl->ioc->run(); });
}

void HttpServer::run() {
  start();
  for (auto& t : impl_->threads)
    if (t.joinable()) t.join();
}

void HttpServer::stop() {
  if (!impl_ || impl_->stopped) return;
  impl_->stopped = true;
  net::post(*impl_->ioc, [impl = impl_.get()] {
    for (auto& l : impl->listeners) {
      beast::error_code ignored;
      l->acceptor.close(ignored);
      l->pause.cancel();
    }
  });
  impl_->ioc->stop();
  for (auto& t : impl_->threads)
    if (t.joinable() && t.get_id() != std::this_thread::get_id()) t.join();
  if (impl_->pool) impl_->pool->join();  // what the handlers post back to the stopped context is dropped
}

int HttpServer::port() const { return impl_->port; }
bool HttpServer::tls() const { return impl_->tls.has_value(); }

TransportStats HttpServer::stats() const {
  const auto& c = impl_->counters;
  TransportStats s;
  s.connections_open = c.open.load();
  s.websockets_open = c.ws_open.load();
  s.refused_max_connections = c.refused_max.load();
  s.refused_per_address = c.refused_address.load();
  s.head_timeouts = c.head_timeouts.load();
  s.body_timeouts = c.body_timeouts.load();
  s.keep_alive_timeouts = c.keep_alive_timeouts.load();
  s.accept_paused_fd_limit = c.accept_paused.load();
  s.tls_handshake_failures = c.tls_failures.load();
  s.proxy_header_refused = c.proxy_refused.load();
  s.ws_auth_timeouts = c.ws_auth_timeouts.load();
  s.ws_too_slow = c.ws_too_slow.load();
  s.refused_overloaded = c.refused_overloaded.load();
  s.pending_bytes = impl_->pending_bytes.load();
  return s;
}

std::vector<std::pair<std::string, std::string>> HttpServer::routes() const {
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& r : impl_->routes) out.emplace_back(r.method, r.pattern);
  return out;
}

}  // namespace wikaf::app
