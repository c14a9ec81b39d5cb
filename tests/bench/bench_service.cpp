// Service benchmark: a load client of ours against the real `wikaf serve` binary, which it starts
// on 127.0.0.1:0 with a temporary database (persistence on, SQLite synchronous=FULL by default),
// and against a bare cpp-httplib echo server with the same thread pool, in the same run:
//   - HTTP batches of 1, 10 and 100 epochs on 1 and 64 connections: epochs/s sustained;
//   - WebSocket: N sessions each sending 1 epoch/s; epoch-to-estimate latency, errors, RSS;
//   - storage: a one-hour track (3600 epochs) queried as JSON and exported as GeoJSON;
//   - start-up time (fresh database; restart replaying a one-hour session).
// Every server it starts binds 127.0.0.1 only and is stopped at the end (SIGTERM, then SIGKILL);
// every load is bounded in time. Prints rows of the table of scripts/bench.sh.
//
// Usage: wikaf_bench_service [--seconds S] [--ws N1,N2,...] [--ws-seconds S] [--prefilter NAME]
//                            [--synchronous full|normal] [--http-threads N] [--batches B,...]
//                            [--connections C,...] [--skip-http] [--skip-ws] [--skip-storage]
//                            [--tls-cert PEM --tls-key PEM]
// With --tls-cert and --tls-key the WebSocket rows run over TLS (wss, and https for the sessions'
// set-up): the server is started with them and the clients do not verify the certificate.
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
#include <atomic>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket.hpp>
#include <boost/beast/websocket/ssl.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <utility>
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

constexpr const char* kAdminKey = "wk_bench_admin_key_0123456789abcdef";

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// ---- child processes -------------------------------------------------------------------------

/// A server child process; its stdout is read for the listening lines.
class Child {
 public:
  Child(const std::vector<std::string>& args, const std::string& log, bool wait_ws) {
    started_ = Clock::now();
    tls_ = std::find(args.begin(), args.end(), "--tls-cert") != args.end();
    int out[2];
    if (pipe(out) != 0) return;
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, out[1], 1);
    posix_spawn_file_actions_addclose(&fa, out[0]);
    posix_spawn_file_actions_addopen(&fa, 2, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    std::vector<std::string> a = args;
    std::vector<char*> argv;
    for (auto& s : a) argv.push_back(s.data());
    argv.push_back(nullptr);
    std::vector<std::string> env_text = {std::string("WIKAF_ADMIN_KEY=") + kAdminKey};
    for (char** e = environ; *e; ++e)
      if (std::strncmp(*e, "WIKAF_", 6) != 0) env_text.emplace_back(*e);
    std::vector<char*> envp;
    for (auto& e : env_text) envp.push_back(e.data());
    envp.push_back(nullptr);
    if (posix_spawn(&pid_, argv[0], &fa, nullptr, argv.data(), envp.data()) != 0) pid_ = -1;
    posix_spawn_file_actions_destroy(&fa);
    close(out[1]);
    out_ = out[0];
    const auto deadline = Clock::now() + std::chrono::seconds(120);
    std::string text;
    const std::string kHttp = std::string("listening on ") + (tls_ ? "https" : "http") + "://127.0.0.1:";
    const std::string kWs = std::string("websocket on ") + (tls_ ? "wss" : "ws") + "://127.0.0.1:";
    while (pid_ > 0 && Clock::now() < deadline) {
      pollfd p{out_, POLLIN, 0};
      if (poll(&p, 1, 100) <= 0) continue;
      char buf[512];
      const ssize_t n = read(out_, buf, sizeof buf);
      if (n <= 0) break;
      text.append(buf, static_cast<std::size_t>(n));
      const auto at = text.find(kHttp);
      if (at == std::string::npos || text.find('\n', at) == std::string::npos) continue;
      port_ = std::atoi(text.c_str() + at + kHttp.size());
      if (wait_ws) {
        const auto ws = text.find(kWs);
        if (ws == std::string::npos || text.find('\n', ws) == std::string::npos) continue;
        ws_port_ = std::atoi(text.c_str() + ws + kWs.size());
      }
      listening_s_ = seconds_since(started_);
      break;
    }
  }
  ~Child() { stop(); }
  int port() const { return port_; }
  int ws_port() const { return ws_port_; }
  pid_t pid() const { return pid_; }
  double listening_s() const { return listening_s_; }
  Clock::time_point started() const { return started_; }
  /// SIGTERM, then SIGKILL after 20 s; returns the wait status.
  int stop() {
    int status = 0;
    if (pid_ <= 0) return -1;
    kill(pid_, SIGTERM);
    for (int i = 0; i < 400; ++i) {
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, &status, 0);
      pid_ = -1;
    }
    if (out_ >= 0) close(out_), out_ = -1;
    return status;
  }
  /// Resident memory (VmRSS), kB.
  long rss_kb() const {
    std::ifstream in("/proc/" + std::to_string(pid_) + "/status");
    for (std::string line; std::getline(in, line);)
      if (line.rfind("VmRSS:", 0) == 0) return std::atol(line.c_str() + 6);
    return -1;
  }

 private:
  pid_t pid_ = -1;
  int out_ = -1;
  int port_ = 0, ws_port_ = 0;
  bool tls_ = false;
  double listening_s_ = -1;
  Clock::time_point started_;
};

struct Options {
  double seconds = 4.0;  // per HTTP configuration
  std::vector<int> ws_sessions = {1000, 5000};
  double ws_seconds = 20.0;
  std::string prefilter;  ///< "": the service's default (the knowledge base)
  std::string synchronous = "full";
  int http_threads = 0;  ///< 0: the service's default
  bool http = true, ws = true, storage = true;
  std::vector<int> batches = {1, 10, 100}, connections = {1, 64};
  std::string dir, tls_cert, tls_key;
};

std::vector<std::string> serve_args(const Options& o, const std::string& db, bool ws) {
  // Every load client connects from 127.0.0.1: the per-address limit (default 1000) would refuse
  // the WebSocket runs' sessions, so it is lifted here; the edge benchmark spreads its clients.
  std::vector<std::string> args = {WIKAF_BINARY,
                                   "serve",
                                   "--exit-with-parent",
                                   "--listen",
                                   "127.0.0.1:0",
                                   "--ws-port",
                                   ws ? "0" : "off",
                                   "--db",
                                   db,
                                   "--synchronous",
                                   o.synchronous,
                                   "--rate-per-s",
                                   "1000000000",
                                   "--rate-burst",
                                   "1000000000",
                                   "--max-connections-per-address",
                                   "1000000",
                                   "--log-level",
                                   "warn"};
  if (!o.prefilter.empty()) args.insert(args.end(), {"--prefilter", o.prefilter});
  if (o.http_threads > 0) args.insert(args.end(), {"--http-threads", std::to_string(o.http_threads)});
  if (ws && !o.tls_cert.empty()) args.insert(args.end(), {"--tls-cert", o.tls_cert, "--tls-key", o.tls_key});
  return args;
}

// ---- HTTP ------------------------------------------------------------------------------------

httplib::Headers bearer(const std::string& key) { return {{"Authorization", "Bearer " + key}}; }

/// A keep-alive client of 127.0.0.1:port with TCP_NODELAY: cpp-httplib writes a request's headers
/// and body separately, and without it Nagle holds the body until the server's delayed ACK (40 ms).
std::unique_ptr<httplib::Client> client(int port, bool tls = false) {
  auto c = std::make_unique<httplib::Client>((tls ? "https://127.0.0.1:" : "http://127.0.0.1:") + std::to_string(port));
  c->enable_server_certificate_verification(false);
  c->set_keep_alive(true);
  c->set_tcp_nodelay(true);
  c->set_read_timeout(120, 0);
  c->set_write_timeout(120, 0);
  c->set_connection_timeout(30, 0);
  return c;
}

std::string make_device_key(int port, bool tls = false) {
  auto r =
      client(port, tls)->Post("/v1/keys", bearer(kAdminKey), R"({"role":"device","user":"bench"})", "application/json");
  if (!r || r->status != 201) return "";
  const auto at = r->body.find("\"key\":\"");
  if (at == std::string::npos) return "";
  return r->body.substr(at + 7, r->body.find('"', at + 7) - at - 7);
}

const char* kOpenBody = R"({"motion_model":"causal","origin":{"lat_deg":48.2,"lon_deg":16.37,"height_m":180.0}})";

std::string open_session(httplib::Client& c, const std::string& key) {
  auto r = c.Post("/v1/sessions", bearer(key), kOpenBody, "application/json");
  if (!r || r->status != 201) return "";
  const auto at = r->body.find("\"id\":\"");
  if (at == std::string::npos) return "";
  return r->body.substr(at + 6, r->body.find('"', at + 6) - at - 6);
}

std::string json_array(const std::vector<std::string>& items, std::size_t from, std::size_t n) {
  std::string s = "[";
  for (std::size_t i = from; i < from + n && i < items.size(); ++i) {
    if (i > from) s += ',';
    s += items[i];
  }
  return s + "]";
}

struct LoadResult {
  double epochs_per_s = 0;
  double median_request_ms = 0, p99_request_ms = 0;
  std::uint64_t errors = 0;
};

/// `connections` threads, each with one keep-alive connection, send batches of `batch` epochs for
/// `seconds`. For wikaf each connection walks its own session (a new one when the hour is used up);
/// for the echo server the same bodies go to POST /echo.
LoadResult http_load(int port, bool echo, const std::string& key, const std::vector<std::string>& epochs,
                     int connections, int batch, double seconds) {
  std::atomic<std::uint64_t> done{0}, errors{0};
  std::mutex mu;
  std::vector<double> request_ms;
  std::atomic<bool> go{false};
  std::vector<std::thread> threads;
  Clock::time_point t0;
  const double warmup_s = 0.5;
  for (int c = 0; c < connections; ++c) {
    threads.emplace_back([&, c] {
      auto client_ptr = client(port);
      httplib::Client& cli = *client_ptr;
      std::vector<double> mine;
      std::string session;
      std::size_t next = 0;
      std::uint64_t counted = 0;
      while (!go.load()) std::this_thread::yield();
      // Each connection starts at its own place in the walk (only matters for the echo server).
      if (echo) next = static_cast<std::size_t>(c * 37) % epochs.size();
      for (;;) {
        const double t = seconds_since(t0);
        if (t >= warmup_s + seconds) break;
        if (!echo && (session.empty() || next + static_cast<std::size_t>(batch) > epochs.size())) {
          session = open_session(cli, key);
          next = 0;
          if (session.empty()) {
            ++errors;
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
            continue;
          }
        }
        if (echo && next + static_cast<std::size_t>(batch) > epochs.size()) next = 0;
        const std::string body = json_array(epochs, next, static_cast<std::size_t>(batch));
        const auto a = Clock::now();
        auto r = cli.Post(echo ? "/echo" : ("/v1/sessions/" + session + "/epochs").c_str(), bearer(key), body,
                          "application/json");
        const double ms = std::chrono::duration<double, std::milli>(Clock::now() - a).count();
        const double end_t = seconds_since(t0);
        if (!r || r->status != 200) {
          ++errors;
          if (r && r->status == 409) session.clear();
          continue;
        }
        next += static_cast<std::size_t>(batch);
        if (end_t >= warmup_s && end_t < warmup_s + seconds) {
          counted += static_cast<std::uint64_t>(batch);
          mine.push_back(ms);
        }
      }
      done += counted;
      std::lock_guard lock(mu);
      request_ms.insert(request_ms.end(), mine.begin(), mine.end());
    });
  }
  t0 = Clock::now();
  go = true;
  for (auto& t : threads) t.join();
  LoadResult r;
  r.epochs_per_s = static_cast<double>(done.load()) / seconds;
  r.median_request_ms = percentile(request_ms, 0.5);
  r.p99_request_ms = percentile(request_ms, 0.99);
  r.errors = errors.load();
  return r;
}

void http_benchmarks(const Options& o, const std::vector<std::string>& epochs) {
  Child echo({WIKAF_ECHO_BINARY, std::to_string(o.http_threads), "900"}, o.dir + "/echo.log", false);
  Child server(serve_args(o, o.dir + "/http.db", false), o.dir + "/http.log", false);
  if (echo.port() <= 0 || server.port() <= 0) {
    row("HTTP", "servers", "did not start (see the logs)", "-");
    return;
  }
  const std::string key = make_device_key(server.port());
  if (key.empty()) {
    row("HTTP", "device key", "could not be created", "-");
    return;
  }
  double single_wikaf_ms = -1, single_echo_ms = -1;
  for (int connections : o.connections) {
    for (int batch : o.batches) {
      const LoadResult e = http_load(echo.port(), true, "", epochs, connections, batch, o.seconds);
      const LoadResult w = http_load(server.port(), false, key, epochs, connections, batch, o.seconds);
      if (connections == 1 && batch == 1) single_wikaf_ms = w.median_request_ms, single_echo_ms = e.median_request_ms;
      std::string target = "-";
      if (batch == 100) target = verdict("≥50,000/s", w.epochs_per_s >= 50000);
      row("HTTP", fmt("batches of %d, %d connection%s", batch, connections, connections > 1 ? "s" : ""),
          fmt("wikaf %.0f epochs/s (request median %.2f ms, p99 %.2f ms, %llu errors); echo %.0f epochs/s "
              "(median %.3f ms); ratio %.1fx",
              w.epochs_per_s, w.median_request_ms, w.p99_request_ms, static_cast<unsigned long long>(w.errors),
              e.epochs_per_s, e.median_request_ms, e.epochs_per_s / std::max(1.0, w.epochs_per_s)),
          target);
    }
  }
  if (single_wikaf_ms < 0) return;  // batches of 1 on one connection were not among the runs
  const double ratio = single_wikaf_ms / std::max(1e-9, single_echo_ms);
  row("HTTP", "single-epoch round trip, 1 connection, against the echo server",
      fmt("%.3f ms against %.3f ms: %.1fx", single_wikaf_ms, single_echo_ms, ratio), verdict("≤2x", ratio <= 2.0));
}

// ---- WebSocket -------------------------------------------------------------------------------

namespace net = boost::asio;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
using tcp = net::ip::tcp;

struct WsRun {
  net::io_context& io;
  net::ssl::context* tls;  ///< the clients' context when the server speaks TLS
  tcp::endpoint endpoint;
  std::string key;
  const std::vector<std::string>& epochs;
  Clock::time_point measure_from, measure_to;
  std::vector<double> latency_ms;
  std::uint64_t connect_errors = 0, protocol_errors = 0, late = 0, attached = 0, sent = 0, answered = 0;
  bool stopping = false;
};

template <bool Tls>
class WsConn : public std::enable_shared_from_this<WsConn<Tls>> {
  using Stream = std::conditional_t<Tls, beast::ssl_stream<beast::tcp_stream>, beast::tcp_stream>;
  using std::enable_shared_from_this<WsConn<Tls>>::shared_from_this;

  static websocket::stream<Stream> make_ws(WsRun& run) {
    if constexpr (Tls)
      return websocket::stream<Stream>(run.io, *run.tls);
    else
      return websocket::stream<Stream>(run.io);
  }

 public:
  WsConn(WsRun& run, std::string session_id, Clock::time_point start_at, Clock::time_point first_tick)
      : run_(run),
        ws_(make_ws(run)),
        timer_(run.io),
        session_(std::move(session_id)),
        start_at_(start_at),
        tick_(first_tick) {}

  void start() {
    timer_.expires_at(start_at_);
    timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
      if (ec || self->run_.stopping) return;
      beast::get_lowest_layer(self->ws_).async_connect(self->run_.endpoint,
                                                       [self](beast::error_code ec2) { self->on_connect(ec2); });
    });
  }
  /// After run.stopping is set: an idle connection closes now, a busy one after its answer.
  void close() { timer_.cancel(); }

 private:
  void fail_connect() { ++run_.connect_errors; }
  void on_connect(beast::error_code ec) {
    if (ec) return fail_connect();
    beast::error_code ignored;
    beast::get_lowest_layer(ws_).socket().set_option(tcp::no_delay(true), ignored);
    if constexpr (Tls) {
      ws_.next_layer().async_handshake(net::ssl::stream_base::client, [self = shared_from_this()](beast::error_code e) {
        if (e) return self->fail_connect();
        self->ws_handshake();
      });
    } else {
      ws_handshake();
    }
  }
  void ws_handshake() {
    ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::client));
    ws_.async_handshake("127.0.0.1", "/v1/ws", [self = shared_from_this()](beast::error_code ec2) {
      if (ec2) return self->fail_connect();
      self->open_ = true;
      self->ws_.text(true);
      self->out_ = "{\"type\":\"auth\",\"key\":\"" + self->run_.key + "\"}";
      self->ws_.async_write(net::buffer(self->out_), [self](beast::error_code ec3, std::size_t) {
        if (ec3) return self->fail_connect();
        self->read([self](const std::string& msg) {
          if (msg.find("\"ready\"") == std::string::npos) return self->fail_protocol();
          self->out_ = "{\"type\":\"attach\",\"session_id\":\"" + self->session_ + "\"}";
          self->ws_.async_write(net::buffer(self->out_), [self](beast::error_code ec4, std::size_t) {
            if (ec4) return self->fail_connect();
            self->read([self](const std::string& msg2) {
              if (msg2.find("\"attached\"") == std::string::npos) return self->fail_protocol();
              ++self->run_.attached;
              self->wait_tick();
            });
          });
        });
      });
    });
  }
  void fail_protocol() { ++run_.protocol_errors; }
  template <typename F>
  void read(F then) {
    buffer_.clear();
    ws_.async_read(buffer_, [self = shared_from_this(), then](beast::error_code ec, std::size_t) {
      if (ec) {
        if (!self->run_.stopping) ++self->run_.protocol_errors;
        return;
      }
      then(beast::buffers_to_string(self->buffer_.data()));
    });
  }
  void wait_tick() {
    if (run_.stopping) return do_close();
    timer_.expires_at(tick_);
    timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
      if (self->run_.stopping) return self->do_close();
      if (ec) return;
      self->send_epoch();
    });
  }
  void do_close() {
    if (!open_ || closing_) return;
    closing_ = true;
    ws_.async_close(websocket::close_code::normal, [self = shared_from_this()](beast::error_code) {});
  }
  void send_epoch() {
    out_ = run_.epochs[next_ % run_.epochs.size()];
    ++next_;
    const auto sent_at = Clock::now();
    ++run_.sent;
    ws_.async_write(net::buffer(out_), [self = shared_from_this(), sent_at](beast::error_code ec, std::size_t) {
      if (ec) {
        if (!self->run_.stopping) ++self->run_.protocol_errors;
        return;
      }
      self->read([self, sent_at](const std::string& msg) {
        const auto now = Clock::now();
        if (msg.find("\"estimate\"") == std::string::npos) {
          self->fail_protocol();
        } else {
          ++self->run_.answered;
          if (sent_at >= self->run_.measure_from && sent_at < self->run_.measure_to)
            self->run_.latency_ms.push_back(std::chrono::duration<double, std::milli>(now - sent_at).count());
        }
        // The next epoch one second after the previous tick; an answer later than that is late.
        self->tick_ += std::chrono::seconds(1);
        if (self->tick_ < now) {
          ++self->run_.late;
          self->tick_ = now;
        }
        self->wait_tick();
      });
    });
  }

  WsRun& run_;
  websocket::stream<Stream> ws_;
  net::steady_timer timer_;
  beast::flat_buffer buffer_;
  std::string session_, out_;
  Clock::time_point start_at_, tick_;
  std::size_t next_ = 0;
  bool open_ = false, closing_ = false;
};

/// Opens n sessions over HTTP with 8 connections; the ids in order.
std::vector<std::string> open_sessions(int port, const std::string& key, int n, bool tls) {
  std::vector<std::string> ids(static_cast<std::size_t>(n));
  std::atomic<int> next{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 8; ++t)
    threads.emplace_back([&] {
      auto c = client(port, tls);
      for (int i; (i = next++) < n;) ids[static_cast<std::size_t>(i)] = open_session(*c, key);
    });
  for (auto& t : threads) t.join();
  return ids;
}

template <bool Tls>
void ws_benchmark(const Options& o, const std::vector<std::string>& epochs, int n) {
  const std::string db = o.dir + "/ws" + std::to_string(n) + ".db";
  Child server(serve_args(o, db, true), o.dir + "/ws.log", true);
  const std::string area = fmt(Tls ? "WebSocket over TLS, %d sessions at 1 Hz" : "WebSocket, %d sessions at 1 Hz", n);
  if (server.port() <= 0 || server.ws_port() <= 0) {
    row(area, "server", "did not start", "-");
    return;
  }
  const std::string key = make_device_key(server.port(), Tls);
  // Warm the server (one session, a few epochs over HTTP) so that the fixed cost is in "before".
  {
    auto c = client(server.port(), Tls);
    const std::string id = open_session(*c, key);
    c->Post(("/v1/sessions/" + id + "/epochs").c_str(), bearer(key), json_array(epochs, 0, 20), "application/json");
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const long rss_before = server.rss_kb();
  const auto open_t0 = Clock::now();
  const std::vector<std::string> ids = open_sessions(server.port(), key, n, Tls);
  const double open_s = seconds_since(open_t0);
  std::size_t opened = 0;
  for (const auto& id : ids) opened += !id.empty();
  const long rss_opened = server.rss_kb();

  net::io_context io(1);
  net::ssl::context tls_context(net::ssl::context::tls_client);
  tls_context.set_verify_mode(net::ssl::verify_none);
  const double ramp_s = std::max(2.0, n / 1000.0);
  const auto t0 = Clock::now() + std::chrono::milliseconds(100);
  const auto ticks_from = t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(ramp_s + 1.0));
  WsRun run{io,
            &tls_context,
            tcp::endpoint(net::ip::make_address("127.0.0.1"), static_cast<unsigned short>(server.ws_port())),
            key,
            epochs,
            ticks_from + std::chrono::seconds(2),
            ticks_from + std::chrono::seconds(2) +
                std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(o.ws_seconds)),
            {},
            0,
            0,
            0,
            0,
            0,
            0,
            false};
  run.latency_ms.reserve(static_cast<std::size_t>(n * (o.ws_seconds + 5)));
  std::vector<std::shared_ptr<WsConn<Tls>>> conns;
  for (int i = 0; i < n; ++i) {
    if (ids[static_cast<std::size_t>(i)].empty()) continue;
    const auto start = t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(ramp_s * i / n));
    // Spread the ticks evenly over each second.
    const auto first =
        ticks_from + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(double(i) / n));
    conns.push_back(std::make_shared<WsConn<Tls>>(run, ids[static_cast<std::size_t>(i)], start, first));
    conns.back()->start();
  }
  long rss_after = -1;
  net::steady_timer end_timer(io);
  end_timer.expires_at(run.measure_to + std::chrono::milliseconds(1500));
  end_timer.async_wait([&](beast::error_code) {
    rss_after = server.rss_kb();
    run.stopping = true;
    for (auto& c : conns) c->close();
  });
  // Bounded: the io_context runs until every connection is closed, at most 60 s after the end.
  std::thread guard([&io, until = run.measure_to + std::chrono::seconds(60)] {
    while (!io.stopped() && Clock::now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    io.stop();
  });
  io.run();
  guard.join();
  const double kb_per_session = static_cast<double>(rss_after - rss_before) / std::max<std::size_t>(1, opened);
  const double p99_ms = percentile(run.latency_ms, 0.99);
  const double max_ms = run.latency_ms.empty() ? 0.0 : *std::max_element(run.latency_ms.begin(), run.latency_ms.end());
  std::string latency_target = "-";
  if (n == 5000) latency_target = verdict("p99 ≤10 ms", p99_ms <= 10.0);
  if (n >= 10000)  // the capacity issue's target, the knowledge base on
    latency_target =
        verdict("p99 ≤25 ms, none later than 1 s, none lost",
                p99_ms <= 25.0 && run.late == 0 && run.sent > 0 && run.answered == run.sent &&
                    run.connect_errors == 0 && run.protocol_errors == 0 && opened == static_cast<std::size_t>(n));
  row(area, fmt("epoch-to-estimate latency (%.0f s window)", o.ws_seconds),
      fmt("p50 %.2f ms, p99 %.2f ms, max %.1f ms (%zu answers)", percentile(run.latency_ms, 0.5), p99_ms, max_ms,
          run.latency_ms.size()),
      latency_target);
  row(area, "errors",
      fmt("%zu/%d sessions opened (%.1f s), %llu attached; connect %llu, protocol %llu, late answers %llu; %llu sent, "
          "%llu answered",
          opened, n, open_s, static_cast<unsigned long long>(run.attached),
          static_cast<unsigned long long>(run.connect_errors), static_cast<unsigned long long>(run.protocol_errors),
          static_cast<unsigned long long>(run.late), static_cast<unsigned long long>(run.sent),
          static_cast<unsigned long long>(run.answered)),
      "-");
  row(area, "server RSS before / sessions opened / after the run",
      fmt("%.1f / %.1f / %.1f MB: %.1f KB per session (%.1f KB before the WebSocket)", rss_before / 1024.0,
          rss_opened / 1024.0, rss_after / 1024.0, kb_per_session,
          static_cast<double>(rss_opened - rss_before) / std::max<std::size_t>(1, opened)),
      n == 5000    ? verdict("≤64 KB/session", kb_per_session <= 64.0)
      : n >= 10000 ? verdict("≤32 KB/session", kb_per_session <= 32.0)
                   : "-");
  // The storage writer's own histograms (GET /metrics, the server's whole run): how long commits
  // took and how long each message's write waited for its commit.
  if (auto m = client(server.port(), Tls)->Get("/metrics", bearer(kAdminKey)); m && m->status == 200) {
    auto value_of = [&](const std::string& line_start) -> double {
      const auto at = m->body.find("\n" + line_start);
      return at == std::string::npos ? -1 : std::atof(m->body.c_str() + at + 1 + line_start.size());
    };
    auto share_at_most = [&](const std::string& name, const char* le) {
      const double count = value_of(name + "_count ");
      const double le_n = value_of(name + "_bucket{le=\"" + le + "\"} ");
      return count > 0 && le_n >= 0 ? 100.0 * le_n / count : -1.0;
    };
    const std::string c = "wikaf_storage_commit_duration_seconds", w = "wikaf_storage_write_wait_seconds";
    const double commits = value_of(c + "_count "), writes = value_of(w + "_count ");
    row(area, "storage writer (the server's /metrics): group commits and each write's wait for its commit",
        fmt("%.0f commits of %.0f writes (%.1f a commit); commits within 5 / 25 / 100 ms: %.2f / %.2f / %.2f %%; "
            "writes committed within 5 / 25 / 100 ms: %.2f / %.2f / %.2f %%",
            commits, writes, commits > 0 ? writes / commits : 0.0, share_at_most(c, "0.005"), share_at_most(c, "0.025"),
            share_at_most(c, "0.1"), share_at_most(w, "0.005"), share_at_most(w, "0.025"), share_at_most(w, "0.1")),
        "-");
  }
}

// ---- storage and start-up --------------------------------------------------------------------

double median_ms(const std::function<bool()>& f, int reps, bool& ok) {
  std::vector<double> ms;
  ok = true;
  for (int i = 0; i < reps; ++i) {
    const auto a = Clock::now();
    ok = f() && ok;
    ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - a).count());
  }
  return percentile(ms, 0.5);
}

/// Polls GET /readyz until 200; seconds since the child's spawn, or -1.
double ready_after(const Child& c) {
  if (c.port() <= 0) return -1;
  auto cli = client(c.port());
  cli->set_keep_alive(false);
  for (int i = 0; i < 20000; ++i) {
    auto r = cli->Get("/readyz");
    if (r && r->status == 200) return seconds_since(c.started());
    std::this_thread::sleep_for(std::chrono::microseconds(500));
  }
  return -1;
}

void storage_and_startup(const Options& o, const std::vector<std::string>& epochs) {
  const std::string db = o.dir + "/track.db";
  std::string id, key;
  {
    Child server(serve_args(o, db, false), o.dir + "/track.log", false);
    const double ready_s = ready_after(server);
    row("start-up", "fresh database: spawn to listening / to /readyz 200",
        fmt("%.0f ms / %.0f ms", server.listening_s() * 1000, ready_s * 1000), "-");
    if (server.port() <= 0) return;
    key = make_device_key(server.port());
    auto client_ptr = client(server.port());
    httplib::Client& c = *client_ptr;
    id = open_session(c, key);
    const std::size_t hour = std::min<std::size_t>(3600, epochs.size());
    for (std::size_t i = 0; i < hour; i += 100) {
      auto r = c.Post(("/v1/sessions/" + id + "/epochs").c_str(), bearer(key),
                      json_array(epochs, i, std::min<std::size_t>(100, hour - i)), "application/json");
      if (!r || r->status != 200) {
        row("storage", "one-hour track", "upload failed", "-");
        return;
      }
    }
    std::size_t json_bytes = 0, geojson_bytes = 0;
    bool ok = true;
    const std::string track = "/v1/sessions/" + id + "/track";
    const double json_ms = median_ms(
        [&] {
          auto r = c.Get((track + "?limit=3600").c_str(), bearer(key));
          if (r) json_bytes = r->body.size();
          return r && r->status == 200 && r->body.find("\"items\":[{") != std::string::npos;
        },
        7, ok);
    row("storage", fmt("one-hour track query (%zu epochs, JSON)", hour),
        fmt("%.1f ms (median of 7, %.0f KB)%s", json_ms, json_bytes / 1024.0, ok ? "" : " FAILED"),
        verdict("<50 ms", ok && json_ms < 50));
    const double geo_ms = median_ms(
        [&] {
          auto r = c.Get((track + "?format=geojson").c_str(), bearer(key));
          if (r) geojson_bytes = r->body.size();
          return r && r->status == 200;
        },
        7, ok);
    row("storage", "GeoJSON export of it",
        fmt("%.1f ms (median of 7, %.0f KB)%s", geo_ms, geojson_bytes / 1024.0, ok ? "" : " FAILED"), "-");
    const double smooth_ms = median_ms(
        [&] {
          auto r = c.Get((track + "?limit=3600&smoothed=true").c_str(), bearer(key));
          return r && r->status == 200;
        },
        3, ok);
    row("storage", "RTS-smoothed track of it (replay of the stored epochs + smoother, JSON)",
        fmt("%.1f ms (median of 3)%s", smooth_ms, ok ? "" : " FAILED"), verdict("<50 ms", ok && smooth_ms < 50));
  }
  Child again(serve_args(o, db, false), o.dir + "/track.log", false);
  const double ready_s = ready_after(again);
  row("start-up", "restart, replaying one open one-hour session: spawn to listening / to /readyz 200",
      fmt("%.0f ms / %.0f ms", again.listening_s() * 1000, ready_s * 1000), "-");
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string { return i + 1 < argc ? argv[++i] : ""; };
    if (a == "--seconds")
      o.seconds = std::atof(next().c_str());
    else if (a == "--ws") {
      o.ws_sessions.clear();
      std::stringstream ss(next());
      for (std::string item; std::getline(ss, item, ',');)
        if (std::atoi(item.c_str()) > 0) o.ws_sessions.push_back(std::atoi(item.c_str()));
    } else if (a == "--ws-seconds")
      o.ws_seconds = std::atof(next().c_str());
    else if (a == "--prefilter")
      o.prefilter = next();
    else if (a == "--synchronous")
      o.synchronous = next();
    else if (a == "--http-threads")
      o.http_threads = std::atoi(next().c_str());
    else if (a == "--skip-http")
      o.http = false;
    else if (a == "--skip-ws")
      o.ws = false;
    else if (a == "--skip-storage")
      o.storage = false;
    else if (a == "--tls-cert")
      o.tls_cert = next();
    else if (a == "--tls-key")
      o.tls_key = next();
    else if (a == "--batches" || a == "--connections") {
      std::vector<int>& v = a == "--batches" ? o.batches : o.connections;
      v.clear();
      std::stringstream ss(next());
      for (std::string item; std::getline(ss, item, ',');)
        if (std::atoi(item.c_str()) > 0) v.push_back(std::atoi(item.c_str()));
    } else {
      std::fprintf(
          stderr,
          "usage: wikaf_bench_service [--seconds S] [--ws N,...] [--ws-seconds S] [--prefilter NAME] "
          "[--synchronous full|normal] [--http-threads N] [--batches B,...] [--connections C,...] [--skip-http] "
          "[--skip-ws] [--skip-storage] [--tls-cert PEM --tls-key PEM]\n");
      return 2;
    }
  }
  if (o.tls_cert.empty() != o.tls_key.empty()) {
    std::fprintf(stderr, "wikaf_bench_service: --tls-cert and --tls-key go together\n");
    return 2;
  }
  o.seconds = std::clamp(o.seconds, 0.5, 60.0);
  o.ws_seconds = std::clamp(o.ws_seconds, 1.0, 120.0);
  const unsigned long long open_files = bench::raise_open_file_limit();  // one socket per session each side
  o.dir = bench::make_temp_dir("wikaf-bench");
  if (o.dir.empty()) return 1;
  signal(SIGPIPE, SIG_IGN);

  const std::vector<std::string> epochs = bench::hour_walk_epoch_texts();
  std::fprintf(
      stderr,
      "service benchmark: %zu epochs of %zu bytes on average, prefilter %s, synchronous=%s, HTTP "
      "threads %s, open files %llu, temp %s\n",
      epochs.size(),
      [&] {
        std::size_t b = 0;
        for (auto& e : epochs) b += e.size();
        return b / epochs.size();
      }(),
      o.prefilter.empty() ? "(the service's default, the knowledge base)" : o.prefilter.c_str(), o.synchronous.c_str(),
      o.http_threads > 0 ? std::to_string(o.http_threads).c_str() : "(the service's default)", open_files,
      o.dir.c_str());
  if (o.storage) storage_and_startup(o, epochs);
  if (o.http) http_benchmarks(o, epochs);
  if (o.ws)
    for (int n : o.ws_sessions) {
      if (static_cast<unsigned long long>(n) + 100 > open_files) {
        row(fmt("WebSocket, %d sessions at 1 Hz", n), "-", fmt("skipped: open-file limit %llu", open_files), "-");
        continue;
      }
      if (o.tls_cert.empty())
        ws_benchmark<false>(o, epochs, n);
      else
        ws_benchmark<true>(o, epochs, n);
    }
  std::error_code ec;
  std::filesystem::remove_all(o.dir, ec);
  return 0;
}
