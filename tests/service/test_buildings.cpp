// Hermetic tests of buildings, their calibration and sessions in a building (issue 4): an
// in-process service on 127.0.0.1, port 0, with a temporary database.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <optional>
#include <random>

#include "service_test_util.hpp"

namespace wikaf::app {
namespace {

constexpr double kPaperSlope = 0.1148;  // hPa/m
constexpr double kPaperOffset = 0.012;  // hPa
constexpr double kPressureRefHpa = 980.0;

class BuildingsTest : public ::testing::Test {
 protected:
  void SetUp() override { start(); }
  void start() {
    std::string error;
    service_ = Service::start(test_config(dir_), error);
    ASSERT_TRUE(service_) << error;
    api_.port = service_->http_port();
  }
  void restart() {
    service_.reset();
    start();
  }
  void expect_problem(const HttpClientResponse& r, int status, const std::string& code) {
    EXPECT_EQ(r.status, status) << r.body;
    EXPECT_EQ(r.content_type, "application/problem+json") << r.body;
    EXPECT_EQ(body_json(r).value("code", ""), code) << r.body;
    EXPECT_SCHEMA(r.body, "Problem");
  }
  /// Creates a building with levels 0..n-1 at the given heights; returns its id.
  std::string create_building(const std::vector<double>& heights, double default_floor_height_m = 3.7) {
    json levels = json::array();
    for (std::size_t i = heights.size(); i-- > 0;)  // any order
      levels.push_back({{"ordinal", static_cast<int>(i)}, {"name", "L" + std::to_string(i)}, {"height_m", heights[i]}});
    auto r = api_.call(
        "POST", "/v1/buildings", kTestAdminKey,
        json({{"name", "test building"}, {"default_floor_height_m", default_floor_height_m}, {"levels", levels}})
            .dump());
    EXPECT_EQ(r.status, 201) << r.body;
    EXPECT_SCHEMA(r.body, "Building");
    return r.status == 201 ? body_json(r).value("id", "") : "";
  }

  TempDir dir_;
  std::unique_ptr<Service> service_;
  Api api_;
};

/// A calibration upload generated with the paper's characteristic, pressure = p0 - (0.1148 dh + 0.012)
/// with white noise, `per_level` readings on each of the given level ordinals (heights per level).
std::string paper_calibration(const std::vector<int>& ordinals, const std::vector<double>& heights, int per_level,
                              double noise_hpa, unsigned seed, double slope = kPaperSlope) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_hpa);
  json readings = json::array();
  for (int l : ordinals)
    for (int i = 0; i < per_level; ++i) {
      const double dh = heights[static_cast<std::size_t>(l)] - heights[0];
      readings.push_back({{"level", l}, {"pressure_hpa", kPressureRefHpa - (slope * dh + kPaperOffset) + noise(rng)}});
    }
  return json({{"readings", readings}, {"reference_pressure_hpa", kPressureRefHpa}}).dump();
}

TEST_F(BuildingsTest, CreateListAndGet) {
  const std::string id = create_building({0.0, 3.7, 7.4});
  ASSERT_FALSE(id.empty());
  auto r = api_.call("GET", "/v1/buildings", kTestAdminKey);
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_SCHEMA(r.body, "BuildingList");
  ASSERT_EQ(body_json(r)["items"].size(), 1u);
  r = api_.call("GET", "/v1/buildings/" + id, kTestAdminKey);
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_SCHEMA(r.body, "Building");
  const json b = body_json(r);
  EXPECT_EQ(b.value("name", ""), "test building");
  EXPECT_DOUBLE_EQ(b.value("default_floor_height_m", 0.0), 3.7);
  ASSERT_EQ(b["levels"].size(), 3u);
  for (int i = 0; i < 3; ++i) {  // sorted by ordinal
    EXPECT_EQ(b["levels"][i].value("ordinal", -9), i);
    EXPECT_NEAR(b["levels"][i].value("height_m", -9.0), 3.7 * i, 1e-12);
    EXPECT_EQ(b["levels"][i].value("name", ""), "L" + std::to_string(i));
  }
  EXPECT_TRUE(b["characteristic"].is_null());
  expect_problem(api_.call("GET", "/v1/buildings/b_nope", kTestAdminKey), 404, "building_not_found");
  expect_problem(api_.call("GET", "/v1/buildings/b_nope/characteristics", kTestAdminKey), 404, "building_not_found");
  expect_problem(api_.call("POST", "/v1/buildings/b_nope/calibrations", kTestAdminKey, "{\"readings\":[]}"), 404,
                 "building_not_found");
  expect_problem(api_.call("POST", "/v1/buildings", kTestAdminKey, "{\"levels\":[]}"), 400, "malformed");
  expect_problem(api_.call("POST", "/v1/buildings", kTestAdminKey,
                           R"({"name":"x","levels":[{"ordinal":0,"height_m":0},{"ordinal":0,"height_m":3}]})"),
                 422, "out_of_range");
  expect_problem(api_.call("POST", "/v1/buildings", kTestAdminKey,
                           R"({"name":"x","levels":[{"ordinal":0,"height_m":3},{"ordinal":1,"height_m":0}]})"),
                 422, "out_of_range");
  expect_problem(api_.call("POST", "/v1/buildings", kTestAdminKey, "{\"name\":\"x\"}", "text/plain"), 415,
                 "unsupported_media_type");
}

TEST_F(BuildingsTest, CalibrationRecoversThePaperCharacteristicAndFailuresKeepThePreviousOne) {
  const std::vector<double> heights = {0.0, 3.7, 7.4, 11.1};
  const std::string id = create_building(heights);
  ASSERT_FALSE(id.empty());
  const std::string path = "/v1/buildings/" + id + "/calibrations";
  auto r = api_.call("POST", path, kTestAdminKey, paper_calibration({0, 1, 2, 3}, heights, 20, 0.01, 3));
  ASSERT_EQ(r.status, 201) << r.body;
  EXPECT_SCHEMA(r.body, "Characteristic");
  const json c = body_json(r);
  EXPECT_EQ(c.value("model", ""), "linear");
  EXPECT_TRUE(c.value("has_offset", false));
  EXPECT_TRUE(c.value("active", false));
  const double b = c["coefficients"][0].get<double>(), a = c["coefficients"][1].get<double>();
  const double sb = std::sqrt(c["covariance"][0][0].get<double>()), sa = std::sqrt(c["covariance"][1][1].get<double>());
  EXPECT_NEAR(a, kPaperSlope, 1e-3);
  EXPECT_NEAR(a, kPaperSlope, 4.0 * sa);
  EXPECT_NEAR(b, kPaperOffset, 0.006);
  EXPECT_NEAR(b, kPaperOffset, 4.0 * sb);
  EXPECT_DOUBLE_EQ(c["coefficients"][2].get<double>(), 0.0);
  EXPECT_NEAR(c["t_values"][1].get<double>(), a / sa, 1e-6 * std::abs(a / sa));
  EXPECT_GT(c["t_values"][1].get<double>(), c.value("t_critical", 1e9));
  EXPECT_EQ(c.value("degrees_of_freedom", 0), 78);
  EXPECT_EQ(c.value("readings", 0), 80);
  EXPECT_EQ(c.value("levels", 0), 4);
  EXPECT_NEAR(c.value("residual_rms_hpa", 0.0), 0.01, 0.003);
  EXPECT_DOUBLE_EQ(c.value("reference_pressure_hpa", 0.0), kPressureRefHpa);
  const std::string first = c.value("id", "");

  // Data that cannot support a fit: 422 with the fit's code; nothing changes.
  r = api_.call("POST", path, kTestAdminKey, paper_calibration({2}, heights, 10, 0.01, 4));
  expect_problem(r, 422, "one_level_only");
  EXPECT_FALSE(body_json(r).value("detail", "").empty());
  expect_problem(api_.call("POST", path, kTestAdminKey, paper_calibration({0, 1}, heights, 1, 0.01, 5)), 422,
                 "too_few_readings");
  expect_problem(api_.call("POST", path, kTestAdminKey, paper_calibration({0, 1, 2}, heights, 5, 0.001, 6, -0.1148)),
                 422, "non_monotonic");
  expect_problem(api_.call("POST", path, kTestAdminKey, R"({"readings":[{"level":9,"pressure_hpa":980}]})"), 422,
                 "out_of_range");
  // An integer beyond 32 bits is out of range, not wrapped onto level 0 (2^32) or floor 1.
  expect_problem(api_.call("POST", path, kTestAdminKey, R"({"readings":[{"level":4294967296,"pressure_hpa":980}]})"),
                 422, "out_of_range");
  expect_problem(api_.call("POST", "/v1/sessions", kTestAdminKey,
                           R"({"anchor":{"lat_deg":48.2,"lon_deg":16.37,"floor":4294967297}})"),
                 422, "out_of_range");
  expect_problem(api_.call("POST", path, kTestAdminKey, R"({"readings":[{"pressure_hpa":980}]})"), 400, "malformed");
  r = api_.call("GET", "/v1/buildings/" + id, "");
  EXPECT_EQ(r.status, 401);
  r = api_.call("GET", "/v1/buildings/" + id, kTestAdminKey);
  ASSERT_EQ(r.status, 200);
  EXPECT_EQ(body_json(r)["characteristic"].value("id", ""), first) << "the previous characteristic stays active";
  EXPECT_SCHEMA(body_json(r)["characteristic"].dump(), "Characteristic");
  // The readings the fit came from, for plots of the characteristic with its residuals.
  const json calibration = body_json(r)["characteristic"]["calibration"];
  ASSERT_EQ(calibration["readings"].size(), 80u) << calibration.dump();
  EXPECT_DOUBLE_EQ(calibration["readings"][79]["height_m"].get<double>(), heights[3]);
  EXPECT_EQ(calibration["readings"][79]["level"], 3);

  // A second campaign (heights given directly) becomes active; the history is newest first.
  json readings = json::array();
  for (int l = 0; l < 4; ++l)
    for (int i = 0; i < 3; ++i)
      readings.push_back(
          {{"height_m", heights[l]}, {"pressure_hpa", kPressureRefHpa - 0.115 * heights[l] + 0.002 * (i - 1)}});
  r = api_.call("POST", path, kTestAdminKey, json({{"readings", readings}}).dump());
  ASSERT_EQ(r.status, 201) << r.body;
  const std::string second = body_json(r).value("id", "");
  r = api_.call("GET", "/v1/buildings/" + id + "/characteristics", kTestAdminKey);
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_SCHEMA(r.body, "CharacteristicList");
  const json list = body_json(r);
  ASSERT_EQ(list["items"].size(), 2u);
  EXPECT_EQ(list["items"][0].value("id", ""), second);
  EXPECT_TRUE(list["items"][0].value("active", false));
  EXPECT_EQ(list["items"][1].value("id", ""), first);
  EXPECT_FALSE(list["items"][1].value("active", true));
  EXPECT_NE(list["items"][0].value("campaign_id", ""), list["items"][1].value("campaign_id", ""));
  EXPECT_EQ(list["items"][0]["calibration"]["readings"].size(), 12u);
  EXPECT_EQ(list["items"][1]["calibration"]["readings"].size(), 80u);
  // Survives a restart.
  restart();
  r = api_.call("GET", "/v1/buildings/" + id, kTestAdminKey);
  ASSERT_EQ(r.status, 200);
  EXPECT_EQ(body_json(r)["characteristic"].value("id", ""), second);
}

/// The walk's epochs with a barometer: on the ground floor, then a climb of climb_m from 60 s to
/// 80 s, then standing at that height; pressure from the paper's characteristic.
std::vector<std::string> walk_with_climb(double climb_m) {
  std::vector<std::string> out;
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, 0.005);
  for (const std::string& text : walk_epochs_json()) {
    json e = json::parse(text);
    const double t = e.value("t_s", 0.0);
    const double h = t < 60 ? 0.0 : t < 80 ? climb_m * (t - 60) / 20 : climb_m;
    e["pressure"] = json::array({{{"sensor", 0}, {"pressure_hpa", kPressureRefHpa - kPaperSlope * h + noise(rng)}}});
    out.push_back(e.dump());
  }
  return out;
}

/// Posts epochs [from, to) in batches the test service accepts; the estimates of all batches.
json post_all(const Api& api, const std::string& key, const std::string& session,
              const std::vector<std::string>& epochs, std::size_t from, std::size_t to) {
  json all = {{"estimates", json::array()}};
  for (std::size_t i = from; i < to; i += 150) {
    auto r = api.call("POST", "/v1/sessions/" + session + "/epochs", key, json_array(epochs, i, std::min(to, i + 150)));
    EXPECT_EQ(r.status, 200) << r.body;
    if (r.status != 200) break;
    const json batch = body_json(r);
    for (const json& e : batch["estimates"]) all["estimates"].push_back(e);
  }
  return all;
}

std::optional<int> last_floor(const json& batch) {
  const json& items = batch["estimates"];
  if (items.empty() || !items.back().contains("floor")) return std::nullopt;
  return items.back()["floor"].get<int>();
}

TEST_F(BuildingsTest, SessionInABuildingGetsItsFloorsAndReplaysTheSame) {
  // Tall floors (4.5 m): 9 m up is floor 2 here, floor 3 with the default 3 m floors.
  const std::vector<double> heights = {0.0, 4.5, 9.0};
  const std::string id = create_building(heights, 4.5);
  ASSERT_FALSE(id.empty());
  ASSERT_EQ(api_.call("POST", "/v1/buildings/" + id + "/calibrations", kTestAdminKey,
                      paper_calibration({0, 1, 2}, heights, 20, 0.01, 8))
                .status,
            201);
  const std::string alice = api_.make_key("device", "alice");
  const auto o = small_walk_scenario().origin;
  const std::string anchor = ",\"anchor\":{\"lat_deg\":" + std::to_string(o.lat_deg) +
                             ",\"lon_deg\":" + std::to_string(o.lon_deg) + ",\"floor\":0}";
  expect_problem(api_.call("POST", "/v1/sessions", alice, "{\"building_id\":\"b_nope\"}"), 422, "building_not_found");
  const std::string in_building = api_.open_session(alice, ",\"building_id\":\"" + id + "\"" + anchor);
  const std::string replayed = api_.open_session(alice, ",\"building_id\":\"" + id + "\"" + anchor);
  const std::string no_building = api_.open_session(alice, anchor);
  ASSERT_FALSE(in_building.empty());
  auto r = api_.call("GET", "/v1/sessions/" + in_building, alice);
  EXPECT_SCHEMA(r.body, "Session");
  EXPECT_EQ(body_json(r).value("building_id", ""), id);

  const auto epochs = walk_with_climb(9.0);
  ASSERT_GT(epochs.size(), 120u);
  const json full = post_all(api_, alice, in_building, epochs, 0, epochs.size());
  ASSERT_EQ(full["estimates"].size(), epochs.size());
  EXPECT_EQ(full["estimates"][0].value("floor", -9), 0);
  EXPECT_EQ(last_floor(full), std::optional<int>(2));
  EXPECT_NEAR(full["estimates"].back().value("height_m", 0.0), 9.0, 0.5);
  EXPECT_EQ(last_floor(post_all(api_, alice, no_building, epochs, 0, epochs.size())), std::optional<int>(3))
      << "default 3 m floors without the building";

  // The session keeps the building as it was at open: a later calibration (another slope) and a
  // restart do not change its estimates.
  const std::size_t half = 70;
  post_all(api_, alice, replayed, epochs, 0, half);
  ASSERT_EQ(api_.call("POST", "/v1/buildings/" + id + "/calibrations", kTestAdminKey,
                      paper_calibration({0, 1, 2}, heights, 20, 0.01, 9, 0.09))
                .status,
            201);
  restart();
  const json rest = post_all(api_, alice, replayed, epochs, half, epochs.size());
  ASSERT_EQ(rest["estimates"].size(), epochs.size() - half);
  for (std::size_t i = 0; i < rest["estimates"].size(); ++i)
    EXPECT_EQ(rest["estimates"][i], full["estimates"][half + i]) << "epoch " << half + i;
}

}  // namespace
}  // namespace wikaf::app
