// The WebSocket protocol on the service's port (/v1/ws and /v1/sessions/{id}/ws): the same
// sessions and keys as the REST API; the deprecated --ws-port alias; /metrics on its own listener;
// TLS for the whole service.
#include <gtest/gtest.h>

#include <cstdlib>

#include "server/transport/ws_client.hpp"
#include "service_test_util.hpp"

namespace wikaf::app {
namespace {

class WebSocketTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string error;
    service_ = Service::start(test_config(dir_), error);
    ASSERT_TRUE(service_) << error;
    api_.port = service_->http_port();
    ASSERT_GT(service_->ws_port(), 0);
  }
  json receive(WsClient& c) {
    std::string text, error;
    EXPECT_TRUE(c.receive(text, 5.0, error)) << error;
    json j = json::parse(text, nullptr, false);
    EXPECT_FALSE(j.is_discarded()) << text;
    return j;
  }
  json exchange(WsClient& c, const std::string& message) {
    std::string error;
    EXPECT_TRUE(c.send(message, error)) << error;
    return receive(c);
  }
  TempDir dir_;
  std::unique_ptr<Service> service_;
  Api api_;
};

TEST_F(WebSocketTest, StreamsAWalkWithLiveOperatorFeed) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string op = api_.make_key("operator", "olga");
  const std::string id = api_.open_session(alice);
  const auto epochs = walk_epochs_json();
  const auto reference = reference_estimates(epochs);
  std::string error;
  // The operator subscribes, with the key in the first message.
  WsClient watcher;
  ASSERT_TRUE(watcher.connect("127.0.0.1", service_->ws_port(), "/v1/ws", "", error)) << error;
  EXPECT_EQ(exchange(watcher, "{\"type\":\"subscribe\"}").value("code", ""), "unauthenticated");
  EXPECT_EQ(exchange(watcher, "{\"type\":\"auth\",\"key\":\"" + op + "\"}").value("role", ""), "operator");
  EXPECT_EQ(exchange(watcher, "{\"type\":\"subscribe\"}").value("type", ""), "subscribed");
  // The device, with the key in the upgrade's Authorization header.
  WsClient device;
  ASSERT_TRUE(device.connect("127.0.0.1", service_->ws_port(), "/v1/ws", alice, error)) << error;
  EXPECT_EQ(receive(device).value("type", ""), "ready");
  EXPECT_EQ(exchange(device, epochs[0]).value("code", ""), "not_attached");
  EXPECT_EQ(exchange(device, "{\"type\":\"attach\",\"session_id\":\"" + id + "\"}").value("type", ""), "attached");
  for (std::size_t i = 0; i < 40; ++i) {
    const std::string msg = i % 2 ? epochs[i] : "{\"type\":\"epoch\",\"epoch\":" + epochs[i] + "}";
    const json a = exchange(device, msg);
    ASSERT_EQ(a.value("type", ""), "estimate") << a.dump();
    EXPECT_EQ(a["estimate"], json::parse(reference[i])) << "epoch " << i;
  }
  // Resent: answered again, not processed twice; time backwards refused.
  json again = exchange(device, epochs[5]);
  EXPECT_TRUE(again.value("replayed", false));
  EXPECT_EQ(again["estimate"], json::parse(reference[5]));
  json back = json::parse(epochs[3]);
  back["seq"] = 1000;
  json refused = exchange(device, back.dump());
  EXPECT_EQ(refused.value("status", 0), 409);
  EXPECT_EQ(refused.value("code", ""), "time_backwards");
  json bad = json::parse(epochs[41]);
  bad["gnss"] = json::array({{{"receiver", 0}, {"lat_deg", 95.0}, {"lon_deg", 16.0}}});
  EXPECT_EQ(exchange(device, bad.dump()).value("status", 0), 422);
  // The operator saw every new estimate, in order.
  for (std::size_t i = 0; i < 40; ++i) {
    const json live = receive(watcher);
    ASSERT_EQ(live.value("type", ""), "live");
    EXPECT_EQ(live.value("session_id", ""), id);
    EXPECT_EQ(live["estimate"], json::parse(reference[i]));
  }
  // The WebSocket epochs are in the same store as the REST ones.
  EXPECT_EQ(json::parse(api_.call("GET", "/v1/sessions/" + id, alice).body).value("epochs", 0), 40);
}

TEST_F(WebSocketTest, UnknownMembersMissingSeqAndReusedSeqAreRefusedAsOverRest) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const auto epochs = walk_epochs_json();
  std::string error;
  WsClient device;
  ASSERT_TRUE(device.connect("127.0.0.1", service_->ws_port(), "/v1/ws", alice, error)) << error;
  receive(device);
  EXPECT_EQ(exchange(device, "{\"type\":\"attach\",\"session_id\":\"" + id + "\"}").value("type", ""), "attached");
  for (std::size_t i = 0; i < 3; ++i) ASSERT_EQ(exchange(device, epochs[i]).value("type", ""), "estimate");
  json misspelt = json::parse(epochs[3]);
  misspelt["steps"] = {{"count", 5}, {"step_length", 0.7}};
  json refused = exchange(device, misspelt.dump());
  EXPECT_EQ(refused.value("status", 0), 400) << refused.dump();
  EXPECT_NE(refused.value("detail", "").find("steps.step_length: unknown field"), std::string::npos) << refused.dump();
  json no_seq = json::parse(epochs[3]);
  no_seq.erase("seq");
  refused = exchange(device, no_seq.dump());
  EXPECT_EQ(refused.value("status", 0), 400) << refused.dump();
  EXPECT_NE(refused.value("detail", "").find("seq: is required"), std::string::npos) << refused.dump();
  json changed = json::parse(epochs[1]);
  changed["t_s"] = changed["t_s"].get<double>() + 0.1;
  refused = exchange(device, changed.dump());
  EXPECT_EQ(refused.value("status", 0), 409) << refused.dump();
  EXPECT_EQ(refused.value("code", ""), "seq_reused") << refused.dump();
  EXPECT_TRUE(exchange(device, epochs[1]).value("replayed", false)) << "the true retry is still answered";
  EXPECT_EQ(json::parse(api_.call("GET", "/v1/sessions/" + id, alice).body).value("epochs", 0), 3);
}

TEST_F(WebSocketTest, KeysAndRolesAreEnforced) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string bob = api_.make_key("device", "bob");
  const std::string op = api_.make_key("operator", "olga");
  const std::string id = api_.open_session(alice);
  std::string error;
  WsClient wrong;
  EXPECT_FALSE(wrong.connect("127.0.0.1", service_->ws_port(), "/v1/ws", "wk_wrong", error))
      << "bad key in the upgrade";
  WsClient b;
  ASSERT_TRUE(b.connect("127.0.0.1", service_->ws_port(), "/v1/ws", bob, error)) << error;
  receive(b);
  EXPECT_EQ(exchange(b, "{\"type\":\"attach\",\"session_id\":\"" + id + "\"}").value("code", ""), "not_owner");
  EXPECT_EQ(exchange(b, "{\"type\":\"subscribe\"}").value("status", 0), 403);
  EXPECT_EQ(exchange(b, "{\"type\":\"attach\",\"session_id\":\"s_none\"}").value("status", 0), 404);
  WsClient o;
  ASSERT_TRUE(o.connect("127.0.0.1", service_->ws_port(), "/v1/ws", op, error)) << error;
  receive(o);
  EXPECT_EQ(exchange(o, "{\"type\":\"attach\",\"session_id\":\"" + id + "\"}").value("status", 0), 403);
  EXPECT_EQ(exchange(o, "not json").value("status", 0), 400);
}

TEST_F(WebSocketTest, MessagesTakeTokensFromTheKeysRestBucket) {
  ServiceConfig c = test_config(dir_);
  c.rate_per_s = 0.01;  // no token comes back within the test
  c.rate_burst = 4;
  service_.reset();
  std::string error;
  service_ = Service::start(c, error);
  ASSERT_TRUE(service_) << error;
  api_.port = service_->http_port();
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);  // token 1 (REST)
  const auto epochs = walk_epochs_json();
  WsClient device;
  ASSERT_TRUE(device.connect("127.0.0.1", service_->ws_port(), "/v1/ws", alice, error)) << error;
  EXPECT_EQ(receive(device).value("type", ""), "ready");
  EXPECT_EQ(exchange(device, "{\"type\":\"attach\",\"session_id\":\"" + id + "\"}").value("type", ""),
            "attached");                                                 // 2
  EXPECT_EQ(exchange(device, epochs[0]).value("type", ""), "estimate");  // 3
  EXPECT_EQ(api_.call("GET", "/v1/sessions/" + id, alice).status, 200);  // 4: the same bucket
  const json refused = exchange(device, epochs[1]);
  EXPECT_EQ(refused.value("status", 0), 429);
  EXPECT_EQ(refused.value("code", ""), "rate_limited");
  EXPECT_GT(refused.value("retry_after_s", 0.0), 0.0);
  EXPECT_LE(refused.value("retry_after_s", 0.0), 100.0);
  EXPECT_EQ(api_.call("GET", "/v1/sessions/" + id, alice).status, 429) << "the WebSocket emptied it for REST too";
  // The refused epoch was not handled: the session holds one epoch.
  const std::string bob = api_.make_key("operator", "bob");
  EXPECT_EQ(json::parse(api_.call("GET", "/v1/sessions/" + id, bob).body).value("epochs", -1), 1);
}

TEST_F(WebSocketTest, ARevokedOperatorsFeedStopsAndANewKeyStartsAfresh) {
  const std::string alice = api_.make_key("device", "alice");
  const json made =
      json::parse(api_.call("POST", "/v1/keys", kTestAdminKey, R"({"role":"operator","user":"olga"})").body);
  const std::string op = made.value("key", ""), op_id = made.value("id", "");
  ASSERT_FALSE(op_id.empty());
  const std::string id = api_.open_session(alice);
  const auto epochs = walk_epochs_json();
  std::string error, text;
  WsClient watcher;
  ASSERT_TRUE(watcher.connect("127.0.0.1", service_->ws_port(), "/v1/ws", op, error)) << error;
  EXPECT_EQ(receive(watcher).value("type", ""), "ready");
  EXPECT_EQ(exchange(watcher, "{\"type\":\"subscribe\"}").value("type", ""), "subscribed");
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, "[" + epochs[0] + "]").status, 200);
  EXPECT_EQ(receive(watcher).value("type", ""), "live") << "the feed works before the revocation";
  ASSERT_EQ(api_.call("DELETE", "/v1/keys/" + op_id, kTestAdminKey).status, 204);
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, "[" + epochs[1] + "]").status, 200);
  EXPECT_FALSE(watcher.receive(text, 1.0, error)) << "a revoked key's feed goes on: " << text;

  // A second auth on a connection drops the previous key's attachment.
  WsClient device;
  ASSERT_TRUE(device.connect("127.0.0.1", service_->ws_port(), "/v1/ws", alice, error)) << error;
  EXPECT_EQ(receive(device).value("type", ""), "ready");
  EXPECT_EQ(exchange(device, "{\"type\":\"attach\",\"session_id\":\"" + id + "\"}").value("type", ""), "attached");
  const std::string reader = api_.make_key("operator", "otto");
  EXPECT_EQ(exchange(device, "{\"type\":\"auth\",\"key\":\"" + reader + "\"}").value("role", ""), "operator");
  EXPECT_EQ(exchange(device, epochs[2]).value("code", ""), "not_attached")
      << "an operator key wrote to alice's session";
}

TEST_F(WebSocketTest, ADeviceStreamsTheSessionInItsUrl) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string bob = api_.make_key("device", "bob");
  const std::string id = api_.open_session(alice);
  const std::string path = "/v1/sessions/" + id + "/ws";
  const auto epochs = walk_epochs_json();
  const auto reference = reference_estimates(epochs);
  EXPECT_EQ(service_->ws_port(), service_->http_port()) << "one port";
  std::string error;
  // The key in the header: attached at once.
  WsClient device;
  ASSERT_TRUE(device.connect("127.0.0.1", service_->http_port(), path, alice, error)) << error;
  EXPECT_EQ(receive(device).value("type", ""), "ready");
  const json attached = receive(device);
  EXPECT_EQ(attached.value("type", ""), "attached");
  EXPECT_EQ(attached.value("session_id", ""), id);
  for (std::size_t i = 0; i < 3; ++i) EXPECT_EQ(exchange(device, epochs[i])["estimate"], json::parse(reference[i]));
  EXPECT_EQ(exchange(device, "{\"type\":\"attach\",\"session_id\":\"" + id + "\"}").value("status", 0), 400);
  EXPECT_EQ(exchange(device, "{\"type\":\"subscribe\"}").value("status", 0), 400);
  // Refused on the upgrade: another user's session, an unknown one, a closed one, a wrong key.
  WsClient other;
  EXPECT_FALSE(other.connect("127.0.0.1", service_->http_port(), path, bob, error));
  EXPECT_EQ(other.status(), 403);
  WsClient unknown;
  EXPECT_FALSE(unknown.connect("127.0.0.1", service_->http_port(), "/v1/sessions/s_none/ws", alice, error));
  EXPECT_EQ(unknown.status(), 404);
  WsClient wrong;
  EXPECT_FALSE(wrong.connect("127.0.0.1", service_->http_port(), path, "wk_wrong", error));
  EXPECT_EQ(wrong.status(), 401);
  // The key in a first message: the same attachment; a key that may not use it, an error message.
  WsClient later;
  ASSERT_TRUE(later.connect("127.0.0.1", service_->http_port(), path, "", error)) << error;
  EXPECT_EQ(exchange(later, epochs[3]).value("code", ""), "unauthenticated");
  EXPECT_EQ(exchange(later, "{\"type\":\"auth\",\"key\":\"" + bob + "\"}").value("code", ""), "not_owner");
  EXPECT_EQ(exchange(later, epochs[3]).value("code", ""), "not_attached");
  EXPECT_EQ(exchange(later, "{\"type\":\"auth\",\"key\":\"" + alice + "\"}").value("type", ""), "ready");
  EXPECT_EQ(receive(later).value("type", ""), "attached");
  EXPECT_EQ(exchange(later, epochs[3])["estimate"], json::parse(reference[3]));
  // auth again starts afresh: bob's key, then, detaches (alice's attachment does not carry over).
  EXPECT_EQ(exchange(later, "{\"type\":\"auth\",\"key\":\"" + bob + "\"}").value("code", ""), "not_owner");
  EXPECT_EQ(exchange(later, epochs[4]).value("code", ""), "not_attached");
  ASSERT_EQ(api_.call("DELETE", "/v1/sessions/" + id, alice).status, 200);
  WsClient closed;
  EXPECT_FALSE(closed.connect("127.0.0.1", service_->http_port(), path, alice, error));
  EXPECT_EQ(closed.status(), 409);
}

TEST_F(WebSocketTest, AStreamWhoseSessionsDataIsDeletedIsClosedWith4410) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const auto epochs = walk_epochs_json();
  std::string error;
  WsClient device;
  ASSERT_TRUE(device.connect("127.0.0.1", service_->http_port(), "/v1/sessions/" + id + "/ws", alice, error)) << error;
  EXPECT_EQ(receive(device).value("type", ""), "ready");
  EXPECT_EQ(receive(device).value("type", ""), "attached");
  EXPECT_TRUE(exchange(device, epochs[0]).contains("estimate"));
  ASSERT_EQ(api_.call("DELETE", "/v1/sessions/" + id + "/data", kTestAdminKey).status, 204);
  std::string text;
  EXPECT_FALSE(device.receive(text, 5.0, error)) << text;
  EXPECT_EQ(device.close_code(), 4410) << error;
}

TEST_F(WebSocketTest, TheWsPortAliasAndTheMetricsListener) {
  ServiceConfig c = test_config(dir_);
  c.ws_enabled = true;  // --ws-port 0: a second port with the same routes
  c.ws_port = 0;
  c.metrics_port = 0;  // --metrics-listen 127.0.0.1:0
  service_.reset();
  std::string error;
  service_ = Service::start(c, error);
  ASSERT_TRUE(service_) << error;
  api_.port = service_->http_port();
  ASSERT_NE(service_->ws_port(), service_->http_port());
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  WsClient device;
  ASSERT_TRUE(device.connect("127.0.0.1", service_->ws_port(), "/v1/sessions/" + id + "/ws", alice, error)) << error;
  EXPECT_EQ(receive(device).value("type", ""), "ready");
  EXPECT_EQ(http_call("127.0.0.1", service_->ws_port(), "GET", "/livez").status, 200) << "HTTP on the alias too";
  // /metrics: a key on the service's ports, none on the metrics listener (which serves nothing else).
  EXPECT_EQ(http_call("127.0.0.1", service_->http_port(), "GET", "/metrics").status, 401);
  ASSERT_GT(service_->metrics_port(), 0);
  const HttpClientResponse m = http_call("127.0.0.1", service_->metrics_port(), "GET", "/metrics");
  EXPECT_EQ(m.status, 200);
  EXPECT_NE(m.body.find("wikaf_ws_connections 1\n"), std::string::npos) << m.body;
  EXPECT_NE(m.body.find("# TYPE wikaf_head_timeouts_total counter\n"), std::string::npos);
  EXPECT_NE(m.body.find("wikaf_connections_refused_per_address_total 0\n"), std::string::npos);
  EXPECT_EQ(http_call("127.0.0.1", service_->metrics_port(), "GET", "/livez").status, 404);
}

TEST_F(WebSocketTest, TlsForHttpsAndWss) {
  const std::string cert = dir_.file("cert.pem"), key = dir_.file("key.pem");
  const std::string cmd =
      "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=127.0.0.1 "
      "-addext subjectAltName=IP:127.0.0.1 -keyout " +
      key + " -out " + cert + " >/dev/null 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  ServiceConfig c = test_config(dir_);
  c.tls_cert = cert;
  c.tls_key = key;
  service_.reset();
  std::string error;
  service_ = Service::start(c, error);
  ASSERT_TRUE(service_) << error;
  EXPECT_TRUE(service_->tls());
  const int port = service_->http_port();
  const auto made = https_call("127.0.0.1", port, cert, "POST", "/v1/keys", R"({"role":"device","user":"alice"})",
                               "application/json", {{"Authorization", std::string("Bearer ") + kTestAdminKey}});
  ASSERT_EQ(made.status, 201) << made.error << made.body;
  const std::string alice = json::parse(made.body).value("key", "");
  const auto opened = https_call("127.0.0.1", port, cert, "POST", "/v1/sessions", R"({"motion_model":"causal"})",
                                 "application/json", {{"Authorization", "Bearer " + alice}});
  ASSERT_EQ(opened.status, 201) << opened.body;
  const std::string id = json::parse(opened.body).value("id", "");
  WsClient device;
  ASSERT_TRUE(device.connect("127.0.0.1", port, "/v1/sessions/" + id + "/ws", alice, error, cert)) << error;
  EXPECT_EQ(receive(device).value("type", ""), "ready");
  EXPECT_EQ(receive(device).value("type", ""), "attached");
  EXPECT_EQ(http_call("127.0.0.1", port, "GET", "/livez", "", "", {}, 3.0).status, 0) << "no plaintext";
}

}  // namespace
}  // namespace wikaf::app
