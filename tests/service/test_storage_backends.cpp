// The Storage interface against both backends, SQLite and PostgreSQL (value-parameterised): every
// WriteBatch member and read, atomicity of a batch in a group, fences, leases, node liveness,
// notifications, checkpoints, deletes cascading, texts and doubles round-tripping exactly. The
// PostgreSQL cases use the ctest fixture's server (tests/service/pg_fixture.sh), a fresh database
// each; they fail with the fixture's message when PostgreSQL could not start.
#include <gtest/gtest.h>
#include <signal.h>
#include <stdlib.h>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <mutex>
#include <thread>
#include <vector>

#include "server/store/storage.hpp"
#include "tests/service/pg_test_db.hpp"

namespace wikaf::app {
namespace {

using namespace std::chrono_literals;

/// A temporary directory removed at the end of the scope.
class TempDir {
 public:
  TempDir() {
    std::string templ = (std::filesystem::temp_directory_path() / "wikaf-storage-XXXXXX").string();
    path_ = ::mkdtemp(templ.data()) ? templ : std::string();
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  std::string file(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

class StorageBackend : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    if (GetParam() == "sqlite") {
      path_ = dir_.file("s.db");
    } else {
      std::string error;
      path_ = test_pg_database(::testing::UnitTest::GetInstance()->current_test_info()->name(), error);
      ASSERT_FALSE(path_.empty()) << "PostgreSQL: " << error;
    }
    storage_ = open();
    ASSERT_TRUE(storage_);
  }
  std::unique_ptr<Storage> open() {
    std::string error;
    auto s = Storage::open({path_, false, 64}, error);
    EXPECT_TRUE(s) << error;
    return s;
  }
  bool pg() const { return GetParam() == "postgresql"; }

  static SessionRecord session(const std::string& id, const std::string& user = "walker") {
    SessionRecord r;
    r.id = id;
    r.user = user;
    r.key_id = "k_dev";
    r.device_profile = "phone";
    r.motion_model = "causal";
    r.setup_json = "{\"origin\":{}}";
    r.created_unix_s = r.updated_unix_s = 1766541234.125;
    return r;
  }
  static EpochRecord epoch(std::int64_t n, std::int64_t seq) {
    EpochRecord e;
    e.n = n;
    e.seq = seq;
    e.t_s = 0.1 * static_cast<double>(n);
    e.raw_json = "{\"t_s\":" + std::to_string(e.t_s) + ",\"gnss\":[]}";
    e.estimate_json = "{\"x\":" + std::to_string(n) + "}";
    e.received_unix_s = 1766541234.5 + static_cast<double>(n);
    e.content_sha256_hex = std::string(64, static_cast<char>('a' + n % 6));
    return e;
  }
  std::string write_session(const std::string& id, const std::string& user = "walker") {
    WriteBatch b;
    b.insert_sessions.push_back(session(id, user));
    return storage_->write(std::move(b));
  }

  TempDir dir_;
  std::string path_;
  std::unique_ptr<Storage> storage_;
};

TEST_P(StorageBackend, NamesItsBackendAndMigratesToTheLastVersion) {
  EXPECT_EQ(storage_->backend(), GetParam());
  EXPECT_EQ(storage_->schema_version(), embedded_migrations(GetParam()).back().version);
  EXPECT_TRUE(storage_->ping());
  storage_.reset();
  storage_ = open();  // migrations are not applied twice
  ASSERT_TRUE(storage_);
  EXPECT_EQ(storage_->schema_version(), embedded_migrations(GetParam()).back().version);
}

TEST_P(StorageBackend, SessionsAndEpochsRoundTrip) {
  ASSERT_EQ(write_session("s1"), "");
  ASSERT_EQ(write_session("s2", "other"), "");
  WriteBatch b;
  // The prefilter's decisions are bytes (zeros among them); epoch 4 has none.
  const auto decisions = [](int n) {
    return n == 4 ? std::string() : std::string("\x01\x02\x00\xff", 4) + char('0' + n);
  };
  for (int n = 1; n <= 5; ++n) {
    b.insert_epochs.emplace_back("s1", epoch(n, n == 5 ? -1 : n - 1));
    b.insert_epochs.back().second.decisions = decisions(n);
  }
  SessionRecord progress = session("s1");
  progress.epochs = 5;
  progress.last_seq = 3;
  progress.last_t_s = 0.5;
  progress.updated_unix_s = 1766541300.25;
  b.update_progress.push_back(progress);
  ASSERT_EQ(storage_->write(std::move(b)), "");

  auto s = storage_->session("s1");
  ASSERT_TRUE(s);
  EXPECT_EQ(s->epochs, 5);
  EXPECT_EQ(s->last_seq, 3);
  EXPECT_EQ(s->last_t_s, 0.5);
  EXPECT_EQ(s->setup_json, "{\"origin\":{}}");
  EXPECT_EQ(s->org, "default");
  EXPECT_FALSE(s->closed_unix_s);
  auto all = storage_->epochs("s1", 0, std::nullopt, std::nullopt, 100);
  ASSERT_EQ(all.size(), 5u);
  for (int i = 0; i < 5; ++i) {
    const EpochRecord want = epoch(i + 1, i == 4 ? -1 : i);
    EXPECT_EQ(all[i].n, want.n);
    EXPECT_EQ(all[i].seq, want.seq);
    EXPECT_EQ(all[i].raw_json, want.raw_json);
    EXPECT_EQ(all[i].estimate_json, want.estimate_json);
    EXPECT_EQ(all[i].content_sha256_hex, want.content_sha256_hex);
    EXPECT_EQ(all[i].decisions, "") << "read by epoch_inputs only";
  }
  EXPECT_EQ(storage_->epochs("s1", 2, std::nullopt, std::nullopt, 2).front().n, 3);
  EXPECT_EQ(storage_->epochs("s1", 0, 0.2, 0.35, 100).size(), 2u);  // t_s 0.2, 0.3
  EXPECT_EQ(storage_->epochs("s1", 0, std::nullopt, std::nullopt, 2).size(), 2u);
  // What a replay reads: the same epochs without their estimates.
  const auto inputs = storage_->epoch_inputs("s1", 1, 3);
  ASSERT_EQ(inputs.size(), 3u);
  for (std::size_t i = 0; i < inputs.size(); ++i) {
    EXPECT_EQ(inputs[i].n, all[i + 1].n);
    EXPECT_EQ(inputs[i].seq, all[i + 1].seq);
    EXPECT_EQ(inputs[i].t_s, all[i + 1].t_s);
    EXPECT_EQ(inputs[i].raw_json, all[i + 1].raw_json);
    EXPECT_EQ(inputs[i].received_unix_s, all[i + 1].received_unix_s);
    EXPECT_EQ(inputs[i].content_sha256_hex, all[i + 1].content_sha256_hex);
    EXPECT_EQ(inputs[i].estimate_json, "");
    EXPECT_EQ(inputs[i].decisions, decisions(static_cast<int>(inputs[i].n)));
  }
  EXPECT_EQ(storage_->epoch_inputs("s1", 4, 100).size(), 1u);
  EXPECT_TRUE(storage_->epoch_inputs("s1", 5, 100).empty());
  auto by_seq = storage_->epoch_by_seq("s1", 2);
  ASSERT_TRUE(by_seq);
  EXPECT_EQ(by_seq->n, 3);
  EXPECT_FALSE(storage_->epoch_by_seq("s1", 9));

  WriteBatch dup;  // a seq already stored: refused (the caller answers from storage)
  dup.insert_epochs.emplace_back("s1", epoch(6, 2));
  EXPECT_NE(storage_->write(std::move(dup)), "");

  EXPECT_EQ(storage_->sessions("", "", "", 10).size(), 2u);
  EXPECT_EQ(storage_->sessions("other", "", "", 10).size(), 1u);
  EXPECT_EQ(storage_->sessions("", "", "s1", 10).size(), 1u);
  EXPECT_EQ(storage_->sessions("", "open", "", 10, "elsewhere").size(), 0u);
  EXPECT_EQ(storage_->open_sessions().size(), 2u);
  WriteBatch close;
  close.close_sessions.push_back({"s2", "client", 1766541400.0});
  ASSERT_EQ(storage_->write(std::move(close)), "");
  EXPECT_EQ(storage_->session("s2")->state, "closed");
  EXPECT_EQ(storage_->session("s2")->close_reason, "client");
  EXPECT_EQ(storage_->open_sessions().size(), 1u);
  EXPECT_EQ(storage_->sessions("", "closed", "", 10).size(), 1u);
  EXPECT_EQ(storage_->sessions_changed_before(1766541350.0, 10), std::vector<std::string>{"s1"});
  EXPECT_TRUE(storage_->user_known("other"));
  EXPECT_FALSE(storage_->user_known("nobody"));

  WriteBatch trim;
  trim.trim_epochs.push_back({"s1", 2});
  ASSERT_EQ(storage_->write(std::move(trim)), "");
  auto left = storage_->epochs("s1", 0, std::nullopt, std::nullopt, 100);
  ASSERT_EQ(left.size(), 3u);
  EXPECT_EQ(left.front().n, 3);  // the oldest went
  const SpaceReport space = storage_->space_report();
  EXPECT_EQ(space.epochs, 3);
  EXPECT_GT(space.raw_json_bytes, 0);
  EXPECT_EQ(space.decisions_bytes, 5 + 0 + 5);  // epochs 3, 4 (none) and 5
  EXPECT_FALSE(space.objects.empty());
}

TEST_P(StorageBackend, KeysPairingCodesAndErasure) {
  KeyRecord admin{"k_admin", std::string(64, '1'), "admin", "root", "", 1.0, std::nullopt, "default"};
  KeyRecord dev{"k_dev", std::string(64, '2'), "device", "walker", "phone", 2.0, std::nullopt, "acme"};
  WriteBatch b;
  b.insert_keys = {admin, dev};
  ASSERT_EQ(storage_->write(std::move(b)), "");
  EXPECT_EQ(storage_->active_admin_keys(), 1);
  ASSERT_TRUE(storage_->key_by_hash(std::string(64, '2')));
  EXPECT_EQ(storage_->key_by_hash(std::string(64, '2'))->org, "acme");
  EXPECT_EQ(storage_->key_by_id("k_admin")->role, "admin");
  EXPECT_FALSE(storage_->key_by_id("k_none"));
  EXPECT_EQ(storage_->keys().size(), 2u);
  WriteBatch revoke;
  revoke.revoke_keys.push_back({"k_admin", 5.0});
  ASSERT_EQ(storage_->write(std::move(revoke)), "");
  EXPECT_EQ(storage_->key_by_id("k_admin")->revoked_unix_s, 5.0);  // the cache was cleared at the commit
  EXPECT_EQ(storage_->active_admin_keys(), 0);

  PairingCodeRecord code{"pc_1", std::string(64, 'c'), "walker", "label", "k_dev", 10.0, 100.0, std::nullopt, ""};
  WriteBatch pc;
  pc.insert_pairing_codes.push_back(code);
  ASSERT_EQ(storage_->write(std::move(pc)), "");
  EXPECT_EQ(storage_->pairing_code(std::string(64, 'c'))->expires_unix_s, 100.0);
  WriteBatch late;  // expired: the whole batch fails, its key is not inserted
  late.claim_pairing_code = WriteBatch::ClaimPairingCode{std::string(64, 'c'), 200.0, "k_new"};
  late.insert_keys.push_back(KeyRecord{"k_new", std::string(64, '3'), "device", "walker", "", 200.0, {}, "acme"});
  EXPECT_EQ(storage_->write(std::move(late)), kPairingCodeNotClaimable);
  EXPECT_FALSE(storage_->key_by_id("k_new"));
  WriteBatch claim;
  claim.claim_pairing_code = WriteBatch::ClaimPairingCode{std::string(64, 'c'), 20.0, "k_new"};
  claim.insert_keys.push_back(KeyRecord{"k_new", std::string(64, '3'), "device", "walker", "", 20.0, {}, "acme"});
  ASSERT_EQ(storage_->write(std::move(claim)), "");
  EXPECT_EQ(storage_->pairing_code(std::string(64, 'c'))->claimed_key_id, "k_new");

  ASSERT_EQ(write_session("s1"), "");
  WriteBatch epochs;
  epochs.insert_epochs = {{"s1", epoch(1, 0)}, {"s1", epoch(2, 1)}};
  ASSERT_EQ(storage_->write(std::move(epochs)), "");
  WriteBatch erase;
  auto counts = std::make_shared<EraseCounts>();
  erase.erase_users.push_back({"walker", counts});
  ASSERT_EQ(storage_->write(std::move(erase)), "");
  EXPECT_EQ(counts->sessions, 1);
  EXPECT_EQ(counts->epochs, 2);
  EXPECT_EQ(counts->keys, 2);
  EXPECT_FALSE(storage_->session("s1"));
  EXPECT_FALSE(storage_->key_by_id("k_dev"));
  EXPECT_FALSE(storage_->user_known("walker"));
}

TEST_P(StorageBackend, BuildingsCharacteristicsAndRuleBases) {
  WriteBatch b;
  b.insert_buildings.push_back(BuildingRecord{"b1", "Hall", 3.5, 1.0, {{0, "G", 0.0}, {1, "1", 4.0}}, "acme"});
  b.insert_campaigns.push_back(CampaignRecord{"c1", "b1", 2.0, "[1,2]"});
  CharacteristicRecord c;
  c.id = "ch1";
  c.building_id = "b1";
  c.campaign_id = "c1";
  c.model = "linear";
  c.coefficients_json = "[1,2,3]";
  c.covariance_json = "[[1]]";
  c.t_values_json = "[4]";
  c.degrees_of_freedom = 7;
  c.created_unix_s = 3.0;
  c.active = true;
  b.insert_characteristics.push_back(c);
  ASSERT_EQ(storage_->write(std::move(b)), "");
  CharacteristicRecord c2 = c;
  c2.id = "ch2";
  WriteBatch b2;
  b2.insert_characteristics.push_back(c2);  // the same time: the later one is newer
  ASSERT_EQ(storage_->write(std::move(b2)), "");
  auto building = storage_->building("b1");
  ASSERT_TRUE(building);
  EXPECT_EQ(building->org, "acme");
  ASSERT_EQ(building->levels.size(), 2u);
  EXPECT_EQ(building->levels[1].height_m, 4.0);
  EXPECT_EQ(storage_->buildings().size(), 1u);
  EXPECT_EQ(storage_->campaign("c1")->readings_json, "[1,2]");
  auto chars = storage_->characteristics("b1");
  ASSERT_EQ(chars.size(), 2u);
  EXPECT_EQ(chars[0].id, "ch2");
  EXPECT_EQ(storage_->active_characteristic("b1")->id, "ch2");
  EXPECT_EQ(chars[1].degrees_of_freedom, 7);
  EXPECT_FALSE(chars[1].active);

  ASSERT_EQ(write_session("s1"), "");
  WriteBatch r;
  r.insert_rule_bases.push_back(RuleBaseRecord{"v1", "clips", "[]", "[]", "config", "/rules", 1.0});
  r.insert_rule_bases.push_back(RuleBaseRecord{"v1", "clips", "[changed]", "[]", "config", "/rules", 1.0});
  r.insert_rule_bases.push_back(RuleBaseRecord{"v2", "clips", "[]", "[]", "upload", "k", 2.0});
  r.insert_rule_activations.push_back(RuleActivationRecord{0, "v1", "config", "start", 1.0, "{}"});
  r.insert_rule_activations.push_back(RuleActivationRecord{0, "v2", "upload", "k", 2.0, "{\"ok\":true}"});
  r.insert_rule_switches.push_back(RuleSwitchRecord{"s1", 1, "v1"});
  r.insert_rule_switches.push_back(RuleSwitchRecord{"s1", 5, "v1"});
  ASSERT_EQ(storage_->write(std::move(r)), "");
  WriteBatch replace;
  replace.insert_rule_switches.push_back(RuleSwitchRecord{"s1", 5, "v2"});
  ASSERT_EQ(storage_->write(std::move(replace)), "");
  EXPECT_EQ(storage_->rule_base("v1")->files_json, "[]");  // an existing version is left as it is
  auto activations = storage_->rule_activations(10);
  ASSERT_EQ(activations.size(), 2u);
  EXPECT_EQ(activations[0].version, "v2");
  EXPECT_GT(activations[0].n, activations[1].n);
  auto switches = storage_->rule_switches("s1");
  ASSERT_EQ(switches.size(), 2u);
  EXPECT_EQ(switches[1].version, "v2");
}

TEST_P(StorageBackend, AFailingBatchInAGroupLeavesTheOthers) {
  ASSERT_EQ(write_session("dup"), "");
  constexpr int kWriters = 24;
  std::vector<std::string> results(kWriters);
  std::vector<std::thread> threads;
  for (int i = 0; i < kWriters; ++i)
    threads.emplace_back([&, i] {
      WriteBatch b;
      b.insert_sessions.push_back(session(i % 4 == 0 ? "dup" : "g" + std::to_string(i)));
      if (i % 4 != 0) b.insert_epochs.emplace_back("g" + std::to_string(i), epoch(1, 0));
      results[i] = storage_->write(std::move(b));
    });
  for (auto& t : threads) t.join();
  for (int i = 0; i < kWriters; ++i) {
    if (i % 4 == 0) {
      EXPECT_NE(results[i], "") << i;
    } else {
      EXPECT_EQ(results[i], "") << i;
      EXPECT_EQ(storage_->epochs("g" + std::to_string(i), 0, std::nullopt, std::nullopt, 10).size(), 1u);
    }
  }
  EXPECT_EQ(storage_->sessions("", "", "", 100).size(), 1u + kWriters - kWriters / 4);
  WriteBatch half;  // a batch is all or nothing: its session goes with its failing epoch
  half.insert_sessions.push_back(session("half"));
  half.insert_epochs.emplace_back("missing-session", epoch(1, 0));
  EXPECT_NE(storage_->write(std::move(half)), "");
  EXPECT_FALSE(storage_->session("half"));
}

TEST_P(StorageBackend, ABatchOfManyEpochsIsStoredWhole) {
  // More rows than one PostgreSQL statement takes parameters for (65,535; 9 a row).
  ASSERT_EQ(write_session("big"), "");
  constexpr int kEpochs = 8000;
  WriteBatch b;
  for (int n = 1; n <= kEpochs; ++n) {
    b.insert_epochs.emplace_back("big", epoch(n, n - 1));
    b.insert_epochs.back().second.decisions = std::to_string(n);
  }
  ASSERT_EQ(storage_->write(std::move(b)), "");
  const auto inputs = storage_->epoch_inputs("big", 0, kEpochs + 1);
  ASSERT_EQ(inputs.size(), static_cast<std::size_t>(kEpochs));
  for (int i : {0, 999, 1000, kEpochs - 1}) {
    EXPECT_EQ(inputs[i].n, i + 1);
    EXPECT_EQ(inputs[i].decisions, std::to_string(i + 1));
  }
}

TEST_P(StorageBackend, TextsAndDoublesRoundTripExactly) {
  // Every double bit for bit (SQLite keeps -0.0 as 0: not a time stamp, not tested).
  const double values[] = {1766541234.123456789,
                           0.1,
                           1.0 / 3.0,
                           4.9406564584124654e-324,
                           2.2250738585072014e-308,
                           std::numeric_limits<double>::max(),
                           -1e-310,
                           1e22,
                           123456789.98765433,
                           -7.25e-5};
  std::string big = "{\"samples\":[";
  for (int i = 0; i < 20000; ++i) big += std::to_string(i * 7 % 1013) + ",";
  big +=
      "0],\"name\":\"Stra\xc3\x9f"
      "e \xe2\x86\x92 \\u00e9\"}";
  std::vector<EpochRecord> written;
  ASSERT_EQ(write_session("s"), "");
  int n = 0;
  for (double v : values) {
    ++n;
    EpochRecord e = epoch(n, n);
    e.t_s = v;
    e.received_unix_s = -v;
    if (n == 1) e.raw_json = big;
    written.push_back(e);
    WriteBatch b;
    b.insert_epochs.emplace_back("s", e);
    SessionRecord p = session("s");
    p.updated_unix_s = v;
    p.last_t_s = v;
    b.update_progress.push_back(p);
    ASSERT_EQ(storage_->write(std::move(b)), "");
    auto s = storage_->session("s");
    EXPECT_EQ(std::memcmp(&s->updated_unix_s, &v, sizeof v), 0) << v;
    EXPECT_EQ(std::memcmp(&*s->last_t_s, &v, sizeof v), 0) << v;
  }
  auto read = storage_->epochs("s", 0, std::nullopt, std::nullopt, 100);
  ASSERT_EQ(read.size(), written.size());
  for (std::size_t i = 0; i < read.size(); ++i) {
    EXPECT_EQ(std::memcmp(&read[i].t_s, &written[i].t_s, sizeof(double)), 0) << written[i].t_s;
    EXPECT_EQ(std::memcmp(&read[i].received_unix_s, &written[i].received_unix_s, sizeof(double)), 0);
    EXPECT_EQ(read[i].raw_json, written[i].raw_json);
    EXPECT_EQ(read[i].content_sha256_hex, written[i].content_sha256_hex);
  }
  // Stored compressed (text_compression), in both.
  const SpaceReport space = storage_->space_report();
  EXPECT_LT(space.raw_json_bytes, static_cast<std::int64_t>(big.size()) / 2);
}

TEST_P(StorageBackend, LeasesGrantExtendExpireAndRelease) {
  ASSERT_EQ(write_session("s"), "");
  std::string error;
  ASSERT_TRUE(storage_->register_node("a", error)) << error;
  ASSERT_TRUE(storage_->register_node("b", error)) << error;
  EXPECT_FALSE(storage_->acquire_lease("unknown-session", "a", 10.0).acquired);
  LeaseResult a = storage_->acquire_lease("s", "a", 30.0);
  ASSERT_TRUE(a.acquired);
  EXPECT_EQ(a.lease.node_id, "a");
  EXPECT_EQ(a.previous_node_id, "");
  const std::int64_t token = a.lease.token;
  const double now_unix_s = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  EXPECT_NEAR(a.lease.expires_unix_s, now_unix_s + 30.0, 5.0);  // the database's clock is this machine's
  // Ours: the same token. Less than half of 100 s is left of the node's expiry, so taking a lease
  // moves it (a lease lives as long as its node).
  LeaseResult again = storage_->acquire_lease("s", "a", 100.0);
  ASSERT_TRUE(again.acquired);
  EXPECT_EQ(again.lease.token, token);
  EXPECT_GT(again.lease.expires_unix_s, a.lease.expires_unix_s);
  EXPECT_EQ(again.previous_node_id, "a");
  LeaseResult b = storage_->acquire_lease("s", "b", 30.0);  // held and alive: not taken
  EXPECT_FALSE(b.acquired);
  EXPECT_EQ(b.lease.node_id, "a");
  EXPECT_EQ(b.previous_node_id, "a");
  EXPECT_EQ(b.lease.token, token);

  ASSERT_EQ(write_session("s2"), "");
  ASSERT_TRUE(storage_->acquire_lease("s2", "a", 30.0).acquired);
  EXPECT_EQ(storage_->renew_leases("a", 0.2), 2);
  EXPECT_EQ(storage_->renew_leases("b", 30.0), 0);
  std::this_thread::sleep_for(400ms);  // expired
  LeaseResult taken = storage_->acquire_lease("s", "b", 30.0);
  ASSERT_TRUE(taken.acquired);
  EXPECT_EQ(taken.lease.token, token + 1);
  EXPECT_EQ(taken.previous_node_id, "a");  // the holder it was taken from
  EXPECT_EQ(storage_->lease("s")->node_id, "b");

  storage_->release_lease("s", "b", token);  // a stale token releases nothing
  EXPECT_EQ(storage_->lease("s")->node_id, "b");
  storage_->release_lease("s", "b", token + 1);
  EXPECT_EQ(storage_->lease("s")->node_id, "");
  LeaseResult back = storage_->acquire_lease("s", "b", 30.0);  // after a release the token still grows
  ASSERT_TRUE(back.acquired);
  EXPECT_EQ(back.previous_node_id, "");  // released: nobody held it
  EXPECT_EQ(back.lease.token, token + 2);
  EXPECT_FALSE(storage_->lease("no-such-session"));
}

TEST_P(StorageBackend, UnheldOpenSessionsChangedBeforeACutoffForTheIdleReaper) {
  // All changed at 1766541234.125 (session()), but "recent"; each lease in another state.
  for (const char* id : {"none", "released", "expired", "held", "closed", "recent"}) {
    WriteBatch b;
    SessionRecord r = session(id);
    if (std::string(id) == "recent") r.updated_unix_s += 1000.0;
    b.insert_sessions.push_back(r);
    ASSERT_EQ(storage_->write(std::move(b)), "");
  }
  std::string error;
  ASSERT_TRUE(storage_->register_node("a", error)) << error;
  ASSERT_TRUE(storage_->register_node("b", error)) << error;
  const LeaseResult released = storage_->acquire_lease("released", "a", 30.0);
  ASSERT_TRUE(released.acquired);
  storage_->release_lease("released", "a", released.lease.token);
  ASSERT_TRUE(storage_->acquire_lease("expired", "b", 0.2).acquired);  // a lease lives as long as its node
  ASSERT_TRUE(storage_->acquire_lease("held", "a", 60.0).acquired);
  WriteBatch close;
  close.close_sessions.push_back({"closed", "client", 1766541234.25});
  ASSERT_EQ(storage_->write(std::move(close)), "");
  std::this_thread::sleep_for(400ms);  // "expired" has expired
  const double cutoff_unix_s = 1766541234.125 + 500.0;
  auto found = storage_->unheld_open_sessions_changed_before(cutoff_unix_s, 10);
  std::sort(found.begin(), found.end());
  EXPECT_EQ(found, (std::vector<std::string>{"expired", "none", "released"}));
  EXPECT_EQ(storage_->unheld_open_sessions_changed_before(cutoff_unix_s, 2).size(), 2u);
  EXPECT_TRUE(storage_->unheld_open_sessions_changed_before(1766541234.0, 10).empty());  // none changed before
}

TEST_P(StorageBackend, ALeaseLivesAsLongAsItsNode) {
  // A node renews one row, its own: every lease naming it expires and lives on with it.
  ASSERT_EQ(write_session("s1"), "");
  ASSERT_EQ(write_session("s2"), "");
  std::string error;
  ASSERT_TRUE(storage_->register_node("a", error)) << error;
  ASSERT_TRUE(storage_->register_node("b", error)) << error;
  ASSERT_TRUE(storage_->acquire_lease("s1", "a", 0.3).acquired);
  ASSERT_TRUE(storage_->acquire_lease("s2", "a", 0.3).acquired);
  std::this_thread::sleep_for(400ms);  // the node's expiry has passed: both leases with it
  const double passed_unix_s =
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  EXPECT_EQ(storage_->lease("s1")->expires_unix_s, storage_->lease("s2")->expires_unix_s);  // one expiry, the node's
  EXPECT_LT(storage_->lease("s1")->expires_unix_s, passed_unix_s);
  EXPECT_EQ(storage_->renew_leases("a", 30.0), 2);  // both live again: nobody took them
  const double now_unix_s = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  EXPECT_NEAR(storage_->lease("s1")->expires_unix_s, now_unix_s + 30.0, 5.0);
  EXPECT_NEAR(storage_->lease("s2")->expires_unix_s, now_unix_s + 30.0, 5.0);
  EXPECT_FALSE(storage_->acquire_lease("s1", "b", 30.0).acquired);
  EXPECT_FALSE(storage_->acquire_lease("s2", "b", 30.0).acquired);
  EXPECT_EQ(storage_->renew_leases("a", 0.2), 2);
  std::this_thread::sleep_for(300ms);
  EXPECT_TRUE(storage_->acquire_lease("s1", "b", 30.0).acquired);  // expired with its node
  EXPECT_EQ(storage_->renew_leases("a", 30.0), 1);                 // s2 only
  EXPECT_EQ(storage_->lease("s1")->node_id, "b");
  EXPECT_FALSE(storage_->acquire_lease("s2", "b", 30.0).acquired);
}

TEST_P(StorageBackend, AGoneHolderNodeFreesItsLeases) {
  ASSERT_EQ(write_session("s"), "");
  auto other = open();
  ASSERT_TRUE(other);
  std::string error;
  ASSERT_TRUE(other->register_node("first", error)) << error;
  ASSERT_TRUE(storage_->register_node("second", error)) << error;
  ASSERT_TRUE(other->acquire_lease("s", "first", 300.0).acquired);
  EXPECT_FALSE(storage_->acquire_lease("s", "second", 300.0).acquired);
  other.reset();  // its node is gone (PostgreSQL: its advisory lock's connection closed)
  LeaseResult r;
  for (int i = 0; i < 100 && !r.acquired; ++i) {  // PostgreSQL: once the server has ended that connection
    r = storage_->acquire_lease("s", "second", 300.0);
    if (!r.acquired) std::this_thread::sleep_for(100ms);
  }
  EXPECT_TRUE(r.acquired);
  EXPECT_EQ(r.lease.token, 2);
}

TEST_P(StorageBackend, TakeoversOfAGoneNodesSessionsRunSideBySide) {
  // After a node dies, the survivors take its sessions from many threads at once; each first try
  // succeeds (PostgreSQL: one takeover's probe of the dead node's lock does not refuse another's).
  constexpr int kSessions = 240, kThreads = 8;
  WriteBatch b;
  for (int i = 0; i <= kSessions; ++i) b.insert_sessions.push_back(session("s" + std::to_string(i)));
  ASSERT_EQ(storage_->write(std::move(b)), "");
  auto other = open();
  ASSERT_TRUE(other);
  std::string error;
  ASSERT_TRUE(other->register_node("first", error)) << error;
  ASSERT_TRUE(storage_->register_node("second", error)) << error;
  for (int i = 0; i <= kSessions; ++i)
    ASSERT_TRUE(other->acquire_lease("s" + std::to_string(i), "first", 300.0).acquired);
  other.reset();
  bool gone = false;  // s0: once the server has ended the first node's connection
  for (int i = 0; i < 100 && !gone; ++i) {
    gone = storage_->acquire_lease("s0", "second", 300.0).acquired;
    if (!gone) std::this_thread::sleep_for(100ms);
  }
  ASSERT_TRUE(gone);
  std::atomic<int> next{1}, refused{0};
  std::vector<std::thread> takers;
  for (int t = 0; t < kThreads; ++t)
    takers.emplace_back([&] {
      for (int i; (i = next++) <= kSessions;)
        if (!storage_->acquire_lease("s" + std::to_string(i), "second", 300.0).acquired) ++refused;
    });
  for (auto& t : takers) t.join();
  EXPECT_EQ(refused.load(), 0) << "of " << kSessions << " takeovers from " << kThreads << " threads";
  for (int i = 1; i <= kSessions; ++i) {
    const auto lease = storage_->lease("s" + std::to_string(i));
    ASSERT_TRUE(lease);
    EXPECT_EQ(lease->node_id, "second");
    EXPECT_EQ(lease->token, 2);
  }
}

TEST_P(StorageBackend, FencesRefuseStaleTokensAndExpiredLeases) {
  ASSERT_EQ(write_session("s"), "");
  std::string error;
  ASSERT_TRUE(storage_->register_node("a", error)) << error;
  ASSERT_TRUE(storage_->register_node("b", error)) << error;
  const LeaseResult a = storage_->acquire_lease("s", "a", 0.5);
  ASSERT_TRUE(a.acquired);
  auto fenced = [&](const std::string& node, std::int64_t token, std::int64_t n) {
    WriteBatch b;
    b.fences.push_back({"s", node, token});
    b.insert_epochs.emplace_back("s", epoch(n, n));
    return storage_->write(std::move(b));
  };
  EXPECT_EQ(fenced("a", a.lease.token, 1), "");
  EXPECT_EQ(fenced("a", a.lease.token + 1, 2), kFenceLost);  // not its token
  EXPECT_EQ(fenced("b", a.lease.token, 2), kFenceLost);      // not its lease
  std::this_thread::sleep_for(700ms);
  EXPECT_EQ(fenced("a", a.lease.token, 2), kFenceLost);  // expired, by the database's clock
  const LeaseResult b = storage_->acquire_lease("s", "b", 30.0);
  ASSERT_TRUE(b.acquired);
  EXPECT_EQ(fenced("a", a.lease.token, 2), kFenceLost);  // taken over: the old holder's commit is refused
  EXPECT_EQ(fenced("b", b.lease.token, 2), "");
  auto stored = storage_->epochs("s", 0, std::nullopt, std::nullopt, 10);
  ASSERT_EQ(stored.size(), 2u);  // nothing of a refused batch was written
  EXPECT_EQ(stored[1].n, 2);
  EXPECT_EQ(storage_->epoch_by_seq("s", 2)->n, 2);
}

TEST_P(StorageBackend, ATakeoverAndAFencedCommitAreOrdered) {
  // Many commits of one holder race with a takeover: every commit that succeeded came before the
  // takeover (its epoch stored), every one after it is refused, and none is lost or doubled.
  ASSERT_EQ(write_session("s"), "");
  std::string error;
  ASSERT_TRUE(storage_->register_node("a", error)) << error;
  ASSERT_TRUE(storage_->register_node("b", error)) << error;
  const LeaseResult a = storage_->acquire_lease("s", "a", 0.3);
  ASSERT_TRUE(a.acquired);
  std::atomic<int> acknowledged{0}, refused{0};
  std::thread writer([&] {
    for (int n = 1; n <= 400; ++n) {
      WriteBatch b;
      b.fences.push_back({"s", "a", a.lease.token});
      b.insert_epochs.emplace_back("s", epoch(n, n));
      const std::string r = storage_->write(std::move(b));
      if (r.empty()) {
        ++acknowledged;
      } else {
        EXPECT_EQ(r, kFenceLost);
        ++refused;
        break;
      }
    }
  });
  LeaseResult b;
  for (int i = 0; i < 400 && !b.acquired; ++i) {
    b = storage_->acquire_lease("s", "b", 30.0);
    std::this_thread::sleep_for(5ms);
  }
  writer.join();
  ASSERT_TRUE(b.acquired);
  EXPECT_EQ(refused.load() + acknowledged.load() > 0, true);
  const auto stored = storage_->epochs("s", 0, std::nullopt, std::nullopt, 1000);
  EXPECT_EQ(static_cast<int>(stored.size()), acknowledged.load());
}

TEST_P(StorageBackend, NotificationsAfterCommitOnly) {
  std::mutex mutex;
  std::vector<std::pair<std::string, std::string>> got;
  storage_->set_notification_handler({"keys", "rules"}, [&](const std::string& c, const std::string& p) {
    std::lock_guard lock(mutex);
    got.emplace_back(c, p);
  });
  std::unique_ptr<Storage> other;
  if (pg()) other = open();  // PostgreSQL: another node's commits are heard too
  ASSERT_EQ(write_session("s"), "");
  WriteBatch failing;  // rolled back: its message is never sent
  failing.insert_sessions.push_back(session("s"));
  failing.notify.emplace_back("keys", "from a rollback");
  EXPECT_NE(storage_->write(std::move(failing)), "");
  WriteBatch ok;
  ok.notify.emplace_back("keys", "revoked k1");
  ok.notify.emplace_back("elsewhere", "not listened to");
  ASSERT_EQ(storage_->write(std::move(ok)), "");
  WriteBatch too_long;
  too_long.notify.emplace_back("keys", std::string(kMaxNotifyPayloadBytes + 1, 'x'));
  EXPECT_NE(storage_->write(std::move(too_long)), "");
  WriteBatch last;
  last.notify.emplace_back("rules", "activated v2");
  ASSERT_EQ((other ? other : storage_)->write(std::move(last)), "");
  std::vector<std::pair<std::string, std::string>> want = {{"keys", "revoked k1"}, {"rules", "activated v2"}};
  for (int i = 0; i < 100; ++i) {
    {
      std::lock_guard lock(mutex);
      if (got.size() >= want.size()) break;
    }
    std::this_thread::sleep_for(50ms);
  }
  std::this_thread::sleep_for(200ms);
  std::lock_guard lock(mutex);
  EXPECT_EQ(got, want);
}

TEST_P(StorageBackend, DeletingASessionDeletesItsLeaseAndCheckpoint) {
  ASSERT_EQ(write_session("s1"), "");
  ASSERT_EQ(write_session("s2", "erased"), "");
  std::string error;
  ASSERT_TRUE(storage_->register_node("a", error)) << error;
  ASSERT_TRUE(storage_->acquire_lease("s1", "a", 30.0).acquired);
  ASSERT_TRUE(storage_->acquire_lease("s2", "a", 30.0).acquired);
  if (pg()) {
    WriteBatch c;
    c.put_checkpoints.push_back({"s1", 1, 1, "x", 1.0});
    c.put_checkpoints.push_back({"s2", 1, 1, "y", 1.0});
    ASSERT_EQ(storage_->write(std::move(c)), "");
  }
  WriteBatch d;
  d.delete_sessions.push_back("s1");
  d.erase_users.push_back({"erased", nullptr});
  ASSERT_EQ(storage_->write(std::move(d)), "");
  EXPECT_FALSE(storage_->lease("s1"));
  EXPECT_FALSE(storage_->lease("s2"));
  EXPECT_FALSE(storage_->checkpoint("s1"));
  EXPECT_FALSE(storage_->checkpoint("s2"));
  EXPECT_EQ(storage_->renew_leases("a", 30.0), 0);
}

TEST_P(StorageBackend, CheckpointsReplaceTheSessionsLast) {
  ASSERT_EQ(write_session("s"), "");
  std::string state(300000, '\0');
  for (std::size_t i = 0; i < state.size(); ++i) state[i] = static_cast<char>(i * 131 % 256);
  WriteBatch b;
  b.put_checkpoints.push_back({"s", 10, 3, state, 1766541234.125});
  ASSERT_EQ(storage_->write(std::move(b)), "");
  auto c = storage_->checkpoint("s");
  ASSERT_TRUE(c);
  EXPECT_EQ(c->after_n, 10);
  EXPECT_EQ(c->format_version, 3);
  EXPECT_EQ(c->state, state);  // binary, every byte value
  EXPECT_EQ(c->created_unix_s, 1766541234.125);
  WriteBatch later;
  later.put_checkpoints.push_back({"s", 20, 3, "later", 2.0});
  ASSERT_EQ(storage_->write(std::move(later)), "");
  EXPECT_EQ(storage_->checkpoint("s")->after_n, 20);
  EXPECT_EQ(storage_->checkpoint("s")->state, "later");
  EXPECT_FALSE(storage_->checkpoint("other"));
}

TEST_P(StorageBackend, RebuildReadsAreTheFourReadsAtOnce) {
  // What a takeover reads: the record, the checkpoint, the rule switches and the epochs after the
  // checkpoint (a page of them), equal to the four reads one by one.
  ASSERT_EQ(write_session("s"), "");
  ASSERT_EQ(write_session("plain"), "");
  WriteBatch b;
  for (int n = 1; n <= 7; ++n) b.insert_epochs.emplace_back("s", epoch(n, n - 1));
  for (int n = 1; n <= 3; ++n) b.insert_epochs.emplace_back("plain", epoch(n, n - 1));
  b.insert_rule_bases.push_back(RuleBaseRecord{"v1", "clips", "[]", "[]", "config", "/rules", 1.0});
  b.insert_rule_switches.push_back(RuleSwitchRecord{"s", 1, "v1"});
  b.insert_rule_switches.push_back(RuleSwitchRecord{"s", 6, "v1"});
  b.put_checkpoints.push_back({"s", 4, 3, std::string("state\0bytes", 11), 1766541234.125});
  ASSERT_EQ(storage_->write(std::move(b)), "");
  for (int round = 0; round < 2; ++round) {  // PostgreSQL: prepared on the connection, then by name
    const SessionRebuildReads r = storage_->rebuild_reads("s", 2);
    ASSERT_TRUE(r.ok);
    ASSERT_TRUE(r.record);
    EXPECT_EQ(r.record->epochs, storage_->session("s")->epochs);
    EXPECT_EQ(r.record->setup_json, "{\"origin\":{}}");
    ASSERT_TRUE(r.checkpoint);
    EXPECT_EQ(r.checkpoint->after_n, 4);
    EXPECT_EQ(r.checkpoint->state, std::string("state\0bytes", 11));
    ASSERT_EQ(r.switches.size(), 2u);
    EXPECT_EQ(r.switches[1].from_n, 6);
    ASSERT_EQ(r.epochs.size(), 2u);  // after the checkpoint, a page of 2
    EXPECT_EQ(r.epochs[0].n, 5);
    EXPECT_EQ(r.epochs[1].n, 6);
    EXPECT_EQ(r.epochs[1].raw_json, storage_->epoch_inputs("s", 5, 1)[0].raw_json);
    EXPECT_EQ(r.epochs[1].seq, 5);
  }
  const SessionRebuildReads plain = storage_->rebuild_reads("plain", 100);  // no checkpoint: from the start
  ASSERT_TRUE(plain.ok && plain.record);
  EXPECT_FALSE(plain.checkpoint);
  EXPECT_TRUE(plain.switches.empty());
  ASSERT_EQ(plain.epochs.size(), 3u);
  EXPECT_EQ(plain.epochs[0].n, 1);
  const SessionRebuildReads none = storage_->rebuild_reads("unknown", 100);
  EXPECT_TRUE(none.ok);
  EXPECT_FALSE(none.record);
  EXPECT_TRUE(none.epochs.empty());
}

INSTANTIATE_TEST_SUITE_P(Backends, StorageBackend, ::testing::Values("sqlite", "postgresql"),
                         [](const auto& info) { return info.param; });

// PostgreSQL only: a node id is held by one live node; lost connections come back.
class PostgresOnly : public StorageBackend {};

TEST_P(PostgresOnly, ANodeIdIsHeldByOneLiveNode) {
  auto other = open();
  std::string error;
  ASSERT_TRUE(storage_->register_node("n1", error)) << error;
  EXPECT_FALSE(other->register_node("n1", error));
  EXPECT_NE(error.find("live node"), std::string::npos) << error;
  storage_.reset();
  bool registered = false;
  for (int i = 0; i < 100 && !registered; ++i) {  // once the server has ended the closed connection
    registered = other->register_node("n1", error);
    if (!registered) std::this_thread::sleep_for(100ms);
  }
  EXPECT_TRUE(registered) << error;
}

TEST_P(PostgresOnly, LostConnectionsFailAWriteAndComeBack) {
  std::mutex mutex;
  std::vector<std::string> got;
  storage_->set_notification_handler({"c"}, [&](const std::string& c, const std::string& p) {
    std::lock_guard lock(mutex);
    got.push_back(c + ":" + p);
  });
  ASSERT_EQ(write_session("s"), "");
  // Every connection of this database is ended by the server (as by a restart or a failover).
  const std::string db = path_.substr(path_.rfind('/') + 1);
  ASSERT_EQ(test_psql(path_, "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity WHERE datname = '" + db +
                                 "' AND pid <> pg_backend_pid()"),
            "");
  const auto begun = std::chrono::steady_clock::now();
  WriteBatch first;
  first.insert_sessions.push_back(session("t"));
  const std::string r = storage_->write(std::move(first));  // fails (or lands on a new connection): never hangs
  EXPECT_LT(std::chrono::steady_clock::now() - begun, 15s);
  WriteBatch second;
  second.insert_sessions.push_back(session("u"));
  second.notify.emplace_back("c", "after");
  EXPECT_EQ(storage_->write(std::move(second)), "");
  EXPECT_TRUE(storage_->session("u"));  // reads come back too
  EXPECT_EQ(storage_->session("t").has_value(), r.empty());
  for (int i = 0; i < 100; ++i) {
    {
      std::lock_guard lock(mutex);
      if (std::find(got.begin(), got.end(), "c:after") != got.end()) break;
    }
    std::this_thread::sleep_for(50ms);
  }
  std::lock_guard lock(mutex);
  EXPECT_NE(std::find(got.begin(), got.end(), ":reconnected"), got.end());
}

/// The pids of the server processes that serve the database's other connections.
std::vector<int> backend_pids(const std::string& url) {
  const std::string db = url.substr(url.rfind('/') + 1);
  const std::string command = "psql -qAtX '" + url + "' -c \"SELECT pid FROM pg_stat_activity WHERE datname = '" + db +
                              "' AND pid <> pg_backend_pid()\"";
  std::vector<int> pids;
  if (FILE* p = ::popen(command.c_str(), "r")) {
    int pid = 0;
    while (std::fscanf(p, "%d", &pid) == 1) pids.push_back(pid);
    ::pclose(p);
  }
  return pids;
}

TEST_P(PostgresOnly, APausedServerFailsAWriteWithinItsTimeout) {
  std::string error;
  StorageOptions o{path_, false, 16};
  o.statement_timeout_s = 1.0;
  storage_.reset();
  storage_ = Storage::open(o, error);
  ASSERT_TRUE(storage_) << error;
  ASSERT_EQ(write_session("s"), "");
  const std::vector<int> pids = backend_pids(path_);
  ASSERT_FALSE(pids.empty());
  for (int pid : pids) ::kill(pid, SIGSTOP);  // paused, its connections open: only the client's timeout helps
  const auto begun = std::chrono::steady_clock::now();
  WriteBatch b;
  b.insert_sessions.push_back(session("t"));
  const std::string r = storage_->write(std::move(b));
  const auto waited = std::chrono::steady_clock::now() - begun;
  for (int pid : pids) ::kill(pid, SIGCONT);
  EXPECT_NE(r, "");
  EXPECT_NE(r.find("no answer"), std::string::npos) << r;
  EXPECT_LT(waited, 15s);
  WriteBatch after;  // a new connection
  after.insert_sessions.push_back(session("u"));
  EXPECT_EQ(storage_->write(std::move(after)), "");
  EXPECT_TRUE(storage_->session("u"));
}

TEST_P(PostgresOnly, ThePasswordIsMaskedInErrors) {
  std::string error;
  const std::string wrong = path_.substr(0, path_.rfind('@')) + "x@" + path_.substr(path_.rfind('@') + 1);
  const std::string password = wrong.substr(wrong.find(':', 13) + 1, wrong.rfind('@') - wrong.find(':', 13) - 1);
  EXPECT_FALSE(Storage::open({wrong, false, 16}, error));
  EXPECT_EQ(error.find(password), std::string::npos) << error;
  EXPECT_NE(error.find("password authentication failed"), std::string::npos) << error;
  EXPECT_NE(error.find("127.0.0.1"), std::string::npos) << error;  // named by host, port and database
}

INSTANTIATE_TEST_SUITE_P(Backends, PostgresOnly, ::testing::Values("postgresql"),
                         [](const auto& info) { return info.param; });

TEST(DatabasePath, PostgresqlUrlsSelectPostgresql) {
  EXPECT_TRUE(is_postgresql_url("postgresql://u:p@h/db"));
  EXPECT_TRUE(is_postgresql_url("postgres://h/db"));
  EXPECT_FALSE(is_postgresql_url("wikaf.db"));
  EXPECT_FALSE(is_postgresql_url("/data/postgresql://x"));
  EXPECT_FALSE(is_postgresql_url("file:postgresql://x"));
}

}  // namespace
}  // namespace wikaf::app
