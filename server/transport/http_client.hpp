#pragma once
// A small blocking HTTP client for the tests and tools (`wikaf replay`), with cpp-httplib behind it
// (http_client.cpp is the only file that includes httplib.h).
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace wikaf::app {

struct HttpClientResponse {
  int status = 0;  ///< 0 = transport error (see error)
  std::string body;
  std::string content_type;
  std::multimap<std::string, std::string> headers;  ///< names as received
  std::string error;
  std::string header(const std::string& name) const;  ///< case-insensitive
};

/// One blocking request to http://host:port path (path may include the query); timeout_s bounds
/// the connect, each read and each write.
HttpClientResponse http_call(const std::string& host, int port, const std::string& method, const std::string& path,
                             const std::string& body = "", const std::string& content_type = "application/json",
                             const std::vector<std::pair<std::string, std::string>>& headers = {},
                             double timeout_s = 10.0);

/// The same over TLS (https://host:port), trusting the PEM certificate file ca_file (tests with a
/// self-signed certificate); the host name is not checked.
HttpClientResponse https_call(const std::string& host, int port, const std::string& ca_file, const std::string& method,
                              const std::string& path, const std::string& body = "",
                              const std::string& content_type = "application/json",
                              const std::vector<std::pair<std::string, std::string>>& headers = {},
                              double timeout_s = 10.0);

/// One keep-alive connection to http://host:port, as a phone keeps one: requests go one after
/// another on it, and a connection the server (or a proxy) has closed is opened again at the next
/// request. Not thread-safe: one per thread.
class KeepAliveHttpClient {
 public:
  KeepAliveHttpClient(const std::string& host, int port, double timeout_s = 10.0);
  ~KeepAliveHttpClient();
  KeepAliveHttpClient(const KeepAliveHttpClient&) = delete;
  KeepAliveHttpClient& operator=(const KeepAliveHttpClient&) = delete;
  HttpClientResponse call(const std::string& method, const std::string& path, const std::string& body = "",
                          const std::string& content_type = "application/json",
                          const std::vector<std::pair<std::string, std::string>>& headers = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  double timeout_s_;
};

}  // namespace wikaf::app
