// The transport on its own (HttpServer with test routes and a WebSocket echo): duplicate
// Content-Length, limits per address and in total, PROXY v2, WebSocket on the HTTP port with its
// authentication deadline and outgoing bound, and TLS for HTTPS and WSS.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <memory>
#include <thread>

#include "server/transport/http_server.hpp"
#include "server/transport/ws_client.hpp"
#include "service_test_util.hpp"
#include "tests/service/raw_socket.hpp"

namespace wikaf::app {
namespace {

/// A socket from the given loopback source address (127.0.0.2, ...) to 127.0.0.1:port; -1 if not.
int connect_from(const char* source, int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in from{};
  from.sin_family = AF_INET;
  ::inet_pton(AF_INET, source, &from.sin_addr);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(static_cast<std::uint16_t>(port));
  to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&from), sizeof from) != 0 ||
      ::connect(fd, reinterpret_cast<sockaddr*>(&to), sizeof to) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

/// Sends a request on fd and reads one response (until its body is complete, the peer closes or 3 s
/// pass).
std::string exchange_fd(int fd, const std::string& bytes) {
  ::send(fd, bytes.data(), bytes.size(), MSG_NOSIGNAL);
  std::string got;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(3);
  while (std::chrono::steady_clock::now() < deadline) {
    timeval tv{0, 100000};
    ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    char buf[4096];
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n == 0) break;
    if (n > 0) got.append(buf, static_cast<std::size_t>(n));
    const auto head_end = got.find("\r\n\r\n");
    const auto length = got.find("Content-Length: ");
    if (head_end != std::string::npos && length != std::string::npos &&
        got.size() >= head_end + 4 + std::strtoull(got.c_str() + length + 16, nullptr, 10))
      break;
  }
  return got;
}

/// Echoes each message; "auth" marks the connection authenticated; "flood" queues 32 MB.
class EchoHandler : public WsHandler {
 public:
  explicit EchoHandler(std::weak_ptr<WsConnection> c) : connection_(std::move(c)) {}
  void on_message(const std::string& text) override {
    auto c = connection_.lock();
    if (!c) return;
    if (text == "auth") c->mark_authenticated();
    if (text == "flood")
      for (int i = 0; i < 2000; ++i) c->send(std::string(16384, 'f'));
    c->send("echo:" + text);
  }

 private:
  std::weak_ptr<WsConnection> connection_;
};

struct TestServer {
  std::unique_ptr<HttpServer> server;
  int port = 0;
  explicit TestServer(HttpServerOptions o) {
    o.port = 0;
    o.threads = 4;
    server = std::make_unique<HttpServer>(o);
    server->route("GET", "/ping", [](const HttpRequest& r) {
      return HttpResponse{200, "text/plain", r.remote_addr, {}};
    });
    server->route("POST", "/ping", [](const HttpRequest& r) { return HttpResponse{200, "text/plain", r.body, {}}; });
    server->websocket("/ws", [](const WsUpgradeRequest& up, const std::shared_ptr<WsConnection>& c) {
      WsAccept a;
      if (up.header("authorization") == "Bearer no") {
        a.refusal = HttpResponse{401, "text/plain", "no", {}};
        return a;
      }
      a.handler = std::make_shared<EchoHandler>(c);
      return a;
    });
    std::string error;
    port = server->bind(error);
    EXPECT_GT(port, 0) << error;
    server->start();
  }
};

TEST(Transport, ADuplicateContentLengthIsRefused) {
  TestServer t{HttpServerOptions{}};
  for (const std::string& lengths :
       {std::string("Content-Length: 2\r\nContent-Length: 2\r\n"), std::string("Content-Length: 2, 2\r\n"),
        std::string("Content-Length: 2\r\nContent-Length: 3\r\n")}) {
    RawSocket s(t.port);
    s.send_all("POST /ping HTTP/1.1\r\nHost: x\r\n" + lengths + "\r\n{}");
    const RawHttpResponse r = parse_http_response(s.receive_http_response(3.0));
    EXPECT_EQ(r.status, 400) << lengths;
  }
  RawSocket ok(t.port);
  ok.send_all("POST /ping HTTP/1.1\r\nHost: x\r\nContent-Length: 2\r\n\r\n{}");
  const RawHttpResponse r = parse_http_response(ok.receive_http_response(3.0));
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(r.body, "{}");
}

TEST(Transport, ExpectContinueIsAnsweredBeforeTheBodyIsRead) {
  TestServer t{HttpServerOptions{}};
  RawSocket s(t.port);
  s.send_all("POST /ping HTTP/1.1\r\nHost: x\r\nContent-Length: 2\r\nExpect: 100-continue\r\n\r\n");
  const std::string interim =
      s.receive(3.0, [](const std::string& got) { return got.find("\r\n\r\n") != std::string::npos; });
  EXPECT_EQ(interim.rfind("HTTP/1.1 100 Continue\r\n\r\n", 0), 0u) << interim;
  s.send_all("{}");
  const std::string all = s.receive(3.0, [](const std::string& got) { return got.find("{}") != std::string::npos; });
  const auto final_at = all.find("HTTP/1.1 200");
  ASSERT_NE(final_at, std::string::npos) << all;
  EXPECT_EQ(all.substr(all.size() - 2), "{}") << "the body echoed after the interim answer";
}

TEST(Transport, RequestsBeyondThePendingBoundAreRefusedAt503) {
  HttpServerOptions o;
  o.port = 0;
  o.threads = 1;
  o.max_pending_bytes = 3000;  // two requests' heads and a small body: the third is one too many
  HttpServer server(o);
  std::atomic<bool> release{false};
  server.route("POST", "/slow", [&](const HttpRequest&) {
    while (!release) std::this_thread::sleep_for(std::chrono::milliseconds(5));  // a storage writer behind
    return HttpResponse{200, "text/plain", "done", {}};
  });
  std::string error;
  const int port = server.bind(error);
  ASSERT_GT(port, 0) << error;
  server.start();
  const std::string request = "POST /slow HTTP/1.1\r\nHost: x\r\nContent-Length: 2\r\n\r\n{}";
  RawSocket first(port), second(port), third(port);
  first.send_all(request);
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  second.send_all(request);  // queued behind the first (one handler thread)
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  third.send_all(request);
  const RawHttpResponse refused = parse_http_response(third.receive_http_response(3.0));
  EXPECT_EQ(refused.status, 503);
  EXPECT_EQ(server.stats().refused_overloaded, 1u);
  release = true;
  EXPECT_EQ(parse_http_response(first.receive_http_response(3.0)).status, 200);
  EXPECT_EQ(parse_http_response(second.receive_http_response(3.0)).status, 200);
  EXPECT_EQ(server.stats().pending_bytes, 0u) << "what the handlers finished is no longer pending";
  server.stop();
}

TEST(Transport, ConnectionsPerAddressAndInTotalAreBounded) {
  HttpServerOptions o;
  o.max_connections_per_address = 2;
  o.max_connections = 4;
  TestServer t{o};
  const int a1 = connect_from("127.0.0.2", t.port), a2 = connect_from("127.0.0.2", t.port);
  ASSERT_GE(a1, 0);
  ASSERT_GE(a2, 0);
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  const int a3 = connect_from("127.0.0.2", t.port);  // the third of one address
  const std::string refused = exchange_fd(a3, "GET /ping HTTP/1.1\r\nHost: x\r\n\r\n");
  EXPECT_EQ(refused.rfind("HTTP/1.1 503", 0), 0u) << refused;
  EXPECT_NE(refused.find("too_many_connections"), std::string::npos);
  EXPECT_EQ(t.server->stats().refused_per_address, 1u);
  // Another address is served; the address's own connections too.
  const int b1 = connect_from("127.0.0.3", t.port);
  EXPECT_NE(exchange_fd(b1, "GET /ping HTTP/1.1\r\nHost: x\r\n\r\n").find("127.0.0.3"), std::string::npos);
  EXPECT_NE(exchange_fd(a1, "GET /ping HTTP/1.1\r\nHost: x\r\n\r\n").find("127.0.0.2"), std::string::npos);
  // 4 open (a1, a2, b1, and one more): the fifth is refused whatever its address.
  const int c1 = connect_from("127.0.0.4", t.port);
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  const int c2 = connect_from("127.0.0.5", t.port);
  EXPECT_EQ(exchange_fd(c2, "GET /ping HTTP/1.1\r\nHost: x\r\n\r\n").rfind("HTTP/1.1 503", 0), 0u);
  EXPECT_EQ(t.server->stats().refused_max_connections, 1u);
  for (int fd : {a1, a2, a3, b1, c1, c2}) ::close(fd);
}

std::string proxy_v2_ipv4(const char* source, int source_port) {
  std::string h("\r\n\r\n\0\r\nQUIT\n", 12);
  h += std::string("\x21\x11\x00\x0c", 4);
  in_addr a{};
  ::inet_pton(AF_INET, source, &a);
  h.append(reinterpret_cast<const char*>(&a), 4);
  h.append("\x7f\x00\x00\x01", 4);
  h.push_back(static_cast<char>(source_port >> 8));
  h.push_back(static_cast<char>(source_port & 0xff));
  h.append("\x1f\x90", 2);
  return h;
}

TEST(Transport, ProxyProtocolFromConfiguredAddressesOnly) {
  HttpServerOptions o;
  o.proxy_protocol_from = {"127.0.0.1"};
  o.max_connections_per_address = 1;
  TestServer t{o};
  // From the proxy: the client's address is the header's, and limits count it.
  RawSocket first(t.port), second(t.port);
  first.send_all(proxy_v2_ipv4("192.0.2.7", 50000) + "GET /ping HTTP/1.1\r\nHost: x\r\n\r\n");
  second.send_all(proxy_v2_ipv4("198.51.100.9", 50001) + "GET /ping HTTP/1.1\r\nHost: x\r\n\r\n");
  EXPECT_EQ(parse_http_response(first.receive_http_response(3.0)).body, "192.0.2.7");
  EXPECT_EQ(parse_http_response(second.receive_http_response(3.0)).body, "198.51.100.9");
  // LOCAL (the proxy's health check): the socket's own address.
  RawSocket local(t.port);
  local.send_all(std::string("\r\n\r\n\0\r\nQUIT\n\x20\x00\x00\x00", 16) + "GET /ping HTTP/1.1\r\nHost: x\r\n\r\n");
  EXPECT_EQ(parse_http_response(local.receive_http_response(3.0)).body, "127.0.0.1");
  // From the proxy without a header: closed.
  RawSocket bare(t.port);
  bare.send_all("GET /ping HTTP/1.1\r\nHost: x\r\n\r\n");
  bare.receive(3.0);
  EXPECT_TRUE(bare.closed());
  EXPECT_EQ(parse_http_response(bare.buffer()).status, 0);
  EXPECT_EQ(t.server->stats().proxy_header_refused, 1u);
  // From another address a header is not honoured: it is a malformed request there.
  const int other = connect_from("127.0.0.2", t.port);
  const std::string answer =
      exchange_fd(other, proxy_v2_ipv4("192.0.2.99", 1) + "GET /ping HTTP/1.1\r\nHost: x\r\n\r\n");
  EXPECT_EQ(answer.rfind("HTTP/1.1 400", 0), 0u) << answer;
  EXPECT_EQ(answer.find("192.0.2.99"), std::string::npos);
  ::close(other);
}

TEST(Transport, AWebSocketThatDoesNotAuthenticateIsClosedPingsNotwithstanding) {
  HttpServerOptions o;
  o.ws_auth_timeout_s = 1.0;
  TestServer t{o};
  RawSocket s(t.port);
  std::string req =
      "GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
      "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n";
  ASSERT_TRUE(s.send_all(req));
  s.receive(3.0, [](const std::string& b) { return b.find("\r\n\r\n") != std::string::npos; });
  ASSERT_EQ(s.buffer().rfind("HTTP/1.1 101", 0), 0u) << s.buffer();
  s.buffer().erase(0, s.buffer().find("\r\n\r\n") + 4);
  const auto t0 = std::chrono::steady_clock::now();
  std::string payload;
  int op = 0;
  for (int i = 0; i < 30 && op != 0x8 && !s.closed(); ++i) {  // a ping every 0.2 s, for at most 6 s
    s.send_all(ws_frame(0x9, "p"));
    op = ws_next_frame(s, payload, 0.2);
    while (op == 0xA) op = ws_next_frame(s, payload, 0.05);  // pongs
  }
  const double took_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(op, 0x8) << "closed with a close frame";
  ASSERT_GE(payload.size(), 2u);
  EXPECT_EQ((static_cast<unsigned char>(payload[0]) << 8) | static_cast<unsigned char>(payload[1]), 1008);
  EXPECT_GT(took_s, 0.7);
  EXPECT_LT(took_s, 2.5);
  EXPECT_EQ(t.server->stats().ws_auth_timeouts, 1u);
  // An authenticated one stays.
  WsClient c;
  std::string error, text;
  ASSERT_TRUE(c.connect("127.0.0.1", t.port, "/ws", "", error)) << error;
  ASSERT_TRUE(c.send("auth", error));
  ASSERT_TRUE(c.receive(text, 3.0, error)) << error;
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  ASSERT_TRUE(c.send("still", error));
  ASSERT_TRUE(c.receive(text, 3.0, error)) << error;
  EXPECT_EQ(text, "echo:still");
  EXPECT_EQ(t.server->stats().ws_auth_timeouts, 1u);
}

TEST(Transport, ASubscriberThatCannotKeepUpLosesTheConnection) {
  HttpServerOptions o;
  o.max_ws_queue_bytes = 256 * 1024;
  TestServer t{o};
  RawSocket s(t.port);
  int small = 4096;
  ::setsockopt(s.fd(), SOL_SOCKET, SO_RCVBUF, &small, sizeof small);
  ASSERT_TRUE(ws_handshake_path(s, "/ws"));
  s.send_all(ws_frame(0x1, "auth"));
  s.send_all(ws_frame(0x1, "flood"));  // 32 MB queued for a client that reads nothing
  for (int i = 0; i < 50 && t.server->stats().ws_too_slow == 0; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_EQ(t.server->stats().ws_too_slow, 1u);
  for (int i = 0; i < 50 && t.server->stats().websockets_open > 0; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_EQ(t.server->stats().websockets_open, 0u) << "closed within the grace";
}

TEST(Transport, AnUpgradeRefusedByTheFactoryIsAnHttpAnswer) {
  TestServer t{HttpServerOptions{}};
  WsClient c;
  std::string error;
  EXPECT_FALSE(c.connect("127.0.0.1", t.port, "/ws", "no", error));
  EXPECT_EQ(c.status(), 401);
  // The WebSocket path without an Upgrade: 400.
  EXPECT_EQ(http_call("127.0.0.1", t.port, "GET", "/ws").status, 400);
  // HTTP on the same port meanwhile.
  EXPECT_EQ(http_call("127.0.0.1", t.port, "GET", "/ping").status, 200);
}

TEST(Transport, ResponseHeadersGoOnEveryAnswerAndTheUpgrade) {
  HttpServerOptions o;
  o.response_headers = {{"Wikaf-Node", "node7"}};
  TestServer t{o};
  // A route's answer and the transport's own refusals (404, the WebSocket path's 400).
  EXPECT_EQ(http_call("127.0.0.1", t.port, "GET", "/ping").header("Wikaf-Node"), "node7");
  const auto missing = http_call("127.0.0.1", t.port, "GET", "/nowhere");
  EXPECT_EQ(missing.status, 404);
  EXPECT_EQ(missing.header("Wikaf-Node"), "node7");
  EXPECT_EQ(http_call("127.0.0.1", t.port, "GET", "/ws").header("Wikaf-Node"), "node7");
  // The WebSocket upgrade's 101, and an upgrade the factory refuses.
  const auto upgrade = [&](const std::string& auth) {
    RawSocket s(t.port);
    EXPECT_TRUE(
        s.send_all("GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n" +
                   auth + "\r\n"));
    return s.receive(5.0, [](const std::string& b) { return b.find("\r\n\r\n") != std::string::npos; });
  };
  const std::string accepted = upgrade("");
  EXPECT_EQ(accepted.rfind("HTTP/1.1 101", 0), 0u) << accepted;
  EXPECT_NE(accepted.find("Wikaf-Node: node7\r\n"), std::string::npos) << accepted;
  const std::string refused = upgrade("Authorization: Bearer no\r\n");
  EXPECT_EQ(refused.rfind("HTTP/1.1 401", 0), 0u) << refused;
  EXPECT_NE(refused.find("Wikaf-Node: node7\r\n"), std::string::npos) << refused;
  // None configured: no such header.
  TestServer plain{HttpServerOptions{}};
  EXPECT_EQ(http_call("127.0.0.1", plain.port, "GET", "/ping").header("Wikaf-Node"), "");
}

/// A self-signed certificate for 127.0.0.1 made with the openssl command; "" if that failed.
std::string make_certificate(const TempDir& dir) {
  const std::string cmd =
      "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=127.0.0.1 "
      "-addext subjectAltName=IP:127.0.0.1 -keyout " +
      dir.file("key.pem") + " -out " + dir.file("cert.pem") + " >/dev/null 2>&1";
  return std::system(cmd.c_str()) == 0 ? dir.file("cert.pem") : "";
}

TEST(Transport, TlsServesHttpsAndWssAndRefusesPlaintext) {
  TempDir dir;
  const std::string cert = make_certificate(dir);
  ASSERT_FALSE(cert.empty()) << "openssl req failed";
  HttpServerOptions o;
  o.tls_cert_file = cert;
  o.tls_key_file = dir.file("key.pem");
  TestServer t{o};
  ASSERT_TRUE(t.server->tls());
  const HttpClientResponse r = https_call("127.0.0.1", t.port, cert, "GET", "/ping");
  EXPECT_EQ(r.status, 200) << r.error;
  EXPECT_EQ(r.body, "127.0.0.1");
  const HttpClientResponse posted = https_call("127.0.0.1", t.port, cert, "POST", "/ping", "{\"a\":1}");
  EXPECT_EQ(posted.body, "{\"a\":1}");
  // Many records each way: a body and an answer of 3 MB (the server encrypts a 16 KB record a write
  // and sends what the socket takes, the rest under the write deadline), each byte in its place.
  std::string big(3u << 20, ' ');
  for (std::size_t i = 0; i < big.size(); ++i) big[i] = static_cast<char>('a' + (i * 7 + i / 4096) % 26);
  const HttpClientResponse echoed = https_call("127.0.0.1", t.port, cert, "POST", "/ping", big);
  EXPECT_EQ(echoed.status, 200) << echoed.error;
  EXPECT_TRUE(echoed.body == big) << "a " << echoed.body.size() << "-byte answer to a " << big.size() << "-byte body";
  WsClient c;
  std::string error, text;
  ASSERT_TRUE(c.connect("127.0.0.1", t.port, "/ws", "", error, cert)) << error;
  ASSERT_TRUE(c.send("hello", error)) << error;
  ASSERT_TRUE(c.receive(text, 3.0, error)) << error;
  EXPECT_EQ(text, "echo:hello");
  // A message larger than a record, then small ones in a row: frames split over records and
  // records holding several frames.
  const std::string large = big.substr(0, 200000);
  ASSERT_TRUE(c.send(large, error)) << error;
  ASSERT_TRUE(c.receive(text, 5.0, error)) << error;
  EXPECT_TRUE(text == "echo:" + large) << text.size();
  for (int i = 0; i < 20; ++i) ASSERT_TRUE(c.send("m" + std::to_string(i), error)) << error;
  for (int i = 0; i < 20; ++i) {
    ASSERT_TRUE(c.receive(text, 3.0, error)) << error;
    EXPECT_EQ(text, "echo:m" + std::to_string(i));
  }
  // Plaintext to the TLS port: no HTTP answer, the connection is closed.
  const HttpClientResponse plain = http_call("127.0.0.1", t.port, "GET", "/ping", "", "", {}, 3.0);
  EXPECT_EQ(plain.status, 0);
  RawSocket s(t.port);
  s.send_all("GET /ping HTTP/1.1\r\nHost: x\r\n\r\n");
  s.receive(3.0);
  EXPECT_TRUE(s.closed());
  EXPECT_EQ(s.buffer().find("HTTP/1.1"), std::string::npos);
  EXPECT_GE(t.server->stats().tls_handshake_failures, 2u);
  // A missing key file: bind says why.
  HttpServerOptions bad = o;
  bad.tls_key_file = dir.file("nothing.pem");
  HttpServer broken(bad);
  std::string bind_error;
  EXPECT_LT(broken.bind(bind_error), 0);
  EXPECT_NE(bind_error.find("TLS"), std::string::npos) << bind_error;
}

}  // namespace
}  // namespace wikaf::app
