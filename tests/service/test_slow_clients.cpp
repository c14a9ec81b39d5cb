// Slow and stalled clients cannot tie up the HTTP workers: a connection that does not deliver a
// complete request within the request deadline is shut down (cpp-httplib 0.11 alone restarts its
// read timeout on every byte, so a client trickling one byte at a time would hold a worker).
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <memory>
#include <chrono>
#include <thread>

#include "server/transport/http_server.hpp"

namespace wikaf::app {
namespace {

int connect_local(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

// A server on 127.0.0.1, port 0, answering GET /ping, with a request deadline of 1 s.
std::unique_ptr<HttpServer> ping_server(int threads, int& port) {
  HttpServerOptions o;
  o.port = 0;
  o.threads = threads;
  o.read_timeout_s = 5.0;      // restarted by every byte in cpp-httplib 0.11
  o.request_deadline_s = 1.0;  // a complete request within 1 s
  auto server = std::make_unique<HttpServer>(o);
  server->route("GET", "/ping", [](const HttpRequest&) { return HttpResponse{200, "text/plain", "pong", {}}; });
  std::string error;
  port = server->bind(error);
  if (port > 0) server->start();
  return server;
}

TEST(SlowClients, ATricklingClientIsCutOffAndTheWorkerServesOthers) {
  int port = 0;
  auto server = ping_server(1, port);  // one worker: the trickler would hold the whole server
  ASSERT_GT(port, 0);

  const int fd = connect_local(port);
  ASSERT_GE(fd, 0);
  std::atomic<bool> cut{false};
  std::thread trickle([&] {
    const std::string head = "GET /ping HTTP/1.1\r\nHost: x\r\nX-Slow: ";
    if (::send(fd, head.data(), head.size(), MSG_NOSIGNAL) < 0) return;
    for (int i = 0; i < 20 && !cut; ++i) {  // one byte every 0.4 s, for at most 8 s
      std::this_thread::sleep_for(std::chrono::milliseconds(400));
      if (::send(fd, "a", 1, MSG_NOSIGNAL) < 0) cut = true;
    }
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // the trickler holds the worker
  const auto t0 = std::chrono::steady_clock::now();
  const HttpClientResponse r = http_call("127.0.0.1", port, "GET", "/ping", "", "", {}, 10.0);
  const double waited_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(r.status, 200) << r.error;
  EXPECT_LT(waited_s, 4.0);  // without the deadline: about 8 s (until the trickler gives up)
  EXPECT_GE(server->stalled_connections_closed(), 1u);
  // The trickler's connection was shut down: a read sees the end (or an error), not a response.
  char buf[64];
  const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
  EXPECT_LE(n, 0);
  cut = true;
  trickle.join();
  ::close(fd);
  server->stop();
}

TEST(SlowClients, PromptClientsOnKeepAliveAreNotCutOff) {
  int port = 0;
  auto server = ping_server(2, port);
  ASSERT_GT(port, 0);
  for (int i = 0; i < 12; ++i) {  // 3 s of requests every 0.25 s
    EXPECT_EQ(http_call("127.0.0.1", port, "GET", "/ping", "", "", {}, 5.0).status, 200);
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
  }
  EXPECT_EQ(server->stalled_connections_closed(), 0u);
  server->stop();
}

}  // namespace
}  // namespace wikaf::app
