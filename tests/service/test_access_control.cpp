// Access control beyond the role matrix of test_rest_api.cpp, against the real `wikaf serve`
// binary (its stderr log captured): guessing another user's session ids, replayed and revoked keys
// (over HTTP and on an open WebSocket), keys in URLs, and that no key string ever reaches the log.
#include <gtest/gtest.h>

#include <fstream>
#include <random>
#include <sstream>

#include "raw_socket.hpp"
#include "service_process.hpp"
#include "service_test_util.hpp"

namespace wikaf::app {
namespace {

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

class AccessControlTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = std::make_unique<ServiceProcess>(
        dir_.file("ac.db"), log_, std::vector<std::string>{"--prefilter", "pass-through", "--log-level", "debug"},
        std::vector<std::string>{std::string("WIKAF_ADMIN_KEY=") + kTestAdminKey});
    ASSERT_GT(server_->port(), 0) << server_->output();
    api_.port = server_->port();
    alice_ = api_.make_key("device", "alice");
    bob_ = api_.make_key("device", "bob");
    alice_session_ = api_.open_session(alice_);
    const auto epochs = walk_epochs_json();
    ASSERT_EQ(api_.call("POST", "/v1/sessions/" + alice_session_ + "/epochs", alice_, json_array(epochs, 0, 20)).status,
              200);
    alice_track_ = api_.call("GET", "/v1/sessions/" + alice_session_ + "/track", alice_).body;
    ASSERT_NE(alice_track_.find("lat_deg"), std::string::npos);
  }
  /// An answer that leaks nothing of alice's session: a 403 or 404 problem without her data, or a
  /// 429 with Retry-After once the guesser has used up its key's rate.
  void expect_no_leak(const HttpClientResponse& r, const std::string& label) {
    EXPECT_TRUE(r.status == 403 || r.status == 404 || r.status == 429)
        << label << ": " << r.status << " " << r.body.substr(0, 200);
    if (r.status == 429) {
      ++rate_limited_;
      EXPECT_FALSE(r.header("Retry-After").empty()) << label;
    }
    EXPECT_EQ(r.content_type, "application/problem+json") << label;
    for (const char* secret :
         {"lat_deg", "lon_deg", "y_east_m", "\"alice\"", "estimates", "items", "<trkpt", "features"})
      EXPECT_EQ(r.body.find(secret), std::string::npos)
          << label << ": leaks " << secret << ": " << r.body.substr(0, 200);
  }

  TempDir dir_;
  std::string log_ = dir_.file("server.log");
  std::unique_ptr<ServiceProcess> server_;
  Api api_;
  std::string alice_, bob_, alice_session_, alice_track_;
  int rate_limited_ = 0;
};

TEST_F(AccessControlTest, GuessingAnotherUsersSessionIdsLeaksNothing) {
  // Candidate ids: alice's own id (known to bob by some leak), its neighbours (sequential guessing),
  // bob's own ids plus and minus one, and random ids of the right shape.
  std::vector<std::string> guesses = {alice_session_};
  const std::string hex = "0123456789abcdef";
  for (std::size_t pos : {alice_session_.size() - 1, alice_session_.size() - 2, std::size_t{2}}) {
    for (int d : {-1, 1}) {
      std::string g = alice_session_;
      g[pos] = hex[(hex.find(g[pos]) + 16 + d) % 16];
      guesses.push_back(g);
    }
  }
  const std::string bob_session = api_.open_session(bob_);
  for (int d : {-1, 1}) {
    std::string g = bob_session;
    g.back() = hex[(hex.find(g.back()) + 16 + d) % 16];
    guesses.push_back(g);
  }
  std::mt19937 rng(99);
  for (int i = 0; i < 20; ++i) {
    std::string g = "s_";
    for (int k = 0; k < 24; ++k) g.push_back(hex[rng() % 16]);
    guesses.push_back(g);
  }
  for (const char* odd : {"s_", "s_0", "%2A", "*", "s_%25", "..%2Fkeys", "1%20OR%201%3D1"}) guesses.emplace_back(odd);
  int tried = 0;
  for (const std::string& id : guesses) {
    const std::string base = "/v1/sessions/" + id;
    for (const std::string& suffix :
         {std::string(), std::string("/track"), std::string("/track?format=geojson"), std::string("/track?format=gpx"),
          std::string("/track?format=csv"), std::string("/track?smoothed=true")}) {
      expect_no_leak(api_.call("GET", base + suffix, bob_), "GET " + base + suffix);
      ++tried;
    }
    expect_no_leak(api_.call("POST", base + "/epochs", bob_, json_array(walk_epochs_json(), 20, 21)),
                   "POST epochs " + id);
    expect_no_leak(api_.call("DELETE", base, bob_), "DELETE " + id);
    expect_no_leak(api_.call("DELETE", base + "/data", bob_), "DELETE data " + id);
    tried += 3;
  }
  // Over WebSocket too: attaching to a guessed id never attaches.
  int ws_rate_limited = 0;
  {
    RawSocket s(server_->ws_port());
    ASSERT_TRUE(ws_handshake(s, bob_));
    std::string payload;
    ASSERT_EQ(ws_next_frame(s, payload, 5.0), 0x1);
    for (const std::string& id : guesses) {
      ASSERT_TRUE(s.send_all(ws_frame(0x1, json({{"type", "attach"}, {"session_id", id}}).dump())));
      ASSERT_EQ(ws_next_frame(s, payload, 5.0), 0x1);
      const json a = json::parse(payload, nullptr, false);
      EXPECT_EQ(a.value("type", ""), "error") << payload;
      const int status = a.value("status", 0);
      EXPECT_TRUE(status == 403 || status == 404 || status == 429) << payload;
      if (status == 429) ++ws_rate_limited;
      ++tried;
    }
    // The REST guesses used up bob's bucket, and his WebSocket messages take from the same one.
    EXPECT_GT(ws_rate_limited, 0) << "guessing over the WebSocket is bounded by the same per-key rate limit";
    // Not attached, so an epoch goes nowhere (or is refused by the rate limit before it is read).
    ASSERT_TRUE(s.send_all(ws_frame(0x1, walk_epochs_json()[20])));
    ASSERT_EQ(ws_next_frame(s, payload, 5.0), 0x1);
    const std::string code = json::parse(payload).value("code", "");
    EXPECT_TRUE(code == "not_attached" || code == "rate_limited") << payload;
  }
  // Listing by user is for operators only.
  expect_no_leak(api_.call("GET", "/v1/sessions?user=alice", bob_), "list alice's sessions");
  // The guessing ran into bob's rate limit (burst 200), not into alice's: her key still works.
  EXPECT_GT(rate_limited_, 0) << "guessing is bounded by the per-key rate limit";
  // Alice's session is untouched.
  EXPECT_EQ(api_.call("GET", "/v1/sessions/" + alice_session_ + "/track", alice_).body, alice_track_);
  EXPECT_EQ(body_json(api_.call("GET", "/v1/sessions/" + alice_session_, alice_)).value("state", ""), "open");
  std::printf(
      "[access control] %d guessed-id requests by another user's device key: 403/404 (%d of them 429 once "
      "its rate was used up), nothing leaked\n",
      tried, rate_limited_);
}

TEST_F(AccessControlTest, RevokedAndReplayedKeys) {
  auto made = body_json(api_.call("POST", "/v1/keys", kTestAdminKey, R"({"role":"device","user":"carol"})"));
  const std::string carol = made.value("key", ""), carol_id = made.value("id", "");
  const std::string session = api_.open_session(carol);
  const auto epochs = walk_epochs_json();
  const std::string path = "/v1/sessions/" + session + "/epochs";
  const std::string batch = json_array(epochs, 0, 5);
  ASSERT_EQ(api_.call("POST", path, carol, batch).status, 200);
  // A replayed request (same key, same body) is answered again, not processed twice.
  auto replay = api_.call("POST", path, carol, batch);
  ASSERT_EQ(replay.status, 200);
  EXPECT_EQ(body_json(replay).value("processed", -1), 0);
  EXPECT_EQ(body_json(replay).value("replayed", -1), 5);
  // An open WebSocket of carol's, attached before the revocation.
  RawSocket ws(server_->ws_port());
  ASSERT_TRUE(ws_handshake(ws, carol));
  std::string payload;
  ASSERT_EQ(ws_next_frame(ws, payload, 5.0), 0x1);
  ASSERT_TRUE(ws.send_all(ws_frame(0x1, json({{"type", "attach"}, {"session_id", session}}).dump())));
  ASSERT_EQ(ws_next_frame(ws, payload, 5.0), 0x1);
  ASSERT_EQ(json::parse(payload).value("type", ""), "attached") << payload;
  ASSERT_TRUE(ws.send_all(ws_frame(0x1, epochs[5])));
  ASSERT_EQ(ws_next_frame(ws, payload, 5.0), 0x1);
  ASSERT_EQ(json::parse(payload).value("type", ""), "estimate") << payload;

  ASSERT_EQ(api_.call("DELETE", "/v1/keys/" + carol_id, kTestAdminKey).status, 204);
  // HTTP: every route refuses the revoked key, replays included.
  for (const auto& [method, p, body] :
       std::vector<std::tuple<std::string, std::string, std::string>>{{"POST", path, batch},
                                                                      {"POST", path, json_array(epochs, 6, 7)},
                                                                      {"GET", "/v1/sessions/" + session, ""},
                                                                      {"GET", "/v1/sessions/" + session + "/track", ""},
                                                                      {"DELETE", "/v1/sessions/" + session, ""},
                                                                      {"POST", "/v1/sessions", "{}"}}) {
    const auto r = api_.call(method, p, carol, body);
    EXPECT_EQ(r.status, 401) << method << " " << p << ": " << r.body;
    EXPECT_EQ(body_json(r).value("code", ""), "invalid_key");
  }
  // WebSocket: the open connection loses its rights with the key.
  ASSERT_TRUE(ws.send_all(ws_frame(0x1, epochs[6])));
  ASSERT_EQ(ws_next_frame(ws, payload, 5.0), 0x1);
  const json after = json::parse(payload, nullptr, false);
  EXPECT_EQ(after.value("status", 0), 401) << payload;
  // A new WebSocket with the revoked key: refused at the upgrade and by an auth message.
  {
    RawSocket s(server_->ws_port());
    EXPECT_FALSE(ws_handshake(s, carol));
  }
  {
    RawSocket s(server_->ws_port());
    ASSERT_TRUE(ws_handshake(s));
    ASSERT_TRUE(s.send_all(ws_frame(0x1, json({{"type", "auth"}, {"key", carol}}).dump())));
    ASSERT_EQ(ws_next_frame(s, payload, 5.0), 0x1);
    EXPECT_EQ(json::parse(payload).value("status", 0), 401) << payload;
  }
  // Nothing after the revocation was stored: 6 epochs (5 by HTTP, 1 over WebSocket).
  const json s = body_json(api_.call("GET", "/v1/sessions/" + session, kTestAdminKey));
  EXPECT_EQ(s.value("epochs", 0), 6) << s.dump();
  EXPECT_EQ(s.value("state", ""), "open");
}

TEST_F(AccessControlTest, KeysInUrlsAreRefusedAndNoKeyIsEverLogged) {
  const std::string id = alice_session_;
  // Every spelling of a key in the query, on every kind of route.
  for (const char* name : {"key", "api_key", "apikey", "access_token", "token"}) {
    for (const std::string& p :
         {"/v1/sessions/" + id, "/v1/sessions/" + id + "/track", std::string("/v1/sessions"), std::string("/livez")}) {
      const auto r = api_.call("GET", p + "?" + name + "=" + alice_);
      EXPECT_EQ(r.status, 400) << p << " " << name << ": " << r.body;
      EXPECT_EQ(body_json(r).value("code", ""), "key_in_url");
      EXPECT_EQ(r.body.find(alice_), std::string::npos) << "the key is not echoed";
    }
  }
  // A key in the path (pasted into the id), a wrong scheme, a wrong key, a truncated key.
  EXPECT_EQ(api_.call("GET", "/v1/sessions/" + alice_, alice_).status, 404);
  EXPECT_EQ(api_.call("GET", "/v1/sessions/" + alice_ + "/track", alice_).status, 404);
  {
    const auto r =
        http_call("127.0.0.1", api_.port, "GET", "/v1/sessions/" + id, "", "", {{"Authorization", "Basic " + alice_}});
    EXPECT_EQ(r.status, 401);
  }
  const std::string wrong = alice_.substr(0, alice_.size() - 4) + "beef";
  EXPECT_EQ(api_.call("GET", "/v1/sessions/" + id, wrong).status, 401);
  EXPECT_EQ(api_.call("GET", "/v1/sessions/" + id, alice_.substr(0, 20)).status, 401);
  // The WebSocket upgrade with a key in its URL.
  {
    RawSocket s(server_->ws_port());
    const std::string req = "GET /v1/ws?key=" + alice_ +
                            " HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                            "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n";
    ASSERT_TRUE(s.send_all(req));
    const RawHttpResponse r = parse_http_response(s.receive_http_response(5.0));
    EXPECT_EQ(r.status, 400) << s.buffer().substr(0, 200);
    EXPECT_NE(r.body.find("key_in_url"), std::string::npos) << r.body;
  }
  // Normal use of every key (admin, device) over HTTP and WebSocket, so that the log has lines.
  ASSERT_EQ(api_.call("GET", "/v1/keys", kTestAdminKey).status, 200);
  {
    RawSocket s(server_->ws_port());
    ASSERT_TRUE(ws_handshake(s, alice_));
    std::string payload;
    ASSERT_EQ(ws_next_frame(s, payload, 5.0), 0x1);
    ASSERT_TRUE(s.send_all(ws_frame(0x1, json({{"type", "auth"}, {"key", wrong}}).dump())));
    ASSERT_EQ(ws_next_frame(s, payload, 5.0), 0x1);
  }
  // SIGTERM flushes and stops; then the log is read whole.
  server_->stop(SIGTERM);
  const std::string text = read_file(log_);
  ASSERT_NE(text.find("http_request"), std::string::npos) << "the log has request lines";
  for (const std::string& key : {alice_, bob_, wrong, std::string(kTestAdminKey), alice_.substr(3)})
    EXPECT_EQ(text.find(key), std::string::npos) << "a key in the log: " << key;
  EXPECT_EQ(text.find("wk_"), std::string::npos) << "no key prefix in the log either";
  EXPECT_EQ(server_->output().find(kTestAdminKey), std::string::npos) << "nor on stdout";
}

}  // namespace
}  // namespace wikaf::app
