// Hermetic integration tests of the REST API v1: an in-process service on 127.0.0.1, port 0,
// with a temporary database.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <chrono>
#include <set>
#include <sstream>
#include <thread>

#include "engine/prefilter_record.hpp"
#include "engine/smoother.hpp"
#include "server/api/rest_api.hpp"
#include "service_test_util.hpp"

namespace wikaf::app {
namespace {

class RestApiTest : public ::testing::Test {
 protected:
  void SetUp() override { start(test_config(dir_)); }
  void start(const ServiceConfig& config) {
    std::string error;
    service_ = Service::start(config, error);
    ASSERT_TRUE(service_) << error;
    api_.port = service_->http_port();
  }
  void restart(ServiceConfig config) {
    service_.reset();
    start(config);
  }
  void expect_problem(const HttpClientResponse& r, int status, const std::string& code) {
    EXPECT_EQ(r.status, status) << r.body;
    EXPECT_EQ(r.content_type, "application/problem+json") << r.body;
    const json j = body_json(r);
    EXPECT_EQ(j.value("code", ""), code) << r.body;
    EXPECT_EQ(j.value("status", 0), status);
    EXPECT_TRUE(j.contains("title") && j.contains("detail") && j.contains("type")) << r.body;
    EXPECT_SCHEMA(r.body, "Problem");
  }
  std::vector<std::string> estimates_of(const HttpClientResponse& r) {
    std::vector<std::string> out;
    const json j = body_json(r);
    for (const json& e : j.value("estimates", json::array())) out.push_back(e.dump());
    return out;
  }

  TempDir dir_;
  std::unique_ptr<Service> service_;
  Api api_;
};

TEST_F(RestApiTest, HealthAndMetrics) {
  auto r = api_.call("GET", "/livez");
  EXPECT_EQ(r.status, 200);
  EXPECT_SCHEMA(r.body, "Status");
  r = api_.call("GET", "/readyz");
  EXPECT_EQ(r.status, 200);
  EXPECT_SCHEMA(r.body, "Readiness");
  EXPECT_EQ(body_json(r).value("database", ""), "ok");
  EXPECT_EQ(body_json(r).value("prefilter", ""), "pass-through");
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const auto epochs = walk_epochs_json();
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, 0, 5)).status, 200);
  EXPECT_EQ(api_.call("GET", "/metrics").status, 401);  // not public on the service's port
  r = api_.call("GET", "/metrics", kTestAdminKey);
  ASSERT_EQ(r.status, 200);
  EXPECT_NE(r.content_type.find("text/plain"), std::string::npos);
  EXPECT_NE(r.body.find("wikaf_epochs_processed_total 5\n"), std::string::npos) << r.body;
  EXPECT_NE(r.body.find("wikaf_sessions_open 1\n"), std::string::npos);
  EXPECT_NE(r.body.find(
                "wikaf_http_requests_total{route=\"/v1/sessions/{id}/epochs\",method=\"POST\",status_class=\"2xx\"} 1"),
            std::string::npos)
      << r.body;
  EXPECT_NE(r.body.find("# TYPE wikaf_http_request_duration_seconds histogram"), std::string::npos);
  EXPECT_NE(r.body.find("wikaf_http_request_duration_seconds_bucket{route=\"/v1/sessions\",le=\"+Inf\"} 1"),
            std::string::npos);
  // The storage writer's histograms: the key, the session and the batch were each one write.
  // Buckets are cumulative (never fewer than the bound before).
  for (const std::string name : {"wikaf_storage_commit_duration_seconds", "wikaf_storage_write_wait_seconds"}) {
    EXPECT_NE(r.body.find("# TYPE " + name + " histogram"), std::string::npos) << r.body;
    std::vector<long> buckets;
    std::istringstream lines(r.body);
    long count = -1;
    for (std::string line; std::getline(lines, line);) {
      if (line.rfind(name + "_bucket{le=\"", 0) == 0) buckets.push_back(std::atol(line.c_str() + line.rfind(' ') + 1));
      if (line.rfind(name + "_count ", 0) == 0) count = std::atol(line.c_str() + line.rfind(' ') + 1);
    }
    ASSERT_EQ(buckets.size(), 13u) << r.body;  // 12 bounds and +Inf
    for (std::size_t i = 1; i < buckets.size(); ++i) EXPECT_LE(buckets[i - 1], buckets[i]) << name << " " << i;
    EXPECT_GE(count, name == "wikaf_storage_write_wait_seconds" ? 3 : 1) << r.body;
    EXPECT_GE(buckets[buckets.size() - 2], 1) << "some commits within 2.5 s: " << r.body;
  }
  EXPECT_EQ(r.body.find("alice"), std::string::npos) << "no per-user labels";
  EXPECT_EQ(r.body.find(id), std::string::npos) << "no per-session labels";
}

TEST_F(RestApiTest, WalkInBatchesEqualsTheInProcessEngine) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const auto epochs = walk_epochs_json();
  const auto reference = reference_estimates(epochs);
  ASSERT_GT(epochs.size(), 100u);
  std::vector<std::string> got;
  for (std::size_t i = 0; i < epochs.size(); i += 25) {
    auto r = api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, i, i + 25));
    ASSERT_EQ(r.status, 200) << r.body;
    EXPECT_SCHEMA(r.body, "EstimateBatch");
    for (auto& e : estimates_of(r)) got.push_back(e);
  }
  ASSERT_EQ(got.size(), reference.size());
  for (std::size_t i = 0; i < got.size(); ++i) EXPECT_TRUE(json_equal(got[i], reference[i])) << "epoch " << i;
  const auto session = api_.call("GET", "/v1/sessions/" + id, alice);
  EXPECT_SCHEMA(session.body, "Session");
  auto s = body_json(session);
  EXPECT_EQ(s.value("epochs", 0), static_cast<int>(epochs.size()));
  EXPECT_EQ(s.value("last_seq", -1), static_cast<int>(epochs.size() - 1));
  EXPECT_EQ(s.value("state", ""), "open");
}

TEST_F(RestApiTest, SessionsRunInParallelEachInOrder) {
  const std::string alice = api_.make_key("device", "alice");
  const auto epochs = walk_epochs_json();
  const auto reference = reference_estimates(epochs);
  constexpr int kSessions = 4;
  std::vector<std::string> ids;
  for (int i = 0; i < kSessions; ++i) ids.push_back(api_.open_session(alice));
  std::vector<std::vector<std::string>> got(kSessions);
  std::vector<std::thread> threads;
  for (int s = 0; s < kSessions; ++s)
    threads.emplace_back([&, s] {
      for (std::size_t i = 0; i < epochs.size(); i += 10) {
        auto r = api_.call("POST", "/v1/sessions/" + ids[s] + "/epochs", alice, json_array(epochs, i, i + 10));
        if (r.status != 200) {
          ADD_FAILURE() << "status " << r.status << " " << r.error << " " << r.body;
          return;
        }
        const json answer = json::parse(r.body);
        for (const json& e : answer["estimates"]) got[s].push_back(e.dump());
      }
    });
  for (auto& t : threads) t.join();
  for (int s = 0; s < kSessions; ++s) {
    ASSERT_EQ(got[s].size(), reference.size()) << "session " << s;
    for (std::size_t i = 0; i < reference.size(); ++i)
      EXPECT_TRUE(json_equal(got[s][i], reference[i])) << s << " " << i;
  }
  // Two clients racing on one session with the same batches: every epoch is processed once, in order.
  const std::string shared = api_.open_session(alice);
  std::vector<std::thread> racers;
  for (int c = 0; c < 2; ++c)
    racers.emplace_back([&] {
      for (std::size_t i = 0; i < epochs.size(); i += 10)
        api_.call("POST", "/v1/sessions/" + shared + "/epochs", alice, json_array(epochs, i, i + 10));
    });
  for (auto& t : racers) t.join();
  const json track = body_json(api_.call("GET", "/v1/sessions/" + shared + "/track?limit=10000", alice));
  ASSERT_EQ(track["items"].size(), reference.size());
  for (std::size_t i = 0; i < reference.size(); ++i) EXPECT_EQ(track["items"][i], json::parse(reference[i])) << i;
}

TEST_F(RestApiTest, JsonLinesExplainAndResentSequenceNumbers) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const auto epochs = walk_epochs_json();
  std::string lines;
  for (int i = 0; i < 10; ++i) lines += epochs[i] + "\n";
  auto r = api_.call("POST", "/v1/sessions/" + id + "/epochs?explain=true", alice, lines, "application/x-ndjson");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_SCHEMA(r.body, "EstimateBatch");
  auto first = estimates_of(r);
  ASSERT_EQ(first.size(), 10u);
  EXPECT_TRUE(json::parse(first[3]).contains("explanation"));
  EXPECT_EQ(body_json(r).value("processed", 0), 10);
  // Resend 5..14: 5..9 are answered from storage (the same answers), 10..14 are new.
  r = api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, 5, 15));
  ASSERT_EQ(r.status, 200) << r.body;
  const json j = body_json(r);
  EXPECT_EQ(j.value("processed", 0), 5);
  EXPECT_EQ(j.value("replayed", 0), 5);
  auto second = estimates_of(r);
  ASSERT_EQ(second.size(), 10u);
  json stripped = json::parse(first[7]);
  stripped.erase("explanation");
  EXPECT_EQ(json::parse(second[2]), stripped);
  EXPECT_FALSE(json::parse(second[2]).contains("explanation"));
  EXPECT_EQ(body_json(api_.call("GET", "/v1/sessions/" + id, alice)).value("epochs", 0), 15);
  const auto reference = reference_estimates(std::vector<std::string>(epochs.begin(), epochs.begin() + 15));
  EXPECT_TRUE(json_equal(second[9], reference[14]));
}

TEST_F(RestApiTest, TimeBackwardsAndBadSequencesAreRefusedWholeBatch) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const auto epochs = walk_epochs_json();
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, 0, 10)).status, 200);
  // A new epoch (seq 100) with a time before the last one: 409, and the batch's other epochs are not stored.
  json back = json::parse(epochs[3]);
  back["seq"] = 100;
  std::string batch = "[" + epochs[10] + "," + back.dump() + "]";
  auto r = api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, batch);
  expect_problem(r, 409, "time_backwards");
  EXPECT_NE(body_json(r).value("detail", "").find("epoch 1"), std::string::npos) << r.body;
  // Within one batch too.
  batch = "[" + epochs[11] + "," + epochs[10] + "]";
  expect_problem(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, batch), 409, "time_backwards");
  // A seq below the last one that was never stored.
  json gap = json::parse(epochs[10]);
  gap["seq"] = 0;
  json fresh = json::parse(epochs[10]);
  fresh["seq"] = 5000;
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, "[" + fresh.dump() + "]").status, 200);
  json old = json::parse(epochs[11]);
  old["seq"] = 4000;
  expect_problem(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, "[" + old.dump() + "]"), 409,
                 "seq_out_of_order");
  EXPECT_EQ(body_json(api_.call("GET", "/v1/sessions/" + id, alice)).value("epochs", 0), 11);
}

TEST_F(RestApiTest, ASeqResentWithOtherContentIsRefusedAndTheWholeBatchWithIt) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const std::string path = "/v1/sessions/" + id + "/epochs";
  const auto epochs = walk_epochs_json();
  ASSERT_EQ(api_.call("POST", path, alice, json_array(epochs, 0, 10)).status, 200);
  // A true retry, spelled otherwise (members reordered, whitespace): answered from storage.
  auto r = api_.call("POST", path, alice, "[ " + json::parse(epochs[3]).dump(2) + " ]");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(body_json(r).value("replayed", 0), 1);
  EXPECT_EQ(body_json(r).value("processed", -1), 0);
  // seq 3 again with another fix: 409 seq_reused, naming the epoch; the new epoch before it is not stored.
  json changed = json::parse(epochs[3]);
  changed["gnss"] = json::array({{{"receiver", 0}, {"lat_deg", 48.3}, {"lon_deg", 16.37}}});
  r = api_.call("POST", path, alice, "[" + epochs[10] + "," + changed.dump() + "]");
  expect_problem(r, 409, "seq_reused");
  EXPECT_EQ(body_json(r).value("type", ""), "https://wikaf.example/problems/seq_reused");
  EXPECT_NE(body_json(r).value("detail", "").find("epoch 1 (seq 3)"), std::string::npos) << r.body;
  EXPECT_EQ(body_json(api_.call("GET", "/v1/sessions/" + id, alice)).value("epochs", 0), 10);
  // Within one batch: the same seq twice with other content.
  json twin = json::parse(epochs[10]);
  twin["steps"] = {{"count", 99999}};
  r = api_.call("POST", path, alice, "[" + epochs[10] + "," + twin.dump() + "]");
  expect_problem(r, 409, "seq_reused");
  EXPECT_NE(body_json(r).value("detail", "").find("epoch 1 (seq 10)"), std::string::npos) << r.body;
  EXPECT_EQ(body_json(api_.call("GET", "/v1/sessions/" + id, alice)).value("epochs", 0), 10);
  // The same seq twice with the same content is one epoch.
  r = api_.call("POST", path, alice, "[" + epochs[10] + "," + epochs[10] + "]");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(body_json(r).value("processed", 0), 1);
  // An epoch without a seq is refused, and says so.
  json no_seq = json::parse(epochs[11]);
  no_seq.erase("seq");
  r = api_.call("POST", path, alice, "[" + epochs[11] + "," + no_seq.dump() + "]");
  expect_problem(r, 400, "malformed");
  EXPECT_NE(body_json(r).value("detail", "").find("[1].seq: is required"), std::string::npos) << r.body;
}

TEST_F(RestApiTest, ARowStoredWithoutAHashIsComparedByItsStoredText) {
  // Epochs stored before migration 0005 carry no hash: a resent seq is compared by the stored text.
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const std::string path = "/v1/sessions/" + id + "/epochs";
  const auto epochs = walk_epochs_json();
  ASSERT_EQ(api_.call("POST", path, alice, json_array(epochs, 0, 5)).status, 200);
  service_.reset();
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(test_config(dir_).db_path.c_str(), &db), SQLITE_OK);
    ASSERT_EQ(sqlite3_exec(db, "UPDATE epochs SET content_sha256 = NULL", nullptr, nullptr, nullptr), SQLITE_OK);
    sqlite3_close(db);
  }
  start(test_config(dir_));
  auto r = api_.call("POST", path, alice, json_array(epochs, 2, 3));
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(body_json(r).value("replayed", 0), 1);
  json changed = json::parse(epochs[2]);
  changed["t_s"] = changed["t_s"].get<double>() + 0.25;
  expect_problem(api_.call("POST", path, alice, "[" + changed.dump() + "]"), 409, "seq_reused");
}

TEST_F(RestApiTest, UnknownMembersInsideReadingsAreRefusedWithTheirPath) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const std::string path = "/v1/sessions/" + id + "/epochs";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {R"({"t_s":1,"seq":0,"gnss":[{"receiver":0,"lat_deg":48.2,"lon_deg":16.37,"accuracy":3}]})", "gnss[0].accuracy"},
      {R"({"t_s":1,"seq":0,"steps":{"count":3,"step_length":0.7}})", "steps.step_length"},
      {R"({"t_s":1,"seq":0,"pressure":[{"sensor":0,"pressure_hpa":990,"temp_c":15}]})", "pressure[0].temp_c"},
  };
  for (const auto& [epoch, field] : cases) {
    const auto r = api_.call("POST", path, alice, "[" + epoch + "]");
    expect_problem(r, 400, "malformed");
    const json j = body_json(r);
    ASSERT_TRUE(j.contains("errors")) << r.body;
    EXPECT_EQ(j["errors"][0].value("field", ""), "[0]." + field) << r.body;
    EXPECT_EQ(j["errors"][0].value("message", ""), "unknown field") << r.body;
  }
  EXPECT_EQ(body_json(api_.call("GET", "/v1/sessions/" + id, alice)).value("epochs", -1), 0);
}

TEST_F(RestApiTest, ValidationLimitsAndMediaTypes) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const std::string path = "/v1/sessions/" + id + "/epochs";
  const auto epochs = walk_epochs_json();
  expect_problem(api_.call("POST", path, alice, "[{\"t_s\": 1,"), 400, "malformed");
  expect_problem(api_.call("POST", path, alice, "[{\"t_s\": 1, \"bogus\": 2}]"), 400, "malformed");
  // One out-of-range epoch refuses the whole batch (nothing processed).
  json bad = json::parse(epochs[2]);
  bad["gnss"] = json::array({{{"receiver", 0}, {"lat_deg", 95.0}, {"lon_deg", 16.0}}});
  auto r = api_.call("POST", path, alice, "[" + epochs[0] + "," + epochs[1] + "," + bad.dump() + "]");
  expect_problem(r, 422, "out_of_range");
  EXPECT_NE(body_json(r).value("detail", "").find("lat_deg"), std::string::npos) << r.body;
  ASSERT_TRUE(body_json(r).contains("errors"));
  json neg = json::parse(epochs[2]);
  neg["gnss"] = json::array({{{"receiver", 0}, {"lat_deg", 48.2}, {"lon_deg", 16.37}, {"accuracy_m", -1.0}}});
  expect_problem(api_.call("POST", path, alice, "[" + neg.dump() + "]"), 422, "out_of_range");
  EXPECT_EQ(body_json(api_.call("GET", "/v1/sessions/" + id, alice)).value("epochs", -1), 0);
  expect_problem(api_.call("POST", path, alice, json_array(epochs, 0, 3), "text/plain"), 415, "unsupported_media_type");
  expect_problem(api_.call("POST", "/v1/sessions", alice, "{}", "application/xml"), 415, "unsupported_media_type");
  // Batch limit (200 in the test configuration) and body limit (512 KiB).
  std::vector<std::string> many;
  for (int i = 0; i < 201; ++i) {
    json e = {{"t_s", i}, {"seq", i}};
    many.push_back(e.dump());
  }
  expect_problem(api_.call("POST", path, alice, json_array(many, 0, many.size())), 413, "batch_too_large");
  expect_problem(api_.call("POST", path, alice, "[" + std::string(600 * 1024, ' ') + "]"), 413, "body_too_large");
  // Session options.
  expect_problem(api_.call("POST", "/v1/sessions", alice, "{\"motion_model\":\"teleport\"}"), 422, "out_of_range");
  expect_problem(api_.call("POST", "/v1/sessions", alice, "{\"origin\":{\"lat_deg\":91,\"lon_deg\":0}}"), 422,
                 "out_of_range");
  expect_problem(api_.call("POST", "/v1/sessions", alice, "{\"colour\":\"red\"}"), 400, "malformed");
  expect_problem(api_.call("POST", "/v1/sessions", alice, "{\"user\":\"bob\"}"), 403, "forbidden_user");
  // Unknown routes and methods; keys in URLs.
  expect_problem(api_.call("GET", "/v2/nothing", alice), 404, "not_found");
  r = api_.call("PATCH", "/v1/sessions/" + id, alice, "{}");
  expect_problem(r, 405, "method_not_allowed");
  EXPECT_NE(r.header("Allow").find("GET"), std::string::npos);
  expect_problem(api_.call("GET", "/v1/sessions/" + id + "?key=" + alice), 400, "key_in_url");
  expect_problem(api_.call("GET", "/v1/sessions/s_nope", alice), 404, "session_not_found");
  expect_problem(api_.call("GET", "/v1/sessions/" + id + "/track?limit=0", alice), 422, "out_of_range");
  expect_problem(api_.call("GET", "/v1/sessions/" + id + "/track?from=abc", alice), 400, "malformed");
  expect_problem(api_.call("GET", "/v1/sessions/" + id + "/track?format=kml", alice), 422, "out_of_range");
}

TEST_F(RestApiTest, TrackPagingAndExports) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice, ",\"t0_unix_s\":1700000000");
  const auto epochs = walk_epochs_json();
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, 0, 60)).status, 200);
  const auto reference = reference_estimates(std::vector<std::string>(epochs.begin(), epochs.begin() + 60));
  std::vector<json> all;
  std::string cursor;
  int pages = 0;
  do {
    auto r =
        api_.call("GET", "/v1/sessions/" + id + "/track?limit=25" + (cursor.empty() ? "" : "&cursor=" + cursor), alice);
    ASSERT_EQ(r.status, 200) << r.body;
    EXPECT_SCHEMA(r.body, "TrackPage");
    const json j = body_json(r);
    for (const json& e : j["items"]) all.push_back(e);
    cursor = j.value("next_cursor", "");
    ++pages;
  } while (!cursor.empty() && pages < 10);
  ASSERT_EQ(all.size(), 60u);
  EXPECT_EQ(pages, 3);
  for (std::size_t i = 0; i < all.size(); ++i) EXPECT_EQ(all[i], json::parse(reference[i])) << i;
  // Time range.
  const json range = body_json(api_.call("GET", "/v1/sessions/" + id + "/track?from=10&to=19.5", alice));
  ASSERT_EQ(range["items"].size(), 10u);
  EXPECT_EQ(range["items"][0].value("t_s", 0.0), 10.0);
  // GeoJSON: RFC 7946 order lon, lat; times in properties.
  auto r = api_.call("GET", "/v1/sessions/" + id + "/track?format=geojson", alice);
  ASSERT_EQ(r.status, 200);
  EXPECT_EQ(r.content_type, "application/geo+json");
  const json g = body_json(r);
  EXPECT_EQ(g.value("type", ""), "FeatureCollection");
  const json& f = g["features"][10];
  const json est = all[static_cast<std::size_t>(f["properties"].value("seq", 0))];
  EXPECT_EQ(f["geometry"]["coordinates"][0].get<double>(), est.value("lon_deg", 0.0));
  EXPECT_EQ(f["geometry"]["coordinates"][1].get<double>(), est.value("lat_deg", 0.0));
  EXPECT_TRUE(f["properties"].contains("t_s"));
  EXPECT_EQ(f["properties"].value("time", "").substr(0, 10), "2023-11-14");
  EXPECT_EQ(g["features"].back()["geometry"].value("type", ""), "LineString");
  // GPX 1.1 and CSV.
  r = api_.call("GET", "/v1/sessions/" + id + "/track?format=gpx", alice);
  ASSERT_EQ(r.status, 200);
  EXPECT_NE(r.body.find("<gpx version=\"1.1\""), std::string::npos);
  EXPECT_NE(r.body.find("xmlns=\"http://www.topografix.com/GPX/1/1\""), std::string::npos);
  EXPECT_NE(r.body.find("<trkpt lat=\"48.2"), std::string::npos);
  EXPECT_NE(r.body.find("<time>2023-11-14T"), std::string::npos);
  EXPECT_NE(r.body.find("xmlns:wikaf=\"https://wikaf.example/gpx/1\""), std::string::npos);  // our extensions
  r = api_.call("GET", "/v1/sessions/" + id + "/track?format=csv", alice);
  ASSERT_EQ(r.status, 200);
  EXPECT_EQ(r.content_type.substr(0, 8), "text/csv");
  EXPECT_EQ(r.body.substr(0, r.body.find('\n')),
            "seq,t_s,time,lat_deg,lon_deg,sigma_m,heading_deg,speed_mps,height_m,floor,mode,flags");
  EXPECT_NE(r.body.find(",2023-11-14T"), std::string::npos) << "the time column, from t0_unix_s";
  EXPECT_GE(std::count(r.body.begin(), r.body.end(), '\n'), 50);
  // explain=true on the track keeps the stored explanation.
  const json ex = body_json(api_.call("GET", "/v1/sessions/" + id + "/track?limit=1&explain=true", alice));
  EXPECT_TRUE(ex["items"][0].contains("explanation"));
}

TEST_F(RestApiTest, CloseDeleteAndList) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string op = api_.make_key("operator", "olga");
  const std::string a = api_.open_session(alice), b = api_.open_session(alice);
  const auto epochs = walk_epochs_json();
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + a + "/epochs", alice, json_array(epochs, 0, 3)).status, 200);
  auto r = api_.call("DELETE", "/v1/sessions/" + a, alice);
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_SCHEMA(r.body, "Session");
  EXPECT_EQ(body_json(r).value("state", ""), "closed");
  EXPECT_EQ(body_json(r).value("close_reason", ""), "client");
  expect_problem(api_.call("DELETE", "/v1/sessions/" + a, alice), 409, "session_closed");
  expect_problem(api_.call("POST", "/v1/sessions/" + a + "/epochs", alice, json_array(epochs, 3, 5)), 409,
                 "session_closed");
  EXPECT_EQ(body_json(api_.call("GET", "/v1/sessions/" + a + "/track", alice))["items"].size(), 3u);
  // The operator lists, with filters and paging.
  const auto listed = api_.call("GET", "/v1/sessions", op);
  EXPECT_SCHEMA(listed.body, "SessionList");
  const json all = body_json(listed);
  EXPECT_EQ(all["items"].size(), 2u);
  EXPECT_EQ(body_json(api_.call("GET", "/v1/sessions?state=open", op))["items"].size(), 1u);
  const json page = body_json(api_.call("GET", "/v1/sessions?limit=1", op));
  ASSERT_EQ(page["items"].size(), 1u);
  const json page2 = body_json(api_.call("GET", "/v1/sessions?limit=1&cursor=" + page.value("next_cursor", ""), op));
  ASSERT_EQ(page2["items"].size(), 1u);
  EXPECT_NE(page["items"][0].value("id", ""), page2["items"][0].value("id", ""));
  // The admin deletes a session's data.
  const auto deleted = api_.call("DELETE", "/v1/sessions/" + b + "/data", kTestAdminKey);
  EXPECT_EQ(deleted.status, 204);
  EXPECT_EQ(deleted.header("Content-Type"), "") << "a 204 has no body, hence no content type";
  EXPECT_EQ(deleted.body, "");
  expect_problem(api_.call("GET", "/v1/sessions/" + b, alice), 404, "session_not_found");
  EXPECT_EQ(body_json(api_.call("GET", "/readyz")).value("status", ""), "ready");
}

TEST_F(RestApiTest, KeysAreManagedByAdminsAndNeverShownAgain) {
  auto r = api_.call("POST", "/v1/keys", kTestAdminKey, "{\"role\":\"device\",\"user\":\"dora\",\"label\":\"phone\"}");
  ASSERT_EQ(r.status, 201);
  EXPECT_SCHEMA(r.body, "Key");
  const json k = body_json(r);
  const std::string secret = k.value("key", ""), id = k.value("id", "");
  ASSERT_EQ(secret.rfind("wk_", 0), 0u);
  EXPECT_EQ(api_.call("GET", "/livez", secret).status, 200);
  r = api_.call("GET", "/v1/keys", kTestAdminKey);
  ASSERT_EQ(r.status, 200);
  EXPECT_SCHEMA(r.body, "KeyList");
  EXPECT_EQ(r.body.find(secret), std::string::npos) << "secrets are shown once only";
  EXPECT_EQ(r.body.find("hash"), std::string::npos);
  EXPECT_NE(r.body.find(id), std::string::npos);
  EXPECT_EQ(api_.call("POST", "/v1/sessions", secret, "{}").status, 201);
  expect_problem(api_.call("POST", "/v1/keys", kTestAdminKey, "{\"role\":\"god\",\"user\":\"x\"}"), 422,
                 "out_of_range");
  expect_problem(api_.call("POST", "/v1/keys", kTestAdminKey,
                           "{\"role\":\"device\",\"user\":\"x\",\"label\":\"" + std::string(201, 'l') + "\"}"),
                 422, "out_of_range");
  const auto revoked = api_.call("DELETE", "/v1/keys/" + id, kTestAdminKey);
  EXPECT_EQ(revoked.status, 204);
  EXPECT_EQ(revoked.header("Content-Type"), "");
  expect_problem(api_.call("DELETE", "/v1/keys/" + id, kTestAdminKey), 409, "key_revoked");
  expect_problem(api_.call("DELETE", "/v1/keys/k_nope", kTestAdminKey), 404, "key_not_found");
  expect_problem(api_.call("POST", "/v1/sessions", secret, "{}"), 401, "invalid_key");
  expect_problem(api_.call("GET", "/v1/keys", "wk_made_up"), 401, "invalid_key");
  r = api_.call("GET", "/v1/keys");
  expect_problem(r, 401, "unauthenticated");
  EXPECT_EQ(r.header("WWW-Authenticate").substr(0, 6), "Bearer");
}

TEST_F(RestApiTest, RoleMatrix) {
  ServiceConfig c = test_config(dir_);
  c.auth_failure_burst = 100;  // a row per route without a key: more 401s than the default burst
  restart(c);
  const std::string alice = api_.make_key("device", "alice");
  const std::string bob = api_.make_key("device", "bob");
  const std::string op = api_.make_key("operator", "olga");
  const std::string admin = kTestAdminKey;
  const auto epochs = walk_epochs_json();
  std::size_t next_epoch = 0;
  // Each row: a route, how to call it on a fresh session of alice's, and the expected status for
  // no key, bob's device key, the operator key, the admin key (and alice's own, for reference).
  struct Row {
    std::string method, route;
    int none, other_device, op, admin, own;
  };
  const std::vector<Row> rows = {
      {"GET", "/livez", 200, 200, 200, 200, 200},
      {"GET", "/readyz", 200, 200, 200, 200, 200},
      {"GET", "/metrics", 401, 403, 200, 200, 403},
      {"POST", "/v1/sessions", 401, 201, 403, 201, 201},
      {"GET", "/v1/sessions", 401, 403, 200, 200, 403},
      {"GET", "/v1/sessions/{id}", 401, 403, 200, 200, 200},
      {"DELETE", "/v1/sessions/{id}", 401, 403, 403, 200, 200},
      {"DELETE", "/v1/sessions/{id}/data", 401, 403, 403, 204, 403},
      {"POST", "/v1/sessions/{id}/epochs", 401, 403, 403, 200, 200},
      {"GET", "/v1/sessions/{id}/track", 401, 403, 200, 200, 200},
      {"POST", "/v1/keys", 401, 403, 403, 201, 403},
      {"GET", "/v1/keys", 401, 403, 403, 200, 403},
      {"DELETE", "/v1/keys/{id}", 401, 403, 403, 204, 403},
      {"DELETE", "/v1/users/{user}", 401, 403, 403, 200, 403},  // a user with one key, made for the call
      {"POST", "/v1/pairing-codes", 401, 403, 201, 201, 403},
      // Public: the code is what counts (an unknown one here), not the key.
      {"POST", "/v1/pairing-codes/claim", 401, 401, 401, 401, 401},
      {"POST", "/v1/buildings", 401, 403, 403, 201, 403},
      {"GET", "/v1/buildings", 401, 200, 200, 200, 200},  // an app finds the building_id it opens with
      {"GET", "/v1/buildings/{id}", 401, 200, 200, 200, 200},
      {"POST", "/v1/buildings/{id}/calibrations", 401, 403, 403, 201, 403},
      {"GET", "/v1/buildings/{id}/characteristics", 401, 200, 200, 200, 200},
      // This service runs pass-through: rule bases cannot be swapped (409 for admins).
      {"GET", "/v1/rules", 401, 403, 200, 200, 403},
      {"POST", "/v1/rules", 401, 403, 403, 409, 403},
      {"POST", "/v1/rules/check", 401, 403, 403, 409, 403},
      {"GET", "/v1/rules/versions/{version}", 401, 403, 200, 200, 403},
  };
  const std::string building_body =
      R"({"name":"b","levels":[{"ordinal":0,"height_m":0},{"ordinal":1,"height_m":3.7}]})";
  auto made = api_.call("POST", "/v1/buildings", admin, building_body);
  ASSERT_EQ(made.status, 201) << made.body;
  const std::string building = body_json(made).value("id", "");
  const std::string calibration =
      R"({"readings":[{"level":0,"pressure_hpa":980.0},{"level":0,"pressure_hpa":980.01},)"
      R"({"level":1,"pressure_hpa":979.57},{"level":1,"pressure_hpa":979.585},{"level":1,"pressure_hpa":979.575}]})";
  std::set<std::pair<std::string, std::string>> covered;
  for (const Row& row : rows) {
    covered.emplace(row.method, row.route);
    const std::vector<std::pair<std::string, int>> callers = {
        {"", row.none}, {bob, row.other_device}, {op, row.op}, {admin, row.admin}, {alice, row.own}};
    for (std::size_t c = 0; c < callers.size(); ++c) {
      const auto& [key, expected] = callers[c];
      std::string path = row.route;
      if (path.find("/v1/sessions/{id}") == 0) path.replace(13, 4, api_.open_session(alice));
      if (path.find("/v1/keys/{id}") == 0) {
        auto k = body_json(api_.call("POST", "/v1/keys", admin, "{\"role\":\"device\",\"user\":\"zed\"}"));
        path.replace(9, 4, k.value("id", ""));
      }
      if (path == "/v1/users/{user}") {
        const std::string user = "erased-" + std::to_string(c);
        ASSERT_EQ(api_.call("POST", "/v1/keys", admin, json({{"role", "device"}, {"user", user}}).dump()).status, 201);
        path = "/v1/users/" + user;
      }
      if (path.find("/v1/buildings/{id}") == 0) path.replace(14, 4, building);
      if (path == "/v1/rules/versions/{version}") path = "/v1/rules/versions/pass-through";
      std::string body;
      if (row.method == "POST" && row.route == "/v1/sessions") body = "{}";
      if (row.method == "POST" && row.route == "/v1/buildings") body = building_body;
      if (row.route.ends_with("/calibrations")) body = calibration;
      if (row.route.starts_with("/v1/rules") && row.method == "POST")
        body = R"j({"files":[{"name":"a.clp","text":"(deffunction f () 1)"}]})j";
      if (row.route == "/v1/keys" && row.method == "POST") body = "{\"role\":\"device\",\"user\":\"yan\"}";
      if (row.route == "/v1/pairing-codes") body = R"({"user":"zoe"})";
      if (row.route == "/v1/pairing-codes/claim") body = R"({"code":"0000-0000-0000"})";
      if (row.route.ends_with("/epochs")) body = json_array(epochs, next_epoch, next_epoch + 1);
      auto r = api_.call(row.method, path, key, body);
      EXPECT_EQ(r.status, expected) << row.method << " " << row.route << " caller " << c << ": " << r.body;
    }
  }
  // Every route of the API is in the matrix.
  for (const auto& route : RestApi::route_table())
    EXPECT_TRUE(covered.count(route)) << route.first << " " << route.second;
}

TEST_F(RestApiTest, ARefusalNamesTheRoleWithItsArticle) {
  const std::string op = api_.make_key("operator", "olga");
  const auto r = api_.call("POST", "/v1/sessions", op, "{}");
  expect_problem(r, 403, "forbidden");
  EXPECT_EQ(body_json(r).value("detail", ""), "an operator key may not POST /v1/sessions");
  const std::string dev = api_.make_key("device", "dora");
  EXPECT_EQ(body_json(api_.call("GET", "/v1/keys", dev)).value("detail", ""), "a device key may not GET /v1/keys");
}

TEST_F(RestApiTest, RateLimitPerKeyWithRetryAfter) {
  ServiceConfig c = test_config(dir_);
  c.rate_per_s = 0.5;
  c.rate_burst = 3;
  restart(c);
  const std::string alice = api_.make_key("device", "alice");
  const std::string bob = api_.make_key("device", "bob");
  for (int i = 0; i < 3; ++i) EXPECT_EQ(api_.call("POST", "/v1/sessions", alice, "{}").status, 201);
  auto r = api_.call("POST", "/v1/sessions", alice, "{}");
  expect_problem(r, 429, "rate_limited");
  EXPECT_EQ(r.header("Retry-After"), "2");
  EXPECT_EQ(api_.call("POST", "/v1/sessions", bob, "{}").status, 201) << "buckets are per key";
  EXPECT_EQ(api_.call("GET", "/livez").status, 200) << "health checks are not limited";
}

TEST_F(RestApiTest, ExpensiveReadsCostTheEpochsTheyRead) {
  ServiceConfig c = test_config(dir_);
  c.rate_per_s = 1;
  c.rate_burst = 20;
  restart(c);
  const std::string alice = api_.make_key("device", "alice");
  const std::string bob = api_.make_key("device", "bob");
  const std::string id = api_.open_session(alice);
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(walk_epochs_json(), 0, 120)).status,
            200);
  // 18 tokens left. A smoothed track replays 120 epochs: 1 + 12 tokens each. Counted by requests,
  // the bucket would still hold 16 after two.
  const std::string smoothed = "/v1/sessions/" + id + "/track?limit=10000&smoothed=true";
  ASSERT_EQ(api_.call("GET", smoothed, alice).status, 200);
  ASSERT_EQ(api_.call("GET", smoothed + "&format=csv", alice).status, 200);
  const auto r = api_.call("GET", "/v1/sessions/" + id, alice);
  expect_problem(r, 429, "rate_limited");
  EXPECT_GE(std::stoi(r.header("Retry-After")), 6) << "8 tokens in debt at 1/s";
  EXPECT_EQ(api_.call("POST", "/v1/sessions", bob, "{}").status, 201) << "another key is not affected";
}

TEST_F(RestApiTest, IdleSessionsExpireToClosed) {
  ServiceConfig c = test_config(dir_);
  c.idle_timeout_s = 0.2;
  restart(c);
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  json s;
  for (int i = 0; i < 30; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    s = body_json(api_.call("GET", "/v1/sessions/" + id, alice));
    if (s.value("state", "") == "closed") break;
  }
  EXPECT_EQ(s.value("state", ""), "closed");
  EXPECT_EQ(s.value("close_reason", ""), "idle");
}

TEST_F(RestApiTest, RestartResumesOpenSessionsByReplay) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const std::string closed = api_.open_session(alice);
  ASSERT_EQ(api_.call("DELETE", "/v1/sessions/" + closed, alice).status, 200);
  const auto epochs = walk_epochs_json();
  const auto reference = reference_estimates(epochs);
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, 0, 50)).status, 200);
  restart(test_config(dir_));
  EXPECT_EQ(service_->resumed_sessions(), 1);
  EXPECT_EQ(service_->resumed_epochs(), 50);
  auto r = api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, 45, epochs.size()));
  ASSERT_EQ(r.status, 200) << r.body;
  const auto got = estimates_of(r);
  ASSERT_EQ(got.size(), epochs.size() - 45);
  for (std::size_t i = 0; i < got.size(); ++i) EXPECT_TRUE(json_equal(got[i], reference[45 + i])) << "epoch " << 45 + i;
  EXPECT_EQ(body_json(r).value("replayed", 0), 5);
}

// A session whose stored epochs cannot be replayed is closed with the reason at the next start;
// the service and the other sessions start as usual, and nothing stored is deleted.
TEST_F(RestApiTest, ASessionThatCannotBeRebuiltIsClosedNotTheServiceStopped) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string broken = api_.open_session(alice);
  const std::string fine = api_.open_session(alice);
  const auto epochs = walk_epochs_json();
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + broken + "/epochs", alice, json_array(epochs, 0, 20)).status, 200);
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + fine + "/epochs", alice, json_array(epochs, 0, 20)).status, 200);
  service_.reset();
  {
    std::string error;
    auto storage = Storage::open({test_config(dir_).db_path, false, 16}, error);
    ASSERT_TRUE(storage) << error;
    WriteBatch b;
    EpochRecord e;
    e.n = 21;  // after the 20 stored: a text that no longer decodes
    e.t_s = 1e6;
    e.raw_json = "{\"t_s\": \"no longer a number\"}";
    e.estimate_json = "{}";
    b.insert_epochs.emplace_back(broken, e);
    ASSERT_EQ(storage->write(b), "");
  }
  start(test_config(dir_));
  EXPECT_EQ(service_->resumed_sessions(), 1);
  const json s = body_json(api_.call("GET", "/v1/sessions/" + broken, alice));
  EXPECT_EQ(s.value("state", ""), "closed");
  EXPECT_EQ(s.value("close_reason", ""), "resume_failed") << s.dump();
  EXPECT_SCHEMA(s.dump(), "Session");
  EXPECT_EQ(s.value("epochs", 0), 20) << "its stored epochs are kept";
  auto r = api_.call("POST", "/v1/sessions/" + fine + "/epochs", alice, json_array(epochs, 20, 30));
  EXPECT_EQ(r.status, 200) << r.body;
}

}  // namespace
}  // namespace wikaf::app

namespace wikaf::app {
namespace {

// ?smoothed=true: the RTS-smoothed track from the stored epochs; same items, same times, marked
// SMOOTHED, positions different from the live filter, and closer to the truth of the walk.
TEST_F(RestApiTest, SmoothedTrackOnRequest) {
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const auto epochs = walk_epochs_json();
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, 0, 120)).status, 200);
  const json live = body_json(api_.call("GET", "/v1/sessions/" + id + "/track?limit=10000", alice));
  auto r = api_.call("GET", "/v1/sessions/" + id + "/track?limit=10000&smoothed=true", alice);
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_SCHEMA(r.body, "TrackPage");
  const json smooth = body_json(r);
  ASSERT_EQ(smooth["items"].size(), live["items"].size());
  int moved = 0;
  for (std::size_t i = 0; i < live["items"].size(); ++i) {
    const json& a = live["items"][i];
    const json& b = smooth["items"][i];
    EXPECT_EQ(a.value("t_s", -1.0), b.value("t_s", -2.0));
    const auto flags = b.value("flags", std::vector<std::string>{});
    EXPECT_NE(std::find(flags.begin(), flags.end(), "SMOOTHED"), flags.end());
    moved += std::abs(a.value("lat_deg", 0.0) - b.value("lat_deg", 0.0)) > 1e-7;
    // The smoothed 1-sigma is never larger than the live one.
    EXPECT_LE(b.value("sigma_m", 1e9), a.value("sigma_m", 0.0) + 1e-9) << i;
  }
  EXPECT_GT(moved, 60);
  // The last epoch has no future: smoothed equals live there.
  EXPECT_NEAR(smooth["items"].back().value("lat_deg", 0.0), live["items"].back().value("lat_deg", 1.0), 1e-12);
  // Exports take it too.
  r = api_.call("GET", "/v1/sessions/" + id + "/track?format=csv&smoothed=true", alice);
  ASSERT_EQ(r.status, 200);
  EXPECT_NE(r.body.find("SMOOTHED"), std::string::npos);
}

// A long smoothed track (more stored epochs than the 512 from which the replay reads ahead in a
// thread of its own, in pages of 256, and the estimates are encoded beside the backward pass):
// each item carries what the in-process smoother, with no thread, gives for the same epochs.
// Also on PostgreSQL (service.on_postgresql), whose reads are pages of their own.
TEST_F(RestApiTest, ALongSmoothedTrackEqualsTheInProcessSmoother) {
  engine::Scenario walk = small_walk_scenario();
  const auto legs = walk.route;
  for (int i = 0; i < 4; ++i) walk.route.insert(walk.route.end(), legs.begin(), legs.end());
  engine::SimulationOptions so;
  so.seed = 11;
  std::vector<std::string> epochs;
  for (auto& se : engine::simulate(walk, so)) {
    se.epoch.seq = static_cast<std::int64_t>(epochs.size());
    epochs.push_back(encode_epoch(se.epoch));
  }
  ASSERT_GT(epochs.size(), 600u);
  static const engine::PassThroughPrefilter prefilter;
  engine::SessionOptions options;
  options.origin = walk.origin;
  options.keep_history = true;
  engine::Session session(options, prefilter);
  std::vector<engine::Estimate> live;
  for (const std::string& text : epochs) {
    std::vector<engine::Epoch> e;
    ASSERT_FALSE(decode_epochs(text, e));
    live.push_back(session.process(e.at(0)));
  }
  engine::SmoothedTrack reference = engine::smoothed_estimates(session, live);

  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  for (std::size_t i = 0; i < epochs.size(); i += 100)
    ASSERT_EQ(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, i, i + 100)).status, 200);
  const auto r = api_.call("GET", "/v1/sessions/" + id + "/track?limit=10000&smoothed=true", alice);
  ASSERT_EQ(r.status, 200) << r.body;
  const json items = body_json(r)["items"];
  ASSERT_EQ(items.size(), epochs.size());
  int smoothed = 0;
  for (std::size_t i = 0; i < epochs.size(); ++i) {
    engine::Estimate& e = reference.estimates[i];
    e.flags.push_back("SMOOTHED");
    smoothed += reference.smoothed[i];
    const json expected = json::parse(encode_estimate(e, false));
    for (const auto& [key, value] : expected.items())
      ASSERT_EQ(items[i].value(key, json()), value) << "epoch " << i << ", " << key;
  }
  EXPECT_GT(smoothed, 600);
}

/// Each stored epoch's prefilter decisions (n, bytes), read from the SQLite file directly.
std::vector<std::pair<std::int64_t, std::string>> stored_decisions(const std::string& db_path) {
  std::vector<std::pair<std::int64_t, std::string>> out;
  sqlite3* db = nullptr;
  EXPECT_EQ(sqlite3_open(db_path.c_str(), &db), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  EXPECT_EQ(sqlite3_prepare_v2(db, "SELECT n, decisions FROM epochs ORDER BY n", -1, &st, nullptr), SQLITE_OK);
  while (st && sqlite3_step(st) == SQLITE_ROW) {
    const auto* p = static_cast<const char*>(sqlite3_column_blob(st, 1));
    out.emplace_back(sqlite3_column_int64(st, 0), p ? std::string(p, sqlite3_column_bytes(st, 1)) : std::string());
  }
  sqlite3_finalize(st);
  sqlite3_close(db);
  return out;
}

void store_decisions(const std::string& db_path, std::int64_t n, const std::string* bytes) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(db_path.c_str(), &db), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(db, "UPDATE epochs SET decisions = ?1 WHERE n = ?2", -1, &st, nullptr), SQLITE_OK);
  if (bytes)
    sqlite3_bind_blob(st, 1, bytes->data(), static_cast<int>(bytes->size()), SQLITE_TRANSIENT);
  else
    sqlite3_bind_null(st, 1);
  sqlite3_bind_int64(st, 2, n);
  EXPECT_EQ(sqlite3_step(st), SQLITE_DONE);
  sqlite3_finalize(st);
  sqlite3_close(db);
}

// A replay (the smoothed track here; a restart's or a takeover's rebuild alike) plays back the
// decisions the prefilter made live, stored with each epoch; a row without them (stored before
// migration 0012) is judged again by its rule base, which reaches the same track.
TEST_F(RestApiTest, ReplaysPlayBackTheStoredDecisions) {
  ServiceConfig c = test_config(dir_);
#ifdef WIKAF_HAVE_CLIPS
  c.prefilter = "clips";  // the knowledge base: decisions of its own, not only the a priori ones
#endif
  restart(c);
  const std::string alice = api_.make_key("device", "alice");
  const std::string id = api_.open_session(alice);
  const auto epochs = walk_epochs_json();
  ASSERT_EQ(api_.call("POST", "/v1/sessions/" + id + "/epochs", alice, json_array(epochs, 0, 120)).status, 200);
  const std::string smoothed = "/v1/sessions/" + id + "/track?limit=10000&smoothed=true";
  const auto track = [&] {
    auto r = api_.call("GET", smoothed, alice);
    EXPECT_EQ(r.status, 200) << r.body;
    return r.body;
  };
  const std::string played = track();
  service_.reset();
  const auto stored = stored_decisions(c.db_path);
  ASSERT_EQ(stored.size(), 120u);
  for (const auto& [n, bytes] : stored) {
    engine::PrefilterOutput d;
    std::string error;
    EXPECT_TRUE(engine::decode_prefilter_record(bytes, d, error)) << "epoch " << n << ": " << error;
  }
  // Without them: judged again, the same track byte for byte.
  for (const auto& [n, bytes] : stored) store_decisions(c.db_path, n, nullptr);
  start(c);
  EXPECT_EQ(track(), played);
  // With other decisions (every fix rejected from epoch 40 on) the replay follows those.
  service_.reset();
  for (const auto& [n, bytes] : stored) {
    engine::PrefilterOutput d;
    std::string error;
    ASSERT_TRUE(engine::decode_prefilter_record(bytes, d, error)) << error;
    if (n >= 40)
      for (engine::ReadingDecision& g : d.gnss) g.verdict = engine::Verdict::reject;
    const std::string changed = engine::encode_prefilter_record(d);
    store_decisions(c.db_path, n, &changed);
  }
  start(c);
  const json a = json::parse(played), b = json::parse(track());
  ASSERT_EQ(a["items"].size(), b["items"].size());
  EXPECT_NE(a["items"].back().value("lat_deg", 0.0), b["items"].back().value("lat_deg", 0.0));
  // A damaged record is judged again by the rule base (and logged), not a failed replay.
  service_.reset();
  for (const auto& [n, bytes] : stored) store_decisions(c.db_path, n, &bytes);
  const std::string damaged = "\x09";
  store_decisions(c.db_path, 60, &damaged);
  start(c);
  EXPECT_EQ(track(), played);
}

}  // namespace
}  // namespace wikaf::app

namespace wikaf::app {
namespace {

// The stored estimate (with its explanation) cut down as text is byte for byte the estimate
// encoded without one: the answers and the track are built that way.
TEST(StripExplanation, EqualsTheEstimateEncodedWithoutExplanation) {
  static const engine::PassThroughPrefilter prefilter;
  engine::SessionOptions so;
  so.origin = small_walk_scenario().origin;
  engine::Session session(so, prefilter);
  std::size_t with_reasons = 0;  // epochs whose explanation lists readings
  for (const std::string& text : walk_epochs_json()) {
    std::vector<engine::Epoch> e;
    ASSERT_FALSE(decode_epochs(text, e));
    const engine::Estimate est = session.process(e.at(0));
    with_reasons += !est.readings.empty();  // the explanation has something to cut
    ASSERT_EQ(strip_explanation(encode_estimate(est, true)), encode_estimate(est, false));
  }
  EXPECT_GT(with_reasons, 0u);
  EXPECT_EQ(strip_explanation("{\"a\":1}"), "{\"a\":1}");
  EXPECT_EQ(strip_explanation("{\"explanation\":{\"x\":\"},\"},\"t_s\":1}"), "{\"t_s\":1}");
  EXPECT_EQ(strip_explanation("not json"), "not json");
}

}  // namespace
}  // namespace wikaf::app
