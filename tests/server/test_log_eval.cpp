// wikaf eval LOG...: the log evaluation on a small synthetic GetSensorData log the test writes.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "clients/import/ipin_score.hpp"
#include "server/cli_args.hpp"
#include "server/log_eval.hpp"
#include "tests/clients/synthetic_log.hpp"

namespace wikaf::app {
int cmd_eval_logs(const std::vector<std::string>& logs, Args& args);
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

TEST_F(LogEvalTest, CommandWritesFilesAndReport) {
  const std::string log = synthetic_log().string();
  const std::string out = (dir_ / "out").string();
  std::vector<std::string> argv_s = {"eval", "--out-dir", out, log};
  std::vector<char*> argv;
  for (auto& s : argv_s) argv.push_back(s.data());
  app::Args args(static_cast<int>(argv.size()), argv.data(), {"model", "prefilter", "rules", "out-dir", "rate-hz", "report"},
                 {"help-logs", "drop-satless"});
  ASSERT_FALSE(args.error());
  EXPECT_EQ(app::cmd_eval_logs(args.positional(), args), 0);
  EXPECT_TRUE(fs::exists(dir_ / "out" / "walk.estimates.csv"));
  EXPECT_TRUE(fs::exists(dir_ / "out" / "walk.smoothed.csv"));
  EXPECT_TRUE(fs::exists(dir_ / "out" / "eval-report.html"));
}

TEST_F(LogEvalTest, CommandFailsOnAMissingLog) {
  std::vector<std::string> argv_s = {"eval", "--out-dir", (dir_ / "out").string(), (dir_ / "nope.txt").string()};
  std::vector<char*> argv;
  for (auto& s : argv_s) argv.push_back(s.data());
  app::Args args(static_cast<int>(argv.size()), argv.data(), {"out-dir"}, {"help-logs"});
  EXPECT_EQ(app::cmd_eval_logs(args.positional(), args), 1);
}

}  // namespace
