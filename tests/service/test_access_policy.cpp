// The access policy alone: keys in URLs, the role table, who may use a session, the bucket.
#include <gtest/gtest.h>

#include "server/api/access_policy.hpp"

namespace wikaf::app {
namespace {

Principal principal(const std::string& role, const std::string& user = "u") { return {"k_" + user, role, user}; }

TEST(AccessPolicy, RefusesAKeyInTheQueryByParameterName) {
  for (const char* target :
       {"/v1/ws?token=x", "/v1/ws?a=1&key=wk_1", "/v1/ws?api_key", "/x?apikey=&b=2", "/x?access_token=t"}) {
    const auto p = AccessPolicy::key_in_target(target);
    ASSERT_TRUE(p) << target;
    EXPECT_EQ(p->status, 400);
    EXPECT_EQ(p->code, "key_in_url");
  }
  for (const char* target : {"/v1/ws", "/v1/ws?", "/v1/ws?tokens=1", "/v1/ws?monkey=1", "/v1/ws?a=key", "/key=1"})
    EXPECT_FALSE(AccessPolicy::key_in_target(target)) << target;
}

TEST(AccessPolicy, RoleTable) {
  const Principal device = principal("device"), op = principal("operator"), admin = principal("admin");
  EXPECT_TRUE(AccessPolicy::allowed(device, Access::reader));
  EXPECT_TRUE(AccessPolicy::allowed(device, Access::writer));
  EXPECT_FALSE(AccessPolicy::allowed(device, Access::operator_));
  EXPECT_FALSE(AccessPolicy::allowed(device, Access::admin));
  EXPECT_TRUE(AccessPolicy::allowed(op, Access::reader));
  EXPECT_FALSE(AccessPolicy::allowed(op, Access::writer));
  EXPECT_TRUE(AccessPolicy::allowed(op, Access::operator_));
  EXPECT_FALSE(AccessPolicy::allowed(op, Access::admin));
  for (Access a : {Access::public_, Access::reader, Access::writer, Access::operator_, Access::admin})
    EXPECT_TRUE(AccessPolicy::allowed(admin, a));
  EXPECT_TRUE(AccessPolicy::allowed(principal("nobody"), Access::public_));
  EXPECT_FALSE(AccessPolicy::allowed(principal("nobody"), Access::reader));
  const auto p = AccessPolicy::require(device, Access::admin, "no");
  ASSERT_TRUE(p);
  EXPECT_EQ(p->status, 403);
  EXPECT_EQ(p->code, "forbidden");
  EXPECT_EQ(p->detail, "no");
}

TEST(AccessPolicy, SessionsBelongToTheirUser) {
  SessionRecord s;
  s.id = "s_1";
  s.user = "alice";
  EXPECT_FALSE(AccessPolicy::may_use_session(principal("device", "alice"), s, true));
  const auto other = AccessPolicy::may_use_session(principal("device", "bob"), s, false);
  ASSERT_TRUE(other);
  EXPECT_EQ(other->code, "not_owner");
  EXPECT_FALSE(AccessPolicy::may_use_session(principal("operator", "olga"), s, false));
  const auto write = AccessPolicy::may_use_session(principal("operator", "olga"), s, true);
  ASSERT_TRUE(write);
  EXPECT_EQ(write->code, "forbidden");
  EXPECT_FALSE(AccessPolicy::may_use_session(principal("admin", "ann"), s, true));
}

TEST(RateLimiter, BurstThenRatePerKey) {
  RateLimiter limiter(1000.0, 2.0);
  EXPECT_FALSE(limiter.take("a"));
  EXPECT_FALSE(limiter.take("a"));
  const auto wait = limiter.take("a");
  ASSERT_TRUE(wait);
  EXPECT_GT(*wait, 0.0);
  EXPECT_LE(*wait, 1e-3);
  EXPECT_FALSE(limiter.take("b")) << "buckets are per key";
}

}  // namespace
}  // namespace wikaf::app
