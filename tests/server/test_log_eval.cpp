// wikaf eval: the log evaluation on a small synthetic GetSensorData log the test writes, and the
// scenario evaluation's comparison of two prefilters.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "clients/import/ipin_score.hpp"
#include "tools/eval/log_eval.hpp"
#include "tests/clients/synthetic_log.hpp"

namespace wikaf::app {
int cmd_eval(int argc, char** argv);
}

namespace {

using namespace wikaf;
namespace fs = std::filesystem;

class LogEvalTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("wikaf_log_eval_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path write(const std::string& name, const std::string& text) const {
    const fs::path p = dir_ / name;
    std::ofstream(p, std::ios::binary) << text;
    return p;
  }
  fs::path synthetic_log() const {
    test::SyntheticWalk w;
    return write("walk.txt", test::make_log(w));
  }

  fs::path dir_;
  engine::PassThroughPrefilter pass_through_;
};

TEST_F(LogEvalTest, RowsCoverTheLandmarksAtTwoHertz) {
  std::string error;
  auto r = app::evaluate_log(synthetic_log(), pass_through_, {}, error);
  ASSERT_TRUE(r) << error;
  EXPECT_EQ(r->name, "walk");
  ASSERT_GE(r->live.size(), 2u);
  EXPECT_EQ(r->live.size(), r->smoothed.size());
  EXPECT_NEAR(r->live.front().t_s, 2.0, 1e-9);  // the first landmark (the start anchor)
  EXPECT_GE(r->live.back().t_s, 25.0);          // the last landmark
  EXPECT_LT(r->live.back().t_s, 25.0 + 0.5 + 1e-9);
  for (std::size_t i = 1; i < r->live.size(); ++i) EXPECT_LE(r->live[i].t_s - r->live[i - 1].t_s, 0.5 + 1e-9);
  // The anchor row is at the first landmark.
  EXPECT_LT(import::horizontal_distance_m(r->live.front().lat_deg, r->live.front().lon_deg, r->landmarks[0].lat_deg,
                                          r->landmarks[0].lon_deg),
            0.5);
  for (const app::TrackRow& row : r->live) {
    EXPECT_EQ(row.floor, 0);
    EXPECT_GT(row.sigma_m, 0.0);
    EXPECT_FALSE(row.mode.empty());
  }
}

TEST_F(LogEvalTest, FollowsAStraightWalkAndScoresAllMethods) {
  std::string error;
  auto r = app::evaluate_log(synthetic_log(), pass_through_, {}, error);
  ASSERT_TRUE(r) << error;
  // Two landmarks after the start are scored, for every method.
  for (const import::WalkScore* s : {&r->live_score, &r->smoothed_score, &r->gnss_score, &r->pdr_score})
    EXPECT_EQ(s->summary.count, 2u);
  EXPECT_LT(r->live_score.summary.p75_m, 5.0);
  EXPECT_LT(r->smoothed_score.summary.p75_m, 5.0);
  EXPECT_DOUBLE_EQ(r->live_score.summary.floor_hit_rate, 1.0);
  // 24 m walked: the estimate did not stay at the start.
  double east = 0, north = 0;
  import::LocalPlane plane(r->landmarks[0].lat_deg, r->landmarks[0].lon_deg);
  plane.to_local(r->live.back().lat_deg, r->live.back().lon_deg, east, north);
  EXPECT_GT(std::hypot(east, north), 15.0);
  EXPECT_EQ(r->gnss_rejected.size(), r->gnss.size());
  EXPECT_GT(r->fixes_used, 10u);
}

TEST_F(LogEvalTest, IsDeterministic) {
  std::string error;
  auto a = app::evaluate_log(synthetic_log(), pass_through_, {}, error);
  auto b = app::evaluate_log(synthetic_log(), pass_through_, {}, error);
  ASSERT_TRUE(a && b);
  ASSERT_EQ(a->live.size(), b->live.size());
  for (std::size_t i = 0; i < a->live.size(); ++i) {
    EXPECT_EQ(a->live[i].lat_deg, b->live[i].lat_deg);
    EXPECT_EQ(a->smoothed[i].lon_deg, b->smoothed[i].lon_deg);
  }
}

TEST_F(LogEvalTest, TraceCarriesTheGyroscopesRateBias) {
  // The phone stands on a straight walk; its gyroscope says 2 deg/s clockwise. The trace shows the
  // learned bias (the filter's state), and 0 for a log without a gyroscope (no rate-bias state).
  test::SyntheticWalk w;
  w.gyro_bias_dps = 2.0;
  std::string error;
  auto biased = app::evaluate_log(write("biased.txt", test::make_log(w)), pass_through_, {}, error);
  ASSERT_TRUE(biased) << error;
  ASSERT_FALSE(biased->trace.empty());
  EXPECT_GT(biased->trace.back().rate_bias_dps, 1.0);
  EXPECT_LT(biased->trace.back().rate_bias_dps, 3.0);
  w.write_gyro = false;
  auto none = app::evaluate_log(write("nogyro.txt", test::make_log(w)), pass_through_, {}, error);
  ASSERT_TRUE(none) << error;
  for (const app::TraceRow& row : none->trace) EXPECT_EQ(row.rate_bias_dps, 0.0);
  const fs::path csv = dir_ / "biased.trace.csv";
  ASSERT_TRUE(app::write_trace_csv(csv, biased->trace, error)) << error;
  std::ifstream in(csv);
  std::string header;
  std::getline(in, header);
  EXPECT_NE(header.find(",offset1_deg,rate_bias_dps,bias_e_m,"), std::string::npos) << header;
}

TEST_F(LogEvalTest, EstimatesCsvReadsBackWithTheScorersReader) {
  std::string error;
  auto r = app::evaluate_log(synthetic_log(), pass_through_, {}, error);
  ASSERT_TRUE(r) << error;
  const fs::path csv = dir_ / "walk.estimates.csv";
  ASSERT_TRUE(app::write_track_csv(csv, r->live, error)) << error;
  std::ifstream in(csv);
  std::string header;
  std::getline(in, header);
  EXPECT_EQ(header, "t,lat,lon,floor,sigma_m,mode");
  std::size_t bad = 0;
  auto rows = import::read_estimates_csv(csv, &error, &bad);
  ASSERT_TRUE(rows) << error;
  EXPECT_EQ(bad, 0u);
  ASSERT_EQ(rows->size(), r->live.size());
  EXPECT_NEAR((*rows)[3].lat_deg, r->live[3].lat_deg, 1e-8);
}

TEST_F(LogEvalTest, ClearErrorsForUnreadableLogsAndLogsWithoutLandmarks) {
  std::string error;
  EXPECT_FALSE(app::evaluate_log(dir_ / "missing.txt", pass_through_, {}, error));
  EXPECT_NE(error.find("cannot read"), std::string::npos) << error;
  std::string text = test::make_log(test::SyntheticWalk{});
  std::string without;
  for (std::size_t pos = 0; pos < text.size();) {
    const std::size_t end = text.find('\n', pos);
    const std::string line = text.substr(pos, end - pos + 1);
    if (line.rfind("POSI", 0) != 0) without += line;
    pos = end == std::string::npos ? text.size() : end + 1;
  }
  error.clear();
  EXPECT_FALSE(app::evaluate_log(write("nolandmarks.txt", without), pass_through_, {}, error));
  EXPECT_NE(error.find("no ground-truth landmarks"), std::string::npos) << error;
}

// The shares within 1 and 2 sigma use the squared Mahalanobis distance under the row's covariance.
TEST_F(LogEvalTest, SigmaSharesByTheMahalanobisDistanceOfTheNearestRow) {
  const import::LocalPlane plane(48.0, 11.0);
  std::vector<import::Landmark> marks;
  double lat = 0, lon = 0;
  for (int i = 0; i < 4; ++i) {
    plane.to_geodetic(0.0, 10.0 * i, lat, lon);
    marks.push_back({10.0 * i, i + 1, lat, lon, 0, 100});
  }
  // Rows at the landmarks' times, 3 m east of each: east sigma 2 m (d^2 = 2.25, within 2 sigma),
  // 4 m (d^2 = 0.5625, within 1 sigma), 1 m (d^2 = 9, beyond); the north sigma alone is 1 m.
  std::vector<app::TrackRow> rows;
  const double east_sigma_m[] = {1.0, 2.0, 4.0, 1.0};
  for (int i = 0; i < 4; ++i) {
    plane.to_geodetic(3.0, 10.0 * i, lat, lon);
    app::TrackRow r{10.0 * i, lat, lon, 0, 1.0, "fused"};
    r.cov_ee_m2 = east_sigma_m[i] * east_sigma_m[i];
    r.cov_nn_m2 = 1.0;
    rows.push_back(r);
  }
  std::vector<import::EstimateRow> est = app::to_estimate_rows(rows);
  const import::WalkScore score = import::score_walk("w", est, marks);
  ASSERT_EQ(score.errors.size(), 3u);
  const app::SigmaShares s = app::sigma_shares(rows, score, marks);
  EXPECT_EQ(s.landmarks, 3u);
  EXPECT_EQ(s.within_1sigma, 1u);
  EXPECT_EQ(s.within_2sigma, 2u);
  // The covariance's correlation counts: east and north errors of 3 m each under a covariance whose
  // large axis lies along them (sigma 4.5 m there, 0.5 m across) are within 1 sigma; across it, not.
  for (int sign : {1, -1}) {
    std::vector<app::TrackRow> tilted;
    for (int i = 0; i < 2; ++i) {
      plane.to_geodetic(3.0, 10.0 * i + 3.0, lat, lon);
      app::TrackRow r{10.0 * i, lat, lon, 0, 1.0, "fused"};
      r.cov_ee_m2 = r.cov_nn_m2 = 0.5 * (4.5 * 4.5 + 0.25);
      r.cov_en_m2 = sign * 0.5 * (4.5 * 4.5 - 0.25);
      tilted.push_back(r);
    }
    const std::vector<import::Landmark> two(marks.begin(), marks.begin() + 2);
    const import::WalkScore sc = import::score_walk("w", app::to_estimate_rows(tilted), two);
    EXPECT_EQ(app::sigma_shares(tilted, sc, two).within_1sigma, sign > 0 ? 1u : 0u) << sign;
  }
}

TEST_F(LogEvalTest, CommandWritesFilesAndReport) {
  const std::string log = synthetic_log().string();
  const std::string out = (dir_ / "out").string();
  std::vector<std::string> argv_s = {"eval", "--out-dir", out, log};
  std::vector<char*> argv;
  for (auto& s : argv_s) argv.push_back(s.data());
  EXPECT_EQ(app::cmd_eval(static_cast<int>(argv.size()), argv.data()), 0);
  EXPECT_TRUE(fs::exists(dir_ / "out" / "walk.estimates.csv"));
  EXPECT_TRUE(fs::exists(dir_ / "out" / "walk.smoothed.csv"));
  EXPECT_TRUE(fs::exists(dir_ / "out" / "eval-report.html"));
}

TEST_F(LogEvalTest, CommandFailsOnAMissingLog) {
  std::vector<std::string> argv_s = {"eval", "--out-dir", (dir_ / "out").string(), (dir_ / "nope.txt").string()};
  std::vector<char*> argv;
  for (auto& s : argv_s) argv.push_back(s.data());
  EXPECT_EQ(app::cmd_eval(static_cast<int>(argv.size()), argv.data()), 1);
}

// wikaf eval on a scenario: --prefilter oracle and --compare-prefilter print the comparison table;
// an unknown name is a clear error.
TEST_F(LogEvalTest, ScenarioComparisonOfTwoPrefilters) {
  const std::string scenario =
      write(
          "mini.json",
          R"JSON({"name":"vienna-tg2","origin":{"lat_deg":48.199,"lon_deg":16.37,"height_m":180.0},"walker":{"speed_mps":1.3,"step_length_m":0.72,"step_length_sd_m":0.04,"cadence_hz":1.8},"route":[{"section":"a","to":[0.0,200.0],"gnss":[{"until_m":80,"class":"good"},{"until_m":120,"class":"none"},{"until_m":200,"class":"good"}]},{"section":"b","to":[100.0,200.0],"gnss":[{"until_m":100,"class":"little"}]}],"start":[0.0,0.0],"gnss_classes":{"very_good":{"etrex":{"sigma_m":1.3,"tau_s":60,"availability":1.0,"outlier_rate":0.0,"outlier_m":0},"drm3":{"sigma_m":4.0,"tau_s":30,"availability":0.95,"outlier_rate":0.01,"outlier_m":15}},"good":{"etrex":{"sigma_m":2.5,"tau_s":40,"availability":0.95,"outlier_rate":0.02,"outlier_m":15},"drm3":{"sigma_m":7.0,"tau_s":20,"availability":0.7,"outlier_rate":0.05,"outlier_m":25}},"little":{"etrex":{"sigma_m":5.0,"tau_s":20,"availability":0.4,"outlier_rate":0.1,"outlier_m":25},"drm3":{"sigma_m":10.0,"tau_s":10,"availability":0.15,"outlier_rate":0.2,"outlier_m":40}},"none":{"etrex":{"availability":0.0},"drm3":{"availability":0.0}}},"compasses":{"hmr3000":{"sigma_gon":4.0,"lag_s":0.0,"mounting_offset_gon":1.5},"drm3":{"sigma_gon":2.8,"lag_s":2.0,"mounting_offset_gon":-2.0},"disturbances":{"rate_per_100m":1.0,"bias_gon":[15,60],"duration_s":[2,8]}},"barometers":{"ptb220":{"sigma_m":0.2},"drm3":{"sigma_m":1.0},"weather_drift_hpa_per_h":0.5},"steps":{"miss_rate":0.02,"extra_rate":0.01},"epoch_rate_hz":1.0,"report_sections":[{"name":"gap","from_m":80,"to_m":200,"paper_gnss":"none","paper_rms_m":9.0},{"name":"east","from_m":200,"to_m":280,"paper_gnss":"little","paper_rms_m":9.0}]})JSON")
          .string();
  auto run = [&](std::vector<std::string> argv_s, std::string& out) {
    std::vector<char*> argv;
    for (auto& s : argv_s) argv.push_back(s.data());
    ::testing::internal::CaptureStdout();
    ::testing::internal::CaptureStderr();
    const int rc = app::cmd_eval(static_cast<int>(argv.size()), argv.data());
    out = ::testing::internal::GetCapturedStdout() + ::testing::internal::GetCapturedStderr();
    return rc;
  };
  std::string out;
  EXPECT_EQ(run({"eval", "--scenario", scenario, "--seeds", "2", "--model", "causal", "--prefilter", "oracle",
                 "--compare-prefilter", "pass-through"},
                out),
            0)
      << out;
  EXPECT_NE(out.find("prefilter oracle against pass-through"), std::string::npos) << out;
  EXPECT_NE(out.find("mean of the sections"), std::string::npos) << out;
  EXPECT_NE(out.find("sections worse than with pass-through: "), std::string::npos) << out;
  EXPECT_NE(out.find("compass disturbances >= 15 gon caught"), std::string::npos) << out;
  EXPECT_EQ(run({"eval", "--scenario", scenario, "--seeds", "2", "--compare-prefilter", "nope"}, out), 1);
  EXPECT_NE(out.find("unknown prefilter 'nope'"), std::string::npos) << out;
}

}  // namespace
