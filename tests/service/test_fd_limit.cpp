// The service at its open-file limit (a child process with a low RLIMIT_NOFILE, filled with
// connections) neither spins nor stays stuck; and behind a proxy (PROXY v2 from 127.0.0.1) it takes
// the client's address from the header.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <arpa/inet.h>
#include <chrono>
#include <fstream>
#include <sstream>
#include <thread>
#include <vector>

#include "service_process.hpp"
#include "service_test_util.hpp"
#include "tests/service/raw_socket.hpp"

namespace wikaf::app {
namespace {

/// `wikaf serve` with RLIMIT_NOFILE set to nofile before exec; the port read from its stdout.
class LimitedService {
 public:
  LimitedService(const TempDir& dir, rlim_t nofile) {
    int out[2];
    if (::pipe(out) != 0) return;
    const std::string db = dir.file("fd.db"), log = dir.file("fd.log");
    log_ = log;
    std::vector<std::string> args = {WIKAF_BINARY, "serve", "--listen", "127.0.0.1:0", "--db", db, "--prefilter",
                                     "pass-through", "--head-timeout-s", "60", "--log-level", "info",
                                     "--exit-with-parent"};
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    std::string key_env = std::string("WIKAF_ADMIN_KEY=") + kTestAdminKey;
    char* envp[] = {key_env.data(), nullptr};
    const int log_fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    pid_ = ::fork();
    if (pid_ == 0) {  // the child: async-signal-safe calls only
      rlimit r{nofile, nofile};
      ::setrlimit(RLIMIT_NOFILE, &r);
      ::dup2(out[1], 1);
      ::dup2(log_fd, 2);
      ::close(out[0]);
      ::execve(argv[0], argv.data(), envp);
      ::_exit(127);
    }
    ::close(out[1]);
    ::close(log_fd);
    std::string text;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    const std::string tag = "listening on http://127.0.0.1:";
    while (pid_ > 0 && std::chrono::steady_clock::now() < deadline) {
      pollfd p{out[0], POLLIN, 0};
      if (::poll(&p, 1, 100) <= 0) continue;
      char buf[512];
      const ssize_t n = ::read(out[0], buf, sizeof buf);
      if (n <= 0) break;
      text.append(buf, static_cast<std::size_t>(n));
      if (const auto at = text.find(tag); at != std::string::npos && text.find('\n', at) != std::string::npos) {
        port_ = std::atoi(text.c_str() + at + tag.size());
        break;
      }
    }
    ::close(out[0]);
  }
  ~LimitedService() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
  }
  int port() const { return port_; }
  /// The child's CPU time so far (user + system), from /proc/PID/stat.
  double cpu_s() const {
    std::ifstream in("/proc/" + std::to_string(pid_) + "/stat");
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::istringstream fields(text.substr(text.rfind(')') + 2));  // after "pid (comm) "
    std::string f;
    double ticks = 0;
    for (int i = 3; i <= 15 && fields >> f; ++i)
      if (i == 14 || i == 15) ticks += std::stod(f);  // utime, stime
    return ticks / static_cast<double>(::sysconf(_SC_CLK_TCK));
  }
  std::string log() const {
    std::ifstream in(log_);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  }

 private:
  pid_t pid_ = -1;
  int port_ = 0;
  std::string log_;
};

TEST(FdLimit, AcceptDoesNotSpinAtTheOpenFileLimitAndRecovers) {
  TempDir dir;
  LimitedService service(dir, 64);
  ASSERT_GT(service.port(), 0) << service.log();
  std::vector<std::unique_ptr<RawSocket>> held;
  for (int i = 0; i < 120; ++i) held.push_back(std::make_unique<RawSocket>(service.port()));  // idle, no key
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const double cpu0_s = service.cpu_s();
  std::this_thread::sleep_for(std::chrono::seconds(3));
  const double cpu_s = service.cpu_s() - cpu0_s;
  EXPECT_LT(cpu_s, 0.5) << "CPU over 3 s at the fd limit (a spinning accept loop takes about 3 s)";
  held.clear();  // the connections close: the service accepts again
  Api api;
  api.port = service.port();
  int status = 0;
  for (int i = 0; i < 50 && status != 200; ++i) {
    status = api.call("GET", "/livez").status;
    if (status != 200) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_EQ(status, 200);
  const HttpClientResponse m = api.call("GET", "/metrics", kTestAdminKey);
  ASSERT_EQ(m.status, 200);
  const auto at = m.body.find("\nwikaf_accept_paused_fd_limit_total ");
  ASSERT_NE(at, std::string::npos);
  EXPECT_GT(std::atof(m.body.c_str() + at + 36), 0.0) << m.body.substr(at, 60);
  // Logged at most once a second.
  const std::string log = service.log();
  std::size_t lines = 0;
  for (std::size_t p = log.find("accept_paused"); p != std::string::npos; p = log.find("accept_paused", p + 1)) ++lines;
  EXPECT_GE(lines, 1u);
  EXPECT_LE(lines, 6u);
}

TEST(ProxyProtocolService, TheClientsAddressComesFromTheHeader) {
  TempDir dir;
  const std::string log = dir.file("proxy.log");
  ServiceProcess server(dir.file("proxy.db"), log,
                        {"--prefilter", "pass-through", "--proxy-protocol-from", "127.0.0.1", "--log-level", "info"},
                        {std::string("WIKAF_ADMIN_KEY=") + kTestAdminKey});
  ASSERT_GT(server.port(), 0) << server.output();
  std::string h("\r\n\r\n\0\r\nQUIT\n\x21\x11\x00\x0c", 16);
  h.append("\xc6\x33\x64\x0d", 4);  // 198.51.100.13
  h.append("\x7f\x00\x00\x01\xc3\x50\x1f\x90", 8);
  RawSocket s(server.port());
  s.send_all(h + "GET /v1/keys HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + kTestAdminKey + "\r\n\r\n");
  EXPECT_EQ(parse_http_response(s.receive_http_response(5.0)).status, 200);
  // Without the header, a connection from the proxy's address is closed unanswered.
  EXPECT_EQ(http_call("127.0.0.1", server.port(), "GET", "/livez", "", "", {}, 3.0).status, 0);
  server.stop(SIGTERM);
  std::ifstream in(log);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("\"remote\":\"198.51.100.13\""), std::string::npos) << text.substr(0, 2000);
}

}  // namespace
}  // namespace wikaf::app
