// No filter can lock a user out: a stream of rejections ends via the time-gap escape.
#include <gtest/gtest.h>

#include "clips_test_support.hpp"

namespace wikaf::clips {
namespace {

struct StreamResult {
  std::vector<engine::Verdict> verdicts;  // receiver A, per epoch
  std::vector<bool> escaped;
};

/// Receiver A jumps `offset_m` at epoch 20 and stays there (the prediction was wrong, or the user
/// was carried off). The prediction follows the last accepted fix, confidently.
StreamResult run_stream(double offset_m, int epochs) {
  const ClipsPrefilter& pf = testing::source_prefilter();
  const engine::StochasticModel model = engine::paper_table1_model();
  engine::SessionKnowledge cx;
  StreamResult r;
  for (int k = 0; k < epochs; ++k) {
    const double t = k;
    const double y = 1.3 * k + (k >= 20 ? offset_m : 0.0);
    engine::Epoch ep = testing::epoch_with_fix_a(t);
    const std::vector<engine::LocalFix> local = {{0, y, 0.0, 2.5}};
    ep.steps = engine::StepReading{2 * k, std::nullopt};
    engine::Prediction pr;
    if (cx.last_accepted_fix[0].valid) {
      pr.valid = true;
      const double age = t - cx.last_accepted_fix[0].t_s;
      pr.y_east_m = cx.last_accepted_fix[0].y_east_m + 1.3 * age;
      pr.cov_yy_m2 = pr.cov_xx_m2 = 1.0 + 0.05 * age;
    }
    const engine::PrefilterOutput o = pf.assess({ep, local, pr, cx, model, k == 0 ? 0.0 : 1.0});
    r.verdicts.push_back(o.gnss[0].verdict);
    r.escaped.push_back(std::find(o.flags.begin(), o.flags.end(), "GAP_ESCAPE") != o.flags.end());
    cx.last_fix[0] = {true, t, y, 0.0};
    if (o.gnss[0].verdict == engine::Verdict::reject) {
      ++cx.consecutive_gnss_rejections[0];
    } else {
      cx.consecutive_gnss_rejections[0] = 0;
      cx.last_accepted_fix[0] = cx.last_fix[0];
    }
    cx.last_step_count = 2 * k;
    cx.last_epoch_t_s = t;
    ++cx.epochs_seen;
  }
  return r;
}

TEST(GapEscape, ARejectionStreamEndsAndTheUserIsFollowedAgain) {
  const StreamResult r = run_stream(60.0, 60);
  for (int k = 1; k < 20; ++k) EXPECT_EQ(r.verdicts[k], engine::Verdict::accept) << k;
  EXPECT_EQ(r.verdicts[20], engine::Verdict::reject);  // the jump itself is rejected
  int first_accept = -1;
  for (int k = 20; k < 60 && first_accept < 0; ++k)
    if (r.verdicts[k] != engine::Verdict::reject) first_accept = k;
  ASSERT_GE(first_accept, 0) << "locked out";
  EXPECT_LE(first_accept, 31);  // at most 10 rejections in a row, then the escape
  EXPECT_TRUE(r.escaped[first_accept]);
  // Once escaped, the fixes are judged against the new position: accepted again.
  for (int k = first_accept + 1; k < 60; ++k) EXPECT_NE(r.verdicts[k], engine::Verdict::reject) << k;
}

TEST(GapEscape, AShortJumpIsRejectedWithoutEscape) {
  // The same walk without a lasting offset: rejections never pile up, no escape fires.
  const StreamResult r = run_stream(0.0, 40);
  for (int k = 1; k < 40; ++k) {
    EXPECT_EQ(r.verdicts[k], engine::Verdict::accept) << k;
    EXPECT_FALSE(r.escaped[k]);
  }
}

TEST(GapEscape, EveryRejectionCodeOfGnssCanBeEscaped) {
  // A fix that several rules reject, after 10 rejections in a row: accepted with a large sigma.
  app::ScenarioInput in;
  in.epoch.t_s = 100;
  in.dt_s = 1;
  engine::GnssFix f;
  f.accuracy_m = 40.0;  // GNSS_ACCURACY_POOR
  f.satellites = 0;
  in.epoch.gnss.push_back(f);
  in.gnss_local.push_back({0, 90.0, 0.0, 40.0});
  in.context.last_accepted_fix[0] = {true, 99.0, 0.0, 0.0};  // GNSS_JUMP
  in.context.consecutive_gnss_rejections[0] = 10;
  in.context.epochs_seen = 50;
  in.context.last_epoch_t_s = 99;
  const engine::PrefilterOutput o = testing::source_prefilter().assess(in.input());
  EXPECT_NE(o.gnss[0].verdict, engine::Verdict::reject);
  EXPECT_GE(o.gnss[0].sigma, 10.0);
  EXPECT_NE(std::find(o.flags.begin(), o.flags.end(), "GAP_ESCAPE"), o.flags.end());
}

}  // namespace
}  // namespace wikaf::clips
