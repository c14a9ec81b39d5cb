#pragma once
// Persistent storage of the service: sessions, their epochs (raw JSON as received, estimate JSON;
// stored compressed, see text_compression.hpp, and read back as the same texts) and API keys, in
// SQLite (WAL mode). The only file that includes sqlite3.h is storage.cpp.
//
// Writes go through one writer thread that groups whatever is queued into one transaction (group
// commit); each submitted WriteBatch is atomic (a savepoint inside the group) and write() returns
// only after the COMMIT, so a caller acknowledges nothing that is not on disk. Reads use their own
// connection (WAL: readers do not block the writer).
//
// Schema: numbered migrations schema/migrations/NNNN_name.sql, embedded into the binary at build
// time (server/embed_migrations.cmake) and applied in order at open; the applied versions are
// kept in table schema_migrations.
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "server/obs/latency_histogram.hpp"

namespace wikaf::app {

struct Migration {
  int version = 0;
  const char* name = "";
  const char* sql = "";
};
/// The migrations compiled into this binary, in version order.
const std::vector<Migration>& embedded_migrations();

struct SessionRecord {
  std::string id;
  std::string user;
  std::string key_id;  ///< the key that opened it
  std::string device_profile;
  std::string motion_model;    ///< "causal" | "circular"
  std::string setup_json;      ///< origin / anchor / time base as given at open (api_json)
  std::string state = "open";  ///< "open" | "closed"
  std::string close_reason;    ///< "client" | "idle" | "admin" (when closed)
  double created_unix_s = 0.0;
  double updated_unix_s = 0.0;
  std::optional<double> closed_unix_s;
  std::int64_t epochs = 0;  ///< epochs stored
  std::int64_t last_seq = -1;
  std::optional<double> last_t_s;
  std::string org = "default";  ///< the building's organisation, else the opening key's
};

struct EpochRecord {
  std::int64_t n = 0;     ///< 1, 2, ... processing order
  std::int64_t seq = -1;  ///< -1 = none given
  double t_s = 0.0;
  std::string raw_json;
  std::string estimate_json;  ///< with the explanation
  double received_unix_s = 0.0;
  std::string content_sha256_hex;  ///< SHA-256 of the canonical epoch text; empty for rows stored before 0005
};

struct KeyRecord {
  std::string id;
  std::string hash_hex;
  std::string role;  ///< "device" | "operator" | "admin"
  std::string user;
  std::string label;
  double created_unix_s = 0.0;
  std::optional<double> revoked_unix_s;
  std::string org = "default";  ///< the organisation whose sessions an operator key sees
};

struct LevelRecord {
  int ordinal = 0;  ///< 0 = ground, negative below
  std::string name;
  double height_m = 0.0;
};

struct BuildingRecord {
  std::string id;
  std::string name;
  double default_floor_height_m = 3.0;
  double created_unix_s = 0.0;
  std::vector<LevelRecord> levels;  ///< by ordinal
  std::string org = "default";      ///< the organisation that owns it
};

/// A calibration campaign: the raw readings as uploaded (JSON text, api_json).
struct CampaignRecord {
  std::string id;
  std::string building_id;
  double created_unix_s = 0.0;
  std::string readings_json;
};

/// A fitted characteristic; the vectors/matrix are JSON texts (api_json converts them).
struct CharacteristicRecord {
  std::string id;
  std::string building_id;
  std::string campaign_id;
  std::string model;  ///< "linear" | "parabolic" | "hyperbolic"
  bool has_offset = true;
  std::string coefficients_json;  ///< [b, a, c]
  std::string covariance_json;    ///< [[..],[..],[..]]
  std::string t_values_json;      ///< [t_b, t_a, t_c]
  double t_critical = 0.0;
  double residual_rms_hpa = 0.0;
  double sigma0_hpa = 0.0;
  int degrees_of_freedom = 0;
  int readings = 0;
  int levels = 0;
  double reference_height_m = 0.0;
  double reference_pressure_hpa = 0.0;
  double created_unix_s = 0.0;
  bool active = false;
};

/// A rule base as stored: its files (JSON texts, api_json) and where it came from.
struct RuleBaseRecord {
  std::string version;
  std::string prefilter;          ///< "clips" | "pass-through"
  std::string files_json;         ///< [{"name", "text"}] in load order
  std::string tests_json = "[]";  ///< [{"name", "text"}]
  std::string source;             ///< "config" | "upload"
  std::string origin;             ///< directory or key id
  double created_unix_s = 0.0;
};

struct RuleActivationRecord {
  std::int64_t n = 0;  ///< 1, 2, ... (assigned by the database)
  std::string version;
  std::string source;  ///< "config" | "upload"
  std::string activated_by;
  double activated_unix_s = 0.0;
  std::string report_json = "{}";
};

/// From epoch `from_n` on, the session's epochs are judged by rule base `version`.
struct RuleSwitchRecord {
  std::string session_id;
  std::int64_t from_n = 1;
  std::string version;
};

/// A session's filter state after its epoch after_n (checkpoints; one per session, the latest).
struct CheckpointRecord {
  std::string session_id;
  std::int64_t after_n = 0;  ///< the state after the session's epoch n (n = 1, 2, ... processing order)
  int format_version = 0;    ///< the engine's session-state format version when written
  std::string state;         ///< binary; stored as BLOB (SQLite) / bytea (PostgreSQL)
  double created_unix_s = 0.0;
};

/// What an erasure deleted.
struct EraseCounts {
  std::int64_t sessions = 0;
  std::int64_t epochs = 0;
  std::int64_t keys = 0;
};

/// A pairing code (only its hash is kept): exchanged once, before it expires, for a device key.
struct PairingCodeRecord {
  std::string id;
  std::string code_hash_hex;  ///< SHA-256 of the normalised code
  std::string user;           ///< the device key's user
  std::string label;          ///< the device key's label
  std::string created_by_key_id;
  double created_unix_s = 0.0;
  double expires_unix_s = 0.0;
  std::optional<double> claimed_unix_s;
  std::string claimed_key_id;
};

/// What a batch's claim_pairing_code fails with when the code is claimed, expired or unknown.
inline constexpr const char* kPairingCodeNotClaimable = "pairing code not claimable";

/// One atomic unit of writes.
struct WriteBatch {
  std::vector<SessionRecord> insert_sessions;
  /// Progress (epochs, last_seq, last_t_s, updated_unix_s) of existing sessions.
  std::vector<SessionRecord> update_progress;
  std::vector<std::pair<std::string, EpochRecord>> insert_epochs;  ///< (session id, epoch)
  struct Close {
    std::string id, reason;
    double at_unix_s = 0.0;
  };
  std::vector<Close> close_sessions;         ///< only sessions still open are changed
  std::vector<std::string> delete_sessions;  ///< the session and all its epochs (and its checkpoint)
  std::vector<KeyRecord> insert_keys;
  struct Revoke {
    std::string id;
    double at_unix_s = 0.0;
  };
  std::vector<Revoke> revoke_keys;
  std::vector<BuildingRecord> insert_buildings;  ///< with their levels
  std::vector<CampaignRecord> insert_campaigns;
  /// Inserted after the campaigns; an active one deactivates the building's previous active one.
  std::vector<CharacteristicRecord> insert_characteristics;
  std::vector<RuleBaseRecord> insert_rule_bases;  ///< an existing version is left as it is
  std::vector<RuleActivationRecord> insert_rule_activations;
  std::vector<RuleSwitchRecord> insert_rule_switches;
  std::vector<CheckpointRecord> put_checkpoints;  ///< replaces the session's checkpoint
  /// Erasure of one user: every session of the user with its epochs, rule switches and checkpoints, and every
  /// key of the user (deleted, not revoked); the counts go to *counts when it is set.
  struct EraseUser {
    std::string user;
    std::shared_ptr<EraseCounts> counts;
  };
  std::vector<EraseUser> erase_users;
  /// Deletes at most max_epochs epochs of the session (retention's bounded steps).
  struct TrimEpochs {
    std::string session_id;
    std::int64_t max_epochs = 0;
  };
  std::vector<TrimEpochs> trim_epochs;
  /// Inserted codes; codes expired more than a day ago are deleted with them.
  std::vector<PairingCodeRecord> insert_pairing_codes;
  struct ClaimPairingCode {
    std::string code_hash_hex;
    double at_unix_s = 0.0;
    std::string key_id;
  };
  /// Marks the code claimed, applied before insert_keys: the whole batch fails with
  /// kPairingCodeNotClaimable unless the code exists, is unclaimed, expires after at_unix_s and its
  /// maker's key is not revoked (the single writer makes this the one check of concurrent claims and
  /// of a revocation landing meanwhile).
  std::optional<ClaimPairingCode> claim_pairing_code;
};

struct StorageOptions {
  std::string path = "wikaf.db";
  bool synchronous_full = true;  ///< FULL survives power loss; NORMAL survives process crashes
  int max_group = 256;           ///< write batches per group commit at most
  int migrate_to_version = 0;    ///< 0: apply every migration; tests stop earlier to exercise a later one on old data
};

/// Where the database's bytes are: its pages by table and index (SQLite's dbstat), and the stored
/// epochs' text columns. A benchmark and an operator's figure; it reads every page (seconds on a
/// large database).
struct SpaceReport {
  struct Object {
    std::string name;        ///< a table or index (SQLite's own, e.g. sqlite_autoindex_..., included)
    std::int64_t bytes = 0;  ///< pages it occupies, bytes
  };
  std::vector<Object> objects;  ///< largest first
  std::int64_t file_bytes = 0;  ///< page count × page size
  std::int64_t epochs = 0;
  std::int64_t raw_json_bytes = 0;       ///< sum over stored epochs, as stored (compressed)
  std::int64_t estimate_json_bytes = 0;  ///< sum over stored epochs, as stored (compressed)
};

struct WriterStats {
  std::uint64_t commits = 0;
  std::uint64_t batches = 0;
  LatencyHistogram commit;  ///< one group commit, BEGIN to COMMIT done (fsync included)
  LatencyHistogram wait;    ///< one write(), queued to committed: what a caller waits
};

class Storage {
 public:
  /// Opens (creating if needed) and migrates the database; null with error on failure.
  static std::unique_ptr<Storage> open(const StorageOptions& options, std::string& error);
  ~Storage();
  Storage(const Storage&) = delete;
  Storage& operator=(const Storage&) = delete;

  /// Commits the batch (grouped with others); returns "" once committed, else the error.
  std::string write(WriteBatch batch);

  int schema_version();
  bool ping();  ///< the database answers a query
  WriterStats writer_stats();
  SpaceReport space_report();

  std::optional<SessionRecord> session(const std::string& id);
  /// Sessions ordered by id, after the given id; user, state and organisation filters optional ("" = any).
  std::vector<SessionRecord> sessions(const std::string& user, const std::string& state, const std::string& after_id,
                                      int limit, const std::string& org = "");
  /// Ids of sessions last changed (closed, or updated while open) before cutoff_unix_s, oldest first.
  std::vector<std::string> sessions_changed_before(double cutoff_unix_s, int limit);
  std::vector<SessionRecord> open_sessions();

  /// A session's epochs with n > after_n and t_s in [from, to], by n.
  std::vector<EpochRecord> epochs(const std::string& session_id, std::int64_t after_n, std::optional<double> from_t_s,
                                  std::optional<double> to_t_s, std::int64_t limit);
  std::optional<EpochRecord> epoch_by_seq(const std::string& session_id, std::int64_t seq);

  /// A key by the SHA-256 of its text (64 hex digits) or by its id; both cached for kKeyCacheTtl_s.
  std::optional<KeyRecord> key_by_hash(const std::string& hash_hex);
  std::optional<KeyRecord> key_by_id(const std::string& id);
  std::vector<KeyRecord> keys();
  /// A pairing code by the SHA-256 of its normalised text (not cached).
  std::optional<PairingCodeRecord> pairing_code(const std::string& code_hash_hex);
  int active_admin_keys();
  /// Whether any key (revoked ones too) or session of the user name is stored, in any organisation.
  bool user_known(const std::string& user);

  std::optional<BuildingRecord> building(const std::string& id);
  std::vector<BuildingRecord> buildings();  ///< by creation time, then id
  /// A building's characteristics, newest first.
  std::vector<CharacteristicRecord> characteristics(const std::string& building_id);
  std::optional<CharacteristicRecord> active_characteristic(const std::string& building_id);
  std::optional<CampaignRecord> campaign(const std::string& id);

  std::optional<RuleBaseRecord> rule_base(const std::string& version);
  /// Activations, newest first, at most `limit`.
  std::vector<RuleActivationRecord> rule_activations(int limit);
  /// A session's rule switches by from_n.
  std::vector<RuleSwitchRecord> rule_switches(const std::string& session_id);
  /// A session's checkpoint (the latest), if it has one.
  std::optional<CheckpointRecord> checkpoint(const std::string& session_id);

 private:
  struct Impl;
  explicit Storage(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace wikaf::app
