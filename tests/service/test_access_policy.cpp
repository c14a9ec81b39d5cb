// The access policy alone: keys in URLs, the role table, who may use a session, the buckets (a
// key's, with debt for expensive reads; a source address's failed authentications).
#include <gtest/gtest.h>

#include "server/api/access_policy.hpp"
#include "service_test_util.hpp"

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

TEST(RateLimiter, AChargeIsPaidBeforeTheNextToken) {
  RateLimiter limiter(100.0, 10.0);
  EXPECT_FALSE(limiter.take("a"));
  limiter.charge("a", 509);  // 9 left, then 509 more: 500 in debt
  const auto wait = limiter.take("a");
  ASSERT_TRUE(wait);
  EXPECT_NEAR(*wait, 5.01, 0.05) << "501 tokens at 100/s";
  EXPECT_FALSE(limiter.wait_s("b")) << "an unknown name has a full bucket";
  EXPECT_EQ(limiter.buckets(), 1u) << "wait_s creates no bucket";
}

TEST(RateLimiter, RefilledBucketsAreDroppedWhenThereAreTooMany) {
  RateLimiter limiter(1e9, 2.0, 100);  // refills at once
  for (int i = 0; i < 1000; ++i) limiter.take("addr" + std::to_string(i));
  EXPECT_LE(limiter.buckets(), 100u);
  RateLimiter slow(1e-6, 1.0, 100);  // buckets in use are kept, whatever their number
  for (int i = 0; i < 150; ++i) slow.take("addr" + std::to_string(i));
  EXPECT_EQ(slow.buckets(), 150u);
}

TEST(AccessPolicy, AddressBucketsGroupAnIpv6Slash64) {
  EXPECT_EQ(address_bucket("127.0.0.2"), "127.0.0.2");
  EXPECT_EQ(address_bucket("2001:db8:1:2:aaaa::1"), address_bucket("2001:db8:1:2:bbbb::9"));
  EXPECT_NE(address_bucket("2001:db8:1:2::1"), address_bucket("2001:db8:1:3::1"));
  EXPECT_EQ(address_bucket("2001:db8:1:2::1"), "2001:0db8:0001:0002::/64");  // the whole prefix, its length too
  EXPECT_EQ(address_bucket("::ffff:10.1.2.3"), "10.1.2.3");
  EXPECT_EQ(address_bucket(""), "");
}

class FailedAuthTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string error;
    storage_ = Storage::open({dir_.file("a.db"), false, 16}, error);
    ASSERT_TRUE(storage_) << error;
    NewKey k = make_key("device", "ann", "");
    WriteBatch b;
    b.insert_keys.push_back(k.record);
    ASSERT_EQ(storage_->write(std::move(b)), "");
    good_ = k.secret;
    policy_ = std::make_unique<AccessPolicy>(*storage_, metrics_, AccessLimits{100, 200, 0.001, 3});
  }
  TempDir dir_;
  std::unique_ptr<Storage> storage_;
  Metrics metrics_;
  std::unique_ptr<AccessPolicy> policy_;
  std::string good_;
};

TEST_F(FailedAuthTest, AnAddressThatFailsTooOftenIsAnswered429) {
  std::optional<Principal> p;
  ASSERT_FALSE(policy_->authenticate_header("Bearer " + good_, "10.0.0.1", p));
  ASSERT_TRUE(p);
  const std::string wrong = "Bearer wk_000000000000_" + std::string(64, '0');
  for (int i = 0; i < 3; ++i) {
    const auto r = i == 1 ? policy_->authenticate_header("", "10.0.0.1", p)  // no key counts too
                          : policy_->authenticate_header(wrong, "10.0.0.1", p);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 401) << i;
  }
  const auto limited = policy_->authenticate_header(wrong, "10.0.0.1", p);
  ASSERT_TRUE(limited);
  EXPECT_EQ(limited->status, 429);
  EXPECT_EQ(limited->code, "too_many_failures");
  ASSERT_TRUE(limited->retry_after_s);
  EXPECT_GT(*limited->retry_after_s, 100.0);
  EXPECT_EQ(policy_->authenticate_header("Bearer " + good_, "10.0.0.1", p)->status, 429)
      << "the address is refused before any key is looked up";
  EXPECT_EQ(policy_->refuse_unauthenticated("10.0.0.1", "auth first")->status, 429) << "WebSocket messages too";
  EXPECT_FALSE(policy_->authenticate_key(good_, "10.0.0.2", p)) << "another address is not affected";
  EXPECT_EQ(policy_->authenticate_key("nonsense", "10.0.0.2", p)->status, 401);
  EXPECT_NE(metrics_.render().find("wikaf_auth_limited_total 3"), std::string::npos) << metrics_.render();
}

TEST_F(FailedAuthTest, SuccessesCostTheAddressNothing) {
  std::optional<Principal> p;
  for (int i = 0; i < 50; ++i) ASSERT_FALSE(policy_->authenticate_key(good_, "10.0.0.3", p)) << i;
}

TEST_F(FailedAuthTest, AnExpensiveReadPutsTheKeyIntoDebt) {
  std::optional<Principal> p;
  ASSERT_FALSE(policy_->authenticate_key(good_, "10.0.0.1", p));
  EXPECT_FALSE(policy_->take_token(*p));
  policy_->charge(*p, 499);  // 199 left, then 499 more: 300 in debt at 100/s
  const auto refused = policy_->take_token(*p);
  ASSERT_TRUE(refused);
  EXPECT_EQ(refused->status, 429);
  EXPECT_NEAR(*refused->retry_after_s, 3.01, 0.05);
}

}  // namespace
}  // namespace wikaf::app
