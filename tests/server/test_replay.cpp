// wikaf replay LOG (issue 6): a synthetic GetSensorData log the test writes, sent to an in-process
// service on 127.0.0.1 (port 0) over HTTP batches, over the WebSocket and paced in (sped-up) real
// time; each time the estimates file equals the one `wikaf eval LOG` writes, byte for byte.
#include <gtest/gtest.h>

#include <stdlib.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "server/codec/api_json.hpp"
#include "server/transport/http_server.hpp"
#include "server/app/prefilters.hpp"
#include "server/api/service.hpp"
#include "tests/clients/synthetic_log.hpp"

namespace wikaf::app {
int cmd_eval(int argc, char** argv);
int cmd_replay(int argc, char** argv);
}  // namespace wikaf::app

namespace {

using namespace wikaf;
namespace fs = std::filesystem;

constexpr const char* kAdminKey = "wk_replay_test_admin_0123456789abcdef";

std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

int run(int (*command)(int, char**), std::vector<std::string> argv_s) {
  std::vector<char*> argv;
  for (auto& s : argv_s) argv.push_back(s.data());
  return command(static_cast<int>(argv.size()), argv.data());
}

class ReplayTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("wikaf_replay_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    test::SyntheticWalk w;
    w.duration_s = 40.0;
    w.walk_end_s = 35.0;
    log_ = (dir_ / "walk.txt").string();
    std::ofstream(log_, std::ios::binary) << test::make_log(w);

    app::ServiceConfig c;
    c.listen_port = 0;
    c.ws_port = 0;
    c.db_path = (dir_ / "wikaf.db").string();
    c.synchronous_full = false;
    c.admin_key = kAdminKey;
    c.log_level = "error";
    c.dashboard_dir = "off";
    std::string error;
    service_ = app::Service::start(c, error);
    ASSERT_TRUE(service_) << error;
    url_ = "http://127.0.0.1:" + std::to_string(service_->http_port());
    ws_url_ = "ws://127.0.0.1:" + std::to_string(service_->ws_port()) + "/v1/ws";
    auto r =
        app::http_call("127.0.0.1", service_->http_port(), "POST", "/v1/keys", R"({"role":"device","user":"phone"})",
                       "application/json", {{"Authorization", std::string("Bearer ") + kAdminKey}}, 10.0);
    ASSERT_EQ(r.status, 201) << r.body;
    ::setenv("WIKAF_KEY", app::json_string_member(r.body, "key").c_str(), 1);

    // What `wikaf eval LOG` writes, with the prefilter the service runs.
    std::vector<std::string> argv_s = {
        "eval", "--out-dir", (dir_ / "eval").string(), "--prefilter", app::default_prefilter_name(), log_};
    std::vector<char*> argv;
    for (auto& s : argv_s) argv.push_back(s.data());
    ASSERT_EQ(app::cmd_eval(static_cast<int>(argv.size()), argv.data()), 0);
    eval_csv_ = read_text(dir_ / "eval" / "walk.estimates.csv");
    ASSERT_GT(std::count(eval_csv_.begin(), eval_csv_.end(), '\n'), 50);
  }
  void TearDown() override {
    ::unsetenv("WIKAF_KEY");
    service_.reset();
    fs::remove_all(dir_);
  }

  fs::path dir_;
  std::string log_, url_, ws_url_, eval_csv_;
  std::unique_ptr<app::Service> service_;
};

TEST_F(ReplayTest, HttpBatchesGiveEvalsEstimates) {
  ASSERT_EQ(
      run(app::cmd_replay, {"replay", log_, "--url", url_, "--out-dir", (dir_ / "http").string(), "--batch", "7"}), 0);
  EXPECT_EQ(read_text(dir_ / "http" / "walk.estimates.csv"), eval_csv_);
}

TEST_F(ReplayTest, WebSocketGivesEvalsEstimates) {
  ASSERT_EQ(run(app::cmd_replay, {"replay", log_, "--url", url_, "--transport", "ws", "--ws-url", ws_url_, "--out-dir",
                                  (dir_ / "ws").string()}),
            0);
  EXPECT_EQ(read_text(dir_ / "ws" / "walk.estimates.csv"), eval_csv_);
}

TEST_F(ReplayTest, RealTimePacesTheEpochs) {
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_EQ(run(app::cmd_replay,
                {"replay", log_, "--url", url_, "--realtime", "--speed", "40", "--out-dir", (dir_ / "rt").string()}),
            0);
  const double elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_GE(elapsed_s, 0.8);  // about 35 s of epochs at 40 x
  EXPECT_EQ(read_text(dir_ / "rt" / "walk.estimates.csv"), eval_csv_);
}

TEST_F(ReplayTest, ClearErrors) {
  EXPECT_EQ(run(app::cmd_replay, {"replay", log_, "--url", "127.0.0.1:1"}), 2);
  EXPECT_EQ(run(app::cmd_replay, {"replay", log_, "--transport", "carrier-pigeon"}), 2);
  EXPECT_EQ(run(app::cmd_replay, {"replay", (dir_ / "missing.txt").string(), "--url", url_}), 1);
  ::setenv("WIKAF_KEY", "wk_not_a_key", 1);
  EXPECT_EQ(run(app::cmd_replay, {"replay", log_, "--url", url_, "--out-dir", (dir_ / "x").string()}), 1);
  ::unsetenv("WIKAF_KEY");
  EXPECT_EQ(run(app::cmd_replay, {"replay", log_, "--url", url_}), 2);
}

}  // namespace
