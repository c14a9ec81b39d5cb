// Fuzz target: query parameters as the REST API receives them, end to end: cpp-httplib's parsing
// and percent-decoding of the query, then the API's own (limit, from, to, cursor, format, explain,
// smoothed on the track; limit, state, user, cursor on the session list; keys in the URL). A real
// service runs in-process on 127.0.0.1:0 with one session of 30 epochs; each input is one query
// string (bytes outside the query's character set are percent-encoded, so that the request line
// stays a request line, while '%', '&', '=' and '+' stay raw). The first byte picks the route.
// Any answer other than 200 or a 4xx problem+json, or no answer, is a crash.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>

#include "server/transport/http_server.hpp"
#include "server/api/service.hpp"

namespace {

using wikaf::app::http_call;

const char* kAdminKey = "wk_fuzz_admin_key_0123456789abcdef";

struct Fixture {
  std::unique_ptr<wikaf::app::Service> service;
  std::string dir, session_path;
  int port = 0;
  Fixture() {
    std::string templ = (std::filesystem::temp_directory_path() / "wikaf-fuzz-XXXXXX").string();
    dir = ::mkdtemp(templ.data()) ? templ : "/tmp";
    wikaf::app::ServiceConfig c;
    c.listen_host = "127.0.0.1";
    c.listen_port = 0;
    c.ws_enabled = false;
    c.db_path = dir + "/fuzz.db";
    c.prefilter = "pass-through";
    c.synchronous_full = false;
    c.http_threads = 2;
    c.rate_per_s = 1e9;
    c.rate_burst = 1e9;
    c.admin_key = kAdminKey;
    c.log_level = "error";
    std::string error;
    service = wikaf::app::Service::start(c, error);
    if (!service) {
      std::fprintf(stderr, "fuzz_query_params: %s\n", error.c_str());
      std::abort();
    }
    port = service->http_port();
    auto r = call("POST", "/v1/sessions", R"({"origin":{"lat_deg":48.2,"lon_deg":16.37}})");
    const auto at = r.body.find("\"id\":\"");
    if (r.status != 201 || at == std::string::npos) std::abort();
    const std::string id = r.body.substr(at + 6, r.body.find('"', at + 6) - at - 6);
    session_path = "/v1/sessions/" + id;
    std::string batch = "[";
    for (int i = 0; i < 30; ++i) {
      char e[200];
      std::snprintf(e, sizeof e,
                    R"(%s{"t_s":%d,"seq":%d,"gnss":[{"receiver":0,"lat_deg":%.7f,"lon_deg":16.37,"accuracy_m":2}]})",
                    i ? "," : "", i, i, 48.2 + i * 1e-5);
      batch += e;
    }
    if (call("POST", session_path + "/epochs", batch + "]").status != 200) std::abort();
  }
  ~Fixture() {
    service.reset();
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
  wikaf::app::HttpClientResponse call(const std::string& method, const std::string& path,
                                      const std::string& body = "") const {
    return http_call("127.0.0.1", port, method, path, body, "application/json",
                     {{"Authorization", std::string("Bearer ") + kAdminKey}}, 10.0);
  }
};

std::string query_text(const std::uint8_t* data, std::size_t size) {
  static const char* hex = "0123456789ABCDEF";
  std::string q;
  for (std::size_t i = 0; i < size; ++i) {
    const unsigned char c = data[i];
    if (std::isalnum(c) ||
        std::string_view("-._~%&=+,:;!*'()/?@$").find(static_cast<char>(c)) != std::string_view::npos) {
      q.push_back(static_cast<char>(c));
    } else {
      q.push_back('%');
      q.push_back(hex[c >> 4]);
      q.push_back(hex[c & 15]);
    }
  }
  return q;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static Fixture fixture;
  if (size == 0 || size > 4096) return 0;
  const std::string query = query_text(data + 1, size - 1);
  std::string path;
  switch (data[0] % 4) {
    case 0: path = fixture.session_path + "/track?" + query; break;
    case 1: path = "/v1/sessions?" + query; break;
    case 2: path = fixture.session_path + "?" + query; break;
    default: path = fixture.session_path + "/track?format=csv&" + query; break;
  }
  const auto r = fixture.call("GET", path);
  if (r.status == 0) {
    std::fprintf(stderr, "no answer to GET %s: %s\n", path.c_str(), r.error.c_str());
    std::abort();
  }
  if (r.status >= 500 || (r.status != 200 && r.status < 400)) {
    std::fprintf(stderr, "GET %s -> %d %s\n", path.c_str(), r.status, r.body.c_str());
    std::abort();
  }
  if (r.status >= 400 && r.content_type != "application/problem+json") {
    std::fprintf(stderr, "GET %s -> %d with %s\n", path.c_str(), r.status, r.content_type.c_str());
    std::abort();
  }
  return 0;
}
