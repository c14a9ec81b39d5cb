#pragma once
// Persistent storage of the service: sessions, their epochs (raw JSON as received, estimate JSON;
// stored compressed, see text_compression.hpp, and read back as the same texts) and API keys.
// `Storage` is the interface; two backends implement it: SQLite (WAL mode, a file; the only file that
// includes sqlite3.h is sqlite_storage.cpp) and PostgreSQL (a server shared by the nodes of a cluster;
// the only file that includes libpq-fe.h is postgres_storage.cpp). Storage::open picks it by the path.
//
// Writes go through one writer thread that groups whatever is queued into one transaction (group
// commit); each submitted WriteBatch is atomic (a savepoint inside the group) and write() returns
// only after the COMMIT, so a caller acknowledges nothing that is not on disk. Reads use their own
// connections (SQLite WAL: readers do not block the writer; PostgreSQL: a pool).
//
// Schema: numbered migrations schema/migrations/DIALECT/NNNN_name.sql (DIALECT: sqlite, postgresql;
// the same versions and names), embedded into the binary at build time
// (server/store/embed_migrations.cmake) and applied in order at open; the applied versions are kept
// in table schema_migrations.
#include <cstdint>
#include <functional>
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
/// The migrations compiled into this binary for the dialect ("sqlite" | "postgresql"), in version order.
const std::vector<Migration>& embedded_migrations(const std::string& dialect = "sqlite");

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
  /// The prefilter's decisions on the epoch (engine/prefilter_record), which a replay plays back;
  /// read by epoch_inputs only. Empty: the epoch asked the prefilter nothing, or the row was stored
  /// before 0012 (a replay then runs its rule base again).
  std::string decisions;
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
/// What a batch fails with when one of its fences does not hold.
inline constexpr const char* kFenceLost = "lease lost";
/// A notify payload's length at most (PostgreSQL's NOTIFY limit is 8,000 bytes).
inline constexpr std::size_t kMaxNotifyPayloadBytes = 7900;

/// A session's filter state after its epoch after_n (checkpoints; one per session, the latest).
struct CheckpointRecord {
  std::string session_id;
  std::int64_t after_n = 0;  ///< the state after the session's epoch n (n = 1, 2, ... processing order)
  int format_version = 0;    ///< the engine's session-state format version when written
  std::string state;         ///< binary; stored as BLOB (SQLite) / bytea (PostgreSQL)
  double created_unix_s = 0.0;
};

/// What rebuilding a session reads (a takeover, once its lease is held): its record, checkpoint and
/// rule switches, and the first page of its stored epochs after the checkpoint (after epoch 0
/// without one), as epoch_inputs reads them.
struct SessionRebuildReads {
  bool ok = false;  ///< every read answered (false: a read failed; the rest is then empty)
  std::optional<SessionRecord> record;
  std::optional<CheckpointRecord> checkpoint;
  std::vector<RuleSwitchRecord> switches;
  std::vector<EpochRecord> epochs;
};

/// Which node runs a session (session ownership): one lease per session.
struct LeaseRecord {
  std::string session_id;
  std::string node_id;          ///< "" once released (release_lease): no holder
  std::int64_t token = 0;       ///< fencing token: per session, increases at every change of holder
  double expires_unix_s = 0.0;  ///< by the database's clock
};

struct LeaseResult {
  bool acquired = false;
  LeaseRecord lease;             ///< ours when acquired, else the current holder's (empty when the session is unknown)
  std::string previous_node_id;  ///< who held it just before this call ("" = nobody, or released)
};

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
  struct Fence {
    std::string session_id, node_id;
    std::int64_t token = 0;
  };
  /// Checked first, inside the batch's transaction: the batch fails with kFenceLost unless node_id
  /// holds each session's lease with exactly that token and the lease has not expired (by the
  /// database's clock). Locks the lease row (PostgreSQL: SELECT ... FOR UPDATE) so that a takeover
  /// and a fenced commit are ordered.
  std::vector<Fence> fences;
  /// Cluster-wide messages, sent if and only if the batch commits (PostgreSQL: pg_notify in the
  /// batch's transaction; SQLite: handed to this process's handler after the commit).
  std::vector<std::pair<std::string, std::string>> notify;  ///< (channel, payload of at most 7,900 bytes)
};

struct StorageOptions {
  /// A SQLite file, or a PostgreSQL URL (postgresql://... or postgres://...) that selects PostgreSQL.
  std::string path = "wikaf.db";
  bool synchronous_full = true;  ///< FULL survives power loss; NORMAL survives process crashes
  int max_group = 256;           ///< write batches per group commit at most
  int migrate_to_version = 0;    ///< 0: apply every migration; tests stop earlier to exercise a later one on old data
  /// PostgreSQL: a statement is cancelled by the server after this, and given up by the client
  /// (its connection closed) 5 s later, also when the server is paused or unreachable.
  double statement_timeout_s = 30.0;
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
  std::int64_t decisions_bytes = 0;      ///< sum over stored epochs: their prefilter decisions
};

/// Storage::node_liveness.
struct NodeLiveness {
  bool held = true;              ///< every registered node's liveness stands
  std::uint64_t reconnects = 0;  ///< times it was lost and taken again
};
/// The longest wait between two attempts to take a lost node liveness again, s.
inline constexpr double kNodeReconnectMax_s = 2.0;

struct WriterStats {
  std::uint64_t commits = 0;
  std::uint64_t batches = 0;
  LatencyHistogram commit;  ///< one group commit, BEGIN to COMMIT done (fsync included)
  LatencyHistogram wait;    ///< one write(), queued to committed: what a caller waits
};

/// Whether the path names a PostgreSQL database (postgresql://... or postgres://...).
bool is_postgresql_url(const std::string& path);

class Storage {
 public:
  /// Opens (creating if needed: SQLite) and migrates the database; null with error on failure. A
  /// PostgreSQL URL (is_postgresql_url) selects PostgreSQL, anything else is a SQLite file.
  static std::unique_ptr<Storage> open(const StorageOptions& options, std::string& error);
  virtual ~Storage() = default;
  Storage(const Storage&) = delete;
  Storage& operator=(const Storage&) = delete;

  virtual std::string backend() const = 0;  ///< "sqlite" | "postgresql"

  /// Commits the batch (grouped with others); returns "" once committed, else the error.
  virtual std::string write(WriteBatch batch) = 0;

  virtual int schema_version() = 0;
  virtual bool ping() = 0;  ///< the database answers a query
  virtual WriterStats writer_stats() = 0;
  virtual SpaceReport space_report() = 0;

  virtual std::optional<SessionRecord> session(const std::string& id) = 0;
  /// Sessions ordered by id, after the given id; user, state and organisation filters optional ("" = any).
  virtual std::vector<SessionRecord> sessions(const std::string& user, const std::string& state,
                                              const std::string& after_id, int limit, const std::string& org = "") = 0;
  /// Ids of sessions last changed (closed, or updated while open) before cutoff_unix_s, oldest first.
  virtual std::vector<std::string> sessions_changed_before(double cutoff_unix_s, int limit) = 0;
  /// A cluster's idle reaper: ids of open sessions last changed before cutoff_unix_s that no node
  /// runs (no lease, a released one, or an expired one), oldest first, at most limit.
  virtual std::vector<std::string> unheld_open_sessions_changed_before(double cutoff_unix_s, int limit) = 0;
  virtual std::vector<SessionRecord> open_sessions() = 0;

  /// A session's epochs with n > after_n and t_s in [from, to], by n.
  virtual std::vector<EpochRecord> epochs(const std::string& session_id, std::int64_t after_n,
                                          std::optional<double> from_t_s, std::optional<double> to_t_s,
                                          std::int64_t limit) = 0;
  /// A session's epochs with n > after_n, by n, up to limit, without their estimates (estimate_json
  /// empty): what a replay reads (a takeover, a resume, the smoothed track), and cheaper to read.
  virtual std::vector<EpochRecord> epoch_inputs(const std::string& session_id, std::int64_t after_n,
                                                std::int64_t limit) = 0;
  virtual std::optional<EpochRecord> epoch_by_seq(const std::string& session_id, std::int64_t seq) = 0;

  /// A key by the SHA-256 of its text (64 hex digits) or by its id; both cached for kKeyCacheTtl_s.
  virtual std::optional<KeyRecord> key_by_hash(const std::string& hash_hex) = 0;
  virtual std::optional<KeyRecord> key_by_id(const std::string& id) = 0;
  virtual std::vector<KeyRecord> keys() = 0;
  /// A pairing code by the SHA-256 of its normalised text (not cached).
  virtual std::optional<PairingCodeRecord> pairing_code(const std::string& code_hash_hex) = 0;
  virtual int active_admin_keys() = 0;
  /// Whether any key (revoked ones too) or session of the user name is stored, in any organisation.
  virtual bool user_known(const std::string& user) = 0;

  virtual std::optional<BuildingRecord> building(const std::string& id) = 0;
  virtual std::vector<BuildingRecord> buildings() = 0;  ///< by creation time, then id
  /// A building's characteristics, newest first.
  virtual std::vector<CharacteristicRecord> characteristics(const std::string& building_id) = 0;
  virtual std::optional<CharacteristicRecord> active_characteristic(const std::string& building_id) = 0;
  virtual std::optional<CampaignRecord> campaign(const std::string& id) = 0;

  virtual std::optional<RuleBaseRecord> rule_base(const std::string& version) = 0;
  /// Activations, newest first, at most `limit`.
  virtual std::vector<RuleActivationRecord> rule_activations(int limit) = 0;
  /// A session's rule switches by from_n.
  virtual std::vector<RuleSwitchRecord> rule_switches(const std::string& session_id) = 0;

  /// A session's checkpoint (the latest), if it has one.
  virtual std::optional<CheckpointRecord> checkpoint(const std::string& session_id) = 0;
  /// session, checkpoint, rule_switches and epoch_inputs (page of them) of one session, read at once:
  /// PostgreSQL sends the four in one pipeline (one round trip, not four), SQLite reads them one
  /// after another.
  virtual SessionRebuildReads rebuild_reads(const std::string& session_id, std::int64_t page) = 0;

  /// Takes the session's lease for node_id for lease_s: granted when the session has no lease,
  /// when node_id holds it already (extended, token unchanged), when it has expired, or when its
  /// holder node is gone (its liveness, see register_node, has ended: PostgreSQL, the holder's
  /// advisory lock is free, its process or connection ended; SQLite, its row in `nodes` is gone,
  /// deleted when its Storage closes). A change of holder increments the token. Else not acquired,
  /// with the holder's lease.
  virtual LeaseResult acquire_lease(const std::string& session_id, const std::string& node_id, double lease_s) = 0;
  /// Extends every lease node_id holds by lease_s from now (one statement); returns how many it holds.
  virtual std::int64_t renew_leases(const std::string& node_id, double lease_s) = 0;
  /// Gives a lease up (a handoff); only when node_id holds it with that token. The lease stays with
  /// no holder (node_id "", expired) and its token, so the next holder's token is higher.
  virtual void release_lease(const std::string& session_id, const std::string& node_id, std::int64_t token) = 0;
  virtual std::optional<LeaseRecord> lease(const std::string& session_id) = 0;
  /// Marks node_id alive for the life of this Storage (PostgreSQL: a session-level advisory lock
  /// on a dedicated connection, plus a row in `nodes`; SQLite: the row only). false with error
  /// (PostgreSQL: also when a live node holds node_id). PostgreSQL frees the lock once its server
  /// process has ended the closed (or broken) connection: soon after, not at the same instant.
  virtual bool register_node(const std::string& node_id, std::string& error) = 0;
  /// Whether the liveness of the nodes registered here stands now, and how often it was taken
  /// again. PostgreSQL: the advisory locks on their connection; when that connection drops (its
  /// server process ended, a server restart), held is false until a new connection (tried again
  /// after 0.1 s, doubling up to kNodeReconnectMax_s) has taken every lock again. SQLite, or no
  /// node registered: always held.
  virtual NodeLiveness node_liveness() = 0;
  /// Receives the notify messages of every node (this one's included) on the given channels, on a
  /// thread of the storage's own; after a lost and re-established listening connection it gets
  /// ("", "reconnected") so that caches can be flushed. Set once, before the first write.
  using NotificationHandler = std::function<void(const std::string& channel, const std::string& payload)>;
  virtual void set_notification_handler(std::vector<std::string> channels, NotificationHandler handler) = 0;

 protected:
  Storage() = default;
};

}  // namespace wikaf::app
