// The front door (issue 18) as an attacker tries it, against the real `wikaf serve` binary: slow
// heads and bodies, idle and trickling connections that must not starve a bystander (HTTP and
// WebSocket on the one port), unauthenticated WebSockets, the connection limits, the open-file
// limit, duplicate Content-Length, the device WebSocket endpoint and a second key on it, /metrics
// behind a key, the failed-authentication limiter and TLS. Attackers bind 127.0.0.2, 127.0.0.3, ...;
// the well-behaved client is 127.0.0.1. Every wait is bounded (a few seconds per test).
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>

#include <atomic>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "front_door_peer.hpp"
#include "service_process.hpp"
#include "service_test_util.hpp"

namespace wikaf::app {
namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// The i-th attacker address: 127.0.0.2, 127.0.0.3, ... (spread over n_addresses).
std::string attacker(int i, int n_addresses = 1) { return "127.0.0." + std::to_string(2 + i % n_addresses); }

/// GET /livez from source on a fresh connection: the status if answered within timeout_s, else 0.
int livez(int port, const std::string& source, double timeout_s) {
  Peer p(source, port);
  if (!p.ok() || !p.send_all(http_request("GET", "/livez"))) return 0;
  return p.http_response(timeout_s).status;
}

/// The service's CPU time so far (user + system, /proc/PID/stat), s.
double cpu_s(pid_t pid) {
  std::string stat = read_text("/proc/" + std::to_string(pid) + "/stat");
  const auto paren = stat.rfind(')');
  if (paren == std::string::npos) return -1;
  std::istringstream rest(stat.substr(paren + 2));  // from field 3 (state) on
  std::string field;
  unsigned long long utime = 0, stime = 0;
  for (int f = 3; f <= 15 && rest >> field; ++f) {
    if (f == 14) utime = std::stoull(field);
    if (f == 15) stime = std::stoull(field);
  }
  return static_cast<double>(utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

/// A message's "type" ("" if it is not an object).
std::string type_of(const json& message) { return message.is_object() ? message.value("type", "") : ""; }

/// True if one of the process's threads is running or waiting for a core (state R).
bool any_thread_runnable(pid_t pid) {
  std::error_code ec;
  for (auto it = std::filesystem::directory_iterator("/proc/" + std::to_string(pid) + "/task", ec);
       !ec && it != std::filesystem::directory_iterator(); it.increment(ec)) {
    const std::string stat = read_text(it->path().string() + "/stat");
    const auto paren = stat.rfind(')');
    if (paren != std::string::npos && paren + 2 < stat.size() && stat[paren + 2] == 'R') return true;
  }
  return false;
}

std::size_t open_fds(pid_t pid) {
  std::error_code ec;
  std::size_t n = 0;
  for (auto it = std::filesystem::directory_iterator("/proc/" + std::to_string(pid) + "/fd", ec);
       !ec && it != std::filesystem::directory_iterator(); it.increment(ec))
    ++n;
  return n;
}

class FrontDoorTest : public ::testing::Test {
 protected:
  void SetUp() override {
    rlimit lim{};  // the attackers' sockets are this process's files
    if (getrlimit(RLIMIT_NOFILE, &lim) == 0 && lim.rlim_cur < 4096) {
      lim.rlim_cur = std::min<rlim_t>(4096, lim.rlim_max);
      setrlimit(RLIMIT_NOFILE, &lim);
    }
  }
  /// Starts `wikaf serve` (pass-through prefilter, the test admin key) with the extra options;
  /// a fatal failure naming the options and quoting the log if it does not start (on a service
  /// without the issue-18 options this is where the test fails: "unknown option").
  void start(const std::vector<std::string>& extra) {
    std::vector<std::string> args = {"--prefilter", "pass-through", "--log-level", "info"};
    args.insert(args.end(), extra.begin(), extra.end());
    server_ = std::make_unique<ServiceProcess>(
        dir_.file("fd.db"), log_, args, std::vector<std::string>{std::string("WIKAF_ADMIN_KEY=") + kTestAdminKey});
    std::string joined;
    for (const auto& a : extra) joined += " " + a;
    ASSERT_GT(server_->port(), 0) << "wikaf serve did not start with" << joined
                                  << " (an option of issue 18's transport unknown?); its log:\n"
                                  << read_text(log_).substr(0, 2000) << "\nstdout: " << server_->output();
    api_.port = server_->port();
  }
  /// A key of role for user; its id in id (for revocation) if given.
  std::string key(const std::string& role, const std::string& user, std::string* id = nullptr) {
    const auto r = api_.call("POST", "/v1/keys", kTestAdminKey, json({{"role", role}, {"user", user}}).dump());
    EXPECT_EQ(r.status, 201) << r.body;
    const json j = json::parse(r.body, nullptr, false);
    if (id) *id = j.is_object() ? j.value("id", "") : "";
    return j.is_object() ? j.value("key", "") : "";
  }
  /// The number of epochs stored in the session (asked with the admin key).
  int epochs_in(const std::string& session) {
    const json s = json::parse(api_.call("GET", "/v1/sessions/" + session, kTestAdminKey).body, nullptr, false);
    return s.is_object() ? s.value("epochs", -1) : -1;
  }
  /// Sends a text message and returns the next text frame parsed (null if none within timeout_s).
  static json ws_ask(Peer& p, const std::string& text, double timeout_s = 2.0) {
    if (!p.send_all(ws_frame(0x1, text))) return nullptr;
    std::string payload;
    for (int op; (op = ws_next(p, payload, timeout_s)) != 0;)
      if (op == 0x1) return json::parse(payload, nullptr, false);
    return nullptr;
  }
  /// Sends an epoch and waits for the text frame answering it (skipping ready/attached); null if none.
  static json ws_epoch(Peer& p, const std::string& epoch, double timeout_s = 2.0) {
    json a = ws_ask(p, epoch, timeout_s);
    while (a.is_object() && (a.value("type", "") == "ready" || a.value("type", "") == "attached")) {
      std::string payload;
      if (ws_next(p, payload, timeout_s) != 0x1) return nullptr;
      a = json::parse(payload, nullptr, false);
    }
    return a;
  }

  TempDir dir_;
  std::string log_ = dir_.file("server.log");
  std::unique_ptr<ServiceProcess> server_;
  Api api_;
  const std::vector<std::string> epochs_ = walk_epochs_json();
};

TEST_F(FrontDoorTest, ATricklingRequestHeadIsClosedAfterTheHeadTimeout) {
  ASSERT_NO_FATAL_FAILURE(start({"--head-timeout-s", "1"}));
  Peer p(attacker(0), server_->port());
  ASSERT_TRUE(p.ok());
  const auto t0 = Clock::now();
  const std::string head = "GET /livez HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ";
  bool cut = false;
  for (std::size_t i = 0; i < 40 && !cut; ++i) {  // one byte every 200 ms, at most 8 s
    cut = !p.send_all(std::string(1, i < head.size() ? head[i] : 'a')) || p.closed_within(0.2);
  }
  const double closed_after_s = seconds_since(t0);
  EXPECT_TRUE(cut) << "a head trickling one byte every 200 ms was still open after " << closed_after_s << " s";
  EXPECT_LT(closed_after_s, 1.0 + 1.5) << "closed, but later than --head-timeout-s 1 + 1.5 s margin";
  EXPECT_GT(closed_after_s, 0.5) << "closed before the head timeout: refused for another reason?";
  EXPECT_EQ(p.buffer().find("HTTP/1.1 200"), std::string::npos) << p.buffer();
  EXPECT_EQ(livez(server_->port(), "127.0.0.1", 1.0), 200);
}

TEST_F(FrontDoorTest, ABodyBelowTheMinimumRateIsClosed) {
  ASSERT_NO_FATAL_FAILURE(start({"--head-timeout-s", "1", "--body-min-rate-bytes-per-s", "1000"}));
  const std::string device = key("device", "alice");
  const std::string session = api_.open_session(device);
  Peer p(attacker(0), server_->port());
  ASSERT_TRUE(p.ok());
  // 2000 bytes announced: allowed 1 s + 2000 / 1000 s = 3 s; sent at 10 bytes/s.
  const auto t0 = Clock::now();
  ASSERT_TRUE(p.send_all("POST /v1/sessions/" + session +
                         "/epochs HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer " + device +
                         "\r\nContent-Type: application/json\r\nContent-Length: 2000\r\n\r\n["));
  bool cut = false;
  while (!cut && seconds_since(t0) < 8.0) cut = !p.send_all(" ") || p.closed_within(0.1);
  const double closed_after_s = seconds_since(t0);
  EXPECT_TRUE(cut) << "a body at 10 bytes/s (minimum 1000) was still open after " << closed_after_s << " s";
  EXPECT_LT(closed_after_s, 3.0 + 1.5) << "closed later than head timeout + length / minimum rate + 1.5 s";
  EXPECT_GT(closed_after_s, 0.5) << "closed at once: the request was refused for another reason";
  const RawHttpResponse r = parse_http_response(p.buffer());
  EXPECT_TRUE(r.status == 0 || r.status == 408 || r.status == 400) << p.buffer().substr(0, 300);
  EXPECT_EQ(epochs_in(session), 0);
}

/// 200 idle connections and 16 trickling ones (one byte every 200 ms) from 127.0.0.2..127.0.0.6,
/// held while body() runs.
template <class Body>
void with_attackers(int port, Body body) {
  std::vector<std::unique_ptr<Peer>> idle, trickling;
  for (int i = 0; i < 200; ++i) idle.push_back(std::make_unique<Peer>(attacker(i, 4), port));
  for (int i = 0; i < 16; ++i) trickling.push_back(std::make_unique<Peer>("127.0.0.6", port));
  std::size_t connected = 0;
  for (const auto& p : idle) connected += p->ok();
  for (const auto& p : trickling) connected += p->ok();
  EXPECT_EQ(connected, 216u) << "the attackers could not all connect";
  std::atomic<bool> stop{false};
  std::thread trickle([&] {
    const std::string head = "GET /livez HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ";
    for (std::size_t i = 0; !stop; ++i) {
      for (auto& p : trickling) p->send_all(std::string(1, i < head.size() ? head[i] : 'a'));
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the service has accepted them
  body();
  stop = true;
  trickle.join();
}

TEST_F(FrontDoorTest, ABystanderIsAnsweredWhileAttackersHoldConnections) {
  ASSERT_NO_FATAL_FAILURE(start({}));
  const std::string device = key("device", "alice");
  const std::string session = api_.open_session(device);
  with_attackers(server_->port(), [&] {
    for (int i = 0; i < 5; ++i) {
      const auto t0 = Clock::now();
      EXPECT_EQ(livez(server_->port(), "127.0.0.1", 1.0), 200)
          << "GET /livez " << i << " not answered within 1 s while 200 idle and 16 trickling connections are held";
      EXPECT_LT(seconds_since(t0), 1.0);
    }
    Peer ws("127.0.0.1", server_->port());
    const auto t0 = Clock::now();
    ASSERT_EQ(ws_upgrade(ws, "/v1/ws", "", 1.0), 101) << "WebSocket on the HTTP port: " << ws.buffer().substr(0, 200);
    EXPECT_EQ(type_of(ws_ask(ws, json({{"type", "auth"}, {"key", device}}).dump(), 1.0)), "ready");
    EXPECT_EQ(type_of(ws_ask(ws, json({{"type", "attach"}, {"session_id", session}}).dump(), 1.0)), "attached");
    const json e = ws_epoch(ws, epochs_[0], 1.0);
    EXPECT_EQ(type_of(e), "estimate") << e.dump();
    EXPECT_LT(seconds_since(t0), 2.0) << "the WebSocket round trip (upgrade, auth, attach, epoch)";
  });
}

TEST_F(FrontDoorTest, AWebSocketThatNeverAuthenticatesIsClosedEvenIfItPings) {
  ASSERT_NO_FATAL_FAILURE(start({"--ws-auth-timeout-s", "1"}));
  const std::string device = key("device", "alice");
  Peer idle(attacker(0), server_->port()), authed("127.0.0.1", server_->port());
  ASSERT_EQ(ws_upgrade(idle, "/v1/ws"), 101) << idle.buffer().substr(0, 200);
  ASSERT_EQ(ws_upgrade(authed, "/v1/ws"), 101) << authed.buffer().substr(0, 200);
  ASSERT_EQ(type_of(ws_ask(authed, json({{"type", "auth"}, {"key", device}}).dump())), "ready");
  const auto t0 = Clock::now();
  bool cut = false;
  std::string payload;
  while (!cut && seconds_since(t0) < 6.0) {  // a ping every 200 ms
    idle.send_all(ws_frame(0x9, "hi"));
    const int op = ws_next(idle, payload, 0.2);
    cut = op == 0x8 || idle.closed();
  }
  EXPECT_TRUE(cut) << "an unauthenticated, pinging WebSocket was still open after " << seconds_since(t0) << " s";
  EXPECT_LT(seconds_since(t0), 1.0 + 1.5) << "closed later than --ws-auth-timeout-s 1 + 1.5 s margin";
  // The authenticated one, as old, stays: it answers a ping.
  ASSERT_TRUE(authed.send_all(ws_frame(0x9, "still")));
  EXPECT_EQ(ws_next(authed, payload, 1.0), 0xA) << "the authenticated WebSocket was closed too";
}

TEST_F(FrontDoorTest, ConnectionsOverThePerAddressLimitAreClosedAtOnce) {
  ASSERT_NO_FATAL_FAILURE(start({"--max-connections-per-address", "5"}));
  std::vector<std::unique_ptr<Peer>> held;
  for (int i = 0; i < 5; ++i) held.push_back(std::make_unique<Peer>("127.0.0.2", server_->port()));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  Peer sixth("127.0.0.2", server_->port());
  ASSERT_TRUE(sixth.ok());
  const auto t0 = Clock::now();
  sixth.send_all(http_request("GET", "/livez"));
  EXPECT_TRUE(sixth.closed_within(1.0)) << "the 6th connection from 127.0.0.2 was not closed";
  EXPECT_LT(seconds_since(t0), 1.0);
  // Refused without being served: closed at once, or with a 503 that says when to come back.
  const auto refused = parse_http_response(sixth.buffer());
  EXPECT_TRUE(refused.status == 0 || refused.status == 503) << "the 6th connection was served: " << sixth.buffer();
  if (refused.status == 503) {
    EXPECT_NE(sixth.buffer().find("Retry-After"), std::string::npos) << sixth.buffer();
  }
  EXPECT_EQ(livez(server_->port(), "127.0.0.3", 1.0), 200) << "another address is served";
  // The 5 held ones are served, and a freed place can be taken again.
  ASSERT_TRUE(held[0]->send_all(http_request("GET", "/livez")));
  EXPECT_EQ(held[0]->http_response(1.0).status, 200);
  held[1]->close_now();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(livez(server_->port(), "127.0.0.2", 1.0), 200) << "a closed connection's place is free again";
}

TEST_F(FrontDoorTest, AtTheOpenFileLimitTheAcceptLoopDoesNotSpin) {
  ASSERT_NO_FATAL_FAILURE(start({}));  // both start-up ports: HTTP and WebSocket (one spun before)
  const pid_t pid = server_->pid();
  const rlim_t limit = static_cast<rlim_t>(open_fds(pid) + 16);
  rlimit old{};
  ASSERT_EQ(prlimit(pid, RLIMIT_NOFILE, nullptr, &old), 0) << std::strerror(errno);
  const rlimit low{limit, old.rlim_max};  // the soft limit only: restored below
  ASSERT_EQ(prlimit(pid, RLIMIT_NOFILE, &low, nullptr), 0) << std::strerror(errno);
  std::vector<std::unique_ptr<Peer>> held;
  for (const int port : {server_->port(), server_->ws_port()}) {
    for (int i = 0; i < 40; ++i) {
      held.push_back(std::make_unique<Peer>(attacker(i, 4), port));
      if (held.back()->ok()) continue;
      held.pop_back();  // a full backlog: enough on this port
      break;
    }
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  EXPECT_GE(open_fds(pid) + 2, limit) << "the connections did not fill the service's open files";
  // Over 2 s: the CPU time it used, and how often one of its threads was runnable (on a loaded
  // machine a spinning thread waits for a core, using less CPU, but it stays runnable).
  const double cpu0 = cpu_s(pid);
  int samples = 0, runnable = 0;
  for (const auto t0 = Clock::now(); seconds_since(t0) < 2.0; ++samples) {
    runnable += any_thread_runnable(pid);
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  const double used_s = cpu_s(pid) - cpu0, runnable_share = static_cast<double>(runnable) / std::max(1, samples);
  std::printf(
      "[front door] %zu connections held, the service at %zu open files of %llu: %.2f s of CPU in 2 s, a thread "
      "runnable in %.0f %% of %d samples\n",
      held.size(), open_fds(pid), static_cast<unsigned long long>(limit), used_s, 100 * runnable_share, samples);
  EXPECT_LT(used_s, 0.2 * 2.0) << "at the open-file limit the service used " << used_s << " s of CPU in 2 s";
  EXPECT_LT(runnable_share, 0.2) << "at the open-file limit a thread of the service is runnable (spinning)";
  held.clear();
  ASSERT_EQ(prlimit(pid, RLIMIT_NOFILE, &old, nullptr), 0);
  int status = 0;
  for (const auto t0 = Clock::now(); status != 200 && seconds_since(t0) < 5.0;)
    status = livez(api_.port, "127.0.0.1", 1.0);
  EXPECT_EQ(status, 200) << "GET /livez is not answered once the connections are gone";
}

TEST_F(FrontDoorTest, ADuplicateContentLengthIsRefused) {
  ASSERT_NO_FATAL_FAILURE(start({}));
  const std::string device = key("device", "alice");
  const std::string body = R"({"motion_model":"causal","origin":{"lat_deg":48.2,"lon_deg":16.37,"height_m":180.0}})";
  const std::string n = std::to_string(body.size()), n_more = std::to_string(body.size() + 100);
  auto send = [&](const std::string& lengths) {
    Peer p(attacker(0), server_->port());
    p.send_all("POST /v1/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer " + device +
               "\r\nContent-Type: application/json\r\n" + lengths + "\r\n" + body);
    return p.http_response(2.0).status;
  };
  ASSERT_EQ(send("Content-Length: " + n + "\r\n"), 201) << "the request itself is good";
  EXPECT_EQ(send("Content-Length: " + n + "\r\nContent-Length: " + n + "\r\n"), 400) << "the same length twice";
  EXPECT_EQ(send("Content-Length: " + n + "\r\nContent-Length: " + n_more + "\r\n"), 400) << "two lengths";
  EXPECT_EQ(send("Content-Length: " + n_more + "\r\nContent-Length: " + n + "\r\n"), 400) << "two lengths";
}

TEST_F(FrontDoorTest, ADeviceStreamsItsSessionOnTheHttpPortAndNoOtherKeyCanAttach) {
  ASSERT_NO_FATAL_FAILURE(start({}));
  const std::string alice = key("device", "alice"), bob = key("device", "bob");
  const std::string session = api_.open_session(alice);
  const std::string path = "/v1/sessions/" + session + "/ws";
  {
    Peer ws("127.0.0.1", server_->port());
    ASSERT_EQ(ws_upgrade(ws, path, alice), 101) << "GET " << path << ": " << ws.buffer().substr(0, 300);
    for (int i = 0; i < 3; ++i) {
      const json e = ws_epoch(ws, epochs_[static_cast<std::size_t>(i)]);
      ASSERT_TRUE(e.is_object()) << "no answer to epoch " << i;
      EXPECT_EQ(e.value("type", ""), "estimate") << e.dump();
      EXPECT_EQ(e.value("session_id", ""), session) << e.dump();
    }
  }
  EXPECT_EQ(epochs_in(session), 3);
  // Bob's key on alice's session: refused at the upgrade, or nothing it sends is stored.
  for (const std::string& other : {bob, std::string()}) {
    Peer ws(attacker(0), server_->port());
    const int status = ws_upgrade(ws, path, other);
    if (status == 101) {
      const json e = ws_epoch(ws, epochs_[3]);
      EXPECT_NE(type_of(e), "estimate") << e.dump();
    } else {
      EXPECT_TRUE(status == 401 || status == 403 || status == 404) << status << " " << ws.buffer().substr(0, 300);
    }
  }
  EXPECT_EQ(epochs_in(session), 3) << "another key wrote into alice's session";
}

TEST_F(FrontDoorTest, ASecondAuthDoesNotLetARevokedKeyWriteIntoItsSession) {
  ASSERT_NO_FATAL_FAILURE(start({}));
  const std::string bob = key("device", "bob");
  for (const bool device_endpoint : {false, true}) {
    std::string alice_id;
    const std::string alice = key("device", device_endpoint ? "alice2" : "alice", &alice_id);
    const std::string session = api_.open_session(alice);
    Peer ws("127.0.0.1", server_->port());
    const std::string where = device_endpoint ? "/v1/sessions/" + session + "/ws" : "/v1/ws";
    if (device_endpoint) {
      ASSERT_EQ(ws_upgrade(ws, where, alice), 101) << where << ": " << ws.buffer().substr(0, 300);
    } else {
      ASSERT_EQ(ws_upgrade(ws, where), 101) << where << ": " << ws.buffer().substr(0, 300);
      ASSERT_EQ(type_of(ws_ask(ws, json({{"type", "auth"}, {"key", alice}}).dump())), "ready");
      ASSERT_EQ(type_of(ws_ask(ws, json({{"type", "attach"}, {"session_id", session}}).dump())), "attached");
    }
    ASSERT_EQ(type_of(ws_epoch(ws, epochs_[0])), "estimate") << where;
    // Bob's key on alice's attached connection (answered: refused or detached), then alice's key revoked.
    const json answer = ws_ask(ws, json({{"type", "auth"}, {"key", bob}}).dump());
    EXPECT_TRUE(answer.is_object() || ws.closed()) << where << ": no answer to the second auth";
    ASSERT_EQ(api_.call("DELETE", "/v1/keys/" + alice_id, kTestAdminKey).status, 204);
    if (!ws.closed()) {
      const json e = ws_epoch(ws, epochs_[1]);
      EXPECT_NE(type_of(e), "estimate") << where << ": " << e.dump();
    }
    EXPECT_EQ(epochs_in(session), 1) << where << ": an epoch reached the revoked key's session under bob's key";
  }
}

TEST_F(FrontDoorTest, MetricsOnTheMainPortNeedAnOperatorKey) {
  ASSERT_NO_FATAL_FAILURE(start({}));
  const std::string operator_key = key("operator", "olga"), device = key("device", "alice");
  const auto anonymous = api_.call("GET", "/metrics");
  EXPECT_TRUE(anonymous.status == 401 || anonymous.status == 403)
      << anonymous.status << " " << anonymous.body.substr(0, 200);
  EXPECT_EQ(anonymous.body.find("wikaf_"), std::string::npos) << "metrics leaked without a key";
  EXPECT_EQ(api_.call("GET", "/metrics", device).status, 403);
  const auto with_key = api_.call("GET", "/metrics", operator_key);
  EXPECT_EQ(with_key.status, 200);
  EXPECT_NE(with_key.body.find("wikaf_"), std::string::npos);
}

TEST_F(FrontDoorTest, FailedAuthenticationsFromOneAddressAreRateLimited) {
  ASSERT_NO_FATAL_FAILURE(start({}));
  const std::string device = key("device", "alice");
  const std::string session = api_.open_session(device);
  int unauthorized = 0, limited = 0;
  std::string retry_after_head;
  for (int i = 0; i < 600 && limited == 0; ++i) {
    Peer p("127.0.0.2", server_->port());
    p.send_all(http_request("GET", "/v1/sessions/" + session, "wk_guess_" + std::to_string(i) + "_0123456789abcdef"));
    const int status = p.http_response(2.0).status;
    unauthorized += status == 401;
    if (status == 429) ++limited, retry_after_head = p.last_head();
  }
  EXPECT_GT(limited, 0) << unauthorized << " bad keys from 127.0.0.2 got 401 and never 429";
  EXPECT_NE(retry_after_head.find("Retry-After"), std::string::npos) << retry_after_head;
  // Another address is not limited: a good key is served, a bad one is told 401.
  Peer good("127.0.0.3", server_->port());
  good.send_all(http_request("GET", "/v1/sessions/" + session, device));
  EXPECT_EQ(good.http_response(2.0).status, 200);
  Peer bad("127.0.0.3", server_->port());
  bad.send_all(http_request("GET", "/v1/sessions/" + session, "wk_guess_other_0123456789abcdef"));
  EXPECT_EQ(bad.http_response(2.0).status, 401);
}

TEST_F(FrontDoorTest, TlsServesHttpsAndWssAndPlaintextGetsNoHttpAnswer) {
  const std::string cert = dir_.file("cert.pem"), key_file = dir_.file("key.pem");
  const std::string make =
      "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=127.0.0.1 -addext "
      "subjectAltName=IP:127.0.0.1 -keyout '" +
      key_file + "' -out '" + cert + "' >/dev/null 2>&1";
  ASSERT_EQ(std::system(make.c_str()), 0) << "the openssl CLI could not make a certificate";
  ServiceProcess tls(dir_.file("tls.db"), dir_.file("tls.log"),
                     {"--prefilter", "pass-through", "--tls-cert", cert, "--tls-key", key_file},
                     {std::string("WIKAF_ADMIN_KEY=") + kTestAdminKey});
  ASSERT_GT(tls.port(), 0) << "wikaf serve did not start with --tls-cert/--tls-key; " << tls.output() << "\n"
                           << read_text(dir_.file("tls.log")).substr(0, 2000);
  {
    Peer p("127.0.0.1", tls.port());
    ASSERT_EQ(p.start_tls(cert, 3.0), "");
    ASSERT_TRUE(p.send_all(http_request("GET", "/livez")));
    EXPECT_EQ(p.http_response(2.0).status, 200) << "HTTPS GET /livez";
  }
  {
    Peer p("127.0.0.1", tls.port());
    ASSERT_EQ(p.start_tls(cert, 3.0), "");
    ASSERT_EQ(ws_upgrade(p, "/v1/ws"), 101) << "WSS upgrade: " << p.buffer().substr(0, 200);
    const json ready = ws_ask(p, json({{"type", "auth"}, {"key", kTestAdminKey}}).dump());
    EXPECT_EQ(type_of(ready), "ready") << ready.dump();
  }
  {
    Peer p(attacker(0), tls.port());
    ASSERT_TRUE(p.send_all(http_request("GET", "/livez")));
    p.closed_within(2.0);
    EXPECT_NE(p.buffer().rfind("HTTP/1.", 0), 0u) << "plaintext HTTP on the TLS port was answered: " << p.buffer();
  }
  // What OpenSSL writes while the server reads goes out from the read: a KeyUpdate that asks for
  // the server's is answered with no request in between, and a peer's close_notify with the
  // server's.
  const auto readable_within = [](int fd, int ms) {
    pollfd pfd{fd, POLLIN, 0};
    return ::poll(&pfd, 1, ms) == 1;
  };
  {
    Peer p(attacker(1), tls.port());
    ASSERT_EQ(p.start_tls(cert, 3.0), "");
    ASSERT_TRUE(p.send_all(http_request("GET", "/livez")));
    ASSERT_EQ(p.http_response(2.0).status, 200);
    ASSERT_EQ(SSL_key_update(p.ssl(), SSL_KEY_UPDATE_REQUESTED), 1);
    ASSERT_EQ(SSL_do_handshake(p.ssl()), 1);  // sends the KeyUpdate
    EXPECT_TRUE(readable_within(p.fd(), 2000)) << "the server's KeyUpdate did not come";
    ASSERT_TRUE(p.send_all(http_request("GET", "/livez")));
    EXPECT_EQ(p.http_response(2.0).status, 200) << "a request after the KeyUpdates";
    EXPECT_EQ(SSL_shutdown(p.ssl()), 0);  // ours out; the server's not read yet
    ASSERT_TRUE(readable_within(p.fd(), 2000)) << "no close_notify in answer";
    EXPECT_EQ(SSL_shutdown(p.ssl()), 1) << "the server closed without its close_notify";
  }
  // A peer that keeps asking for KeyUpdates (each a key derivation on an I/O thread) is cut after
  // 64; the server serves the others meanwhile. (OpenSSL writes to the socket the server closed:
  // no SIGPIPE.)
  signal(SIGPIPE, SIG_IGN);
  {
    Peer p(attacker(2), tls.port());
    ASSERT_EQ(p.start_tls(cert, 3.0), "");
    for (int i = 0; i < 100 && SSL_key_update(p.ssl(), SSL_KEY_UPDATE_REQUESTED) == 1; ++i)
      if (SSL_do_handshake(p.ssl()) != 1) break;
    EXPECT_TRUE(p.closed_within(3.0)) << "100 KeyUpdates and the connection is still open";
    Peer q("127.0.0.1", tls.port());
    ASSERT_EQ(q.start_tls(cert, 3.0), "");
    ASSERT_TRUE(q.send_all(http_request("GET", "/livez")));
    EXPECT_EQ(q.http_response(2.0).status, 200);
  }
}

}  // namespace
}  // namespace wikaf::app
