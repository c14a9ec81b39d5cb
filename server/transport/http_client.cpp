// cpp-httplib behind http_call / https_call: the only file that includes httplib.h.
#include "server/transport/http_client.hpp"

#include <httplib.h>

#include <algorithm>
#include <cctype>
#include <cmath>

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

HttpClientResponse send_with(httplib::ClientImpl& client, const std::string& method, const std::string& path,
                             const std::string& body, const std::string& content_type,
                             const std::vector<std::pair<std::string, std::string>>& headers, double timeout_s) {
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
  httplib::Response res;
  httplib::Error error = httplib::Error::Success;
  if (!client.send(req, res, error)) {
    out.error = httplib::to_string(error);
    return out;
  }
  out.status = res.status;
  out.body = res.body;
  for (const auto& [k, v] : res.headers) out.headers.emplace(k, v);
  out.content_type = out.header("Content-Type");
  return out;
}

}  // namespace

std::string HttpClientResponse::header(const std::string& name) const {
  const std::string want = lower(name);
  for (const auto& [k, v] : headers)
    if (lower(k) == want) return v;
  return "";
}

HttpClientResponse http_call(const std::string& host, int port, const std::string& method, const std::string& path,
                             const std::string& body, const std::string& content_type,
                             const std::vector<std::pair<std::string, std::string>>& headers, double timeout_s) {
  httplib::ClientImpl client(host, port);
  return send_with(client, method, path, body, content_type, headers, timeout_s);
}

struct KeepAliveHttpClient::Impl {
  Impl(const std::string& host, int port) : client(host, port) { client.set_keep_alive(true); }
  httplib::ClientImpl client;
};

KeepAliveHttpClient::KeepAliveHttpClient(const std::string& host, int port, double timeout_s)
    : impl_(std::make_unique<Impl>(host, port)), timeout_s_(timeout_s) {}

KeepAliveHttpClient::~KeepAliveHttpClient() = default;

HttpClientResponse KeepAliveHttpClient::call(const std::string& method, const std::string& path,
                                             const std::string& body, const std::string& content_type,
                                             const std::vector<std::pair<std::string, std::string>>& headers) {
  return send_with(impl_->client, method, path, body, content_type, headers, timeout_s_);
}

HttpClientResponse https_call(const std::string& host, int port, const std::string& ca_file, const std::string& method,
                              const std::string& path, const std::string& body, const std::string& content_type,
                              const std::vector<std::pair<std::string, std::string>>& headers, double timeout_s) {
  httplib::SSLClient client(host, port);
  client.set_ca_cert_path(ca_file.c_str());
  client.enable_server_certificate_verification(true);
  return send_with(client, method, path, body, content_type, headers, timeout_s);
}

}  // namespace wikaf::app
