// SQLite behind the Storage interface: the only file that includes sqlite3.h.
#include "server/store/storage.hpp"
#include "server/store/storage_common.hpp"
#include "server/store/text_compression.hpp"

#include <fcntl.h>
#include <sqlite3.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <condition_variable>
#include <deque>
#include <future>
#include <limits>
#include <map>
#include <mutex>
#include <thread>
#include <unordered_map>

namespace wikaf::app {
namespace {

/// Prepared statements kept for reuse, per connection and SQL text: preparing a statement costs
/// more than running the short queries that every request makes (its key, its session). A
/// statement is taken out while in use, so two threads never share one.
class StatementCache {
 public:
  sqlite3_stmt* take(sqlite3* db, const char* sql) {
    {
      std::lock_guard lock(mutex_);
      auto it = free_.find(Key{db, sql});
      if (it != free_.end()) {
        sqlite3_stmt* stmt = it->second;
        free_.erase(it);
        return stmt;
      }
    }
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v3(db, sql, -1, SQLITE_PREPARE_PERSISTENT, &stmt, nullptr) != SQLITE_OK) {
      sqlite3_finalize(stmt);
      return nullptr;
    }
    return stmt;
  }
  void give_back(sqlite3* db, sqlite3_stmt* stmt) {
    sqlite3_reset(stmt);
    sqlite3_clear_bindings(stmt);
    std::lock_guard lock(mutex_);
    if (!free_.emplace(Key{db, sqlite3_sql(stmt)}, stmt).second) sqlite3_finalize(stmt);  // one kept per text
  }
  /// Finalises the connection's statements; called before it closes.
  void forget(sqlite3* db) {
    std::lock_guard lock(mutex_);
    for (auto it = free_.begin(); it != free_.end();) {
      if (it->first.first == db) {
        sqlite3_finalize(it->second);
        it = free_.erase(it);
      } else {
        ++it;
      }
    }
  }

 private:
  using Key = std::pair<sqlite3*, std::string>;
  std::mutex mutex_;
  std::map<Key, sqlite3_stmt*> free_;
};

StatementCache& statement_cache() {
  static StatementCache cache;
  return cache;
}

/// A prepared statement (from the cache, returned to it when done) with typed binding.
class Statement {
 public:
  Statement(sqlite3* db, const char* sql) : db_(db), stmt_(statement_cache().take(db, sql)) {}
  ~Statement() {
    if (stmt_) statement_cache().give_back(db_, stmt_);
  }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  bool ok() const { return stmt_ != nullptr; }
  const char* error() const { return sqlite3_errmsg(db_); }
  Statement& bind(int i, const std::string& s) {
    sqlite3_bind_text(stmt_, i, s.data(), static_cast<int>(s.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Statement& bind(int i, std::int64_t v) {
    sqlite3_bind_int64(stmt_, i, v);
    return *this;
  }
  Statement& bind(int i, int v) { return bind(i, static_cast<std::int64_t>(v)); }
  Statement& bind(int i, double v) {
    sqlite3_bind_double(stmt_, i, v);
    return *this;
  }
  Statement& bind(int i, std::optional<double> v) {
    if (v) return bind(i, *v);
    sqlite3_bind_null(stmt_, i);
    return *this;
  }
  Statement& bind_blob(int i, const std::string& bytes) {
    sqlite3_bind_blob(stmt_, i, bytes.data(), static_cast<int>(bytes.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Statement& bind_null(int i) {
    sqlite3_bind_null(stmt_, i);
    return *this;
  }
  /// SQLITE_ROW, SQLITE_DONE or an error code.
  int step() { return sqlite3_step(stmt_); }
  void reset() {
    sqlite3_reset(stmt_);
    sqlite3_clear_bindings(stmt_);
  }
  std::string text(int col) const {
    const unsigned char* p = sqlite3_column_text(stmt_, col);
    return p ? std::string(reinterpret_cast<const char*>(p), static_cast<std::size_t>(sqlite3_column_bytes(stmt_, col)))
             : std::string();
  }
  std::int64_t integer(int col) const { return sqlite3_column_int64(stmt_, col); }
  double real(int col) const { return sqlite3_column_double(stmt_, col); }
  bool null(int col) const { return sqlite3_column_type(stmt_, col) == SQLITE_NULL; }
  bool is_blob(int col) const { return sqlite3_column_type(stmt_, col) == SQLITE_BLOB; }
  std::string_view blob(int col) const {
    const void* p = sqlite3_column_blob(stmt_, col);
    return p ? std::string_view(static_cast<const char*>(p), static_cast<std::size_t>(sqlite3_column_bytes(stmt_, col)))
             : std::string_view();
  }
  std::optional<double> opt_real(int col) const { return null(col) ? std::nullopt : std::optional<double>(real(col)); }

 private:
  sqlite3* db_;
  sqlite3_stmt* stmt_ = nullptr;
};

bool exec(sqlite3* db, const std::string& sql, std::string& error) {
  char* msg = nullptr;
  if (sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &msg) != SQLITE_OK) {
    error = msg ? msg : sqlite3_errmsg(db);
    sqlite3_free(msg);
    return false;
  }
  return true;
}

/// The database file exists and is readable by its owner only (0600), before SQLite opens it: SQLite
/// gives its -wal and -shm files the database file's mode, and the file holds every key's hash and
/// every track. An existing file (and its -wal, -shm) with group or other bits loses them. Skipped
/// for ":memory:" and URI names.
bool make_private(const std::string& path, std::string& error) {
  if (path.empty() || path == ":memory:" || path.rfind("file:", 0) == 0) return true;
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (fd < 0) {
    error = "cannot open database '" + path + "': " + std::strerror(errno);
    return false;
  }
  struct stat st {};
  bool ok = ::fstat(fd, &st) == 0 && ((st.st_mode & 077) == 0 || ::fchmod(fd, st.st_mode & 0700) == 0);
  ::close(fd);
  for (const char* suffix : {"-wal", "-shm"}) {
    const std::string side = path + suffix;
    if (::stat(side.c_str(), &st) == 0 && (st.st_mode & 077) != 0)
      ok = ::chmod(side.c_str(), st.st_mode & 0700) == 0 && ok;
  }
  if (!ok) error = "cannot make database '" + path + "' private (mode 0600): " + std::strerror(errno);
  return ok;
}

sqlite3* open_connection(const std::string& path, bool full, std::string& error) {
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX, nullptr) !=
      SQLITE_OK) {
    error = "cannot open database '" + path + "': " + (db ? sqlite3_errmsg(db) : "out of memory");
    sqlite3_close(db);
    return nullptr;
  }
  sqlite3_busy_timeout(db, 5000);
  if (!exec(db,
            std::string("PRAGMA journal_mode=WAL; PRAGMA foreign_keys=ON; PRAGMA synchronous=") +
                (full ? "FULL" : "NORMAL") + ";",
            error)) {
    error = "database '" + path + "': " + error;
    sqlite3_close(db);
    return nullptr;
  }
  return db;
}

constexpr const char* kSessionColumns =
    "id, user_name, key_id, device_profile, motion_model, setup_json, state, close_reason, created_unix_s, "
    "updated_unix_s, closed_unix_s, epochs, last_seq, last_t_s, org";

SessionRecord read_session(const Statement& s) {
  SessionRecord r;
  r.id = s.text(0);
  r.user = s.text(1);
  r.key_id = s.text(2);
  r.device_profile = s.text(3);
  r.motion_model = s.text(4);
  r.setup_json = s.text(5);
  r.state = s.text(6);
  r.close_reason = s.text(7);
  r.created_unix_s = s.real(8);
  r.updated_unix_s = s.real(9);
  r.closed_unix_s = s.opt_real(10);
  r.epochs = s.integer(11);
  r.last_seq = s.integer(12);
  r.last_t_s = s.opt_real(13);
  r.org = s.text(14);
  return r;
}

constexpr const char* kEpochColumns = "n, seq, t_s, raw_json, estimate_json, received_unix_s, content_sha256, NULL";
/// For a replay: without the estimate (read as ""), with the prefilter's decisions.
constexpr const char* kEpochInputColumns = "n, seq, t_s, raw_json, NULL, received_unix_s, content_sha256, decisions";
/// The same for a database kept before migration 0012 (the tests of earlier migrations).
constexpr const char* kEpochInputColumnsBefore12 = "n, seq, t_s, raw_json, NULL, received_unix_s, content_sha256, NULL";
/// The migration that gives epochs their prefilter decisions (column decisions).
constexpr int kDecisionsMigration = 12;

/// A stored text: a blob is compressed (text_compression), a text is as written before compression.
/// A blob that does not decompress (a damaged database) reads as `damaged`: the raw epoch then no
/// longer decodes (replay names the epoch), and the estimate is JSON null.
std::string stored_text(const Statement& s, int col, const char* damaged) {
  if (!s.is_blob(col)) return s.text(col);
  std::string out, error;
  if (!decompress_text(s.blob(col), out, error)) return damaged;
  return out;
}

EpochRecord read_epoch(const Statement& s) {
  EpochRecord e;
  e.n = s.integer(0);
  e.seq = s.null(1) ? -1 : s.integer(1);
  e.t_s = s.real(2);
  e.raw_json = stored_text(s, 3, "");
  e.estimate_json = s.null(4) ? std::string() : stored_text(s, 4, "null");
  e.received_unix_s = s.real(5);
  e.content_sha256_hex = s.null(6) ? std::string() : s.text(6);
  if (s.is_blob(7)) e.decisions = s.blob(7);
  return e;
}

constexpr const char* kKeyColumns = "id, hash_hex, role, user_name, label, created_unix_s, revoked_unix_s, org";

KeyRecord read_key(const Statement& s) {
  KeyRecord k;
  k.id = s.text(0);
  k.hash_hex = s.text(1);
  k.role = s.text(2);
  k.user = s.text(3);
  k.label = s.text(4);
  k.created_unix_s = s.real(5);
  k.revoked_unix_s = s.opt_real(6);
  k.org = s.text(7);
  return k;
}

constexpr const char* kCharacteristicColumns =
    "id, building_id, campaign_id, model, has_offset, coefficients_json, covariance_json, t_values_json, t_critical, "
    "residual_rms_hpa, sigma0_hpa, degrees_of_freedom, readings, levels, reference_height_m, reference_pressure_hpa, "
    "created_unix_s, active";

CharacteristicRecord read_characteristic(const Statement& s) {
  CharacteristicRecord c;
  c.id = s.text(0);
  c.building_id = s.text(1);
  c.campaign_id = s.text(2);
  c.model = s.text(3);
  c.has_offset = s.integer(4) != 0;
  c.coefficients_json = s.text(5);
  c.covariance_json = s.text(6);
  c.t_values_json = s.text(7);
  c.t_critical = s.real(8);
  c.residual_rms_hpa = s.real(9);
  c.sigma0_hpa = s.real(10);
  c.degrees_of_freedom = static_cast<int>(s.integer(11));
  c.readings = static_cast<int>(s.integer(12));
  c.levels = static_cast<int>(s.integer(13));
  c.reference_height_m = s.real(14);
  c.reference_pressure_hpa = s.real(15);
  c.created_unix_s = s.real(16);
  c.active = s.integer(17) != 0;
  return c;
}

/// The levels of a building, by ordinal.
std::vector<LevelRecord> read_levels(sqlite3* db, const std::string& building_id) {
  Statement s(db, "SELECT ordinal, name, height_m FROM levels WHERE building_id = ? ORDER BY ordinal");
  s.bind(1, building_id);
  std::vector<LevelRecord> out;
  while (s.step() == SQLITE_ROW) out.push_back(LevelRecord{static_cast<int>(s.integer(0)), s.text(1), s.real(2)});
  return out;
}

/// The database's clock, seconds since 1970 (the leases' clock).
constexpr const char* kNowSql = "((julianday('now') - 2440587.5) * 86400.0)";

/// The migration that gives keys, buildings and sessions their organisation (column org).
constexpr int kOrgMigration = 6;

struct SqliteImpl {
  StorageOptions options;
  /// Whether the schema has the org columns: false only for a database kept before migration 0006
  /// (StorageOptions::migrate_to_version, the tests of earlier migrations), whose rows are written
  /// without it and become the default organisation's when 0006 runs.
  bool org_columns = true;
  bool pairing_codes_table = true;  ///< false only in tests stopped before migration 0007
  bool checkpoints_table = true;    ///< false only in tests stopped before migration 0008
  bool decisions_column = true;     ///< false only in tests stopped before migration 0012
  sqlite3* writer_db = nullptr;
  sqlite3* reader_db = nullptr;
  std::mutex reader_mutex;

  KeyCache key_cache;
  std::optional<KeyRecord> read_key_uncached(KeyCache::Column column, const std::string& value) {
    std::lock_guard lock(reader_mutex);
    const std::string sql = std::string("SELECT ") + kKeyColumns + " FROM api_keys WHERE " +
                            (column == KeyCache::Column::kId ? "id" : "hash_hex") + " = ?";
    Statement s(reader_db, sql.c_str());
    s.bind(1, value);
    if (s.step() == SQLITE_ROW) return read_key(s);
    return std::nullopt;
  }

  GroupCommitQueue queue;
  NotificationDispatcher notifications;
  std::vector<std::string> registered_nodes;  ///< by this Storage: their rows go when it closes

  /// Runs a statement that returns no rows on the writer's connection; "" or the error.
  std::string run(const char* sql) {
    Statement st(writer_db, sql);  // prepared once, then from the statement cache
    if (!st.ok()) return sqlite3_errmsg(writer_db);
    const int rc = st.step();
    return rc == SQLITE_DONE || rc == SQLITE_ROW ? std::string() : std::string(sqlite3_errmsg(writer_db));
  }

  // Checkpoints run on their own connection and thread, off the commit path: the writer's WAL hook
  // asks for one when the WAL has grown by kCheckpointPages since the last; a commit never waits
  // for one. (Durability is the WAL's: a commit is on disk once its frames are, FULL or NORMAL.)
  static constexpr int kCheckpointPages = 1000;         // SQLite's own auto-checkpoint size
  static constexpr int kInlineCheckpointPages = 50000;  // the checkpointer falls behind: help it
  sqlite3* checkpoint_db = nullptr;
  std::mutex checkpoint_mutex;
  std::condition_variable checkpoint_cv;
  bool checkpoint_wanted = false, checkpoint_stopping = false;
  std::thread checkpointer;

  static int wal_hook(void* arg, sqlite3* db, const char* name, int pages) {
    auto* self = static_cast<SqliteImpl*>(arg);
    if (pages >= kInlineCheckpointPages) {
      sqlite3_wal_checkpoint_v2(db, name, SQLITE_CHECKPOINT_PASSIVE, nullptr, nullptr);
    } else if (pages >= kCheckpointPages) {
      {
        std::lock_guard lock(self->checkpoint_mutex);
        self->checkpoint_wanted = true;
      }
      self->checkpoint_cv.notify_one();
    }
    return SQLITE_OK;
  }

  void checkpoint_loop() {
    for (;;) {
      {
        std::unique_lock lock(checkpoint_mutex);
        checkpoint_cv.wait(lock, [&] { return checkpoint_stopping || checkpoint_wanted; });
        if (checkpoint_stopping) return;
        checkpoint_wanted = false;
      }
      sqlite3_wal_checkpoint_v2(checkpoint_db, nullptr, SQLITE_CHECKPOINT_PASSIVE, nullptr, nullptr);
    }
  }

  ~SqliteImpl() {
    if (!registered_nodes.empty()) {
      queue.submit({{}, [this] {
                      for (const std::string& node_id : registered_nodes) {
                        Statement s(writer_db, "DELETE FROM nodes WHERE node_id = ?");
                        s.bind(1, node_id);
                        if (s.step() != SQLITE_DONE) return std::string("delete node: ") + s.error();
                      }
                      return std::string();
                    }});
    }
    queue.stop();
    notifications.stop();
    {
      std::lock_guard lock(checkpoint_mutex);
      checkpoint_stopping = true;
    }
    checkpoint_cv.notify_all();
    if (checkpointer.joinable()) checkpointer.join();
    for (sqlite3* db : {checkpoint_db, reader_db, writer_db}) {
      statement_cache().forget(db);
      sqlite3_close(db);
    }
  }

  bool migrate(int to_version, std::string& error) {
    if (!exec(writer_db,
              "CREATE TABLE IF NOT EXISTS schema_migrations (version INTEGER PRIMARY KEY, name TEXT NOT NULL, "
              "applied_unix_s REAL NOT NULL DEFAULT (strftime('%s','now')))",
              error))
      return false;
    for (const Migration& m : embedded_migrations("sqlite")) {
      if (to_version > 0 && m.version > to_version) break;
      Statement check(writer_db, "SELECT 1 FROM schema_migrations WHERE version = ?");
      check.bind(1, m.version);
      if (check.step() == SQLITE_ROW) continue;
      std::string sql = std::string("BEGIN IMMEDIATE;\n") + m.sql +
                        "\nINSERT INTO schema_migrations (version, name) VALUES (" + std::to_string(m.version) + ", '" +
                        m.name + "');\nCOMMIT;";
      if (!exec(writer_db, sql, error)) {
        std::string ignored;
        exec(writer_db, "ROLLBACK", ignored);
        error = std::string("migration ") + m.name + ": " + error;
        return false;
      }
    }
    return true;
  }

  /// Deletes the checkpoints of every session of one user (explicitly: the same in every dialect,
  /// whatever the foreign keys do); "" or the error.
  std::string delete_user_checkpoints(const std::string& user) {
    if (!checkpoints_table) return "";
    Statement s(writer_db, "DELETE FROM checkpoints WHERE session_id IN (SELECT id FROM sessions WHERE user_name = ?)");
    s.bind(1, user);
    return s.step() == SQLITE_DONE ? "" : std::string("erase user: ") + s.error();
  }

  /// Replaces each session's checkpoint; "" or the error.
  std::string put_checkpoints(const WriteBatch& b) {
    for (const CheckpointRecord& c : b.put_checkpoints) {
      Statement s(writer_db,
                  "INSERT OR REPLACE INTO checkpoints (session_id, after_n, format_version, state, created_unix_s) "
                  "VALUES (?,?,?,?,?)");
      s.bind(1, c.session_id).bind(2, c.after_n).bind(3, c.format_version).bind_blob(4, c.state);
      s.bind(5, c.created_unix_s);
      if (s.step() != SQLITE_DONE) return std::string("put checkpoint: ") + s.error();
    }
    return "";
  }

  /// Deletes every session (with its epochs, rule switches and checkpoints) and every key of one user; "" or the error.
  std::string erase_user(const WriteBatch::EraseUser& u) {
    EraseCounts counts;
    if (std::string e = delete_user_checkpoints(u.user); !e.empty()) return e;
    const std::pair<const char*, std::int64_t*> steps[] = {
        {"DELETE FROM epochs WHERE session_id IN (SELECT id FROM sessions WHERE user_name = ?)", &counts.epochs},
        {"DELETE FROM rule_switches WHERE session_id IN (SELECT id FROM sessions WHERE user_name = ?)", nullptr},
        {"DELETE FROM sessions WHERE user_name = ?", &counts.sessions},
        {"DELETE FROM api_keys WHERE user_name = ?", &counts.keys}};
    for (const auto& [sql, count] : steps) {
      Statement s(writer_db, sql);
      s.bind(1, u.user);
      if (s.step() != SQLITE_DONE) return std::string("erase user: ") + s.error();
      if (count) *count = sqlite3_changes(writer_db);
    }
    if (pairing_codes_table) {
      // The user's outstanding codes go too: none of them may mint a key for the erased user.
      Statement s(writer_db, "DELETE FROM pairing_codes WHERE user_name = ?");
      s.bind(1, u.user);
      if (s.step() != SQLITE_DONE) return std::string("erase user: ") + s.error();
    }
    if (u.counts) *u.counts = counts;
    return "";
  }

  /// Applies one batch inside the current transaction; "" or the error.
  std::string apply(const WriteBatch& b) {
    for (const auto& f : b.fences) {
      Statement s(writer_db,
                  (std::string("SELECT 1 FROM leases l JOIN nodes n ON n.node_id = l.node_id WHERE "
                               "l.session_id = ? AND l.node_id = ? AND l.token = ? AND n.expires_unix_s > ") +
                   kNowSql)
                      .c_str());
      s.bind(1, f.session_id).bind(2, f.node_id).bind(3, f.token);
      const int rc = s.step();
      if (rc == SQLITE_DONE) return kFenceLost;
      if (rc != SQLITE_ROW) return std::string("fence: ") + s.error();
    }
    for (const SessionRecord& r : b.insert_sessions) {
      Statement s(writer_db, org_columns ? "INSERT INTO sessions (id, user_name, key_id, device_profile, motion_model, "
                                           "setup_json, state, close_reason, created_unix_s, updated_unix_s, "
                                           "closed_unix_s, epochs, last_seq, last_t_s, org) "
                                           "VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)"
                                         : "INSERT INTO sessions (id, user_name, key_id, device_profile, motion_model, "
                                           "setup_json, state, close_reason, created_unix_s, updated_unix_s, "
                                           "closed_unix_s, epochs, last_seq, last_t_s) "
                                           "VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)");
      s.bind(1, r.id).bind(2, r.user).bind(3, r.key_id).bind(4, r.device_profile).bind(5, r.motion_model);
      s.bind(6, r.setup_json).bind(7, r.state).bind(8, r.close_reason).bind(9, r.created_unix_s);
      s.bind(10, r.updated_unix_s).bind(11, r.closed_unix_s).bind(12, r.epochs).bind(13, r.last_seq);
      s.bind(14, r.last_t_s);
      if (org_columns) s.bind(15, r.org);
      if (s.step() != SQLITE_DONE) return std::string("insert session: ") + s.error();
    }
    if (!b.insert_epochs.empty()) {
      Statement st(writer_db, decisions_column
                                  ? "INSERT INTO epochs (session_id, n, seq, t_s, raw_json, estimate_json, "
                                    "received_unix_s, content_sha256, decisions) VALUES (?,?,?,?,?,?,?,?,?)"
                                  : "INSERT INTO epochs (session_id, n, seq, t_s, raw_json, estimate_json, "
                                    "received_unix_s, content_sha256) VALUES (?,?,?,?,?,?,?,?)");
      Statement* s = &st;
      if (!s->ok()) return std::string("insert epoch: ") + sqlite3_errmsg(writer_db);
      for (const auto& [id, e] : b.insert_epochs) {
        s->bind(1, id).bind(2, e.n);
        if (e.seq >= 0)
          s->bind(3, e.seq);
        else
          s->bind_null(3);
        // The texts were compressed by write(), on the caller's thread.
        s->bind(4, e.t_s).bind_blob(5, e.raw_json).bind_blob(6, e.estimate_json).bind(7, e.received_unix_s);
        if (e.content_sha256_hex.empty())
          s->bind_null(8);
        else
          s->bind(8, e.content_sha256_hex);
        if (decisions_column) {
          if (e.decisions.empty())
            s->bind_null(9);
          else
            s->bind_blob(9, e.decisions);
        }
        const int rc = s->step();
        s->reset();
        if (rc != SQLITE_DONE) return std::string("insert epoch: ") + sqlite3_errmsg(writer_db);
      }
    }
    for (const SessionRecord& r : b.update_progress) {
      Statement st(writer_db,
                   "UPDATE sessions SET epochs = ?, last_seq = ?, last_t_s = ?, updated_unix_s = ? WHERE id = ?");
      Statement* s = &st;
      if (!s->ok()) return std::string("update session: ") + sqlite3_errmsg(writer_db);
      s->bind(1, r.epochs).bind(2, r.last_seq).bind(3, r.last_t_s).bind(4, r.updated_unix_s).bind(5, r.id);
      const int rc = s->step();
      s->reset();
      if (rc != SQLITE_DONE) return std::string("update session: ") + sqlite3_errmsg(writer_db);
    }
    for (const auto& c : b.close_sessions) {
      Statement s(writer_db,
                  "UPDATE sessions SET state = 'closed', close_reason = ?, closed_unix_s = ?, updated_unix_s = ? "
                  "WHERE id = ? AND state = 'open'");
      s.bind(1, c.reason).bind(2, c.at_unix_s).bind(3, c.at_unix_s).bind(4, c.id);
      if (s.step() != SQLITE_DONE) return std::string("close session: ") + s.error();
    }
    if (std::string e = put_checkpoints(b); !e.empty()) return e;
    for (const std::string& id : b.delete_sessions) {
      if (checkpoints_table) {
        Statement c(writer_db, "DELETE FROM checkpoints WHERE session_id = ?");
        c.bind(1, id);
        if (c.step() != SQLITE_DONE) return std::string("delete checkpoint: ") + c.error();
      }
      Statement e(writer_db, "DELETE FROM epochs WHERE session_id = ?");
      e.bind(1, id);
      if (e.step() != SQLITE_DONE) return std::string("delete epochs: ") + e.error();
      Statement s(writer_db, "DELETE FROM sessions WHERE id = ?");
      s.bind(1, id);
      if (s.step() != SQLITE_DONE) return std::string("delete session: ") + s.error();
    }
    for (const auto& t : b.trim_epochs) {
      Statement e(writer_db,
                  "DELETE FROM epochs WHERE rowid IN (SELECT rowid FROM epochs WHERE session_id = ? LIMIT ?)");
      e.bind(1, t.session_id).bind(2, t.max_epochs);
      if (e.step() != SQLITE_DONE) return std::string("trim epochs: ") + e.error();
    }
    for (const auto& u : b.erase_users)
      if (std::string e = erase_user(u); !e.empty()) return e;
    if (std::string e = apply_pairing_codes(b); !e.empty()) return e;
    for (const KeyRecord& k : b.insert_keys) {
      Statement s(writer_db, org_columns
                                 ? "INSERT INTO api_keys (id, hash_hex, role, user_name, label, created_unix_s, "
                                   "revoked_unix_s, org) VALUES (?,?,?,?,?,?,?,?)"
                                 : "INSERT INTO api_keys (id, hash_hex, role, user_name, label, created_unix_s, "
                                   "revoked_unix_s) VALUES (?,?,?,?,?,?,?)");
      s.bind(1, k.id).bind(2, k.hash_hex).bind(3, k.role).bind(4, k.user).bind(5, k.label);
      s.bind(6, k.created_unix_s).bind(7, k.revoked_unix_s);
      if (org_columns) s.bind(8, k.org);
      if (s.step() != SQLITE_DONE) return std::string("insert key: ") + s.error();
    }
    for (const auto& r : b.revoke_keys) {
      Statement s(writer_db, "UPDATE api_keys SET revoked_unix_s = ? WHERE id = ? AND revoked_unix_s IS NULL");
      s.bind(1, r.at_unix_s).bind(2, r.id);
      if (s.step() != SQLITE_DONE) return std::string("revoke key: ") + s.error();
    }
    for (const BuildingRecord& r : b.insert_buildings) {
      Statement s(writer_db,
                  org_columns
                      ? "INSERT INTO buildings (id, name, default_floor_height_m, created_unix_s, org) "
                        "VALUES (?,?,?,?,?)"
                      : "INSERT INTO buildings (id, name, default_floor_height_m, created_unix_s) VALUES (?,?,?,?)");
      s.bind(1, r.id).bind(2, r.name).bind(3, r.default_floor_height_m).bind(4, r.created_unix_s);
      if (org_columns) s.bind(5, r.org);
      if (s.step() != SQLITE_DONE) return std::string("insert building: ") + s.error();
      for (const LevelRecord& l : r.levels) {
        Statement ls(writer_db, "INSERT INTO levels (building_id, ordinal, name, height_m) VALUES (?,?,?,?)");
        ls.bind(1, r.id).bind(2, l.ordinal).bind(3, l.name).bind(4, l.height_m);
        if (ls.step() != SQLITE_DONE) return std::string("insert level: ") + ls.error();
      }
    }
    for (const CampaignRecord& r : b.insert_campaigns) {
      Statement s(
          writer_db,
          "INSERT INTO calibration_campaigns (id, building_id, created_unix_s, readings_json) VALUES (?,?,?,?)");
      s.bind(1, r.id).bind(2, r.building_id).bind(3, r.created_unix_s).bind(4, r.readings_json);
      if (s.step() != SQLITE_DONE) return std::string("insert campaign: ") + s.error();
    }
    for (const CharacteristicRecord& c : b.insert_characteristics) {
      if (c.active) {
        Statement d(writer_db, "UPDATE characteristics SET active = 0 WHERE building_id = ? AND active = 1");
        d.bind(1, c.building_id);
        if (d.step() != SQLITE_DONE) return std::string("deactivate characteristic: ") + d.error();
      }
      Statement s(writer_db, (std::string("INSERT INTO characteristics (") + kCharacteristicColumns +
                              ") VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)")
                                 .c_str());
      s.bind(1, c.id).bind(2, c.building_id).bind(3, c.campaign_id).bind(4, c.model).bind(5, c.has_offset ? 1 : 0);
      s.bind(6, c.coefficients_json).bind(7, c.covariance_json).bind(8, c.t_values_json).bind(9, c.t_critical);
      s.bind(10, c.residual_rms_hpa).bind(11, c.sigma0_hpa).bind(12, c.degrees_of_freedom).bind(13, c.readings);
      s.bind(14, c.levels).bind(15, c.reference_height_m).bind(16, c.reference_pressure_hpa);
      s.bind(17, c.created_unix_s).bind(18, c.active ? 1 : 0);
      if (s.step() != SQLITE_DONE) return std::string("insert characteristic: ") + s.error();
    }
    return apply_rule_bases(b);
  }

  std::string apply_pairing_codes(const WriteBatch& b) {
    for (const PairingCodeRecord& r : b.insert_pairing_codes) {
      Statement d(writer_db, "DELETE FROM pairing_codes WHERE expires_unix_s < ?");
      d.bind(1, r.created_unix_s - 86400.0);
      if (d.step() != SQLITE_DONE) return std::string("prune pairing codes: ") + d.error();
      Statement s(writer_db,
                  "INSERT INTO pairing_codes (id, code_hash_hex, user_name, label, created_by_key_id, created_unix_s, "
                  "expires_unix_s) VALUES (?,?,?,?,?,?,?)");
      s.bind(1, r.id).bind(2, r.code_hash_hex).bind(3, r.user).bind(4, r.label).bind(5, r.created_by_key_id);
      s.bind(6, r.created_unix_s).bind(7, r.expires_unix_s);
      if (s.step() != SQLITE_DONE) return std::string("insert pairing code: ") + s.error();
    }
    if (const auto& c = b.claim_pairing_code) {
      Statement s(writer_db,
                  "UPDATE pairing_codes SET claimed_unix_s = ?, claimed_key_id = ? WHERE code_hash_hex = ? AND "
                  "claimed_unix_s IS NULL AND expires_unix_s > ? AND EXISTS (SELECT 1 FROM api_keys WHERE id = "
                  "pairing_codes.created_by_key_id AND revoked_unix_s IS NULL)");
      s.bind(1, c->at_unix_s).bind(2, c->key_id).bind(3, c->code_hash_hex).bind(4, c->at_unix_s);
      if (s.step() != SQLITE_DONE) return std::string("claim pairing code: ") + s.error();
      if (sqlite3_changes(writer_db) != 1) return kPairingCodeNotClaimable;
    }
    return "";
  }

  std::string apply_rule_bases(const WriteBatch& b) {
    for (const RuleBaseRecord& r : b.insert_rule_bases) {
      Statement s(writer_db,
                  "INSERT OR IGNORE INTO rule_bases (version, prefilter, files_json, tests_json, source, origin, "
                  "created_unix_s) VALUES (?,?,?,?,?,?,?)");
      s.bind(1, r.version).bind(2, r.prefilter).bind(3, r.files_json).bind(4, r.tests_json).bind(5, r.source);
      s.bind(6, r.origin).bind(7, r.created_unix_s);
      if (s.step() != SQLITE_DONE) return std::string("insert rule base: ") + s.error();
    }
    for (const RuleActivationRecord& r : b.insert_rule_activations) {
      Statement s(writer_db,
                  "INSERT INTO rule_activations (version, source, activated_by, activated_unix_s, report_json) "
                  "VALUES (?,?,?,?,?)");
      s.bind(1, r.version).bind(2, r.source).bind(3, r.activated_by).bind(4, r.activated_unix_s).bind(5, r.report_json);
      if (s.step() != SQLITE_DONE) return std::string("insert rule activation: ") + s.error();
    }
    for (const RuleSwitchRecord& r : b.insert_rule_switches) {
      Statement s(writer_db, "INSERT OR REPLACE INTO rule_switches (session_id, from_n, version) VALUES (?,?,?)");
      s.bind(1, r.session_id).bind(2, r.from_n).bind(3, r.version);
      if (s.step() != SQLITE_DONE) return std::string("insert rule switch: ") + s.error();
    }
    return "";
  }

  /// Commits one group: a transaction, each item in a savepoint; each item's result.
  std::vector<std::string> commit_group(const std::vector<GroupCommitQueue::Item*>& group) {
    std::vector<std::string> results(group.size());
    if (std::string error = run("BEGIN IMMEDIATE"); !error.empty()) {
      for (auto& r : results) r = "begin: " + error;
      return results;
    }
    for (std::size_t i = 0; i < group.size(); ++i) {
      run("SAVEPOINT batch");
      results[i] = group[i]->op ? group[i]->op() : apply(group[i]->batch);
      if (!results[i].empty()) run("ROLLBACK TO batch");
      run("RELEASE batch");
    }
    if (std::string error = run("COMMIT"); !error.empty()) {
      run("ROLLBACK");
      for (auto& r : results)
        if (r.empty()) r = "commit: " + error;
    }
    return results;
  }

  /// After a group's commit: the key cache cleared (a revoked key is refused from now on) and the
  /// committed batches' notifications handed to this process's handler.
  void after_commit(const std::vector<const GroupCommitQueue::Item*>& committed) {
    for (const auto* item : committed)
      if (batch_changes_keys(item->batch)) {
        key_cache.clear();
        break;
      }
    for (const auto* item : committed)
      for (const auto& [channel, payload] : item->batch.notify) notifications.post(channel, payload);
  }
};

class SqliteStorage final : public Storage {
 public:
  explicit SqliteStorage(std::unique_ptr<SqliteImpl> impl) : impl_(std::move(impl)) {}
  std::string backend() const override { return "sqlite"; }
  std::string write(WriteBatch batch) override;
  int schema_version() override;
  bool ping() override;
  WriterStats writer_stats() override;
  SpaceReport space_report() override;
  std::optional<SessionRecord> session(const std::string& id) override;
  std::vector<SessionRecord> sessions(const std::string& user, const std::string& state, const std::string& after_id,
                                      int limit, const std::string& org) override;
  std::vector<std::string> sessions_changed_before(double cutoff_unix_s, int limit) override;
  std::vector<std::string> unheld_open_sessions_changed_before(double cutoff_unix_s, int limit) override;
  std::vector<SessionRecord> open_sessions() override;
  std::vector<EpochRecord> epochs(const std::string& session_id, std::int64_t after_n, std::optional<double> from_t_s,
                                  std::optional<double> to_t_s, std::int64_t limit) override;
  std::vector<EpochRecord> epoch_inputs(const std::string& session_id, std::int64_t after_n,
                                        std::int64_t limit) override;
  std::optional<EpochRecord> epoch_by_seq(const std::string& session_id, std::int64_t seq) override;
  std::optional<KeyRecord> key_by_hash(const std::string& hash_hex) override;
  std::optional<KeyRecord> key_by_id(const std::string& id) override;
  std::vector<KeyRecord> keys() override;
  std::optional<PairingCodeRecord> pairing_code(const std::string& code_hash_hex) override;
  int active_admin_keys() override;
  bool user_known(const std::string& user) override;
  std::optional<BuildingRecord> building(const std::string& id) override;
  std::vector<BuildingRecord> buildings() override;
  std::vector<CharacteristicRecord> characteristics(const std::string& building_id) override;
  std::optional<CharacteristicRecord> active_characteristic(const std::string& building_id) override;
  std::optional<CampaignRecord> campaign(const std::string& id) override;
  std::optional<RuleBaseRecord> rule_base(const std::string& version) override;
  std::vector<RuleActivationRecord> rule_activations(int limit) override;
  std::vector<RuleSwitchRecord> rule_switches(const std::string& session_id) override;
  std::optional<CheckpointRecord> checkpoint(const std::string& session_id) override;
  SessionRebuildReads rebuild_reads(const std::string& session_id, std::int64_t page) override {
    // One read after another (a local file: no round trips to save); a failed SQLite read answers
    // "none", as each of these methods does, so ok is always true.
    SessionRebuildReads out;
    out.ok = true;
    out.record = session(session_id);
    if (!out.record) return out;
    out.checkpoint = checkpoint(session_id);
    out.switches = rule_switches(session_id);
    out.epochs = epoch_inputs(session_id, out.checkpoint ? out.checkpoint->after_n : 0, page);
    return out;
  }
  LeaseResult acquire_lease(const std::string& session_id, const std::string& node_id, double lease_s) override;
  std::int64_t renew_leases(const std::string& node_id, double lease_s) override;
  void release_lease(const std::string& session_id, const std::string& node_id, std::int64_t token) override;
  std::optional<LeaseRecord> lease(const std::string& session_id) override;
  bool register_node(const std::string& node_id, std::string& error) override;
  NodeLiveness node_liveness() override { return {}; }  // its row lives as long as this Storage
  void set_notification_handler(std::vector<std::string> channels, NotificationHandler handler) override;

 private:
  std::unique_ptr<SqliteImpl> impl_;
};

}  // namespace

std::unique_ptr<Storage> open_sqlite_storage(const StorageOptions& options, std::string& error) {
  auto impl = std::make_unique<SqliteImpl>();
  impl->options = options;
  if (!make_private(options.path, error)) return nullptr;
  impl->writer_db = open_connection(options.path, options.synchronous_full, error);
  if (!impl->writer_db) return nullptr;
  if (!impl->migrate(options.migrate_to_version, error)) return nullptr;
  impl->org_columns = options.migrate_to_version == 0 || options.migrate_to_version >= kOrgMigration;
  impl->pairing_codes_table = options.migrate_to_version == 0 || options.migrate_to_version >= 7;
  impl->checkpoints_table = options.migrate_to_version == 0 || options.migrate_to_version >= 8;
  impl->decisions_column = options.migrate_to_version == 0 || options.migrate_to_version >= kDecisionsMigration;
  impl->reader_db = open_connection(options.path, options.synchronous_full, error);
  if (!impl->reader_db) return nullptr;
  impl->checkpoint_db = open_connection(options.path, options.synchronous_full, error);
  if (!impl->checkpoint_db) return nullptr;
  // The writer keeps more of the tree in memory (16 MB instead of 2 MB) and leaves checkpoints to
  // the checkpointer (its WAL hook replaces SQLite's auto-checkpoint).
  if (!exec(impl->writer_db, "PRAGMA cache_size=-16384", error)) return nullptr;
  SqliteImpl* raw = impl.get();
  sqlite3_wal_hook(impl->writer_db, &SqliteImpl::wal_hook, raw);
  impl->checkpointer = std::thread([raw] { raw->checkpoint_loop(); });
  impl->queue.start(
      options.max_group, [raw](const auto& group) { return raw->commit_group(group); },
      [raw](const auto& committed) { raw->after_commit(committed); });
  return std::make_unique<SqliteStorage>(std::move(impl));
}

std::string SqliteStorage::write(WriteBatch batch) {
  if (std::string error = prepare_batch(batch); !error.empty()) return error;
  return impl_->queue.submit({std::move(batch), nullptr});
}

WriterStats SqliteStorage::writer_stats() { return impl_->queue.stats(); }

int SqliteStorage::schema_version() {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db, "SELECT COALESCE(MAX(version), 0) FROM schema_migrations");
  return s.step() == SQLITE_ROW ? static_cast<int>(s.integer(0)) : 0;
}

bool SqliteStorage::ping() {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db, "SELECT COUNT(*) FROM sessions WHERE 0");
  return s.ok() && s.step() == SQLITE_ROW;
}

SpaceReport SqliteStorage::space_report() {
  std::lock_guard lock(impl_->reader_mutex);
  SpaceReport r;
  Statement objects(impl_->reader_db,
                    "SELECT name, SUM(pgsize) AS bytes FROM dbstat GROUP BY name ORDER BY bytes DESC, name");
  while (objects.step() == SQLITE_ROW) r.objects.push_back({objects.text(0), objects.integer(1)});
  Statement file(impl_->reader_db, "SELECT page_count * page_size FROM pragma_page_count(), pragma_page_size()");
  if (file.step() == SQLITE_ROW) r.file_bytes = file.integer(0);
  Statement epochs(impl_->reader_db,
                   (std::string("SELECT COUNT(*), COALESCE(SUM(LENGTH(CAST(raw_json AS BLOB))), 0), "
                                "COALESCE(SUM(LENGTH(CAST(estimate_json AS BLOB))), 0), ") +
                    (impl_->decisions_column ? "COALESCE(SUM(LENGTH(decisions)), 0)" : "0") + " FROM epochs")
                       .c_str());
  if (epochs.step() == SQLITE_ROW) {
    r.epochs = epochs.integer(0);
    r.raw_json_bytes = epochs.integer(1);
    r.estimate_json_bytes = epochs.integer(2);
    r.decisions_bytes = epochs.integer(3);
  }
  return r;
}

std::optional<SessionRecord> SqliteStorage::session(const std::string& id) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db, (std::string("SELECT ") + kSessionColumns + " FROM sessions WHERE id = ?").c_str());
  s.bind(1, id);
  if (s.step() != SQLITE_ROW) return std::nullopt;
  return read_session(s);
}

std::vector<SessionRecord> SqliteStorage::sessions(const std::string& user, const std::string& state,
                                                   const std::string& after_id, int limit, const std::string& org) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              (std::string("SELECT ") + kSessionColumns +
               " FROM sessions WHERE (?1 = '' OR user_name = ?1) AND (?2 = '' OR state = ?2) AND id > ?3 "
               "AND (?5 = '' OR org = ?5) ORDER BY id LIMIT ?4")
                  .c_str());
  s.bind(1, user).bind(2, state).bind(3, after_id).bind(4, limit).bind(5, org);
  std::vector<SessionRecord> out;
  while (s.step() == SQLITE_ROW) out.push_back(read_session(s));
  return out;
}

std::vector<std::string> SqliteStorage::sessions_changed_before(double cutoff_unix_s, int limit) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              "SELECT id FROM sessions WHERE updated_unix_s < ?1 ORDER BY updated_unix_s, id LIMIT ?2");
  s.bind(1, cutoff_unix_s).bind(2, limit);
  std::vector<std::string> out;
  while (s.step() == SQLITE_ROW) out.push_back(s.text(0));
  return out;
}

std::vector<std::string> SqliteStorage::unheld_open_sessions_changed_before(double cutoff_unix_s, int limit) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              (std::string("SELECT s.id FROM sessions s LEFT JOIN leases l ON l.session_id = s.id WHERE "
                           "s.state = 'open' AND s.updated_unix_s < ?1 AND (l.session_id IS NULL OR l.node_id = '' OR "
                           "NOT EXISTS (SELECT 1 FROM nodes n WHERE n.node_id = l.node_id AND n.expires_unix_s > ") +
               kNowSql + ")) ORDER BY s.updated_unix_s, s.id LIMIT ?2")
                  .c_str());
  s.bind(1, cutoff_unix_s).bind(2, limit);
  std::vector<std::string> out;
  while (s.step() == SQLITE_ROW) out.push_back(s.text(0));
  return out;
}

std::vector<SessionRecord> SqliteStorage::open_sessions() {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              (std::string("SELECT ") + kSessionColumns + " FROM sessions WHERE state = 'open' ORDER BY id").c_str());
  std::vector<SessionRecord> out;
  while (s.step() == SQLITE_ROW) out.push_back(read_session(s));
  return out;
}

std::vector<EpochRecord> SqliteStorage::epochs(const std::string& session_id, std::int64_t after_n,
                                               std::optional<double> from_t_s, std::optional<double> to_t_s,
                                               std::int64_t limit) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(
      impl_->reader_db,
      (std::string("SELECT ") + kEpochColumns +
       " FROM epochs WHERE session_id = ?1 AND n > ?2 AND (?3 IS NULL OR t_s >= ?3) AND (?4 IS NULL OR t_s <= ?4) "
       "ORDER BY n LIMIT ?5")
          .c_str());
  s.bind(1, session_id).bind(2, after_n).bind(3, from_t_s).bind(4, to_t_s).bind(5, limit);
  std::vector<EpochRecord> out;
  while (s.step() == SQLITE_ROW) out.push_back(read_epoch(s));
  return out;
}

std::vector<EpochRecord> SqliteStorage::epoch_inputs(const std::string& session_id, std::int64_t after_n,
                                                     std::int64_t limit) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              (std::string("SELECT ") + (impl_->decisions_column ? kEpochInputColumns : kEpochInputColumnsBefore12) +
               " FROM epochs WHERE session_id = ?1 AND n > ?2 ORDER BY n LIMIT ?3")
                  .c_str());
  s.bind(1, session_id).bind(2, after_n).bind(3, limit);
  std::vector<EpochRecord> out;
  while (s.step() == SQLITE_ROW) out.push_back(read_epoch(s));
  return out;
}

std::optional<EpochRecord> SqliteStorage::epoch_by_seq(const std::string& session_id, std::int64_t seq) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              (std::string("SELECT ") + kEpochColumns + " FROM epochs WHERE session_id = ? AND seq = ?").c_str());
  s.bind(1, session_id).bind(2, seq);
  if (s.step() != SQLITE_ROW) return std::nullopt;
  return read_epoch(s);
}

std::optional<KeyRecord> SqliteStorage::key_by_hash(const std::string& hash_hex) {
  return impl_->key_cache.get(KeyCache::Column::kHash, hash_hex,
                              [this](auto c, const auto& v) { return impl_->read_key_uncached(c, v); });
}

std::optional<KeyRecord> SqliteStorage::key_by_id(const std::string& id) {
  return impl_->key_cache.get(KeyCache::Column::kId, id,
                              [this](auto c, const auto& v) { return impl_->read_key_uncached(c, v); });
}

bool SqliteStorage::user_known(const std::string& user) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              "SELECT EXISTS (SELECT 1 FROM api_keys WHERE user_name = ?1) OR "
              "EXISTS (SELECT 1 FROM sessions WHERE user_name = ?1)");
  s.bind(1, user);
  return s.step() == SQLITE_ROW && s.integer(0) != 0;
}

std::vector<KeyRecord> SqliteStorage::keys() {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              (std::string("SELECT ") + kKeyColumns + " FROM api_keys ORDER BY created_unix_s, id").c_str());
  std::vector<KeyRecord> out;
  while (s.step() == SQLITE_ROW) out.push_back(read_key(s));
  return out;
}

std::optional<PairingCodeRecord> SqliteStorage::pairing_code(const std::string& code_hash_hex) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              "SELECT id, code_hash_hex, user_name, label, created_by_key_id, created_unix_s, expires_unix_s, "
              "claimed_unix_s, claimed_key_id FROM pairing_codes WHERE code_hash_hex = ?");
  s.bind(1, code_hash_hex);
  if (s.step() != SQLITE_ROW) return std::nullopt;
  PairingCodeRecord r;
  r.id = s.text(0);
  r.code_hash_hex = s.text(1);
  r.user = s.text(2);
  r.label = s.text(3);
  r.created_by_key_id = s.text(4);
  r.created_unix_s = s.real(5);
  r.expires_unix_s = s.real(6);
  if (!s.null(7)) r.claimed_unix_s = s.real(7);
  r.claimed_key_id = s.null(8) ? "" : s.text(8);
  return r;
}

int SqliteStorage::active_admin_keys() {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db, "SELECT COUNT(*) FROM api_keys WHERE role = 'admin' AND revoked_unix_s IS NULL");
  return s.step() == SQLITE_ROW ? static_cast<int>(s.integer(0)) : 0;
}

std::optional<BuildingRecord> SqliteStorage::building(const std::string& id) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              "SELECT id, name, default_floor_height_m, created_unix_s, org FROM buildings WHERE id = ?");
  s.bind(1, id);
  if (s.step() != SQLITE_ROW) return std::nullopt;
  BuildingRecord b{s.text(0), s.text(1), s.real(2), s.real(3), {}, s.text(4)};
  b.levels = read_levels(impl_->reader_db, b.id);
  return b;
}

std::vector<BuildingRecord> SqliteStorage::buildings() {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(
      impl_->reader_db,
      "SELECT id, name, default_floor_height_m, created_unix_s, org FROM buildings ORDER BY created_unix_s, id");
  std::vector<BuildingRecord> out;
  while (s.step() == SQLITE_ROW)
    out.push_back(BuildingRecord{s.text(0), s.text(1), s.real(2), s.real(3), {}, s.text(4)});
  for (BuildingRecord& b : out) b.levels = read_levels(impl_->reader_db, b.id);
  return out;
}

std::vector<CharacteristicRecord> SqliteStorage::characteristics(const std::string& building_id) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db, (std::string("SELECT ") + kCharacteristicColumns +
                                 " FROM characteristics WHERE building_id = ? ORDER BY created_unix_s DESC, rowid DESC")
                                    .c_str());
  s.bind(1, building_id);
  std::vector<CharacteristicRecord> out;
  while (s.step() == SQLITE_ROW) out.push_back(read_characteristic(s));
  return out;
}

std::optional<CharacteristicRecord> SqliteStorage::active_characteristic(const std::string& building_id) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db, (std::string("SELECT ") + kCharacteristicColumns +
                                 " FROM characteristics WHERE building_id = ? AND active = 1")
                                    .c_str());
  s.bind(1, building_id);
  if (s.step() != SQLITE_ROW) return std::nullopt;
  return read_characteristic(s);
}

std::optional<RuleBaseRecord> SqliteStorage::rule_base(const std::string& version) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              "SELECT version, prefilter, files_json, tests_json, source, origin, created_unix_s FROM rule_bases "
              "WHERE version = ?");
  s.bind(1, version);
  if (s.step() != SQLITE_ROW) return std::nullopt;
  return RuleBaseRecord{s.text(0), s.text(1), s.text(2), s.text(3), s.text(4), s.text(5), s.real(6)};
}

std::vector<RuleActivationRecord> SqliteStorage::rule_activations(int limit) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              "SELECT n, version, source, activated_by, activated_unix_s, report_json FROM rule_activations "
              "ORDER BY n DESC LIMIT ?");
  s.bind(1, static_cast<std::int64_t>(limit));
  std::vector<RuleActivationRecord> out;
  while (s.step() == SQLITE_ROW)
    out.push_back(RuleActivationRecord{s.integer(0), s.text(1), s.text(2), s.text(3), s.real(4), s.text(5)});
  return out;
}

std::vector<RuleSwitchRecord> SqliteStorage::rule_switches(const std::string& session_id) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              "SELECT session_id, from_n, version FROM rule_switches WHERE session_id = ? ORDER BY from_n");
  s.bind(1, session_id);
  std::vector<RuleSwitchRecord> out;
  while (s.step() == SQLITE_ROW) out.push_back(RuleSwitchRecord{s.text(0), s.integer(1), s.text(2)});
  return out;
}

std::optional<CheckpointRecord> SqliteStorage::checkpoint(const std::string& session_id) {
  if (!impl_->checkpoints_table) return std::nullopt;
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(
      impl_->reader_db,
      "SELECT session_id, after_n, format_version, state, created_unix_s FROM checkpoints WHERE session_id = ?");
  s.bind(1, session_id);
  if (s.step() != SQLITE_ROW) return std::nullopt;
  const std::int64_t version = s.integer(2);
  CheckpointRecord c{s.text(0), s.integer(1), 0, std::string(s.blob(3)), s.real(4)};
  // A version beyond int is no version this engine writes: kept as -1 so that it is ignored.
  c.format_version = version >= 0 && version <= std::numeric_limits<int>::max() ? static_cast<int>(version) : -1;
  return c;
}

std::optional<CampaignRecord> SqliteStorage::campaign(const std::string& id) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db,
              "SELECT id, building_id, created_unix_s, readings_json FROM calibration_campaigns WHERE id = ?");
  s.bind(1, id);
  if (s.step() != SQLITE_ROW) return std::nullopt;
  return CampaignRecord{s.text(0), s.text(1), s.real(2), s.text(3)};
}

namespace {

LeaseRecord read_lease(const Statement& s) { return LeaseRecord{s.text(0), s.text(1), s.integer(2), s.real(3)}; }

/// A lease with its holder's expiry (0 when released or the node is unknown): a lease lives as
/// long as its node (0011_node_expiry).
constexpr const char* kLeaseSelect =
    "SELECT l.session_id, l.node_id, l.token, COALESCE(n.expires_unix_s, 0) FROM leases l "
    "LEFT JOIN nodes n ON n.node_id = l.node_id AND l.node_id <> '' WHERE l.session_id = ?";

}  // namespace

LeaseResult SqliteStorage::acquire_lease(const std::string& session_id, const std::string& node_id, double lease_s) {
  LeaseResult result;
  const std::string error = impl_->queue.submit(
      {{}, [&]() -> std::string {
         sqlite3* db = impl_->writer_db;
         {  // the holder before (this writer runs one statement at a time: nothing changes between)
           Statement before(db, "SELECT node_id FROM leases WHERE session_id = ?");
           before.bind(1, session_id);
           if (before.step() == SQLITE_ROW) result.previous_node_id = before.text(0);
         }
         // A node that takes leases is alive: its own expiry is moved to lease_s ahead when less
         // than half of that is left (its renewals normally keep it further ahead).
         Statement alive(db, (std::string("UPDATE nodes SET seen_unix_s = ") + kNowSql + ", expires_unix_s = " +
                              kNowSql + " + ?2 WHERE node_id = ?1 AND expires_unix_s < " + kNowSql + " + ?2 / 2.0")
                                 .c_str());
         alive.bind(1, node_id).bind(2, lease_s);
         if (alive.step() != SQLITE_DONE) return std::string("acquire lease: ") + alive.error();
         // Taken when free (released), ours, or when its holder's node has expired or has no row
         // (its Storage closed); a change of holder increments the token.
         Statement up(
             db, (std::string("INSERT INTO leases (session_id, node_id, token, expires_unix_s) VALUES (?1, ?2, 1, 0) "
                              "ON CONFLICT (session_id) DO UPDATE SET node_id = excluded.node_id, "
                              "token = CASE WHEN leases.node_id = excluded.node_id THEN leases.token ELSE "
                              "leases.token + 1 END WHERE leases.node_id = excluded.node_id OR NOT EXISTS (SELECT 1 "
                              "FROM nodes WHERE nodes.node_id = leases.node_id AND nodes.expires_unix_s > ") +
                  kNowSql + ")")
                     .c_str());
         up.bind(1, session_id).bind(2, node_id);
         if (up.step() != SQLITE_DONE) return std::string("acquire lease: ") + up.error();
         result.acquired = sqlite3_changes(db) == 1;
         Statement s(db, kLeaseSelect);
         s.bind(1, session_id);
         if (s.step() == SQLITE_ROW) result.lease = read_lease(s);
         return "";
       }});
  if (!error.empty()) result = LeaseResult{};
  return result;
}

std::int64_t SqliteStorage::renew_leases(const std::string& node_id, double lease_s) {
  std::int64_t held = 0;
  impl_->queue.submit({{}, [&]() -> std::string {
                         // One row, the node's own: every lease naming it lives on with it.
                         Statement s(impl_->writer_db, (std::string("UPDATE nodes SET seen_unix_s = ") + kNowSql +
                                                        ", expires_unix_s = " + kNowSql + " + ?2 WHERE node_id = ?1")
                                                           .c_str());
                         s.bind(1, node_id).bind(2, lease_s);
                         if (s.step() != SQLITE_DONE) return std::string("renew leases: ") + s.error();
                         Statement count(impl_->writer_db, "SELECT COUNT(*) FROM leases WHERE node_id = ?");
                         count.bind(1, node_id);
                         if (count.step() != SQLITE_ROW) return std::string("renew leases: ") + count.error();
                         held = count.integer(0);
                         return "";
                       }});
  return held;
}

void SqliteStorage::release_lease(const std::string& session_id, const std::string& node_id, std::int64_t token) {
  impl_->queue.submit(
      {{}, [&]() -> std::string {
         Statement s(
             impl_->writer_db,
             "UPDATE leases SET node_id = '', expires_unix_s = 0 WHERE session_id = ? AND node_id = ? AND token = ?");
         s.bind(1, session_id).bind(2, node_id).bind(3, token);
         return s.step() == SQLITE_DONE ? "" : std::string("release lease: ") + s.error();
       }});
}

std::optional<LeaseRecord> SqliteStorage::lease(const std::string& session_id) {
  std::lock_guard lock(impl_->reader_mutex);
  Statement s(impl_->reader_db, kLeaseSelect);
  s.bind(1, session_id);
  if (s.step() != SQLITE_ROW) return std::nullopt;
  return read_lease(s);
}

bool SqliteStorage::register_node(const std::string& node_id, std::string& error) {
  if (node_id.empty()) {
    error = "a node id must not be empty";
    return false;
  }
  error = impl_->queue.submit(
      {{}, [&]() -> std::string {
         Statement s(impl_->writer_db,
                     (std::string("INSERT INTO nodes (node_id, started_unix_s, seen_unix_s) VALUES (?1, ") + kNowSql +
                      ", " + kNowSql +
                      ") ON CONFLICT (node_id) DO UPDATE SET started_unix_s = excluded.started_unix_s, "
                      "seen_unix_s = excluded.seen_unix_s")
                         .c_str());
         s.bind(1, node_id);
         if (s.step() != SQLITE_DONE) return std::string("register node: ") + s.error();
         impl_->registered_nodes.push_back(node_id);  // on the writer thread, as its deletion at close
         return "";
       }});
  return error.empty();
}

void SqliteStorage::set_notification_handler(std::vector<std::string> channels, NotificationHandler handler) {
  impl_->notifications.set(std::move(channels), std::move(handler));
}

}  // namespace wikaf::app
