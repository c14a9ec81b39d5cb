// Front-door benchmark (issue 18): a load client of ours (Boost.Asio, one io_context thread, epoll)
// against the real `wikaf serve` binary, which it starts on 127.0.0.1:0 with a temporary database
// (the default prefilter, the knowledge base, unless --prefilter says otherwise; rate limit lifted):
//   1. 1,000 idle TCP connections (nothing sent) and 100 trickling ones (one byte of a request head
//      per second), without a key, from 127.0.0.2..127.0.0.9; meanwhile one well-behaved client on
//      127.0.0.1 posts one epoch every 20 ms over keep-alive HTTP (its own session), and one
//      WebSocket client does the same: their latency over the window, and how many attacker
//      connections were still open at its end;
//   2. 2,000 keep-alive HTTP clients (127.0.0.2..127.0.0.9), each with its own session, each posting
//      one epoch a second, spread evenly over the second: latency, answers/s, errors.
// A latency is from the request's scheduled send time to its answer, so a stalled connection counts
// the whole stall (no coordinated omission). The WebSocket goes to GET /v1/ws on the HTTP port if
// the service upgrades there, else to its --ws-port; the attackers are spread over every port the
// clients use. It prints rows of the table of scripts/bench.sh and asserts nothing.
//
// Usage: wikaf_bench_edge [--seconds S] [--prefilter NAME] [--skip-attack] [--skip-fleet] [--clients N]
// The project's headers (Eigen) come before httplib.h, whose <resolv.h> defines the macro _res.
#include "bench_walk.hpp"
#include "server/codec/json_codec.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <httplib.h>

extern char** environ;

namespace {

using namespace wikaf;
using bench::fmt;
using bench::percentile;
using bench::row;
using bench::verdict;
using Clock = std::chrono::steady_clock;
namespace net = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = net::ip::tcp;

constexpr const char* kAdminKey = "wk_bench_admin_key_0123456789abcdef";
constexpr int kAttackerAddresses = 8;  // 127.0.0.2 .. 127.0.0.9

Clock::duration secs(double s) { return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s)); }
double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

/// `wikaf serve` as a child process; stdout is read for its ports, stderr goes to the log.
class Service {
 public:
  Service(const std::vector<std::string>& extra, const std::string& dir) {
    std::vector<std::string> args = {
        WIKAF_BINARY, "serve",          "--exit-with-parent", "--listen",   "127.0.0.1:0",  "--ws-port",  "0",
        "--db",       dir + "/edge.db", "--rate-per-s",       "1000000000", "--rate-burst", "1000000000", "--log-level",
        "warn"};
    args.insert(args.end(), extra.begin(), extra.end());
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    std::vector<std::string> env_text = {std::string("WIKAF_ADMIN_KEY=") + kAdminKey};
    for (char** e = environ; *e; ++e)
      if (std::strncmp(*e, "WIKAF_", 6) != 0) env_text.emplace_back(*e);
    std::vector<char*> envp;
    for (auto& e : env_text) envp.push_back(e.data());
    envp.push_back(nullptr);
    int out[2];
    if (pipe(out) != 0) return;
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, out[1], 1);
    posix_spawn_file_actions_addclose(&fa, out[0]);
    const std::string log = dir + "/edge.log";
    posix_spawn_file_actions_addopen(&fa, 2, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (posix_spawn(&pid_, argv[0], &fa, nullptr, argv.data(), envp.data()) != 0) pid_ = -1;
    posix_spawn_file_actions_destroy(&fa);
    close(out[1]);
    out_ = out[0];
    read_ports();
  }
  ~Service() {
    if (pid_ > 0) {
      kill(pid_, SIGTERM);  // then SIGKILL after 10 s
      bool gone = false;
      for (int i = 0; i < 200 && !(gone = waitpid(pid_, nullptr, WNOHANG) == pid_); ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      if (!gone) kill(pid_, SIGKILL), waitpid(pid_, nullptr, 0);
    }
    close_out();
  }
  Service(const Service&) = delete;
  Service& operator=(const Service&) = delete;
  int port() const { return port_; }
  /// The --ws-port listener's port, 0 if it printed none.
  int ws_port() const { return ws_port_; }

 private:
  /// The HTTP port line (at most 120 s), then the WebSocket port line if one follows within 1 s.
  void read_ports() {
    std::string text;
    const std::string http_tag = "listening on http://127.0.0.1:", ws_tag = "websocket on ws://127.0.0.1:";
    auto deadline = Clock::now() + std::chrono::seconds(120);
    while (pid_ > 0 && Clock::now() < deadline) {
      pollfd p{out_, POLLIN, 0};
      if (poll(&p, 1, 50) <= 0) continue;
      char buf[512];
      const ssize_t n = read(out_, buf, sizeof buf);
      if (n <= 0) break;
      text.append(buf, static_cast<std::size_t>(n));
      const auto at = text.find(http_tag);
      if (port_ == 0 && at != std::string::npos && text.find('\n', at) != std::string::npos) {
        port_ = std::atoi(text.c_str() + at + http_tag.size());
        deadline = std::min(deadline, Clock::now() + std::chrono::seconds(1));
      }
      const auto ws = text.find(ws_tag);
      if (ws != std::string::npos && text.find('\n', ws) != std::string::npos) {
        ws_port_ = std::atoi(text.c_str() + ws + ws_tag.size());
        if (port_ > 0) break;
      }
    }
  }
  void close_out() {
    if (out_ >= 0) close(out_), out_ = -1;
  }
  pid_t pid_ = -1;
  int out_ = -1, port_ = 0, ws_port_ = 0;
};

// ---- set-up over cpp-httplib -----------------------------------------------------------------

httplib::Headers bearer(const std::string& key) { return {{"Authorization", "Bearer " + key}}; }

std::string member(const std::string& body, const std::string& name) {
  const std::string tag = "\"" + name + "\":\"";
  const auto at = body.find(tag);
  return at == std::string::npos ? "" : body.substr(at + tag.size(), body.find('"', at + tag.size()) - at - tag.size());
}

std::string make_device_key(int port) {
  httplib::Client c("127.0.0.1", port);
  auto r = c.Post("/v1/keys", bearer(kAdminKey), R"({"role":"device","user":"edge"})", "application/json");
  return r && r->status == 201 ? member(r->body, "key") : "";
}

/// Opens n sessions over 8 keep-alive connections; the ids in order ("" where one failed).
std::vector<std::string> open_sessions(int port, const std::string& key, int n) {
  std::vector<std::string> ids(static_cast<std::size_t>(n));
  std::atomic<int> next{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 8; ++t)
    threads.emplace_back([&] {
      httplib::Client c("127.0.0.1", port);
      c.set_keep_alive(true);
      c.set_read_timeout(60, 0);
      for (int i; (i = next++) < n;) {
        auto r = c.Post("/v1/sessions", bearer(key),
                        R"({"motion_model":"causal","origin":{"lat_deg":48.2,"lon_deg":16.37,"height_m":180.0}})",
                        "application/json");
        if (r && r->status == 201) ids[static_cast<std::size_t>(i)] = member(r->body, "id");
      }
    });
  for (auto& t : threads) t.join();
  return ids;
}

/// True if the service upgrades GET /v1/ws on port (the one-port transport).
bool upgrades_on(int port) {
  try {
    net::io_context io;
    websocket::stream<tcp::socket> ws(io);
    ws.next_layer().connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), static_cast<unsigned short>(port)));
    ws.handshake("127.0.0.1", "/v1/ws");
    ws.close(websocket::close_code::normal);
    return true;
  } catch (const std::exception&) {
    return false;
  }
}

// ---- the load ----------------------------------------------------------------------------------

struct Window {
  Clock::time_point from, to;
  bool contains(Clock::time_point t) const { return t >= from && t < to; }
};

/// What one group of clients measured.
struct Tally {
  /// answers whose scheduled send fell in the window, and, as a lower bound, the wait so far of each
  /// request still unanswered at the end that was scheduled before the window's end
  std::vector<double> latency_ms;
  std::uint64_t answered = 0, errors = 0, late = 0, unanswered = 0;
  /// Counts a still-unanswered request scheduled at tick (at the end of the run).
  void unanswered_since(Clock::time_point tick, const Window& window) {
    if (tick >= window.to) return;
    latency_ms.push_back(ms_between(tick, Clock::now()));
    ++unanswered;
  }
};

/// Opens s bound to source and connects it to 127.0.0.1:port asynchronously.
template <class Socket, class Then>
void connect_from(Socket& s, const std::string& source, int port, Then then) {
  beast::error_code ec;
  s.open(tcp::v4(), ec);
  if (!ec) s.set_option(tcp::no_delay(true), ec);
  if (!ec) s.bind(tcp::endpoint(net::ip::make_address(source), 0), ec);
  if (ec) return then(ec);
  s.async_connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), static_cast<unsigned short>(port)), then);
}

/// An attacker: idle (sends nothing) or trickling (one byte of a request head per second); open
/// until the service closes it.
class Attacker : public std::enable_shared_from_this<Attacker> {
 public:
  Attacker(net::io_context& io, bool trickle) : socket_(io), timer_(io), trickle_(trickle) {}
  void start(const std::string& source, int port, Clock::time_point first_byte) {
    connect_from(socket_, source, port, [self = shared_from_this(), first_byte](beast::error_code ec) {
      if (ec) return;
      self->open_ = true;
      self->read();
      if (self->trickle_) self->tick(first_byte);
    });
  }
  bool open() const { return open_; }
  void stop() {
    timer_.cancel();
    beast::error_code ignored;
    socket_.close(ignored);
  }

 private:
  void read() {
    socket_.async_read_some(net::buffer(in_), [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) return self->closed();
      self->read();  // e.g. a 408 before the close
    });
  }
  void closed() {
    open_ = false;
    timer_.cancel();
  }
  void tick(Clock::time_point at) {
    timer_.expires_at(at);
    timer_.async_wait([self = shared_from_this(), at](beast::error_code ec) {
      if (ec || !self->open_) return;
      static const std::string head = "POST /v1/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ";
      self->out_ = self->sent_ < head.size() ? head[self->sent_] : 'a';
      ++self->sent_;
      net::async_write(self->socket_, net::buffer(&self->out_, 1), [self](beast::error_code, std::size_t) {});
      self->tick(at + std::chrono::seconds(1));
    });
  }
  tcp::socket socket_;
  net::steady_timer timer_;
  bool trickle_, open_ = false;
  std::size_t sent_ = 0;
  char out_ = 0;
  std::array<char, 512> in_{};
};

/// A keep-alive HTTP client posting one epoch to its session every period (from first_tick on);
/// on an error it counts it and connects again.
class HttpPoster : public std::enable_shared_from_this<HttpPoster> {
 public:
  HttpPoster(net::io_context& io, Tally& tally, const Window& window, const std::vector<std::string>& epochs)
      : stream_(io), timer_(io), tally_(tally), window_(window), epochs_(epochs) {}
  void start(std::string source, int port, std::string key, std::string session, Clock::time_point first_tick,
             Clock::duration period) {
    source_ = std::move(source), port_ = port, key_ = std::move(key), session_ = std::move(session);
    tick_ = first_tick, period_ = period;
    connect();
  }
  void stop() {
    if (waiting_) tally_.unanswered_since(tick_, window_);
    stopping_ = true;
    timer_.cancel();
    beast::error_code ignored;
    stream_.socket().close(ignored);
  }

 private:
  void connect() {
    if (stopping_) return;
    waiting_ = true;  // a connection not yet accepted delays the next epoch as a slow answer does
    beast::error_code ignored;
    stream_.socket().close(ignored);  // a failed connection's socket is opened afresh
    connect_from(stream_.socket(), source_, port_, [self = shared_from_this()](beast::error_code ec) {
      if (ec) return self->failed();
      self->waiting_ = false;
      self->wait_tick();
    });
  }
  void failed() {
    if (stopping_) return;
    ++tally_.errors;
    timer_.expires_after(std::chrono::milliseconds(100));
    timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
      if (!ec) self->connect();
    });
  }
  void wait_tick() {
    if (stopping_) return;
    timer_.expires_at(tick_);
    timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
      if (!ec) self->post();
    });
  }
  void post() {
    waiting_ = true;
    req_ = {http::verb::post, "/v1/sessions/" + session_ + "/epochs", 11};
    req_.set(http::field::host, "127.0.0.1");
    req_.set(http::field::authorization, "Bearer " + key_);
    req_.set(http::field::content_type, "application/json");
    req_.keep_alive(true);
    req_.body() = "[" + epochs_[next_++ % epochs_.size()] + "]";
    req_.prepare_payload();
    stream_.expires_after(std::chrono::seconds(60));
    http::async_write(stream_, req_, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) return self->failed();
      self->res_ = {};
      self->buffer_.clear();
      http::async_read(self->stream_, self->buffer_, self->res_, [self](beast::error_code ec2, std::size_t) {
        if (ec2) return self->failed();
        self->waiting_ = false;
        self->answered(self->res_.result_int() == 200);
      });
    });
  }
  void answered(bool ok) {
    const auto now = Clock::now();
    if (!ok) ++tally_.errors;
    if (ok && window_.contains(tick_)) tally_.latency_ms.push_back(ms_between(tick_, now));
    tally_.answered += ok;
    tick_ += period_;
    if (tick_ < now) ++tally_.late, tick_ = now;  // the schedule slips; the stall is in this latency
    if (!res_.keep_alive()) return connect();     // the server ended keep-alive: a new connection, no error
    wait_tick();
  }

  beast::tcp_stream stream_;
  net::steady_timer timer_;
  Tally& tally_;
  const Window& window_;
  const std::vector<std::string>& epochs_;
  std::string source_, key_, session_;
  int port_ = 0;
  Clock::time_point tick_;
  Clock::duration period_{};
  std::size_t next_ = 0;
  bool stopping_ = false, waiting_ = false;
  http::request<http::string_body> req_;
  http::response<http::string_body> res_;
  beast::flat_buffer buffer_;
};

/// A WebSocket client: auth, attach, then one epoch every period, each answer awaited.
class WsPoster : public std::enable_shared_from_this<WsPoster> {
 public:
  WsPoster(net::io_context& io, Tally& tally, const Window& window, const std::vector<std::string>& epochs)
      : ws_(io), timer_(io), tally_(tally), window_(window), epochs_(epochs) {}
  void start(int port, const std::string& key, const std::string& session, Clock::time_point first_tick,
             Clock::duration period) {
    tick_ = first_tick, period_ = period;
    waiting_ = true;
    auth_ = "{\"type\":\"auth\",\"key\":\"" + key + "\"}";
    attach_ = "{\"type\":\"attach\",\"session_id\":\"" + session + "\"}";
    connect_from(beast::get_lowest_layer(ws_).socket(), "127.0.0.1", port,
                 [self = shared_from_this()](beast::error_code ec) {
                   if (ec) return self->failed();
                   self->ws_.async_handshake("127.0.0.1", "/v1/ws", [self](beast::error_code ec2) {
                     if (ec2) return self->failed();
                     self->ws_.text(true);
                     self->ask(self->auth_, [self] {
                       self->ask(self->attach_, [self] {
                         self->waiting_ = false;
                         self->wait_tick();
                       });
                     });
                   });
                 });
  }
  void stop() {
    if (waiting_) tally_.unanswered_since(tick_, window_);
    stopping_ = true;
    timer_.cancel();
    beast::error_code ignored;
    beast::get_lowest_layer(ws_).socket().close(ignored);
  }

 private:
  void failed() {
    if (!stopping_) ++tally_.errors;
  }
  template <class Then>
  void ask(const std::string& text, Then then) {
    out_ = text;
    ws_.async_write(net::buffer(out_), [self = shared_from_this(), then](beast::error_code ec, std::size_t) {
      if (ec) return self->failed();
      self->buffer_.clear();
      self->ws_.async_read(self->buffer_, [self, then](beast::error_code ec2, std::size_t) {
        if (ec2) return self->failed();
        then();
      });
    });
  }
  void wait_tick() {
    if (stopping_) return;
    timer_.expires_at(tick_);
    timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
      if (ec) return;
      self->waiting_ = true;
      self->ask(self->epochs_[self->next_++ % self->epochs_.size()], [self] {
        self->waiting_ = false;
        self->answered();
      });
    });
  }
  void answered() {
    const auto now = Clock::now();
    const bool ok = beast::buffers_to_string(buffer_.data()).find("\"estimate\"") != std::string::npos;
    if (!ok) ++tally_.errors;
    if (ok && window_.contains(tick_)) tally_.latency_ms.push_back(ms_between(tick_, now));
    tally_.answered += ok;
    tick_ += period_;
    if (tick_ < now) ++tally_.late, tick_ = now;
    wait_tick();
  }

  websocket::stream<beast::tcp_stream> ws_;
  net::steady_timer timer_;
  Tally& tally_;
  const Window& window_;
  const std::vector<std::string>& epochs_;
  std::string auth_, attach_, out_;
  Clock::time_point tick_;
  Clock::duration period_{};
  std::size_t next_ = 0;
  bool stopping_ = false, waiting_ = false;
  beast::flat_buffer buffer_;
};

struct Options {
  double seconds = 20.0;
  std::string prefilter;  // "" = the service's default (the knowledge base)
  bool attack = true, fleet = true;
  int clients = 2000;
  std::string dir;
};

std::string source_address(int i) { return "127.0.0." + std::to_string(2 + i % kAttackerAddresses); }

std::string latency_text(const Tally& t, double window_s) {
  const auto& v = t.latency_ms;
  const std::size_t answers = v.size() - t.unanswered;
  return fmt(
      "p50 %.2f ms, p99 %.2f ms, max %.1f ms (%zu answers in the window, %.0f/s; %llu unanswered at the end, their "
      "wait so far counted; %llu errors, %llu late)",
      percentile(v, 0.5), percentile(v, 0.99), v.empty() ? 0.0 : *std::max_element(v.begin(), v.end()), answers,
      static_cast<double>(answers) / window_s, static_cast<unsigned long long>(t.unanswered),
      static_cast<unsigned long long>(t.errors), static_cast<unsigned long long>(t.late));
}

/// Runs io until the window's end plus grace, then stops everything (stop()) and drains for at most 5 s.
void run_until(net::io_context& io, Clock::time_point end, const std::function<void()>& stop) {
  net::steady_timer end_timer(io);
  end_timer.expires_at(end);
  end_timer.async_wait([&](beast::error_code) { stop(); });
  std::thread guard([&io, until = end + std::chrono::seconds(5)] {
    while (!io.stopped() && Clock::now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    io.stop();
  });
  io.run();
  guard.join();
}

void attack_scenario(const Options& o, const std::vector<std::string>& epochs) {
  const std::string area = "edge", attack = "1000 idle + 100 trickling, ";
  std::vector<std::string> extra;
  if (!o.prefilter.empty()) extra = {"--prefilter", o.prefilter};
  Service server(extra, o.dir);
  const std::string key = server.port() > 0 ? make_device_key(server.port()) : "";
  const std::vector<std::string> ids = key.empty() ? std::vector<std::string>() : open_sessions(server.port(), key, 2);
  if (ids.size() != 2 || ids[0].empty() || ids[1].empty())
    return row(area, "service", "did not start or refused the set-up", "-");
  const int ws_port = upgrades_on(server.port()) ? server.port() : server.ws_port();
  std::vector<int> attacked = {server.port()};
  if (ws_port > 0 && ws_port != server.port()) attacked.push_back(ws_port);

  net::io_context io(1);
  const auto t0 = Clock::now();
  const Window window{t0 + std::chrono::seconds(3), t0 + std::chrono::seconds(3) + secs(o.seconds)};
  std::vector<std::shared_ptr<Attacker>> idle, trickling;
  for (int i = 0; i < 1100; ++i) {
    auto a = std::make_shared<Attacker>(io, i >= 1000);
    // Connections over the first second, trickled bytes spread over each second.
    net::post(io, [a, i, &attacked, t0] {
      a->start(source_address(i), attacked[static_cast<std::size_t>(i) % attacked.size()],
               t0 + secs(1.0 + (i % 100) / 100.0));
    });
    (i < 1000 ? idle : trickling).push_back(a);
  }
  Tally http_tally, ws_tally;
  auto poster = std::make_shared<HttpPoster>(io, http_tally, window, epochs);
  poster->start("127.0.0.1", server.port(), key, ids[0], t0 + secs(1.5), std::chrono::milliseconds(20));
  auto ws = std::make_shared<WsPoster>(io, ws_tally, window, epochs);
  if (ws_port > 0) ws->start(ws_port, key, ids[1], t0 + secs(1.5), std::chrono::milliseconds(20));
  std::size_t idle_open = 0, trickling_open = 0;
  run_until(io, window.to + std::chrono::seconds(1), [&] {
    for (auto& a : idle) idle_open += a->open();
    for (auto& a : trickling) trickling_open += a->open();
    poster->stop(), ws->stop();
    for (auto& a : idle) a->stop();
    for (auto& a : trickling) a->stop();
  });
  const std::string window_text = fmt("%.0f s window, one epoch every 20 ms", o.seconds);
  row(area, attack + "well-behaved HTTP p99", latency_text(http_tally, o.seconds) + "; keep-alive, " + window_text,
      verdict("< 50 ms", !http_tally.latency_ms.empty() && percentile(http_tally.latency_ms, 0.99) < 50));
  row(area, attack + "well-behaved WebSocket p99",
      (ws_port > 0 ? latency_text(ws_tally, o.seconds) : std::string("no WebSocket listener")) + "; " +
          (ws_port == server.port() ? "GET /v1/ws on the HTTP port, " : "the --ws-port listener, ") + window_text,
      verdict("< 50 ms", !ws_tally.latency_ms.empty() && percentile(ws_tally.latency_ms, 0.99) < 50));
  row(area, attack + "attacker connections still open at the window's end",
      fmt("idle %zu/1000, trickling %zu/100 (spread over %zu port%s)", idle_open, trickling_open, attacked.size(),
          attacked.size() > 1 ? "s" : ""),
      "-");
}

void fleet_scenario(const Options& o, const std::vector<std::string>& epochs) {
  const std::string area = "edge";
  std::vector<std::string> extra;
  if (!o.prefilter.empty()) extra = {"--prefilter", o.prefilter};
  Service server(extra, o.dir);
  const std::string key = server.port() > 0 ? make_device_key(server.port()) : "";
  const auto open_t0 = Clock::now();
  const std::vector<std::string> ids =
      key.empty() ? std::vector<std::string>() : open_sessions(server.port(), key, o.clients);
  const double open_s = std::chrono::duration<double>(Clock::now() - open_t0).count();
  std::size_t opened = 0;
  for (const auto& id : ids) opened += !id.empty();
  if (opened == 0) return row(area, "service", "did not start or opened no session", "-");

  net::io_context io(1);
  const auto t0 = Clock::now();
  const double ramp_s = 2.0, warm_s = 3.0;
  const Window window{t0 + secs(ramp_s + warm_s), t0 + secs(ramp_s + warm_s + o.seconds)};
  Tally tally;
  std::vector<std::shared_ptr<HttpPoster>> clients;
  for (int i = 0; i < o.clients; ++i) {
    if (ids[static_cast<std::size_t>(i)].empty()) continue;
    auto c = std::make_shared<HttpPoster>(io, tally, window, epochs);
    const auto connect_at = t0 + secs(ramp_s * i / o.clients);
    const auto first_tick = t0 + secs(ramp_s + static_cast<double>(i) / o.clients);  // spread over each second
    auto timer = std::make_shared<net::steady_timer>(io, connect_at);
    timer->async_wait([c, timer, i, &server, &key, &ids, first_tick](beast::error_code) {
      c->start(source_address(i), server.port(), key, ids[static_cast<std::size_t>(i)], first_tick,
               std::chrono::seconds(1));
    });
    clients.push_back(c);
  }
  run_until(io, window.to + std::chrono::seconds(2), [&] {
    for (auto& c : clients) c->stop();
  });
  row(area, fmt("%d keep-alive HTTP clients at 1 Hz p99", o.clients),
      latency_text(tally, o.seconds) +
          fmt("; each its own session, %.0f s window after %.0f s warm-up, %zu sessions opened in %.1f s", o.seconds,
              ramp_s + warm_s, opened, open_s),
      verdict("<= 50 ms", !tally.latency_ms.empty() && percentile(tally.latency_ms, 0.99) <= 50));
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string { return i + 1 < argc ? argv[++i] : ""; };
    if (a == "--seconds")
      o.seconds = std::clamp(std::atof(next().c_str()), 1.0, 120.0);
    else if (a == "--prefilter")
      o.prefilter = next();
    else if (a == "--clients")
      o.clients = std::clamp(std::atoi(next().c_str()), 1, 10000);
    else if (a == "--skip-attack")
      o.attack = false;
    else if (a == "--skip-fleet")
      o.fleet = false;
    else {
      std::fprintf(stderr,
                   "usage: wikaf_bench_edge [--seconds S (default 20)] [--prefilter NAME (default: the service's)] "
                   "[--clients N (default 2000)] [--skip-attack] [--skip-fleet]\n");
      return 2;
    }
  }
  const unsigned long long open_files = bench::raise_open_file_limit();
  o.dir = bench::make_temp_dir("wikaf-bench-edge");
  if (o.dir.empty()) return 1;
  signal(SIGPIPE, SIG_IGN);
  const std::vector<std::string> epochs = bench::hour_walk_epoch_texts();
  std::fprintf(stderr, "edge benchmark: %.0f s windows, prefilter %s, open files %llu, temp %s\n", o.seconds,
               o.prefilter.empty() ? "(service default)" : o.prefilter.c_str(), open_files, o.dir.c_str());
  if (o.attack) attack_scenario(o, epochs);
  if (o.fleet) fleet_scenario(o, epochs);
  std::error_code ec;
  std::filesystem::remove_all(o.dir, ec);
  return 0;
}
