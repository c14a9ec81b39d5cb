#pragma once
// The HTTP front end's transport, with cpp-httplib hidden behind it (http_server.cpp is the only
// file that includes httplib.h). Routes are patterns like "/v1/sessions/{id}/epochs"; handlers get
// our own request type and return our own response type. Also a small blocking HTTP client for the
// tests and tools.
#include <cstddef>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace wikaf::app {

struct HttpRequest {
  std::string method;
  std::string path;
  std::string route;                          ///< the matched pattern, e.g. "/v1/sessions/{id}"
  std::map<std::string, std::string> params;  ///< path parameters by name
  std::multimap<std::string, std::string> query;
  std::multimap<std::string, std::string> headers;  ///< names in lower case
  std::string body;
  std::string remote_addr;

  std::string header(const std::string& lower_name) const;
  std::optional<std::string> query_value(const std::string& name) const;
};

struct HttpResponse {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;
};

using HttpHandler = std::function<HttpResponse(const HttpRequest&)>;

struct HttpServerOptions {
  std::string host = "127.0.0.1";
  int port = 8080;  ///< 0 = any free port
  int threads = 8;  ///< worker threads (cpp-httplib holds one per keep-alive connection)
  int keep_alive_max_count = 100;
  double keep_alive_timeout_s = 5.0;
  double read_timeout_s = 5.0;
  double write_timeout_s = 5.0;
  std::size_t max_body_bytes = 8u << 20;
  int listen_backlog = 128;  ///< pending connections (cpp-httplib 0.11 alone listens with 5)
  /// A connection must deliver a complete request within this long after it opened or after its
  /// previous request, else it is shut down (slow or stalled clients; cpp-httplib 0.11 restarts
  /// its read timeout on every byte). 0 = off.
  double request_deadline_s = 30.0;
};

class HttpServer {
 public:
  explicit HttpServer(HttpServerOptions options);
  ~HttpServer();
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  /// Registers a route; method "GET", "POST", "PUT", "PATCH" or "DELETE".
  void route(const std::string& method, const std::string& pattern, HttpHandler handler);
  /// Answers what no route handles (404, 405 with Allow, 413 from the transport): gets the request
  /// with route "" and the status; returns the response to send.
  void set_fallback(std::function<HttpResponse(const HttpRequest&, int status)> fallback);
  /// Serves the files under dir for GET requests below prefix (e.g. "/dashboard/"; the prefix
  /// without its slash redirects to it): content types by extension, index.html for a folder,
  /// nothing outside dir ("..", symbolic links leading out, hidden names: 404). generated holds
  /// answers for names below prefix that are not files (e.g. "config.json"). Checked after the
  /// routes, before the fallback; call before start().
  void mount_static(const std::string& prefix, const std::string& dir,
                    std::map<std::string, HttpResponse> generated = {});
  /// Binds; returns the port (the chosen one for port 0) or -1 with error.
  int bind(std::string& error);
  /// Serves on a background thread (after bind).
  void start();
  /// Serves on this thread until stop() (after bind).
  void run();
  void stop();
  /// Connections shut down for missing the request deadline so far.
  std::uint64_t stalled_connections_closed() const;
  int port() const;
  /// (method, pattern) of every registered route.
  std::vector<std::pair<std::string, std::string>> routes() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

struct HttpClientResponse {
  int status = 0;  ///< 0 = transport error (see error)
  std::string body;
  std::string content_type;
  std::multimap<std::string, std::string> headers;  ///< names as received
  std::string error;
  std::string header(const std::string& name) const;  ///< case-insensitive
};

/// One blocking request to http://host:port path (path may include the query).
HttpClientResponse http_call(const std::string& host, int port, const std::string& method, const std::string& path,
                             const std::string& body = "", const std::string& content_type = "application/json",
                             const std::vector<std::pair<std::string, std::string>>& headers = {},
                             double timeout_s = 10.0);

}  // namespace wikaf::app
