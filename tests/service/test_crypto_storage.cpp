// Unit tests of the service's building blocks: SHA-256, keys, storage (migrations, group commit).
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/stat.h>

#include <atomic>
#include <filesystem>
#include <memory>
#include <mutex>
#include <thread>

#include "server/app/crypto.hpp"
#include "server/app/keys.hpp"
#include "server/store/storage.hpp"
#include "service_test_util.hpp"

namespace wikaf::app {
namespace {

TEST(Sha256, KnownVectors) {
  EXPECT_EQ(sha256_hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(sha256_hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  EXPECT_EQ(sha256_hex(std::string(1000000, 'a')), "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
  // Lengths around the padding boundary (55, 56, 63, 64 bytes) must not crash and must differ.
  EXPECT_NE(sha256_hex(std::string(55, 'x')), sha256_hex(std::string(56, 'x')));
  EXPECT_NE(sha256_hex(std::string(63, 'x')), sha256_hex(std::string(64, 'x')));
}

TEST(Crypto, ConstantTimeEqualAndRandom) {
  EXPECT_TRUE(constant_time_equal("abc", "abc"));
  EXPECT_FALSE(constant_time_equal("abc", "abd"));
  EXPECT_FALSE(constant_time_equal("abc", "abcd"));
  EXPECT_EQ(random_bytes(32).size(), 32u);
  EXPECT_NE(random_bytes(16), random_bytes(16));
}

/// An open session "s1" to hang epochs on.
SessionRecord session_s1() {
  SessionRecord r;
  r.id = "s1";
  r.user = "u";
  r.key_id = "k";
  r.device_profile = "paper-table1";
  r.motion_model = "causal";
  r.setup_json = "{}";
  return r;
}

TEST(Storage, MigratesAndReopens) {
  TempDir dir;
  std::string error;
  {
    auto s = Storage::open({dir.file("a.db"), true, 16}, error);
    ASSERT_TRUE(s) << error;
    EXPECT_EQ(s->schema_version(), embedded_migrations().back().version);
    EXPECT_TRUE(s->ping());
  }
  auto s = Storage::open({dir.file("a.db"), true, 16}, error);  // migrations are not applied twice
  ASSERT_TRUE(s) << error;
  EXPECT_EQ(s->schema_version(), embedded_migrations().back().version);
}

TEST(Storage, TheDatabaseAndItsWalAreReadableByTheOwnerOnly) {
  TempDir dir;
  std::string error;
  const auto mode = [](const std::string& path) {
    struct stat st {};
    return ::stat(path.c_str(), &st) == 0 ? static_cast<int>(st.st_mode & 0777) : -1;
  };
  {
    auto s = Storage::open({dir.file("p.db"), true, 16}, error);
    ASSERT_TRUE(s) << error;
    WriteBatch b;
    b.insert_keys.push_back(make_key("device", "ann", "").record);
    ASSERT_EQ(s->write(std::move(b)), "");
    EXPECT_EQ(mode(dir.file("p.db")), 0600);
    EXPECT_EQ(mode(dir.file("p.db-wal")), 0600);
    EXPECT_EQ(mode(dir.file("p.db-shm")), 0600);
  }
  // A database made readable to all before (by an older version, or cp) is made private again.
  ::chmod(dir.file("p.db").c_str(), 0644);
  auto s = Storage::open({dir.file("p.db"), true, 16}, error);
  ASSERT_TRUE(s) << error;
  EXPECT_EQ(mode(dir.file("p.db")), 0600);
}

TEST(Storage, EpochsKeepTheirRowsAcrossTheRowidMigration) {
  // Migration 0004 rebuilds the epochs table: rows written under 0003 must come back unchanged,
  // and the keys (session, n) and (session, seq) must still be enforced.
  TempDir dir;
  std::string error;
  const SessionRecord r = session_s1();
  std::vector<EpochRecord> written;
  {
    StorageOptions o{dir.file("m.db"), false, 16};
    o.migrate_to_version = 3;
    auto s = Storage::open(o, error);
    ASSERT_TRUE(s) << error;
    ASSERT_EQ(s->schema_version(), 3);
    WriteBatch b;
    b.insert_sessions.push_back(r);
    ASSERT_EQ(s->write(b), "");
  }
  {  // the epochs as rows of schema version 3 (the storage writes the columns of the newest one)
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(dir.file("m.db").c_str(), &db), SQLITE_OK);
    sqlite3_stmt* st = nullptr;
    ASSERT_EQ(sqlite3_prepare_v2(db,
                                 "INSERT INTO epochs (session_id, n, seq, t_s, raw_json, estimate_json, "
                                 "received_unix_s) VALUES ('s1', ?, ?, ?, ?, ?, ?)",
                                 -1, &st, nullptr),
              SQLITE_OK);
    for (int i = 1; i <= 30; ++i) {
      EpochRecord e;
      e.n = i;
      e.seq = i % 7 == 0 ? -1 : 100 + i;
      e.t_s = 0.5 * i;
      e.raw_json = "{\"t_s\":" + std::to_string(e.t_s) + ",\"pad\":\"" +
                   std::string(static_cast<std::size_t>(i) * 97, 'x') + "\"}";
      e.estimate_json = "{\"n\":" + std::to_string(i) + "}";
      e.received_unix_s = 1000.0 + i;
      sqlite3_bind_int64(st, 1, e.n);
      if (e.seq >= 0)
        sqlite3_bind_int64(st, 2, e.seq);
      else
        sqlite3_bind_null(st, 2);
      sqlite3_bind_double(st, 3, e.t_s);
      sqlite3_bind_text(st, 4, e.raw_json.c_str(), -1, SQLITE_TRANSIENT);
      sqlite3_bind_text(st, 5, e.estimate_json.c_str(), -1, SQLITE_TRANSIENT);
      sqlite3_bind_double(st, 6, e.received_unix_s);
      ASSERT_EQ(sqlite3_step(st), SQLITE_DONE) << sqlite3_errmsg(db);
      sqlite3_reset(st);
      written.push_back(e);
    }
    sqlite3_finalize(st);
    sqlite3_close(db);
  }
  auto s = Storage::open({dir.file("m.db"), false, 16}, error);
  ASSERT_TRUE(s) << error;
  EXPECT_EQ(s->schema_version(), embedded_migrations().back().version);
  const std::vector<EpochRecord> back = s->epochs("s1", 0, std::nullopt, std::nullopt, 1000);
  ASSERT_EQ(back.size(), written.size());
  for (std::size_t i = 0; i < back.size(); ++i) {
    EXPECT_EQ(back[i].n, written[i].n);
    EXPECT_EQ(back[i].seq, written[i].seq);
    EXPECT_EQ(back[i].t_s, written[i].t_s);
    EXPECT_EQ(back[i].raw_json, written[i].raw_json);
    EXPECT_EQ(back[i].estimate_json, written[i].estimate_json);
    EXPECT_EQ(back[i].received_unix_s, written[i].received_unix_s);
    EXPECT_EQ(back[i].content_sha256_hex, "") << "rows from before 0005 have no content hash";
  }
  EXPECT_TRUE(s->epoch_by_seq("s1", 101));
  WriteBatch dup_n, dup_seq;
  EpochRecord e = written[3];
  dup_n.insert_epochs.emplace_back("s1", e);
  EXPECT_NE(s->write(dup_n), "") << "(session, n) is still the key";
  e.n = 31;
  dup_seq.insert_epochs.emplace_back("s1", e);
  EXPECT_NE(s->write(dup_seq), "") << "(session, seq) is still unique";
}

TEST(Storage, TheSpaceReportCountsTheStoredEpochsAndTheirPages) {
  TempDir dir;
  std::string error;
  auto s = Storage::open({dir.file("space.db"), false, 16}, error);
  ASSERT_TRUE(s) << error;
  WriteBatch b;
  b.insert_sessions.push_back(session_s1());
  std::int64_t raw_bytes = 0, estimate_bytes = 0;
  for (int i = 1; i <= 200; ++i) {
    EpochRecord e;
    e.n = i;
    e.seq = i;
    e.t_s = i;
    e.raw_json = "{\"t_s\":" + std::to_string(i) + ",\"pad\":\"" + std::string(500, 'r') + "\"}";
    e.estimate_json = "{\"n\":" + std::to_string(i) + ",\"pad\":\"" + std::string(300, 'e') + "\"}";
    raw_bytes += static_cast<std::int64_t>(e.raw_json.size());
    estimate_bytes += static_cast<std::int64_t>(e.estimate_json.size());
    b.insert_epochs.emplace_back("s1", e);
  }
  ASSERT_EQ(s->write(b), "");
  const SpaceReport r = s->space_report();
  EXPECT_EQ(r.epochs, 200);
  // As stored: compressed, and these repetitive texts shrink a lot.
  EXPECT_GT(r.raw_json_bytes, 0);
  EXPECT_LT(r.raw_json_bytes, raw_bytes / 4);
  EXPECT_GT(r.estimate_json_bytes, 0);
  EXPECT_LT(r.estimate_json_bytes, estimate_bytes / 4);
  ASSERT_FALSE(r.objects.empty());
  EXPECT_EQ(r.objects.front().name, "epochs") << "the largest object";
  EXPECT_GE(r.objects.front().bytes, r.raw_json_bytes + r.estimate_json_bytes);
  std::int64_t pages = 0;
  for (const auto& o : r.objects) pages += o.bytes;
  EXPECT_LE(pages, r.file_bytes);
  EXPECT_GT(r.file_bytes, 0);
}

TEST(Storage, EmbeddedMigrationsMatchTheSchemaFolder) {
  for (const std::string dialect : {"sqlite", "postgresql"}) {
    std::vector<std::string> files;
    for (const auto& e : std::filesystem::directory_iterator(std::string(WIKAF_MIGRATIONS_DIR) + "/" + dialect))
      if (e.path().extension() == ".sql") files.push_back(e.path().stem().string());
    std::sort(files.begin(), files.end());
    const auto& embedded = embedded_migrations(dialect);
    ASSERT_EQ(files.size(), embedded.size()) << dialect;
    for (std::size_t i = 0; i < files.size(); ++i) {
      EXPECT_EQ(files[i], embedded[i].name) << dialect;
      if (i > 0) {
        EXPECT_GT(embedded[i].version, embedded[i - 1].version) << dialect;
      }
    }
  }
  // Both dialects have every version, numbered 0001, 0002, ..., with the same names.
  const auto& pg = embedded_migrations("postgresql");
  ASSERT_EQ(embedded_migrations("sqlite").size(), pg.size());
  for (std::size_t i = 0; i < pg.size(); ++i)
    EXPECT_EQ(pg[i].version, static_cast<int>(i + 1)) << "migrations are numbered 0001, 0002, ...";
  for (const Migration& m : embedded_migrations("sqlite"))
    EXPECT_TRUE(
        std::any_of(pg.begin(), pg.end(),
                    [&](const Migration& p) { return p.version == m.version && std::string(p.name) == m.name; }))
        << m.name << " has no PostgreSQL dialect";
  EXPECT_TRUE(embedded_migrations("mysql").empty());
  for (const auto& e : std::filesystem::directory_iterator(WIKAF_MIGRATIONS_DIR))  // none outside a dialect
    EXPECT_NE(e.path().extension(), ".sql") << e.path() << ": migrations live in sqlite/ and postgresql/";
}

TEST(Storage, GroupCommitsConcurrentWritersAtomically) {
  TempDir dir;
  std::string error;
  auto s = Storage::open({dir.file("g.db"), false, 256}, error);
  ASSERT_TRUE(s) << error;
  const SessionRecord r = session_s1();
  WriteBatch b;
  b.insert_sessions.push_back(r);
  ASSERT_EQ(s->write(b), "");
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] {
      for (int i = 0; i < 50; ++i) {
        WriteBatch w;
        EpochRecord e;
        e.n = t * 1000 + i + 1;
        e.seq = e.n;
        e.t_s = e.n;
        e.raw_json = "{}";
        e.estimate_json = "{}";
        w.insert_epochs.emplace_back("s1", e);
        EXPECT_EQ(s->write(w), "");
      }
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(s->epochs("s1", 0, std::nullopt, std::nullopt, 1000).size(), 200u);
  EXPECT_LE(s->writer_stats().commits, 201u);
  // A failing batch (duplicate key) rolls back entirely and does not affect its group.
  WriteBatch bad;
  EpochRecord e;
  e.n = 9999;
  e.seq = 9999;
  e.raw_json = e.estimate_json = "{}";
  bad.insert_epochs.emplace_back("s1", e);
  e.n = 1;  // exists
  bad.insert_epochs.emplace_back("s1", e);
  EXPECT_NE(s->write(bad), "");
  EXPECT_FALSE(s->epoch_by_seq("s1", 9999));
}

TEST(Keys, VerifiedAndRevocable) {
  TempDir dir;
  std::string error;
  auto s = Storage::open({dir.file("k.db"), false, 16}, error);
  ASSERT_TRUE(s) << error;
  const std::string boot = ensure_bootstrap_admin(*s, "", error);
  ASSERT_EQ(error, "");
  ASSERT_EQ(boot.size(), 3u + 12u + 1u + 64u) << boot;
  EXPECT_EQ(ensure_bootstrap_admin(*s, "", error), "") << "printed once only";
  auto p = verify_key(*s, boot);
  ASSERT_TRUE(p);
  EXPECT_EQ(p->role, "admin");
  EXPECT_FALSE(verify_key(*s, boot + "x"));
  for (const KeyRecord& k : s->keys()) EXPECT_EQ(k.hash_hex.find(boot), std::string::npos);
  WriteBatch b;
  b.revoke_keys.push_back({p->key_id, 1.0});
  ASSERT_EQ(s->write(b), "");
  EXPECT_FALSE(verify_key(*s, boot));
}

/// Stores a key record and returns "" or the storage's error.
std::string store_key(Storage& s, const KeyRecord& r) {
  WriteBatch b;
  b.insert_keys.push_back(r);
  return s.write(std::move(b));
}

/// A key record as make_key wrote it before key ids: "wk_" + 64 hex digits, any "k_" id.
KeyRecord old_format_record(const std::string& secret, const std::string& id) {
  KeyRecord r;
  r.id = id;
  r.hash_hex = sha256_hex(secret);
  r.role = "device";
  r.user = "old";
  r.created_unix_s = 1.0;
  return r;
}

TEST(Keys, NewKeysCarryTheirRecordId) {
  const NewKey k = make_key("device", "u", "");
  ASSERT_EQ(k.secret.rfind("wk_", 0), 0u) << k.secret;
  EXPECT_EQ(key_id_of(k.secret), k.record.id);
  EXPECT_EQ(k.record.id.size(), 2u + 12u);
  EXPECT_NE(make_key("device", "u", "").record.id, k.record.id);
  EXPECT_FALSE(key_id_of("wk_" + std::string(64, 'a'))) << "the form before key ids";
  EXPECT_FALSE(key_id_of("wk_test_admin_key_0123456789abcdef"));
  EXPECT_FALSE(key_id_of("wk_0123456789AB_" + std::string(64, 'a'))) << "upper-case id";
  EXPECT_FALSE(key_id_of(k.secret + "0")) << "longer secret";
  EXPECT_FALSE(key_id_of(""));
}

TEST(Keys, ANewKeyIsAcceptedAndOneWithAChangedSecretIsRefused) {
  TempDir dir;
  std::string error;
  auto s = Storage::open({dir.file("k.db"), false, 16}, error);
  ASSERT_TRUE(s) << error;
  const NewKey k = make_key("operator", "op", "");
  ASSERT_EQ(store_key(*s, k.record), "");
  auto p = verify_key(*s, k.secret);
  ASSERT_TRUE(p);
  EXPECT_EQ(p->key_id, k.record.id);
  EXPECT_EQ(p->role, "operator");
  for (const std::size_t at : {k.secret.size() - 1, k.secret.size() - 64}) {  // the secret's last and first digit
    std::string changed = k.secret;
    changed[at] = changed[at] == '0' ? '1' : '0';
    ASSERT_EQ(key_id_of(changed), k.record.id) << "same id, other secret";
    EXPECT_FALSE(verify_key(*s, changed)) << changed;
  }
  // Another stored key's secret under this key's id: the id exists, the hash differs.
  const NewKey other = make_key("admin", "root", "");
  ASSERT_EQ(store_key(*s, other.record), "");
  ASSERT_TRUE(verify_key(*s, other.secret));
  const std::string mixed = k.secret.substr(0, 3 + 12 + 1) + other.secret.substr(3 + 12 + 1);
  EXPECT_FALSE(verify_key(*s, mixed)) << "a stored secret under another key's id";
  EXPECT_TRUE(verify_key(*s, k.secret)) << "the refusals cached nothing";
  WriteBatch b;
  b.revoke_keys.push_back({k.record.id, 1.0});
  ASSERT_EQ(s->write(b), "");
  EXPECT_FALSE(verify_key(*s, k.secret));
  EXPECT_TRUE(verify_key(*s, other.secret));
}

TEST(Keys, AKeyWhoseIdExistsButWhoseHashDiffersIsRefused) {
  TempDir dir;
  std::string error;
  auto s = Storage::open({dir.file("k.db"), false, 16}, error);
  ASSERT_TRUE(s) << error;
  const std::string presented = "wk_00112233aabb_" + std::string(64, 'c');
  KeyRecord r = old_format_record(presented, "k_00112233aabb");
  r.hash_hex = sha256_hex(presented + "x");
  ASSERT_EQ(store_key(*s, r), "");
  EXPECT_FALSE(verify_key(*s, presented));
  r.id = "k_99112233aabb";  // the same key under another id: found by id no longer, by hash
  r.hash_hex = sha256_hex(presented);
  ASSERT_EQ(store_key(*s, r), "");
  EXPECT_FALSE(verify_key(*s, presented)) << "its id's record decides, not a hash match elsewhere";
}

TEST(Keys, KeysIssuedBeforeKeyIdsAndAnArbitraryAdminKeyKeepWorking) {
  TempDir dir;
  std::string error;
  auto s = Storage::open({dir.file("k.db"), false, 16}, error);
  ASSERT_TRUE(s) << error;
  const std::string old_key = "wk_" + to_hex(random_bytes(32));
  ASSERT_EQ(store_key(*s, old_format_record(old_key, "k_" + to_hex(random_bytes(6)))), "");
  auto p = verify_key(*s, old_key);
  ASSERT_TRUE(p);
  EXPECT_EQ(p->user, "old");
  std::string changed = old_key;
  changed.back() = changed.back() == '0' ? '1' : '0';
  EXPECT_FALSE(verify_key(*s, changed));
  // WIKAF_ADMIN_KEY: any text, also one of the new form whose id is not stored.
  for (const std::string& env : {std::string("my own admin key"), "wk_abcdefabcdef_" + std::string(64, '7')}) {
    ASSERT_EQ(ensure_bootstrap_admin(*s, env, error), "");
    ASSERT_EQ(error, "");
    auto admin = verify_key(*s, env);
    ASSERT_TRUE(admin) << env;
    EXPECT_EQ(admin->role, "admin");
    EXPECT_FALSE(verify_key(*s, env + "x"));
  }
  WriteBatch b;
  b.revoke_keys.push_back({p->key_id, 1.0});
  ASSERT_EQ(s->write(b), "");
  EXPECT_FALSE(verify_key(*s, old_key)) << "revoked";
}

TEST(Keys, NoCheckAcceptsAKeyAfterItsRevocationReturned) {
  // Checks race with revocations: a check that starts after write() returned the revocation must
  // refuse the key, whatever the cache held or a check running across the commit put into it.
  TempDir dir;
  std::string error;
  auto s = Storage::open({dir.file("k.db"), false, 16}, error);
  ASSERT_TRUE(s) << error;
  std::atomic<bool> stop{false};
  std::atomic<long> late_accepts{0}, checks{0};
  struct Revoked {
    std::string secret;
    std::atomic<bool> returned{false};
  };
  std::vector<std::unique_ptr<Revoked>> keys;
  std::mutex keys_mutex;
  std::vector<std::thread> checkers;
  for (int t = 0; t < 3; ++t)
    checkers.emplace_back([&] {
      while (!stop) {
        std::vector<std::pair<std::string, bool>> now;
        {
          std::lock_guard lock(keys_mutex);  // the newest keys: where the race is
          for (std::size_t i = keys.size() > 2 ? keys.size() - 2 : 0; i < keys.size(); ++i)
            now.emplace_back(keys[i]->secret, keys[i]->returned.load());
        }
        for (const auto& [secret, revoked_before] : now) {
          const bool accepted = verify_key(*s, secret).has_value();
          ++checks;
          if (accepted && revoked_before) ++late_accepts;
        }
      }
    });
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(1500);
  for (int i = 0; std::chrono::steady_clock::now() < until; ++i) {
    const NewKey k = make_key("device", "u" + std::to_string(i), "");
    WriteBatch add;
    add.insert_keys.push_back(k.record);
    ASSERT_EQ(s->write(add), "");
    auto r = std::make_unique<Revoked>();
    r->secret = k.secret;
    Revoked* raw = r.get();
    {
      std::lock_guard lock(keys_mutex);
      keys.push_back(std::move(r));
    }
    std::this_thread::sleep_for(std::chrono::microseconds(200 + (i % 7) * 100));  // checked, cached
    WriteBatch revoke;
    revoke.revoke_keys.push_back({k.record.id, 1.0});
    ASSERT_EQ(s->write(revoke), "");
    raw->returned = true;
    // The next key's commit clears the cache too: leave the checkers time to hit a stale entry.
    std::this_thread::sleep_for(std::chrono::microseconds(300));
  }
  stop = true;
  for (auto& t : checkers) t.join();
  EXPECT_GT(checks.load(), 1000);
  EXPECT_EQ(late_accepts.load(), 0);
}

TEST(Keys, ARevocationByAnotherProcessTakesEffectWithinASecond) {
  // Keys are cached for a second (each request and WebSocket message checks its key); a revocation
  // written through another connection to the file, as `wikaf keys revoke` does while the service
  // runs, is seen once the cached entry is older than that.
  TempDir dir;
  std::string error;
  auto service = Storage::open({dir.file("k.db"), false, 16}, error);
  ASSERT_TRUE(service) << error;
  const std::string boot = ensure_bootstrap_admin(*service, "", error);
  ASSERT_TRUE(verify_key(*service, boot)) << "read and cached";
  auto other = Storage::open({dir.file("k.db"), false, 16}, error);
  ASSERT_TRUE(other) << error;
  WriteBatch b;
  b.revoke_keys.push_back({verify_key(*other, boot)->key_id, 1.0});
  ASSERT_EQ(other->write(b), "");
  EXPECT_FALSE(verify_key(*other, boot)) << "the writing side at once";
  std::this_thread::sleep_for(std::chrono::milliseconds(1100));
  EXPECT_FALSE(verify_key(*service, boot)) << "the other within the cache's second";
}

}  // namespace
}  // namespace wikaf::app
