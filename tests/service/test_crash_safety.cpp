// Crash safety: the real `wikaf serve` binary under sustained ingestion from several client
// threads (HTTP batches into several sessions) is SIGKILLed at random moments, more than 20 times,
// and restarted each time on the same database. Afterwards every epoch a client saw acknowledged
// (a 200) must be stored with the very estimate it was answered with, every open session must have
// been resumed at every start and must go on taking epochs, and the database must pass
// PRAGMA integrity_check after every kill.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <mutex>
#include <random>
#include <thread>

#include "service_process.hpp"
#include "service_test_util.hpp"

namespace wikaf::app {
namespace {

constexpr int kKills = 22;
constexpr int kClients = 4;
constexpr int kSessionsPerClient = 2;

/// A synthetic epoch of session k: walking north at about 1.1 m/s with a GNSS fix and a compass.
std::string synthetic_epoch(int k, std::int64_t n) {
  char buf[320];
  std::snprintf(buf, sizeof buf,
                R"({"t_s":%lld.0,"seq":%lld,"gnss":[{"receiver":0,"lat_deg":%.8f,"lon_deg":%.8f,"accuracy_m":2.0}],)"
                R"("compass":[{"sensor":0,"azimuth_deg":%.2f}]})",
                static_cast<long long>(n), static_cast<long long>(n), 48.2 + 1e-5 * static_cast<double>(n),
                16.37 + 1e-3 * k, std::fmod(0.5 * static_cast<double>(n % 7), 360.0));
  return buf;
}

std::string integrity_check(const std::string& db) {
  sqlite3* h = nullptr;
  if (sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READWRITE, nullptr) != SQLITE_OK) {
    std::string e = h ? sqlite3_errmsg(h) : "cannot open";
    sqlite3_close(h);
    return e;
  }
  std::string result;
  sqlite3_stmt* st = nullptr;
  if (sqlite3_prepare_v2(h, "PRAGMA integrity_check", -1, &st, nullptr) == SQLITE_OK) {
    while (sqlite3_step(st) == SQLITE_ROW) {
      if (!result.empty()) result += "; ";
      result += reinterpret_cast<const char*>(sqlite3_column_text(st, 0));
    }
  } else {
    result = sqlite3_errmsg(h);
  }
  sqlite3_finalize(st);
  sqlite3_close(h);
  return result;
}

/// The resumed_sessions of every "listening" line in the server's log, in order.
std::vector<int> resumed_per_start(const std::string& log) {
  std::vector<int> out;
  std::ifstream in(log);
  std::string line;
  while (std::getline(in, line)) {
    const json j = json::parse(line, nullptr, false);
    if (j.is_object() && j.value("event", "") == "listening") out.push_back(j.value("resumed_sessions", -1));
  }
  return out;
}

struct ClientState {
  std::string key;
  std::vector<std::string> sessions;
  std::vector<int> session_index;                          ///< k of synthetic_epoch
  std::vector<std::int64_t> next;                          ///< next seq to send, per session
  std::vector<std::map<std::int64_t, json>> acknowledged;  ///< per session: seq -> estimate
  int retried = 0;                                         ///< batches sent again after a transport error
  int unexpected = 0;  ///< answers other than 200 (a transport error is expected at a kill)
  std::string first_unexpected;
};

TEST(CrashSafety, RandomSigkillsDuringIngestionLoseNoAcknowledgedEpoch) {
  TempDir dir;
  const std::string db = dir.file("crash.db"), log = dir.file("server.log");
  const std::vector<std::string> args = {"--prefilter", "pass-through", "--log-level", "info",           "--rate-per-s",
                                         "100000",      "--rate-burst", "100000",      "--http-threads", "8"};
  const std::vector<std::string> env = {std::string("WIKAF_ADMIN_KEY=") + kTestAdminKey};
  std::mt19937 rng(20261213);
  std::atomic<int> port{0};
  std::atomic<bool> stop{false};
  std::vector<ClientState> clients(kClients);
  std::vector<std::thread> threads;
  struct Joiner {  // on any early exit (a failed ASSERT) the clients stop before their state goes
    std::atomic<bool>& stop;
    std::vector<std::thread>& threads;
    ~Joiner() {
      stop = true;
      for (auto& t : threads)
        if (t.joinable()) t.join();
    }
  } joiner{stop, threads};
  int kills = 0;
  const auto t0 = std::chrono::steady_clock::now();

  for (int round = 0; round <= kKills; ++round) {
    ServiceProcess server(db, log, args, env);
    ASSERT_GT(server.port(), 0) << "start " << round << " failed: " << server.output();
    if (round == 0) {
      Api api{server.port()};
      for (int c = 0; c < kClients; ++c) {
        ClientState& cs = clients[c];
        cs.key = api.make_key("device", "user" + std::to_string(c));
        for (int s = 0; s < kSessionsPerClient; ++s) {
          cs.sessions.push_back(api.open_session(cs.key));
          ASSERT_FALSE(cs.sessions.back().empty());
          cs.session_index.push_back(c * kSessionsPerClient + s);
          cs.next.push_back(0);
          cs.acknowledged.emplace_back();
        }
      }
      for (int c = 0; c < kClients; ++c)
        threads.emplace_back([&, c] {
          ClientState& cs = clients[c];
          std::mt19937 crng(static_cast<unsigned>(c + 1));
          std::size_t s = 0, pending = 0;  // pending: the size of a batch that must be sent again
          while (!stop) {
            const int p = port.load();
            if (p == 0) {
              std::this_thread::sleep_for(std::chrono::milliseconds(5));
              continue;
            }
            const std::size_t size = pending ? pending : 1 + crng() % 8;
            std::string body = "[";
            for (std::size_t i = 0; i < size; ++i)
              body += (i ? "," : "") + synthetic_epoch(cs.session_index[s], cs.next[s] + static_cast<std::int64_t>(i));
            body += "]";
            const HttpClientResponse r =
                http_call("127.0.0.1", p, "POST", "/v1/sessions/" + cs.sessions[s] + "/epochs", body,
                          "application/json", {{"Authorization", "Bearer " + cs.key}}, 5.0);
            if (r.status == 0) {  // killed mid-request: send the same batch again once it is back
              pending = size;
              ++cs.retried;
              std::this_thread::sleep_for(std::chrono::milliseconds(5));
              continue;
            }
            pending = 0;
            if (r.status != 200) {
              if (cs.unexpected++ == 0) cs.first_unexpected = std::to_string(r.status) + " " + r.body.substr(0, 200);
              s = (s + 1) % cs.sessions.size();
              continue;
            }
            const json answer = json::parse(r.body, nullptr, false);
            const auto& est = answer["estimates"];
            for (std::size_t i = 0; i < size && i < est.size(); ++i)
              cs.acknowledged[s][cs.next[s] + static_cast<std::int64_t>(i)] = est[i];
            cs.next[s] += static_cast<std::int64_t>(size);
            s = (s + 1) % cs.sessions.size();
          }
        });
    }
    if (round == kKills) {  // the last start: verify with the server running, then stop it cleanly
      port = 0;
      stop = true;
      for (auto& t : threads) t.join();
      Api api{server.port()};
      std::size_t acknowledged = 0, lost = 0, changed = 0;
      for (ClientState& cs : clients) {
        for (std::size_t s = 0; s < cs.sessions.size(); ++s) {
          const std::string& id = cs.sessions[s];
          const json session = body_json(api.call("GET", "/v1/sessions/" + id, cs.key));
          EXPECT_EQ(session.value("state", ""), "open") << id;
          std::map<std::int64_t, json> stored;
          std::string cursor;
          for (;;) {
            const json page = body_json(api.call(
                "GET", "/v1/sessions/" + id + "/track?limit=10000" + (cursor.empty() ? "" : "&cursor=" + cursor),
                cs.key));
            for (const json& item : page.value("items", json::array())) stored[item.value("seq", -1LL)] = item;
            cursor = page.value("next_cursor", "");
            if (cursor.empty()) break;
          }
          for (const auto& [seq, estimate] : cs.acknowledged[s]) {
            ++acknowledged;
            auto it = stored.find(seq);
            if (it == stored.end()) {
              ++lost;
              ADD_FAILURE() << "session " << id << ": acknowledged seq " << seq << " is not stored";
            } else if (it->second != estimate) {
              ++changed;
              ADD_FAILURE() << "session " << id << " seq " << seq << ": stored " << it->second.dump()
                            << " but answered " << estimate.dump();
            }
          }
          // Stored epochs form one gap-free run 0..n-1 (a batch is stored whole or not at all).
          std::int64_t expect = 0;
          for (const auto& [seq, item] : stored) EXPECT_EQ(seq, expect++) << id;
          EXPECT_GE(static_cast<std::int64_t>(stored.size()), cs.next[s]) << id;
          // The resumed session goes on where it stood.
          const auto next = static_cast<std::int64_t>(stored.size());
          auto r = api.call("POST", "/v1/sessions/" + id + "/epochs", cs.key,
                            "[" + synthetic_epoch(cs.session_index[s], next) + "]");
          EXPECT_EQ(r.status, 200) << r.body;
          EXPECT_EQ(body_json(r).value("processed", 0), 1) << r.body;
        }
        EXPECT_EQ(cs.unexpected, 0) << "first: " << cs.first_unexpected;
      }
      int retried = 0;
      for (const ClientState& cs : clients) retried += cs.retried;
      const int status = server.stop(SIGTERM);
      EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "clean stop";
      EXPECT_EQ(integrity_check(db), "ok");
      // Every start after the first resumed every open session.
      const std::vector<int> resumed = resumed_per_start(log);
      ASSERT_EQ(resumed.size(), static_cast<std::size_t>(kKills + 1));
      EXPECT_EQ(resumed[0], 0);
      for (std::size_t i = 1; i < resumed.size(); ++i)
        EXPECT_EQ(resumed[i], kClients * kSessionsPerClient) << "start " << i;
      const double took_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::printf(
          "[crash safety] %d SIGKILLs survived in %.1f s; %zu epochs acknowledged, %zu lost, %zu changed; "
          "%d batches resent after a kill; integrity_check ok after every kill\n",
          kills, took_s, acknowledged, lost, changed, retried);
      EXPECT_GT(acknowledged, 200u) << "too little ingestion to prove anything";
      break;
    }
    port = server.port();
    // Run for a random moment (uniform 0.15..0.9 s), then SIGKILL.
    std::this_thread::sleep_for(std::chrono::milliseconds(150 + rng() % 750));
    port = 0;
    const int status = server.stop(SIGKILL);
    ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "round " << round;
    ++kills;
    const std::string check = integrity_check(db);
    ASSERT_EQ(check, "ok") << "after kill " << kills;
  }
}

}  // namespace
}  // namespace wikaf::app
