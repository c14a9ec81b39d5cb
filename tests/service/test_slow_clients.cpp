// Slow and stalled clients cannot tie up the transport: a connection whose request head does not
// arrive within head_timeout_s, or whose body is slower than body_min_rate_bytes_per_s, is closed;
// while it trickles, others are served; prompt keep-alive clients are not closed.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <thread>

#include "server/transport/http_server.hpp"
#include "tests/service/raw_socket.hpp"

namespace wikaf::app {
namespace {

/// Waits up to 2 s for a counter to reach n (the stream's timer closes the socket a moment before the
/// transport's handler counts it); returns the last value read.
template <class Read>
std::uint64_t wait_for_count(Read read, std::uint64_t n) {
  std::uint64_t v = read();
  for (int i = 0; i < 200 && v < n; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    v = read();
  }
  return v;
}

// A server on 127.0.0.1, port 0, answering GET/POST /ping, with a head timeout of 1 s.
std::unique_ptr<HttpServer> ping_server(int threads, int& port, double body_rate_bytes_per_s = 1000.0) {
  HttpServerOptions o;
  o.port = 0;
  o.threads = threads;
  o.head_timeout_s = 1.0;
  o.keep_alive_timeout_s = 5.0;
  o.body_min_rate_bytes_per_s = body_rate_bytes_per_s;
  auto server = std::make_unique<HttpServer>(o);
  server->route("GET", "/ping", [](const HttpRequest&) { return HttpResponse{200, "text/plain", "pong", {}}; });
  server->route("POST", "/ping", [](const HttpRequest& r) { return HttpResponse{200, "text/plain", r.body, {}}; });
  std::string error;
  port = server->bind(error);
  if (port > 0) server->start();
  return server;
}

TEST(SlowClients, ATricklingClientIsClosedAndOthersAreServed) {
  int port = 0;
  auto server = ping_server(1, port);  // one handler thread
  ASSERT_GT(port, 0);
  RawSocket trickler(port);
  ASSERT_TRUE(trickler.ok());
  std::atomic<bool> cut{false};
  std::thread trickle([&] {
    if (!trickler.send_all("GET /ping HTTP/1.1\r\nHost: x\r\nX-Slow: ")) return;
    for (int i = 0; i < 20 && !cut; ++i) {  // one byte every 0.4 s, for at most 8 s
      std::this_thread::sleep_for(std::chrono::milliseconds(400));
      if (!trickler.send_all("a")) cut = true;
    }
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  const auto t0 = std::chrono::steady_clock::now();
  const HttpClientResponse r = http_call("127.0.0.1", port, "GET", "/ping", "", "", {}, 10.0);
  const double waited_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(r.status, 200) << r.error;
  EXPECT_LT(waited_s, 0.5);  // the trickler holds no thread
  // The trickler's connection is closed after the 1 s head timeout: a read sees the end.
  trickler.receive(4.0, [](const std::string&) { return false; });
  EXPECT_TRUE(trickler.closed());
  EXPECT_EQ(trickler.buffer(), "") << "closed without an answer";
  EXPECT_GE(wait_for_count([&] { return server->stats().head_timeouts; }, 1), 1u);
  cut = true;
  trickle.join();
  server->stop();
}

TEST(SlowClients, ABodyBelowTheMinimumRateIsClosed) {
  int port = 0;
  auto server = ping_server(1, port, 200.0);  // 1000 bytes: within 1 s + 5 s
  ASSERT_GT(port, 0);
  RawSocket s(port);
  ASSERT_TRUE(s.send_all("POST /ping HTTP/1.1\r\nHost: x\r\nContent-Length: 1000\r\n\r\n"));
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 60 && !s.closed(); ++i) {  // 10 bytes a second: 100 s for the body, or 12 s of it
    if (!s.send_all(std::string(2, 'x'))) break;
    s.receive(0.2, [](const std::string&) { return false; });
  }
  const double took_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  s.receive(1.0, [](const std::string&) { return false; });
  EXPECT_TRUE(s.closed());
  EXPECT_GT(took_s, 5.0);  // not before head_timeout_s + n / rate (6 s from the head's start)
  EXPECT_LT(took_s, 8.0);
  EXPECT_EQ(wait_for_count([&] { return server->stats().body_timeouts; }, 1), 1u);
  server->stop();
}

TEST(SlowClients, PromptClientsOnKeepAliveAreNotClosed) {
  int port = 0;
  auto server = ping_server(2, port);
  ASSERT_GT(port, 0);
  RawSocket s(port);  // one connection for all the requests
  ASSERT_TRUE(s.ok());
  for (int i = 0; i < 12; ++i) {  // 3 s of requests every 0.25 s: three times the head timeout
    ASSERT_TRUE(s.send_all("GET /ping HTTP/1.1\r\nHost: x\r\n\r\n")) << i;
    const std::string text = s.receive(5.0, [](const std::string& b) { return b.find("pong") != std::string::npos; });
    ASSERT_NE(text.find("HTTP/1.1 200"), std::string::npos) << i << ": " << text;
    s.buffer().clear();
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
  }
  EXPECT_FALSE(s.closed());
  EXPECT_EQ(server->stats().head_timeouts, 0u);
  EXPECT_EQ(server->stats().connections_open, 1u);
  server->stop();
}

}  // namespace
}  // namespace wikaf::app
