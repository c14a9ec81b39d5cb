#pragma once
// Helpers of the service tests: temporary directories, a small walk built in code (tests never
// read shared data), the in-process reference engine, an in-process service on 127.0.0.1:0.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/prefilter.hpp"
#include "engine/session.hpp"
#include "sim/simulator.hpp"
#include "engine/units.hpp"
#include "server/transport/http_server.hpp"
#include "server/codec/json_codec.hpp"
#include "server/api/service.hpp"
#include "tests/service/pg_test_db.hpp"

namespace wikaf::app {

using json = nlohmann::json;

/// A temporary directory removed at the end of the scope.
class TempDir {
 public:
  TempDir() {
    std::string templ = (std::filesystem::temp_directory_path() / "wikaf-service-XXXXXX").string();
    path_ = ::mkdtemp(templ.data()) ? templ : std::string();
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  std::string file(const std::string& name) const { return path_ + "/" + name; }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

/// An L-shaped walk (about 200 m, 1 Hz) with good GNSS and a stretch without.
inline engine::Scenario small_walk_scenario() {
  using engine::GnssClass;
  engine::Scenario s;
  s.name = "service-walk";
  s.origin = {48.2, 16.37, 180.0};
  s.route = {{"north", 0, 100, {{100, GnssClass::good}}},
             {"east", 60, 100, {{15, GnssClass::good}, {45, GnssClass::none}, {60, GnssClass::good}}},
             {"north again", 60, 140, {{40, GnssClass::good}}}};
  for (int c = 0; c < 4; ++c) {
    s.gnss[c][0] = {2.0, 40, 0.95, 0.0, 0.0, 0.3};
    s.gnss[c][1] = {6.0, 20, 0.7, 0.0, 0.0, 1.0};
  }
  s.gnss[3][0].availability = s.gnss[3][1].availability = 0;
  s.compass[0] = {engine::gon_to_rad(4.0), 0.0, engine::gon_to_rad(1.5)};
  s.compass[1] = {engine::gon_to_rad(2.8), 2.0, engine::gon_to_rad(-2.0)};
  s.step_miss_rate = 0.02, s.step_extra_rate = 0.01;
  return s;
}

/// The walk's epochs as JSON texts, with seq = index.
inline std::vector<std::string> walk_epochs_json(std::uint64_t seed = 7) {
  engine::SimulationOptions so;
  so.seed = seed;
  std::vector<std::string> out;
  std::int64_t seq = 0;
  for (auto& se : engine::simulate(small_walk_scenario(), so)) {
    se.epoch.seq = seq++;
    out.push_back(encode_epoch(se.epoch));
  }
  return out;
}

/// The in-process engine's estimates (no explanation) for the epochs' texts, decoded as the server does.
inline std::vector<std::string> reference_estimates(const std::vector<std::string>& epochs) {
  static const engine::PassThroughPrefilter prefilter;
  engine::SessionOptions so;
  so.origin = small_walk_scenario().origin;
  engine::Session session(so, prefilter);
  std::vector<std::string> out;
  for (const std::string& text : epochs) {
    std::vector<engine::Epoch> e;
    EXPECT_FALSE(decode_epochs(text, e));
    out.push_back(encode_estimate(session.process(e.at(0)), false));
  }
  return out;
}

inline std::string json_array(const std::vector<std::string>& items, std::size_t from, std::size_t to) {
  std::string s = "[";
  for (std::size_t i = from; i < to && i < items.size(); ++i) s += (i > from ? "," : "") + items[i];
  return s + "]";
}

inline const char* kTestAdminKey = "wk_test_admin_key_0123456789abcdef";

/// The configuration of a hermetic test service.
inline ServiceConfig test_config(const TempDir& dir) {
  ServiceConfig c;
  c.listen_host = "127.0.0.1";
  c.listen_port = 0;
  c.db_path = test_db_file(dir.file("wikaf.db"));  // WIKAF_TEST_DB=postgresql: a PostgreSQL database
  c.prefilter = "pass-through";
  c.synchronous_full = false;
  c.http_threads = 4;
  c.max_body_bytes = 512 * 1024;
  c.max_batch_epochs = 200;
  c.admin_key = kTestAdminKey;
  c.log_level = "error";
  return c;
}

/// A client of one service: requests with a key.
struct Api {
  int port = 0;
  HttpClientResponse call(const std::string& method, const std::string& path, const std::string& key = "",
                          const std::string& body = "", const std::string& content_type = "application/json") const {
    std::vector<std::pair<std::string, std::string>> headers;
    if (!key.empty()) headers.emplace_back("Authorization", "Bearer " + key);
    return http_call("127.0.0.1", port, method, path, body, content_type, headers, 10.0);
  }
  /// Creates a key with the admin key; returns the secret.
  std::string make_key(const std::string& role, const std::string& user) const {
    auto r = call("POST", "/v1/keys", kTestAdminKey, json({{"role", role}, {"user", user}}).dump());
    EXPECT_EQ(r.status, 201) << r.body;
    return json::parse(r.body).value("key", "");
  }
  /// Opens a session on the walk's origin; returns its id.
  std::string open_session(const std::string& key, const std::string& extra = "") const {
    const auto o = small_walk_scenario().origin;
    std::string body = "{\"motion_model\":\"causal\",\"origin\":{\"lat_deg\":" + std::to_string(o.lat_deg) +
                       ",\"lon_deg\":" + std::to_string(o.lon_deg) + ",\"height_m\":" + std::to_string(o.height_m) +
                       "}" + extra + "}";
    auto r = call("POST", "/v1/sessions", key, body);
    EXPECT_EQ(r.status, 201) << r.body;
    return r.status == 201 ? json::parse(r.body).value("id", "") : "";
  }
};

/// A small JSON Schema (2020-12 subset) validator over schema/messages.schema.json: type,
/// required, properties, additionalProperties: false, items, enum, minimum, maximum,
/// exclusiveMinimum, minLength, maxLength, maxItems, local $ref. Returns the first violation ("" if none).
class MessageSchemas {
 public:
  static const MessageSchemas& get() {
    static const MessageSchemas instance;
    return instance;
  }
  std::string validate(const json& value, const std::string& def) const {
    if (!root_.contains("$defs") || !root_["$defs"].contains(def)) return "no schema " + def;
    return check(value, root_["$defs"][def], def);
  }

 private:
  MessageSchemas() {
    std::ifstream in(WIKAF_MESSAGE_SCHEMAS);
    root_ = json::parse(in, nullptr, false);
  }
  static bool has_type(const json& v, const std::string& t) {
    if (t == "object") return v.is_object();
    if (t == "array") return v.is_array();
    if (t == "string") return v.is_string();
    if (t == "integer")
      return v.is_number_integer() || (v.is_number_float() && v.get<double>() == std::floor(v.get<double>()));
    if (t == "number") return v.is_number();
    if (t == "boolean") return v.is_boolean();
    if (t == "null") return v.is_null();
    return false;
  }
  std::string check(const json& v, const json& s, const std::string& at) const {
    if (s.contains("$ref")) {
      const std::string ref = s["$ref"].get<std::string>();
      const std::string name = ref.substr(ref.rfind('/') + 1);
      return check(v, root_["$defs"][name], at);
    }
    if (s.contains("type")) {
      bool ok = false;
      if (s["type"].is_array()) {
        for (const auto& t : s["type"]) ok = ok || has_type(v, t.get<std::string>());
      } else {
        ok = has_type(v, s["type"].get<std::string>());
      }
      if (!ok) return at + ": not of type " + s["type"].dump() + ": " + v.dump().substr(0, 80);
    }
    if (s.contains("enum")) {
      bool ok = false;
      for (const auto& e : s["enum"]) ok = ok || e == v;
      if (!ok) return at + ": " + v.dump() + " not in enum";
    }
    if (v.is_number()) {
      const double d = v.get<double>();
      if (s.contains("minimum") && d < s["minimum"].get<double>()) return at + ": below minimum";
      if (s.contains("maximum") && d > s["maximum"].get<double>()) return at + ": above maximum";
      if (s.contains("exclusiveMinimum") && d <= s["exclusiveMinimum"].get<double>())
        return at + ": not above exclusiveMinimum";
    }
    if (v.is_string()) {
      const auto n = v.get<std::string>().size();
      if (s.contains("minLength") && n < s["minLength"].get<std::size_t>()) return at + ": too short";
      if (s.contains("maxLength") && n > s["maxLength"].get<std::size_t>()) return at + ": too long";
    }
    if (v.is_array()) {
      if (s.contains("maxItems") && v.size() > s["maxItems"].get<std::size_t>()) return at + ": too many items";
      if (s.contains("items"))
        for (std::size_t i = 0; i < v.size(); ++i)
          if (auto e = check(v[i], s["items"], at + "[" + std::to_string(i) + "]"); !e.empty()) return e;
    }
    if (v.is_object()) {
      if (s.contains("required"))
        for (const auto& r : s["required"])
          if (!v.contains(r.get<std::string>())) return at + ": missing required " + r.get<std::string>();
      const json props = s.value("properties", json::object());
      for (auto it = v.begin(); it != v.end(); ++it) {
        if (props.contains(it.key())) {
          if (auto e = check(it.value(), props[it.key()], at + "." + it.key()); !e.empty()) return e;
        } else if (s.contains("additionalProperties") && s["additionalProperties"] == false) {
          return at + ": unexpected member " + it.key();
        }
      }
    }
    return "";
  }
  json root_;
};

/// Expects the text to satisfy the message schema def.
#define EXPECT_SCHEMA(text, def)                                                        \
  do {                                                                                  \
    const json parsed_ = json::parse(text, nullptr, false);                             \
    EXPECT_EQ(::wikaf::app::MessageSchemas::get().validate(parsed_, def), "") << (def); \
  } while (0)

/// Parses a JSON body, failing the test (and returning null) if it is not JSON.
inline json body_json(const HttpClientResponse& r) {
  json j = json::parse(r.body, nullptr, false);
  EXPECT_FALSE(j.is_discarded()) << "not JSON: " << r.body;
  return j;
}

}  // namespace wikaf::app
