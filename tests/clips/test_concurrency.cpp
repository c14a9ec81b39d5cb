// Many sessions on several threads give exactly the results of the same sessions run one by one;
// environments are pooled per rule base and shared by the threads, never created per session.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <thread>

#include "clips_test_support.hpp"

namespace wikaf::clips {
namespace {

TEST(ClipsConcurrency, ThreadsGiveTheResultsOfRunningOneByOne) {
  constexpr int kSessions = 48;
  constexpr int kThreads = 4;
  const ClipsPrefilter pf(testing::rules_dir());
  std::vector<std::vector<std::string>> one_by_one(kSessions), parallel(kSessions);
  for (int s = 0; s < kSessions; ++s) one_by_one[s] = testing::SimulatedSession(1000 + s, 80).run(pf);

  std::atomic<int> next{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&] {
      for (int s; (s = next.fetch_add(1)) < kSessions;) parallel[s] = testing::SimulatedSession(1000 + s, 80).run(pf);
    });
  }
  for (auto& t : threads) t.join();

  std::size_t flagged = 0;
  for (int s = 0; s < kSessions; ++s) {
    ASSERT_EQ(parallel[s].size(), one_by_one[s].size());
    for (std::size_t k = 0; k < one_by_one[s].size(); ++k) {
      ASSERT_EQ(parallel[s][k], one_by_one[s][k]) << "session " << s << " epoch " << k;
      if (one_by_one[s][k].find('|') != std::string::npos) ++flagged;
    }
  }
  EXPECT_GT(flagged, 100u);  // the sessions do exercise the rules
  // At most one per epoch judged at once (the loading thread's checked one among them), never one
  // per session.
  EXPECT_LE(pf.environments_created(), static_cast<std::uint64_t>(kThreads + 1));
  EXPECT_EQ(pf.runtime_error_count(), 0u);
}

TEST(ClipsConcurrency, ThePoolHoldsAtMostTwoEnvironmentsPerCpu) {
  // Many more threads than CPUs judge at once: threads preempted inside CLIPS hold theirs, and the
  // others wait for one instead of building more (each holds about 2 MB).
  const unsigned cpus = std::max(1u, std::thread::hardware_concurrency());
  const int threads_n = static_cast<int>(8 * cpus);
  const ClipsPrefilter pf(testing::rules_dir());
  std::atomic<int> ready{0};
  std::vector<std::thread> threads;
  std::vector<std::vector<std::string>> results(static_cast<std::size_t>(threads_n));
  for (int t = 0; t < threads_n; ++t)
    threads.emplace_back([&, t] {
      ++ready;
      while (ready.load() < threads_n) std::this_thread::yield();
      results[static_cast<std::size_t>(t)] = testing::SimulatedSession(2000 + t, 300).run(pf);
    });
  for (auto& t : threads) t.join();
  for (int t = 0; t < threads_n; ++t)
    EXPECT_EQ(results[static_cast<std::size_t>(t)], testing::SimulatedSession(2000 + t, 300).run(pf)) << t;
  EXPECT_LE(pf.environments_created(), 2u * cpus);
  EXPECT_EQ(pf.runtime_error_count(), 0u);
}

TEST(ClipsConcurrency, TwoRuleBasesOnOneThreadKeepTheirOwnEnvironments) {
  const ClipsPrefilter a(testing::rules_dir());
  const ClipsPrefilter b(testing::rules_dir(), ClipsOptions{"noisy-compass", 10000});
  const auto ra = testing::SimulatedSession(7, 30).run(a);
  const auto rb = testing::SimulatedSession(7, 30).run(b);
  const auto ra2 = testing::SimulatedSession(7, 30).run(a);
  EXPECT_EQ(ra, ra2);
  EXPECT_NE(ra, rb);  // the profile changes the compass sigmas
  EXPECT_EQ(a.environments_created(), 1u);
}

TEST(ClipsConcurrency, ASwappedOutRuleBaseFreesItsEnvironments) {
  testing::source_prefilter();  // the shared rule base and its environment exist already
  const std::uint64_t live_before = ClipsPrefilter::live_environments();
  std::uint64_t created = 0;
  std::shared_ptr<const ClipsPrefilter> current;
  for (int i = 0; i < 5; ++i) {
    current = std::make_shared<const ClipsPrefilter>(testing::rules_dir());  // a swap
    std::thread([&] { testing::SimulatedSession(3, 5).run(*current); }).join();
    // The swapped-out rule base's environment went with it; the current one's serves this
    // thread too.
    testing::SimulatedSession(3, 2).run(*current);
    created += current->environments_created();
    EXPECT_EQ(ClipsPrefilter::live_environments(), live_before + 1);
  }
  // The environment checked at load served the worker and then this thread: one per rule base, not
  // one per thread that used it.
  EXPECT_EQ(created, 5u);
  current.reset();
}

}  // namespace
}  // namespace wikaf::clips
