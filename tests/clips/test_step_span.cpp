// A step count that comes only every other epoch (an event-driven pedometer, a client that sends it
// now and then) spans two epochs: its cadence and its speed are over that span, for the
// pass-through decisions and for the knowledge base alike.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "clips_test_support.hpp"

namespace wikaf::clips {
namespace {

struct StepJudgement {
  int counted = 0;             ///< epochs that carried a count (after the first)
  int running = 0;             ///< of those, classed running
  int steps_not_accepted = 0;  ///< of those, steps rejected or down-weighted
  double mean_sigma_mps = 0;   ///< mean steps sigma of those
};

/// A walk north at 1.3 m/s with 1.8 steps/s, 1 Hz epochs, a fix on the track every epoch; the
/// count is sent every `every` epochs.
StepJudgement judge(const engine::Prefilter& pf, int every) {
  const engine::StochasticModel model = engine::paper_table1_model();
  engine::SessionKnowledge cx;
  StepJudgement j;
  for (int k = 0; k < 60; ++k) {
    const double t = k, x = 1.3 * k;
    engine::Epoch ep = testing::epoch_with_fix_a(t);
    const std::vector<engine::LocalFix> local = {{0, 0.0, x, 2.5}};
    ep.compass = {{0, 0.0, std::nullopt}, {1, 0.0, std::nullopt}};
    const bool counted = k % every == 0;
    if (counted) ep.steps = engine::StepReading{static_cast<std::int64_t>(std::floor(1.8 * t)), std::nullopt};
    engine::Prediction pr;
    pr.valid = k > 0;
    pr.x_north_m = x;
    pr.cov_yy_m2 = pr.cov_xx_m2 = 2.0;
    pr.speed_mps = 1.3;
    pr.speed_sigma_mps = 0.2;
    const engine::PrefilterOutput o = pf.assess({ep, local, pr, cx, model, k == 0 ? 0.0 : 1.0});
    if (counted && cx.last_step_count) {
      ++j.counted;
      j.running += o.situation.gait == engine::Gait::running;
      j.steps_not_accepted += o.steps.verdict != engine::Verdict::accept;
      j.mean_sigma_mps += o.steps.sigma;
    }
    testing::remember_epoch(cx, ep, local, o, t,
                            ep.steps ? std::optional<std::int64_t>(ep.steps->count) : std::nullopt);
  }
  j.mean_sigma_mps /= std::max(j.counted, 1);
  return j;
}

TEST(StepSpan, ACountEveryOtherEpochIsAWalkOverTwoEpochs) {
  const engine::PassThroughPrefilter pass;
  for (const engine::Prefilter* pf : {static_cast<const engine::Prefilter*>(&pass),
                                      static_cast<const engine::Prefilter*>(&testing::source_prefilter())}) {
    const StepJudgement every = judge(*pf, 1), other = judge(*pf, 2);
    ASSERT_EQ(every.counted, 59) << pf->name();
    ASSERT_EQ(other.counted, 29) << pf->name();
    // 3 to 4 steps in two seconds is walking, as 1 to 2 in one is.
    EXPECT_EQ(every.running, 0) << pf->name();
    EXPECT_EQ(other.running, 0) << pf->name();
    // Nothing about these steps is implausible, nor do they disagree with the fixes.
    EXPECT_EQ(every.steps_not_accepted, 0) << pf->name();
    EXPECT_EQ(other.steps_not_accepted, 0) << pf->name();
    // The speed over two seconds is known better: the count's quantisation is spread over twice
    // the time.
    EXPECT_LT(other.mean_sigma_mps, 0.6 * every.mean_sigma_mps) << pf->name();
  }
}

}  // namespace
}  // namespace wikaf::clips
