// cpp-httplib behind HttpServer / http_call: the only file that includes httplib.h.
#include "server/transport/http_server.hpp"

#include <httplib.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <unordered_map>
#include <cmath>
#include <mutex>
#include <regex>
#include <thread>
#include <chrono>

namespace wikaf::app {
namespace {

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

void split_seconds(double s, time_t& sec, time_t& usec) {
  sec = static_cast<time_t>(std::floor(s));
  usec = static_cast<time_t>(std::lround((s - std::floor(s)) * 1e6));
}

struct CompiledRoute {
  std::string method, pattern;
  std::regex regex;
  std::vector<std::string> names;
  HttpHandler handler;
};

CompiledRoute compile(const std::string& method, const std::string& pattern, HttpHandler handler) {
  CompiledRoute r{method, pattern, {}, {}, std::move(handler)};
  std::string re;
  for (std::size_t i = 0; i < pattern.size(); ++i) {
    if (pattern[i] == '{') {
      const std::size_t end = pattern.find('}', i);
      r.names.push_back(pattern.substr(i + 1, end - i - 1));
      re += "([^/]+)";
      i = end;
    } else if (std::isalnum(static_cast<unsigned char>(pattern[i])) || pattern[i] == '/' || pattern[i] == '_' ||
               pattern[i] == '-') {
      re.push_back(pattern[i]);
    } else {
      re += std::string("\\") + pattern[i];
    }
  }
  r.regex = std::regex(re);
  return r;
}

HttpRequest convert(const httplib::Request& in) {
  HttpRequest r;
  r.method = in.method;
  r.path = in.path;
  for (const auto& [k, v] : in.params) r.query.emplace(k, v);
  for (const auto& [k, v] : in.headers) r.headers.emplace(lower(k), v);
  r.body = in.body;
  r.remote_addr = in.remote_addr;
  return r;
}

void apply(const HttpResponse& from, httplib::Response& to) {
  to.status = from.status;
  for (const auto& [k, v] : from.headers) to.set_header(k, v);
  to.set_content(from.body, from.content_type);
}

struct StaticMount {
  std::string prefix;          ///< ends with '/'
  std::filesystem::path root;  ///< canonical
  std::map<std::string, HttpResponse> generated;
};

std::string content_type_of(const std::filesystem::path& file) {
  static const std::map<std::string, std::string> types = {{".html", "text/html; charset=utf-8"},
                                                           {".js", "text/javascript; charset=utf-8"},
                                                           {".mjs", "text/javascript; charset=utf-8"},
                                                           {".css", "text/css; charset=utf-8"},
                                                           {".json", "application/json"},
                                                           {".map", "application/json"},
                                                           {".svg", "image/svg+xml"},
                                                           {".png", "image/png"},
                                                           {".ico", "image/x-icon"},
                                                           {".txt", "text/plain; charset=utf-8"},
                                                           {".woff2", "font/woff2"}};
  auto it = types.find(lower(file.extension().string()));
  return it == types.end() ? "application/octet-stream" : it->second;
}

/// The answer of a static mount for path (below its prefix), or nullopt if the file is not there.
std::optional<HttpResponse> serve_static(const StaticMount& m, const std::string& path) {
  std::string rel = path.substr(m.prefix.size());
  if (auto g = m.generated.find(rel); g != m.generated.end()) return g->second;
  // Each segment must be a plain name: no "..", no hidden names, no backslashes or NULs.
  std::size_t start = 0;
  while (start <= rel.size()) {
    const std::size_t end = std::min(rel.find('/', start), rel.size());
    const std::string seg = rel.substr(start, end - start);
    if (!seg.empty() && (seg[0] == '.' || seg.find('\\') != std::string::npos || seg.find('\0') != std::string::npos))
      return std::nullopt;
    start = end + 1;
  }
  std::error_code ec;
  std::filesystem::path file = m.root / rel;
  if (std::filesystem::is_directory(file, ec)) {
    if (!rel.empty() && rel.back() != '/') return std::nullopt;
    file /= "index.html";
  }
  file = std::filesystem::canonical(file, ec);  // follows links: must still lie under the root
  if (ec || !std::filesystem::is_regular_file(file, ec)) return std::nullopt;
  const std::string f = file.string(), root = m.root.string();
  if (f.size() <= root.size() || f.compare(0, root.size(), root) != 0 || f[root.size()] != '/') return std::nullopt;
  std::ifstream in(file, std::ios::binary);
  if (!in) return std::nullopt;
  std::ostringstream body;
  body << in.rdbuf();
  HttpResponse res{200, content_type_of(file), body.str(), {}};
  res.headers.emplace_back("Cache-Control", "no-cache");
  res.headers.emplace_back("X-Content-Type-Options", "nosniff");
  return res;
}

}  // namespace

std::string HttpRequest::header(const std::string& lower_name) const {
  auto it = headers.find(lower_name);
  return it == headers.end() ? std::string() : it->second;
}

std::optional<std::string> HttpRequest::query_value(const std::string& name) const {
  auto it = query.find(name);
  if (it == query.end()) return std::nullopt;
  return it->second;
}

std::string HttpClientResponse::header(const std::string& name) const {
  const std::string want = lower(name);
  for (const auto& [k, v] : headers)
    if (lower(k) == want) return v;
  return "";
}

struct HttpServer::Impl {
  HttpServerOptions options;
  httplib::Server server;
  std::vector<CompiledRoute> routes;
  std::function<HttpResponse(const HttpRequest&, int)> fallback;
  std::vector<StaticMount> mounts;
  std::thread thread;
  int port = -1;
  socket_t listen_socket = INVALID_SOCKET;

  // The request-deadline watchdog. cpp-httplib gives no hook on accepted connections, so the
  // watchdog finds them itself: the process's sockets (/proc/self/fd) bound to our port with a
  // peer. A connection's clock starts when the watchdog first sees it, restarts at each request
  // that reached dispatch (matched by the peer's address and port), and restarts while unread
  // bytes wait in its buffer (queued behind busy workers, not trickling).
  std::mutex watch_mutex;
  std::condition_variable watch_cv;
  bool watch_stop = false;
  std::thread watchdog;
  std::unordered_map<std::string, double> last_request_s;  ///< peer "addr:port" -> time
  std::unordered_map<ino_t, double> first_seen_s;          ///< socket inode -> time
  std::atomic<std::uint64_t> stalled_closed{0};

  static double now_s() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
  }
  static std::string peer_of(const sockaddr_storage& a) {
    char host[INET6_ADDRSTRLEN] = {};
    int p = 0;
    if (a.ss_family == AF_INET) {
      const auto* v4 = reinterpret_cast<const sockaddr_in*>(&a);
      ::inet_ntop(AF_INET, &v4->sin_addr, host, sizeof host);
      p = ntohs(v4->sin_port);
    } else if (a.ss_family == AF_INET6) {
      const auto* v6 = reinterpret_cast<const sockaddr_in6*>(&a);
      ::inet_ntop(AF_INET6, &v6->sin6_addr, host, sizeof host);
      p = ntohs(v6->sin6_port);
    }
    return std::string(host) + ":" + std::to_string(p);
  }
  static int port_of(const sockaddr_storage& a) {
    if (a.ss_family == AF_INET) return ntohs(reinterpret_cast<const sockaddr_in*>(&a)->sin_port);
    if (a.ss_family == AF_INET6) return ntohs(reinterpret_cast<const sockaddr_in6*>(&a)->sin6_port);
    return -1;
  }
  void note_request(const std::string& addr, int remote_port) {
    std::lock_guard lock(watch_mutex);
    last_request_s[addr + ":" + std::to_string(remote_port)] = now_s();
  }
  void watch_once(double deadline_s) {
    const double now = now_s();
    std::unordered_map<ino_t, double> seen;
    std::error_code ec;
    for (const auto& entry : std::filesystem::directory_iterator("/proc/self/fd", ec)) {
      const int fd = std::atoi(entry.path().filename().c_str());
      struct stat st {};
      if (::fstat(fd, &st) != 0 || !S_ISSOCK(st.st_mode)) continue;
      sockaddr_storage local{}, remote{};
      socklen_t ll = sizeof local, rl = sizeof remote;
      if (::getsockname(fd, reinterpret_cast<sockaddr*>(&local), &ll) != 0 || port_of(local) != port) continue;
      if (::getpeername(fd, reinterpret_cast<sockaddr*>(&remote), &rl) != 0) continue;  // the listener
      // Unread bytes in the kernel's buffer: the connection waits for a worker (queued behind busy
      // ones) rather than trickling into one; its clock starts again.
      int pending = 0;
      const bool queued = ::ioctl(fd, FIONREAD, &pending) == 0 && pending > 0;
      std::lock_guard lock(watch_mutex);
      if (queued) {
        seen[st.st_ino] = now;
        continue;
      }
      auto it = first_seen_s.find(st.st_ino);
      const double first = it == first_seen_s.end() ? now : it->second;
      seen[st.st_ino] = first;
      double last = first;
      if (auto r = last_request_s.find(peer_of(remote)); r != last_request_s.end()) last = std::max(last, r->second);
      if (now - last > deadline_s) {
        ::shutdown(fd, SHUT_RDWR);  // the worker's read fails and it moves on
        ++stalled_closed;
      }
    }
    std::lock_guard lock(watch_mutex);
    first_seen_s.swap(seen);
    for (auto it = last_request_s.begin(); it != last_request_s.end();)
      it = now - it->second > 2 * deadline_s + 60 ? last_request_s.erase(it) : std::next(it);
  }
  void start_watchdog() {
    const double deadline_s = options.request_deadline_s;
    if (!(deadline_s > 0) || watchdog.joinable()) return;
    watchdog = std::thread([this, deadline_s] {
      const auto period = std::chrono::duration<double>(std::clamp(deadline_s / 4, 0.05, 1.0));
      std::unique_lock lock(watch_mutex);
      while (!watch_stop) {
        lock.unlock();
        watch_once(deadline_s);
        lock.lock();
        watch_cv.wait_for(lock, period, [this] { return watch_stop; });
      }
    });
  }
  void stop_watchdog() {
    {
      std::lock_guard lock(watch_mutex);
      watch_stop = true;
    }
    watch_cv.notify_all();
    if (watchdog.joinable()) watchdog.join();
  }

  void dispatch(const httplib::Request& in, httplib::Response& out) {
    if (options.request_deadline_s > 0) note_request(in.remote_addr, in.remote_port);
    HttpRequest req = convert(in);
    std::smatch m;
    std::vector<std::string> allowed;
    for (const CompiledRoute& r : routes) {
      if (!std::regex_match(req.path, m, r.regex)) continue;
      if (r.method != req.method) {
        allowed.push_back(r.method);
        continue;
      }
      req.route = r.pattern;
      for (std::size_t i = 0; i < r.names.size(); ++i) req.params[r.names[i]] = m[i + 1].str();
      apply(r.handler(req), out);
      return;
    }
    if (allowed.empty() && (req.method == "GET" || req.method == "HEAD")) {
      for (const StaticMount& mount : mounts) {
        if (req.path + "/" == mount.prefix) {
          apply(HttpResponse{301, "text/plain", "moved", {{"Location", mount.prefix}}}, out);
          return;
        }
        if (req.path.rfind(mount.prefix, 0) != 0) continue;
        if (auto res = serve_static(mount, req.path)) {
          apply(*res, out);
          return;
        }
      }
    }
    HttpResponse res;
    if (!allowed.empty()) {
      std::string allow;
      for (const auto& a : allowed) allow += (allow.empty() ? "" : ", ") + a;
      res = fallback ? fallback(req, 405) : HttpResponse{405, "text/plain", "method not allowed", {}};
      res.headers.emplace_back("Allow", allow);
    } else {
      res = fallback ? fallback(req, 404) : HttpResponse{404, "text/plain", "not found", {}};
    }
    apply(res, out);
  }
};

HttpServer::HttpServer(HttpServerOptions options) : impl_(std::make_unique<Impl>()) {
  impl_->options = std::move(options);
  const HttpServerOptions& o = impl_->options;
  httplib::Server& s = impl_->server;
  const int threads = std::max(1, o.threads);
  s.new_task_queue = [threads] { return new httplib::ThreadPool(static_cast<std::size_t>(threads)); };
  s.set_keep_alive_max_count(static_cast<std::size_t>(std::max(1, o.keep_alive_max_count)));
  time_t sec = 0, usec = 0;
  split_seconds(o.keep_alive_timeout_s, sec, usec);
  s.set_keep_alive_timeout(sec);
  split_seconds(o.read_timeout_s, sec, usec);
  s.set_read_timeout(sec, usec);
  split_seconds(o.write_timeout_s, sec, usec);
  s.set_write_timeout(sec, usec);
  s.set_payload_max_length(o.max_body_bytes);
  // cpp-httplib writes a response's head and body separately: without TCP_NODELAY the body waits
  // for the client's delayed ACK (40 ms on Linux) on every keep-alive request.
  s.set_tcp_nodelay(true);
  Impl* impl = impl_.get();
  // The server socket passes through here before bind/listen: keep it to raise the backlog.
  s.set_socket_options([impl](socket_t sock) {
    int yes = 1;
    ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
    impl->listen_socket = sock;
  });
  auto handler = [impl](const httplib::Request& in, httplib::Response& out) { impl->dispatch(in, out); };
  s.Get(".*", handler);
  s.Post(".*", handler);
  s.Put(".*", handler);
  s.Patch(".*", handler);
  s.Delete(".*", handler);
  // Errors raised by the transport itself (413 payload too large, 400 bad request line, ...):
  // only fill in a body when there is none yet.
  s.set_error_handler(httplib::Server::HandlerWithResponse([impl](const httplib::Request& in, httplib::Response& out) {
    if (!out.body.empty() || !impl->fallback) return httplib::Server::HandlerResponse::Unhandled;
    apply(impl->fallback(convert(in), out.status), out);
    return httplib::Server::HandlerResponse::Handled;
  }));
  // Bodies, before a byte of them is read:
  // - chunked bodies are refused (411): cpp-httplib 0.11 does not apply the body limit to them, so
  //   one request could fill the memory;
  // - a Content-Length that is not a plain number is malformed (400);
  // - a body announced at more than twice the limit is refused at once (413; cpp-httplib would
  //   first read and discard all of it, 100 MB or more). Up to twice the limit it is read and
  //   discarded, so that the client, still writing, gets to read its 413.
  // The connection is closed after these answers.
  const std::size_t max_body_bytes = o.max_body_bytes;
  s.set_pre_routing_handler([impl, max_body_bytes](const httplib::Request& in, httplib::Response& out) {
    int status = 0;
    if (in.has_header("Transfer-Encoding")) {
      status = 411;
    } else if (in.has_header("Content-Length")) {
      const std::string v = in.get_header_value("Content-Length");
      const bool digits = !v.empty() && v.size() <= 19 &&
                          std::all_of(v.begin(), v.end(), [](unsigned char c) { return std::isdigit(c) != 0; });
      status = !digits ? 400 : std::stoull(v) / 2 > max_body_bytes ? 413 : 0;
    }
    if (status == 0) return httplib::Server::HandlerResponse::Unhandled;
    out.status = status;
    if (impl->fallback) apply(impl->fallback(convert(in), status), out);
    out.set_header("Connection", "close");
    return httplib::Server::HandlerResponse::Handled;
  });
  s.set_exception_handler([impl](const httplib::Request& in, httplib::Response& out, std::exception_ptr) {
    out.status = 500;
    if (impl->fallback) apply(impl->fallback(convert(in), 500), out);
  });
}

HttpServer::~HttpServer() { stop(); }

void HttpServer::route(const std::string& method, const std::string& pattern, HttpHandler handler) {
  impl_->routes.push_back(compile(method, pattern, std::move(handler)));
}

void HttpServer::set_fallback(std::function<HttpResponse(const HttpRequest&, int)> fallback) {
  impl_->fallback = std::move(fallback);
}

void HttpServer::mount_static(const std::string& prefix, const std::string& dir,
                              std::map<std::string, HttpResponse> generated) {
  std::error_code ec;
  auto root = std::filesystem::canonical(dir, ec);
  if (ec) root = std::filesystem::path(dir);
  impl_->mounts.push_back(
      StaticMount{prefix.empty() || prefix.back() != '/' ? prefix + "/" : prefix, root, std::move(generated)});
}

int HttpServer::bind(std::string& error) {
  const auto& o = impl_->options;
  if (o.port == 0) {
    impl_->port = impl_->server.bind_to_any_port(o.host);
  } else {
    impl_->port = impl_->server.bind_to_port(o.host, o.port) ? o.port : -1;
  }
  if (impl_->port < 0) {
    error = "cannot listen on " + o.host + ":" + std::to_string(o.port);
    return -1;
  }
  // cpp-httplib 0.11 listens with a backlog of 5; listening again on the socket raises it.
  if (impl_->listen_socket != INVALID_SOCKET && o.listen_backlog > 5) ::listen(impl_->listen_socket, o.listen_backlog);
  return impl_->port;
}

void HttpServer::start() {
  impl_->start_watchdog();
  impl_->thread = std::thread([this] { impl_->server.listen_after_bind(); });
  // cpp-httplib's stop() is a no-op until the accept loop runs: wait for it, so that a stop()
  // right after start() cannot be lost.
  for (int i = 0; i < 5000 && !impl_->server.is_running(); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
}

void HttpServer::run() {
  impl_->start_watchdog();
  impl_->server.listen_after_bind();
}

std::uint64_t HttpServer::stalled_connections_closed() const { return impl_->stalled_closed.load(); }

void HttpServer::stop() {
  if (!impl_) return;
  impl_->server.stop();
  if (impl_->thread.joinable()) impl_->thread.join();
  impl_->stop_watchdog();
}

int HttpServer::port() const { return impl_->port; }

std::vector<std::pair<std::string, std::string>> HttpServer::routes() const {
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& r : impl_->routes) out.emplace_back(r.method, r.pattern);
  return out;
}

HttpClientResponse http_call(const std::string& host, int port, const std::string& method, const std::string& path,
                             const std::string& body, const std::string& content_type,
                             const std::vector<std::pair<std::string, std::string>>& headers, double timeout_s) {
  httplib::Client client(host, port);
  client.set_tcp_nodelay(true);
  time_t sec = 0, usec = 0;
  split_seconds(timeout_s, sec, usec);
  client.set_connection_timeout(sec, usec);
  client.set_read_timeout(sec, usec);
  client.set_write_timeout(sec, usec);
  httplib::Request req;
  req.method = method;
  req.path = path;
  for (const auto& [k, v] : headers) req.headers.emplace(k, v);
  if (!body.empty() || method == "POST" || method == "PUT" || method == "PATCH") {
    req.body = body;
    if (!content_type.empty()) req.headers.emplace("Content-Type", content_type);
  }
  HttpClientResponse out;
  auto result = client.send(req);
  if (!result) {
    out.error = httplib::to_string(result.error());
    return out;
  }
  out.status = result->status;
  out.body = result->body;
  for (const auto& [k, v] : result->headers) out.headers.emplace(k, v);
  out.content_type = out.header("Content-Type");
  return out;
}

}  // namespace wikaf::app
