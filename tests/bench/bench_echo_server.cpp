// A bare cpp-httplib echo server, configured as `wikaf serve` configures cpp-httplib (thread pool,
// keep-alive, timeouts, backlog), plus TCP_NODELAY: the ceiling of the HTTP layer for
// wikaf_bench_service.
// Usage: wikaf_bench_echo_server THREADS [SECONDS]. Binds 127.0.0.1 on a free port, prints
// "listening on http://127.0.0.1:PORT", answers every POST with its body, and stops by itself after
// SECONDS (default 600) or on SIGTERM.
#include <httplib.h>
#include <signal.h>
#include <sys/socket.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <thread>

namespace {
httplib::Server* g_server = nullptr;
void on_signal(int) {
  if (g_server) g_server->stop();
}
}  // namespace

int main(int argc, char** argv) {
  const int threads = argc > 1 ? std::max(1, std::atoi(argv[1])) : 8;
  const int seconds = argc > 2 ? std::max(1, std::atoi(argv[2])) : 600;
  httplib::Server s;
  s.new_task_queue = [threads] { return new httplib::ThreadPool(static_cast<std::size_t>(threads)); };
  s.set_keep_alive_max_count(100);
  s.set_keep_alive_timeout(5);
  s.set_read_timeout(5, 0);
  s.set_write_timeout(5, 0);
  s.set_payload_max_length(8u << 20);
  // cpp-httplib writes a response's headers and body separately: without TCP_NODELAY the body
  // waits for the client's delayed ACK (40 ms) on a keep-alive connection.
  s.set_tcp_nodelay(true);
  int listen_socket = -1;
  s.set_socket_options([&listen_socket](socket_t sock) {
    int yes = 1;
    ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
    listen_socket = sock;
  });
  s.Post(".*", [](const httplib::Request& req, httplib::Response& res) {
    res.set_content(req.body, req.get_header_value("Content-Type").c_str());
  });
  s.Get("/livez", [](const httplib::Request&, httplib::Response& res) { res.set_content("ok", "text/plain"); });
  const int port = s.bind_to_any_port("127.0.0.1");
  if (port <= 0) return 1;
  if (listen_socket >= 0) ::listen(listen_socket, 128);
  g_server = &s;
  signal(SIGTERM, on_signal);
  signal(SIGINT, on_signal);
  std::thread stopper([&s, seconds] {
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
    while (std::chrono::steady_clock::now() < end && !s.is_running())
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    while (std::chrono::steady_clock::now() < end && s.is_running())
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    s.stop();
  });
  std::printf("listening on http://127.0.0.1:%d\n", port);
  std::fflush(stdout);
  s.listen_after_bind();
  stopper.join();
  return 0;
}
