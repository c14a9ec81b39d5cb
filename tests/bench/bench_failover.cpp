// Failover time of a cluster (issue 19; docs/scaling.md): sessions that live on one node, each with
// a long stored history, streaming at 1 Hz through HAProxy, when that node is killed (SIGKILL) or
// paused (SIGSTOP). Printed: for every moved session, the time from the signal to its first
// estimate answered by another node, as a distribution.
//
// Usage: wikaf_bench_failover --url http://HAPROXY --admin-key K --victim NODE_ID --victim-pid PID
//          [--sessions 1000] [--epochs 1800] [--signal KILL|STOP] [--threads 32] [--timeout-s 120]
// The victim is told by its Wikaf-Node header (the nodes run with --node-id). Sessions are opened
// through HAProxy until `sessions` of them answer from the victim; the others are closed. Each is
// filled with `epochs` epochs at speed (batches of 200), then all stream one epoch a second; after
// 10 s the victim gets the signal (SIGSTOP: SIGCONT once every session has moved or at the timeout).
// Each session streams from its own thread on its own keep-alive connection, as a phone does
// (--threads is the fill's parallelism).
// An epoch that fails (a closed connection, a 5xx, a 503 session_moving) is sent again, same seq,
// 0.1 s later (or after its Retry-After).
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/transport/http_client.hpp"
#include "tests/load/synthetic_epochs.hpp"

namespace {

using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

struct Options {
  std::string host = "127.0.0.1", admin_key, victim;
  int port = 0, victim_pid = 0, sessions = 1000, threads = 32;
  long long epochs = 1800;
  std::string signal = "KILL";
  double timeout_s = 120;
};

struct Walker {
  std::string id;
  int k = 0;
  long long next_seq = 0;
  double first_moved_s = -1;  ///< since the signal, s; -1 = not yet
};

wikaf::app::HttpClientResponse call(const Options& o, const std::string& key, const std::string& method,
                                    const std::string& path, const std::string& body = "") {
  return wikaf::app::http_call(o.host, o.port, method, path, body, "application/json",
                               {{"Authorization", "Bearer " + key}}, 10.0);
}

std::string batch(int k, long long from, long long to) {
  std::string s = "[";
  for (long long n = from; n < to; ++n) {
    if (n > from) s += ',';
    s += wikaf::load::epoch_json(k, n);
  }
  return s + "]";
}

bool parse(int argc, char** argv, Options& o) {
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i], v = argv[i + 1];
    if (a == "--url") {
      const auto colon = v.rfind(':');
      if (v.rfind("http://", 0) != 0 || colon == std::string::npos) return false;
      o.host = v.substr(7, colon - 7);
      o.port = std::atoi(v.c_str() + colon + 1);
    } else if (a == "--admin-key") {
      o.admin_key = v;
    } else if (a == "--victim") {
      o.victim = v;
    } else if (a == "--victim-pid") {
      o.victim_pid = std::atoi(v.c_str());
    } else if (a == "--sessions") {
      o.sessions = std::atoi(v.c_str());
    } else if (a == "--epochs") {
      o.epochs = std::atoll(v.c_str());
    } else if (a == "--signal") {
      o.signal = v;
    } else if (a == "--threads") {
      o.threads = std::atoi(v.c_str());
    } else if (a == "--timeout-s") {
      o.timeout_s = std::atof(v.c_str());
    } else {
      return false;
    }
  }
  return o.port > 0 && !o.admin_key.empty() && !o.victim.empty() && o.victim_pid > 0 && o.sessions > 0 &&
         o.epochs > 1 && (o.signal == "KILL" || o.signal == "STOP");
}

/// Opens sessions until `sessions` answer from the victim; their first epoch (seq 0) is stored.
std::vector<Walker> open_on_victim(const Options& o, const std::string& key) {
  std::vector<Walker> out;
  for (int k = 0; static_cast<int>(out.size()) < o.sessions && k < o.sessions * 20; ++k) {
    auto r = call(o, key, "POST", "/v1/sessions", wikaf::load::kSessionSetupJson);
    if (r.status != 201) continue;
    const std::string id = json::parse(r.body, nullptr, false).value("id", "");
    auto e = call(o, key, "POST", "/v1/sessions/" + id + "/epochs", batch(k, 0, 1));
    if (e.status == 200 && e.header("Wikaf-Node") == o.victim)
      out.push_back({id, k, 1, -1});
    else
      call(o, key, "DELETE", "/v1/sessions/" + id);
  }
  return out;
}

template <class Fn>
void in_parallel(int threads, std::size_t n, Fn fn) {
  std::atomic<std::size_t> next{0};
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t)
    pool.emplace_back([&] {
      for (std::size_t i; (i = next++) < n;) fn(i);
    });
  for (auto& th : pool) th.join();
}

void print_distribution(const std::vector<Walker>& walkers, const Options& o) {
  std::vector<double> moved;
  for (const Walker& w : walkers)
    if (w.first_moved_s >= 0) moved.push_back(w.first_moved_s);
  using wikaf::load::percentile;
  std::printf("| cluster | failover (SIG%s), %d sessions x %lld epochs: moved | %zu of %zu |\n", o.signal.c_str(),
              o.sessions, o.epochs, moved.size(), walkers.size());
  std::printf(
      "| cluster | failover (SIG%s): signal to first estimate elsewhere, p50 / p90 / p99 / max | "
      "%.2f / %.2f / %.2f / %.2f s |\n",
      o.signal.c_str(), percentile(moved, 0.5), percentile(moved, 0.9), percentile(moved, 0.99),
      moved.empty() ? 0.0 : *std::max_element(moved.begin(), moved.end()));
  // The distribution: how many had moved by each time since the signal.
  std::string within;
  for (const double limit_s : {0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 12.0, 15.0, 20.0}) {
    const auto n = std::count_if(moved.begin(), moved.end(), [&](double t_s) { return t_s <= limit_s; });
    char part[48];
    std::snprintf(part, sizeof part, "%s%td by %.1f s", within.empty() ? "" : ", ", n, limit_s);
    within += part;
  }
  std::printf("| cluster | failover (SIG%s): sessions moved by a time after the signal | %s |\n", o.signal.c_str(),
              within.c_str());
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  if (!parse(argc, argv, o)) {
    std::fprintf(stderr, "usage: see the comment at the top of tests/bench/bench_failover.cpp\n");
    return 2;
  }
  auto made = call(o, o.admin_key, "POST", "/v1/keys", R"({"role":"device","user":"failover-bench"})");
  if (made.status != 201) {
    std::fprintf(stderr, "creating a device key: %d %s\n", made.status, made.body.c_str());
    return 1;
  }
  const std::string key = json::parse(made.body, nullptr, false).value("key", "");
  std::vector<Walker> walkers = open_on_victim(o, key);
  std::fprintf(stderr, "%zu sessions on %s; filling %lld epochs each\n", walkers.size(), o.victim.c_str(), o.epochs);
  in_parallel(o.threads, walkers.size(), [&](std::size_t i) {
    Walker& w = walkers[i];
    while (w.next_seq < o.epochs) {
      const long long to = std::min(o.epochs, w.next_seq + 200);
      if (call(o, key, "POST", "/v1/sessions/" + w.id + "/epochs", batch(w.k, w.next_seq, to)).status == 200)
        w.next_seq = to;
    }
  });
  // Stream at 1 Hz; the signal after 10 s.
  std::fprintf(stderr, "filled; streaming at 1 Hz, SIG%s to %s in 10 s\n", o.signal.c_str(), o.victim.c_str());
  std::mutex mutex;
  Clock::time_point signalled{};
  bool sent = false;
  std::thread killer([&] {
    std::this_thread::sleep_for(std::chrono::seconds(10));
    std::lock_guard lock(mutex);
    ::kill(o.victim_pid, o.signal == "KILL" ? SIGKILL : SIGSTOP);
    signalled = Clock::now();
    sent = true;
  });
  // One thread a walker, so that one session's slow answer (a takeover, a request to the paused
  // node) delays no other; their epochs spread evenly over the second. A walker stops once another
  // node has answered it.
  const auto start = Clock::now();
  const auto deadline = start + std::chrono::duration<double>(10 + o.timeout_s);
  std::vector<std::thread> streams;
  streams.reserve(walkers.size());
  for (std::size_t i = 0; i < walkers.size(); ++i)
    streams.emplace_back([&, i] {
      Walker& w = walkers[i];
      wikaf::app::KeepAliveHttpClient conn(o.host, o.port, 10.0);  // a phone's one keep-alive connection
      auto due = start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(
                             static_cast<double>(i) / static_cast<double>(walkers.size())));
      while (due < deadline) {
        std::this_thread::sleep_until(due);
        auto r = conn.call("POST", "/v1/sessions/" + w.id + "/epochs", batch(w.k, w.next_seq, w.next_seq + 1),
                           "application/json", {{"Authorization", "Bearer " + key}});
        if (r.status == 200) {
          ++w.next_seq;
          due += std::chrono::seconds(1);
          std::lock_guard lock(mutex);
          if (sent && r.header("Wikaf-Node") != o.victim) {
            w.first_moved_s = std::chrono::duration<double>(Clock::now() - signalled).count();
            return;
          }
        } else {  // resent, same seq: after its Retry-After or 0.1 s
          const double wait_s = r.header("Retry-After").empty() ? 0.1 : std::atof(r.header("Retry-After").c_str());
          due = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(wait_s));
        }
      }
    });
  for (auto& th : streams) th.join();
  killer.join();
  if (o.signal == "STOP") ::kill(o.victim_pid, SIGCONT);
  print_distribution(walkers, o);
  return 0;
}
