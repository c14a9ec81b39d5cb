// The soak load client: N WebSocket sessions against a running `wikaf serve`, each sending one epoch
// per second and reading its estimate, with random disconnects (clean closes and dropped sockets)
// and reconnects that attach to the same session again. Every 10 s it samples the server's resident
// memory (/proc/PID/status VmRSS) and open file descriptors (/proc/PID/fd) and prints a line; at the
// end a summary: errors, resident memory growth after the warm-up, descriptors at start and end.
// Exit status 0 only if there was no error, the growth stayed under 5 % and no descriptor leaked.
//
// Usage: wikaf_soak_client --port HTTP --ws-port WS --pid PID --admin-key KEY
//                          [--sessions 2000] [--minutes 20] [--disconnect-per-s 0.003] [--seed 1]
#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/transport/http_server.hpp"
#include "tests/load/synthetic_epochs.hpp"

namespace {

namespace beast = boost::beast;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;
using wikaf::load::epoch_json;
using wikaf::load::percentile;

struct Options {
  int port = 0, ws_port = 0, pid = 0;
  std::string admin_key;
  int sessions = 2000;
  double minutes = 20;
  double disconnect_per_s = 0.003;  ///< per session: on average one disconnect every 5.5 min
  unsigned seed = 1;
};

struct Stats {
  long long sent = 0, answered = 0, errors = 0, disconnects = 0, reconnects = 0, timeouts = 0;
  std::vector<double> latency_ms;
  std::map<std::string, long long> error_kinds;
  void error(const std::string& kind, const std::string& detail) {
    ++errors;
    if (error_kinds[kind]++ < 3)
      std::fprintf(stderr, "soak: error %s: %s\n", kind.c_str(), detail.substr(0, 200).c_str());
  }
};

class Session : public std::enable_shared_from_this<Session> {
 public:
  Session(net::io_context& ioc, const Options& o, Stats& stats, std::mt19937& rng, int k, std::string key,
          std::string id)
      : ioc_(ioc), o_(o), stats_(stats), rng_(rng), k_(k), key_(std::move(key)), id_(std::move(id)), timer_(ioc) {}

  void start(Clock::duration delay) {
    wait(delay, [self = shared_from_this()] { self->connect(); });
  }
  void stop() {
    stopping_ = true;
    timer_.cancel();
    if (ws_) {
      beast::error_code ec;
      beast::get_lowest_layer(*ws_).socket().close(ec);  // ends what is pending
    }
  }
  bool connected() const { return connected_; }

 private:
  template <class F>
  void wait(Clock::duration d, F f) {
    timer_.expires_after(d);
    timer_.async_wait([f = std::move(f), self = shared_from_this()](beast::error_code ec) {
      if (!ec && !self->stopping_) f();
    });
  }
  void fail(const std::string& kind, const beast::error_code& ec) {
    if (stopping_ || closing_) return;
    stats_.error(kind, ec.message());
    reconnect_later();
  }
  void reconnect_later() {
    connected_ = false;
    ws_.reset();
    const auto d = std::chrono::milliseconds(200 + rng_() % 1800);
    wait(d, [self = shared_from_this()] {
      ++self->stats_.reconnects;
      self->connect();
    });
  }
  void connect() {
    closing_ = false;
    ws_ = std::make_unique<websocket::stream<beast::tcp_stream>>(net::make_strand(ioc_));
    beast::get_lowest_layer(*ws_).expires_after(std::chrono::seconds(10));
    const tcp::endpoint ep(net::ip::make_address("127.0.0.1"), static_cast<unsigned short>(o_.ws_port));
    beast::get_lowest_layer(*ws_).async_connect(ep, [self = shared_from_this()](beast::error_code ec) {
      if (ec) return self->fail("connect", ec);
      beast::get_lowest_layer(*self->ws_).expires_never();
      self->ws_->set_option(websocket::stream_base::timeout::suggested(beast::role_type::client));
      const std::string key = self->key_;
      self->ws_->set_option(websocket::stream_base::decorator(
          [key](websocket::request_type& req) { req.set(beast::http::field::authorization, "Bearer " + key); }));
      self->ws_->async_handshake("127.0.0.1", "/v1/ws", [self](beast::error_code ec2) {
        if (ec2) return self->fail("handshake", ec2);
        self->read_expect("ready", [self] {
          self->write(json({{"type", "attach"}, {"session_id", self->id_}}).dump(), [self] {
            self->read_expect("attached", [self] {
              self->connected_ = true;
              self->tick();
            });
          });
        });
      });
    });
  }
  template <class F>
  void write(std::string text, F then) {
    out_ = std::move(text);
    ws_->text(true);
    ws_->async_write(net::buffer(out_),
                     [self = shared_from_this(), then = std::move(then)](beast::error_code ec, std::size_t) {
                       if (ec) return self->fail("write", ec);
                       then();
                     });
  }
  template <class F>
  void read_expect(const char* type, F then) {
    in_.clear();
    ws_->async_read(in_, [self = shared_from_this(), type, then = std::move(then)](beast::error_code ec, std::size_t) {
      if (ec) return self->fail(std::string("read ") + type, ec);
      const json j = json::parse(beast::buffers_to_string(self->in_.data()), nullptr, false);
      if (!j.is_object() || j.value("type", "") != type) {
        self->stats_.error(std::string("answer to ") + type, j.is_object() ? j.dump() : "not JSON");
        return self->reconnect_later();
      }
      then();
    });
  }
  void tick() {
    // Random disconnects: a clean close or a dropped socket, then a reconnect.
    const double p = o_.disconnect_per_s;
    if (p > 0 && std::uniform_real_distribution<double>(0, 1)(rng_) < p) {
      ++stats_.disconnects;
      closing_ = true;
      connected_ = false;
      if (rng_() % 2) {
        ws_->async_close(websocket::close_code::normal,
                         [self = shared_from_this()](beast::error_code) { self->reconnect_later(); });
      } else {
        beast::error_code ec;
        beast::get_lowest_layer(*ws_).socket().close(ec);
        reconnect_later();
      }
      return;
    }
    const auto sent_at = Clock::now();
    ++stats_.sent;
    write(epoch_json(k_, seq_), [self = shared_from_this(), sent_at] {
      // At most 10 s for the answer.
      beast::get_lowest_layer(*self->ws_).expires_after(std::chrono::seconds(10));
      self->in_.clear();
      self->ws_->async_read(self->in_, [self, sent_at](beast::error_code ec, std::size_t) {
        if (self->ws_) beast::get_lowest_layer(*self->ws_).expires_never();
        if (ec) {
          if (ec == beast::error::timeout) ++self->stats_.timeouts;
          return self->fail("read estimate", ec);
        }
        const json j = json::parse(beast::buffers_to_string(self->in_.data()), nullptr, false);
        if (!j.is_object() || j.value("type", "") != "estimate") {
          self->stats_.error("answer", j.is_object() ? j.dump() : "not JSON");
        } else {
          ++self->stats_.answered;
          self->stats_.latency_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - sent_at).count());
          ++self->seq_;
        }
        // The next epoch one second after this one was sent.
        const auto next = sent_at + std::chrono::seconds(1);
        self->wait(std::max<Clock::duration>(next - Clock::now(), Clock::duration::zero()), [self] { self->tick(); });
      });
    });
  }

  net::io_context& ioc_;
  const Options& o_;
  Stats& stats_;
  std::mt19937& rng_;
  int k_;
  std::string key_, id_;
  net::steady_timer timer_;
  std::unique_ptr<websocket::stream<beast::tcp_stream>> ws_;
  beast::flat_buffer in_;
  std::string out_;
  long long seq_ = 0;
  bool connected_ = false, stopping_ = false, closing_ = false;
};

long rss_kb(int pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::atol(line.c_str() + 6);
  return -1;
}

int fd_count(int pid) {
  std::error_code ec;
  int n = 0;
  for (auto it = std::filesystem::directory_iterator("/proc/" + std::to_string(pid) + "/fd", ec);
       !ec && it != std::filesystem::directory_iterator(); it.increment(ec))
    ++n;
  return ec && n == 0 ? -1 : n;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i], v = argv[i + 1];
    if (a == "--port")
      o.port = std::atoi(v.c_str());
    else if (a == "--ws-port")
      o.ws_port = std::atoi(v.c_str());
    else if (a == "--pid")
      o.pid = std::atoi(v.c_str());
    else if (a == "--admin-key")
      o.admin_key = v;
    else if (a == "--sessions")
      o.sessions = std::atoi(v.c_str());
    else if (a == "--minutes")
      o.minutes = std::atof(v.c_str());
    else if (a == "--disconnect-per-s")
      o.disconnect_per_s = std::atof(v.c_str());
    else if (a == "--seed")
      o.seed = static_cast<unsigned>(std::atoi(v.c_str()));
    else {
      std::fprintf(stderr, "soak: unknown option %s\n", a.c_str());
      return 2;
    }
  }
  if (!o.port || !o.ws_port || !o.pid || o.admin_key.empty()) {
    std::fprintf(stderr, "usage: %s --port P --ws-port W --pid PID --admin-key K [--sessions N] [--minutes M]\n",
                 argv[0]);
    return 2;
  }
  // Keys (one user per 100 sessions) and sessions, over HTTP.
  auto call = [&](const std::string& method, const std::string& path, const std::string& key, const std::string& body) {
    return wikaf::app::http_call("127.0.0.1", o.port, method, path, body, "application/json",
                                 {{"Authorization", "Bearer " + key}}, 30.0);
  };
  std::vector<std::string> keys, ids;
  for (int u = 0; u * 100 < o.sessions; ++u) {
    auto r =
        call("POST", "/v1/keys", o.admin_key, json({{"role", "device"}, {"user", "soak" + std::to_string(u)}}).dump());
    if (r.status != 201) {
      std::fprintf(stderr, "soak: cannot create a key: %d %s %s\n", r.status, r.error.c_str(), r.body.c_str());
      return 1;
    }
    keys.push_back(json::parse(r.body).value("key", ""));
  }
  const auto setup_t0 = Clock::now();
  for (int k = 0; k < o.sessions; ++k) {
    auto r = call("POST", "/v1/sessions", keys[k / 100], wikaf::load::kSessionSetupJson);
    if (r.status != 201) {
      std::fprintf(stderr, "soak: cannot open session %d: %d %s %s\n", k, r.status, r.error.c_str(), r.body.c_str());
      return 1;
    }
    ids.push_back(json::parse(r.body).value("id", ""));
  }
  std::printf(
      "soak: %d sessions opened in %.1f s; %d WebSocket clients at 1 epoch/s for %.1f min, "
      "disconnect rate %.4f/s per session\n",
      o.sessions, std::chrono::duration<double>(Clock::now() - setup_t0).count(), o.sessions, o.minutes,
      o.disconnect_per_s);
  std::fflush(stdout);

  const int fd_base = fd_count(o.pid);  // before any WebSocket client
  const long rss_base = rss_kb(o.pid);
  net::io_context ioc;
  Stats stats;
  std::mt19937 rng(o.seed);
  std::vector<std::shared_ptr<Session>> sessions;
  for (int k = 0; k < o.sessions; ++k) {
    sessions.push_back(std::make_shared<Session>(ioc, o, stats, rng, k, keys[k / 100], ids[k]));
    sessions.back()->start(std::chrono::milliseconds(rng() % 5000));  // ramp up over 5 s
  }
  const auto t0 = Clock::now();
  const double duration_s = o.minutes * 60.0;
  const double warmup_s = std::max(60.0, 0.2 * duration_s);
  long rss_warm = -1, rss_end = -1, rss_max = 0;
  int fd_start = -1, fd_end = -1, fd_max = 0, fd_warm = -1;
  long long answered_before = 0;
  // (time since t0, latencies recorded by then) at each sample: the windows' bounds.
  std::vector<std::pair<double, std::size_t>> marks = {{0.0, 0}};
  std::printf("%8s %10s %6s %10s %9s %8s %8s %10s\n", "t_s", "rss_kB", "fds", "connected", "epochs/s", "errors",
              "discon", "p99_ms");
  net::steady_timer sampler(ioc);
  std::function<void()> sample = [&] {
    const double t = std::chrono::duration<double>(Clock::now() - t0).count();
    const long rss = rss_kb(o.pid);
    const int fds = fd_count(o.pid);
    int connected = 0;
    for (const auto& s : sessions) connected += s->connected();
    if (fd_start < 0) fd_start = fds;
    if (rss_warm < 0 && t >= warmup_s) rss_warm = rss, fd_warm = fds;
    rss_max = std::max(rss_max, rss);
    fd_max = std::max(fd_max, fds);
    rss_end = rss;
    fd_end = fds;
    // This 10 s window's answers.
    std::vector<double> recent(stats.latency_ms.begin() + static_cast<std::ptrdiff_t>(marks.back().second),
                               stats.latency_ms.end());
    marks.emplace_back(t, stats.latency_ms.size());
    std::printf("%8.0f %10ld %6d %10d %9.0f %8lld %8lld %10.1f\n", t, rss, fds, connected,
                static_cast<double>(stats.answered - answered_before) / 10.0, stats.errors, stats.disconnects,
                percentile(recent, 0.99));
    std::fflush(stdout);
    answered_before = stats.answered;
    if (rss < 0) {
      std::fprintf(stderr, "soak: the server (pid %d) is gone\n", o.pid);
      stats.error("server", "gone");
      ioc.stop();
      return;
    }
    if (t >= duration_s) {
      for (auto& s : sessions) s->stop();
      return;
    }
    sampler.expires_after(std::chrono::seconds(10));
    sampler.async_wait([&](beast::error_code ec) {
      if (!ec) sample();
    });
  };
  sampler.expires_after(std::chrono::seconds(10));
  sampler.async_wait([&](beast::error_code ec) {
    if (!ec) sample();
  });
  ioc.run();
  // After the clients are gone, the server must give back their descriptors.
  std::this_thread::sleep_for(std::chrono::seconds(3));
  const int fd_after = fd_count(o.pid);
  const long rss_after = rss_kb(o.pid);
  const double growth_pct =
      rss_warm > 0 ? 100.0 * static_cast<double>(rss_end - rss_warm) / static_cast<double>(rss_warm) : 0;
  const double elapsed_s = std::chrono::duration<double>(Clock::now() - t0).count();
  std::printf("\nsoak summary: %d sessions, %.1f min\n", o.sessions, elapsed_s / 60.0);
  std::printf("  epochs sent %lld, answered %lld (%.0f/s), errors %lld, timeouts %lld\n", stats.sent, stats.answered,
              static_cast<double>(stats.answered) / elapsed_s, stats.errors, stats.timeouts);
  for (const auto& [kind, n] : stats.error_kinds) std::printf("    error %s: %lld\n", kind.c_str(), n);
  std::printf("  disconnects %lld, reconnects %lld\n", stats.disconnects, stats.reconnects);
  std::printf("  latency p50 %.1f ms, p99 %.1f ms, max %.1f ms\n", percentile(stats.latency_ms, 0.5),
              percentile(stats.latency_ms, 0.99), percentile(stats.latency_ms, 1.0));
  std::printf("  server RSS after warm-up (%.0f s) %.1f MB, at the end %.1f MB, max %.1f MB: growth %+.2f %%\n",
              warmup_s, rss_warm / 1024.0, rss_end / 1024.0, rss_max / 1024.0, growth_pct);
  std::printf(
      "  server fds: before the clients %d, first sample %d, after warm-up %d, at the end %d (max %d), "
      "3 s after the clients left %d\n",
      fd_base, fd_start, fd_warm, fd_end, fd_max, fd_after);
  std::printf("  server RSS before the clients %.1f MB, 3 s after they left %.1f MB\n", rss_base / 1024.0,
              rss_after / 1024.0);
  // Flat latency: the p99 of the last stretch against the first one after the warm-up (10 minutes
  // each, or a third of the time after the warm-up in a shorter run).
  const double stretch_s = std::min(600.0, (duration_s - warmup_s) / 3.0);
  const auto answers_between = [&](double from_s, double to_s) {
    std::size_t a = marks.back().second, b = marks.back().second;
    for (const auto& [t, i] : marks) {
      if (t <= from_s + 1e-9) a = i;
      if (t <= to_s + 1e-9) b = i;
    }
    return std::vector<double>(stats.latency_ms.begin() + static_cast<std::ptrdiff_t>(std::min(a, b)),
                               stats.latency_ms.begin() + static_cast<std::ptrdiff_t>(b));
  };
  const std::vector<double> first = answers_between(warmup_s, warmup_s + stretch_s);
  const std::vector<double> last = answers_between(duration_s - stretch_s, duration_s);
  const double p99_first = percentile(first, 0.99), p99_last = percentile(last, 0.99);
  const bool latency_flat = stretch_s > 0 && !first.empty() && !last.empty() && p99_last <= 1.2 * p99_first;
  std::printf(
      "  latency p99 of the first %.1f min after the warm-up %.1f ms (%zu answers), of the last %.1f min "
      "%.1f ms (%zu answers): %+.0f %% (flat: within +20 %%)\n",
      stretch_s / 60.0, p99_first, first.size(), stretch_s / 60.0, p99_last, last.size(),
      p99_first > 0 ? 100.0 * (p99_last - p99_first) / p99_first : 0.0);
  const bool fd_ok = fd_after >= 0 && fd_base >= 0 && fd_after <= fd_base + 5;
  const bool ok = stats.errors == 0 && growth_pct < 5.0 && fd_ok && latency_flat;
  std::printf("  %s\n", ok ? "PASS: no errors, memory flat, no descriptor leak, latency flat" : "FAIL");
  return ok ? 0 : 1;
}
