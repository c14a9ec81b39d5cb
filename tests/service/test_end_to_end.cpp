// End to end: the real `wikaf serve` binary on 127.0.0.1:0 and a temporary database. A simulated
// walk goes in over HTTP batches; the estimates must equal the in-process engine's. The server is
// SIGKILLed mid-walk (with a batch in flight), restarted on the same database, and the walk goes
// on: no acknowledged epoch may be missing and every estimate still equals the engine's.
#include <signal.h>

#include <chrono>
#include <future>
#include <map>
#include <thread>

#include "server/transport/ws_client.hpp"
#include "service_process.hpp"
#include "service_test_util.hpp"

namespace wikaf::app {
namespace {

/// A `wikaf serve` child (pass-through, info log) with the test admin key unless told otherwise.
struct ServerProcess : ServiceProcess {
  ServerProcess(const std::string& db, const std::string& log, bool with_admin_key = true)
      : ServiceProcess(db, log, {"--prefilter", "pass-through", "--log-level", "info"},
                       with_admin_key ? std::vector<std::string>{std::string("WIKAF_ADMIN_KEY=") + kTestAdminKey}
                                      : std::vector<std::string>{}) {}
  int kill_now(int sig) { return stop(sig); }
};

std::vector<json> estimates_in(const HttpClientResponse& r) {
  const json j = json::parse(r.body, nullptr, false);
  return j.is_object() ? j.value("estimates", std::vector<json>{}) : std::vector<json>{};
}

TEST(EndToEnd, SigkillMidWalkLosesNoAcknowledgedEpoch) {
  TempDir dir;
  const std::string db = test_db_file(dir.file("e2e.db")), log = dir.file("server.log");
  const auto epochs = walk_epochs_json(11);
  const auto reference = reference_estimates(epochs);
  const std::size_t n = epochs.size(), batch = 20;
  ASSERT_GT(n, 120u);
  std::map<std::int64_t, json> acknowledged;  // seq -> estimate
  Api api;
  std::string alice, id;
  std::size_t next = 0;
  {
    ServerProcess server(db, log);
    ASSERT_GT(server.port(), 0) << "server did not start: " << server.output();
    EXPECT_EQ(server.output().find("bootstrap admin key"), std::string::npos) << "WIKAF_ADMIN_KEY given";
    api.port = server.port();
    alice = api.make_key("device", "alice");
    id = api.open_session(alice);
    ASSERT_FALSE(id.empty());
    for (; next < n / 2; next += batch) {
      auto r = api.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, next, next + batch));
      ASSERT_EQ(r.status, 200) << r.body;
      const auto got = estimates_in(r);
      ASSERT_EQ(got.size(), std::min(batch, n - next));
      for (std::size_t i = 0; i < got.size(); ++i) {
        EXPECT_EQ(got[i], json::parse(reference[next + i])) << "epoch " << next + i;
        acknowledged[static_cast<std::int64_t>(next + i)] = got[i];
      }
    }
    // A batch in flight when the server is killed: it counts only if it was answered.
    auto in_flight = std::async(std::launch::async, [&] {
      return api.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, next, next + batch),
                      "application/json");
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    const int status = server.kill_now(SIGKILL);
    EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
    const auto r = in_flight.get();
    if (r.status == 200) {
      const auto got = estimates_in(r);
      for (std::size_t i = 0; i < got.size(); ++i) acknowledged[static_cast<std::int64_t>(next + i)] = got[i];
    }
  }
  ServerProcess server(db, log);
  ASSERT_GT(server.port(), 0) << "server did not restart: " << server.output();
  api.port = server.port();
  // Every acknowledged epoch is there, with the same estimate.
  auto track = api.call("GET", "/v1/sessions/" + id + "/track?limit=10000", alice);
  ASSERT_EQ(track.status, 200) << track.body;
  std::map<std::int64_t, json> stored;
  const json first_track = json::parse(track.body);
  for (const json& e : first_track["items"]) stored[e.value("seq", -1)] = e;
  EXPECT_GE(stored.size(), acknowledged.size()) << "committed but unanswered epochs may be more, never fewer";
  for (const auto& [seq, est] : acknowledged) {
    ASSERT_TRUE(stored.count(seq)) << "acknowledged epoch " << seq << " is missing after SIGKILL";
    EXPECT_EQ(stored[seq], est) << "epoch " << seq;
  }
  // The walk goes on from the batch that was in flight (resent: answered again, not processed twice).
  for (; next < n; next += batch) {
    auto r = api.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, next, next + batch));
    ASSERT_EQ(r.status, 200) << r.body;
    const auto got = estimates_in(r);
    ASSERT_EQ(got.size(), std::min(batch, n - next));
    for (std::size_t i = 0; i < got.size(); ++i)
      EXPECT_EQ(got[i], json::parse(reference[next + i])) << "epoch " << next + i << " after the restart";
  }
  track = api.call("GET", "/v1/sessions/" + id + "/track?limit=10000", alice);
  const json items = json::parse(track.body)["items"];
  ASSERT_EQ(items.size(), n) << "each epoch stored exactly once";
  for (std::size_t i = 0; i < n; ++i) EXPECT_EQ(items[i], json::parse(reference[i])) << "epoch " << i;
  // A clean stop on SIGTERM.
  const int status = server.kill_now(SIGTERM);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
}

TEST(EndToEnd, WalkOverWebSocketEqualsTheInProcessEngine) {
  TempDir dir;
  ServerProcess server(test_db_file(dir.file("ws.db")), dir.file("server.log"), true);
  ASSERT_GT(server.port(), 0) << server.output();
  ASSERT_GT(server.ws_port(), 0) << server.output();
  Api api{server.port()};
  const std::string alice = api.make_key("device", "alice");
  const std::string id = api.open_session(alice);
  const auto epochs = walk_epochs_json(5);
  const auto reference = reference_estimates(epochs);
  WsClient ws;
  std::string error, text;
  ASSERT_TRUE(ws.connect("127.0.0.1", server.ws_port(), "/v1/ws", "", error)) << error;
  ASSERT_TRUE(ws.send("{\"type\":\"auth\",\"key\":\"" + alice + "\"}", error));
  ASSERT_TRUE(ws.receive(text, 5, error)) << error;
  ASSERT_TRUE(ws.send("{\"type\":\"attach\",\"session_id\":\"" + id + "\"}", error));
  ASSERT_TRUE(ws.receive(text, 5, error)) << error;
  ASSERT_EQ(json::parse(text).value("type", ""), "attached") << text;
  for (std::size_t i = 0; i < epochs.size(); ++i) {
    ASSERT_TRUE(ws.send(epochs[i], error)) << error;
    ASSERT_TRUE(ws.receive(text, 5, error)) << error;
    const json answer = json::parse(text);
    ASSERT_EQ(answer.value("type", ""), "estimate") << text;
    EXPECT_EQ(answer["estimate"], json::parse(reference[i])) << "epoch " << i;
  }
  ws.close();
  const json s = json::parse(api.call("GET", "/v1/sessions/" + id, alice).body);
  EXPECT_EQ(s.value("epochs", 0), static_cast<int>(epochs.size()));
  EXPECT_EQ(server.kill_now(SIGTERM), 0);
}

TEST(EndToEnd, FirstStartPrintsTheBootstrapAdminKeyOnce) {
  TempDir dir;
  const std::string db = test_db_file(dir.file("boot.db")), log = dir.file("server.log");
  std::string key;
  {
    ServerProcess first(db, log, false);
    ASSERT_GT(first.port(), 0) << first.output();
    const auto at = first.output().find("bootstrap admin key (shown once, keep it): wk_");
    ASSERT_NE(at, std::string::npos) << first.output();
    const auto key_at = first.output().find("wk_", at);
    key = first.output().substr(key_at, first.output().find_first_of(" \n", key_at) - key_at);
    Api api{first.port()};
    EXPECT_EQ(api.call("GET", "/v1/keys", key).status, 200);
    EXPECT_EQ(first.kill_now(SIGTERM), 0);
  }
  ServerProcess second(db, log, false);
  ASSERT_GT(second.port(), 0) << second.output();
  EXPECT_EQ(second.output().find("bootstrap"), std::string::npos) << "printed once only";
  EXPECT_EQ(Api{second.port()}.call("GET", "/v1/keys", key).status, 200);
  // The key never appears in the logs.
  std::string logged;
  if (FILE* f = std::fopen(log.c_str(), "r")) {
    char buf[4096];
    std::size_t n;
    while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) logged.append(buf, n);
    std::fclose(f);
  }
  EXPECT_EQ(logged.find(key), std::string::npos);
}

}  // namespace
}  // namespace wikaf::app
