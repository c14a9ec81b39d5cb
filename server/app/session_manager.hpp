#pragma once
// The live sessions: one engine::Session per open session, its epochs processed in order under the
// session's own mutex, different sessions in parallel; one shared prefilter for all.
//
// Checkpoints: the engine is deterministic (the same epochs give the same estimates), and every
// epoch is stored, in processing order, before it is acknowledged. A session also stores its engine
// state (engine/session_state: the filter, the knowledge base's memory of the session, every
// member) every checkpoint_every_epochs epochs or checkpoint_interval_s seconds, whichever comes
// first, in the same write as the epoch that makes it due (atomic with it; one checkpoint per
// session, the latest). resume() at start-up and rebuild() (a takeover) restore a session from its
// checkpoint and replay through it only the epochs stored after it, which leaves it exactly where
// it stood: bit for bit what a replay from the start gives. A checkpoint of another format
// version, of other session options, or one that does not decode is ignored (log event
// checkpoint_ignored) and the session is replayed from its start. The smoothed track needs the
// whole history and always replays from the start.
//
// Rule bases: each session judges its epochs with the rule base that is active when the epoch is
// processed (RuleBases); a session switches at an epoch boundary, and every switch is stored
// (rule_switches) with the epochs, so that a replay uses the same rule base for the same epochs.
//
// Ownership (a cluster: several nodes on one PostgreSQL store, options.node_id set): at any moment
// one node runs a session, the holder of its lease (Storage::acquire_lease, lease_s, renewed every
// lease_s / 3). Every write of a session's epochs carries the lease's fencing token
// (WriteBatch::fences), so a node that lost the lease (paused past it, a takeover meanwhile) can no
// longer commit, hence never acknowledge, an epoch: it drops the session and answers not_owner. A
// node takes a session when a request for it arrives (HAProxy routes by session id): at once when
// the session has no lease, when the lease expired or when its holder's process is gone; else it
// asks the holder on the bus (wikaf_handoff) to give the session up and waits up to
// handoff_wait_s, and answers not_owner (503, Retry-After) if it did not. A taken session is
// rebuilt from storage. A node that comes back (started, or its leases found lost after a pause)
// announces itself (wikaf_nodes "up NODE"); the nodes that took sessions from it give them up after
// handback_delay_s, so that their streams reconnect to it (the hash sends them there again).
// While the node's liveness in the store is lost (Storage::node_liveness: its connection dropped,
// being taken again), other nodes may take its sessions at once: it takes no session then (not_owner),
// renews no lease, and answers the sessions in memory only while their fences hold; once the
// liveness is back it renews, gives up the sessions taken meanwhile and announces itself.
// Sessions are opened without a lease: the first request takes it where the hash points.
#include <atomic>
#include <utility>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <shared_mutex>
#include <string>
#include <thread>
#include <condition_variable>
#include <unordered_map>
#include <vector>

#include "engine/epoch.hpp"
#include "engine/prefilter.hpp"
#include "engine/session.hpp"
#include "server/codec/api_json.hpp"
#include "server/obs/clock.hpp"
#include "server/app/rule_bases.hpp"
#include "server/store/storage.hpp"

namespace wikaf::app {

struct EpochInput {
  engine::Epoch epoch;
  std::string raw_json;  ///< as received (stored, replayed after a restart)
};

/// seq_reused: a seq stored (or earlier in the batch) with other content.
/// not_owner: another node of the cluster serves the session and did not give it up in time (retry).
enum class SubmitError { none, not_found, closed, time_backwards, seq_out_of_order, seq_reused, storage, not_owner };

struct SubmitResult {
  SubmitError error = SubmitError::none;
  std::string detail;                  ///< for errors: which epoch and why
  std::vector<std::string> estimates;  ///< one per input epoch (explained if asked)
  std::size_t processed = 0;           ///< new epochs run and stored
  std::size_t replayed = 0;            ///< resent epochs answered from storage
};

struct SessionManagerOptions {
  double idle_timeout_s = 3600.0;  ///< open sessions with no activity for this long are closed
  double reap_interval_s = 1.0;    ///< how often idle sessions are looked for
  /// A checkpoint after this many epochs since the session's last one (0: not by count).
  std::int64_t checkpoint_every_epochs = 100;
  /// A checkpoint when this long has passed since the session's last one (or its start here), at
  /// its next epoch, s (0: not by time).
  double checkpoint_interval_s = 60.0;
  /// This node's id in a cluster of nodes sharing one store (PostgreSQL); "" = the only node: no
  /// leases, every open session is this process's (the embedded SQLite default).
  std::string node_id;
  double lease_s = 10.0;          ///< a session lease's length, renewed every lease_s / 3
  double handoff_wait_s = 2.0;    ///< how long a request waits for the session's holder to give it up
  double handback_delay_s = 3.0;  ///< after a node is back, when the sessions taken from it are given up
};

class ClusterBus;

class SessionManager {
 public:
  /// `rules` must outlive the manager.
  SessionManager(Storage& storage, RuleBases& rules, SessionManagerOptions options);
  ~SessionManager();

  /// Opens a session of the organisation org (stored before it is returned).
  std::optional<SessionRecord> open(const SessionSetup& setup, const std::string& user, const std::string& key_id,
                                    std::string& error, const std::string& org = "default");
  /// Runs a batch: validated as a whole first (time order, sequence numbers); then the new epochs
  /// are processed in order, stored in one atomic write, and answered after the commit. Epochs with
  /// a seq already stored (or earlier in the batch) and the same content (the SHA-256 of the canonical
  /// epoch text) are answered from storage and not processed again; with other content the whole
  /// batch is refused (seq_reused, the detail names the epoch's index and seq).
  SubmitResult submit(const std::string& session_id, const std::vector<EpochInput>& epochs, bool explain);
  /// Closes an open session; false if it is not open, or (a cluster) with *moving set if another
  /// node serves it and did not give it up in time (retry).
  bool close(const std::string& session_id, const std::string& reason, std::string& error, bool* moving = nullptr);
  /// Forgets an open session in memory (before its data is deleted; an epoch in flight finishes
  /// first) and tells the end listener why ("deleted", "erased", "expired").
  void forget(const std::string& session_id, const std::string& reason);
  /// Forgets every open session of the user in memory (before an erasure); returns their ids.
  std::vector<std::string> forget_user(const std::string& user, const std::string& reason);
  /// A cluster: adds to the write that deletes a session's data (reason "deleted" or "expired") the
  /// message that tells the node running the session to forget it at once (wikaf_erased), which
  /// closes its streams there; nothing on a single node.
  void notify_session_deleted(WriteBatch& batch, const std::string& session_id, const std::string& reason) const;
  /// The same for the write that erases a user: every node forgets the user's open sessions.
  void notify_user_erased(WriteBatch& batch, const std::string& user) const;
  /// Smoothed tracks computed at once at most. Each holds its session's whole history in memory
  /// while it runs (about 8.5 KB a stored epoch at its peak: 31 MB for an hour at 1 Hz, 0.7 GB for
  /// a day) and a core: without a bound, a few requests for a long session's smoothed track would
  /// take the machine's memory.
  static constexpr int kSmoothedTracksAtOnce = 2;
  /// One of the kSmoothedTracksAtOnce places, held while it lives: a smoothed track is computed
  /// only with one, and its caller holds it until the answer is made (the transport writes it
  /// afterwards: a client that reads slowly holds no place).
  class SmoothingPlace {
   public:
    SmoothingPlace(SmoothingPlace&& o) noexcept : taken_(std::exchange(o.taken_, nullptr)) {}
    SmoothingPlace& operator=(SmoothingPlace&&) = delete;
    ~SmoothingPlace() {
      if (taken_) taken_->fetch_sub(1);
    }

   private:
    friend class SessionManager;
    explicit SmoothingPlace(std::atomic<int>& taken) : taken_(&taken) {}
    std::atomic<int>* taken_;
  };
  /// A place, or nullopt when all are taken (the caller answers busy: waiting would hold a thread).
  std::optional<SmoothingPlace> take_smoothing_place() const;
  /// The session's track smoothed with the RTS smoother: its stored epochs replayed through a
  /// fresh engine session (deterministic) with history kept, smoothed, and returned as the stored
  /// records (number, seq, times and raw epoch) with estimate_json holding the smoothed estimate
  /// (without explanation). Open or closed sessions alike; nullopt with error if a stored epoch
  /// does not decode or fewer epochs could be read than the record counts. `place`: see above.
  std::optional<std::vector<EpochRecord>> smoothed_track(const SessionRecord& record, const SmoothingPlace& place,
                                                         std::string& error) const;
  /// Rebuilds every open session from its checkpoint and the epochs stored after it; returns how
  /// many, or -1 with error. epochs_replayed counts the epochs run through the engines.
  int resume(std::string& error, std::int64_t* epochs_replayed = nullptr);
  /// Rebuilds one open session from storage (its checkpoint and the epochs stored after it) and
  /// puts it in place of this process's copy, if any: after a takeover, the stored epochs are the
  /// truth. An epoch in flight on the old copy finishes first; later ones run on the new copy.
  /// false with error if the session is not stored, is closed, or cannot be rebuilt.
  bool rebuild(const std::string& session_id, std::string& error, std::int64_t* epochs_replayed = nullptr);
  /// Closes sessions idle for longer than the timeout; returns how many. In a cluster also those in
  /// no node's memory (expire_unheld_idle). A closed session's lease is released.
  int expire_idle();
  std::size_t open_count() const;
  /// The user and organisation of an open session in memory (nullopt if it is not open here).
  std::optional<std::pair<std::string, std::string>> open_session_owner(const std::string& session_id) const;
  /// Called after each new estimate is committed (session id, user, organisation, estimate JSON
  /// without explanation).
  using Listener = std::function<void(const std::string&, const std::string&, const std::string&, const std::string&)>;
  void set_listener(Listener listener);
  /// Called when an open session is forgotten (session id, organisation, reason).
  using EndListener = std::function<void(const std::string&, const std::string&, const std::string&)>;
  void set_end_listener(EndListener listener);
  RuleBases& rules() const { return rules_; }
  /// Called when a session this node served has moved to another node (it asked for it, or this
  /// node's lease was lost): its streams here should close so that their clients reconnect.
  using MovedListener = std::function<void(const std::string& session_id)>;
  void set_moved_listener(MovedListener listener);
  /// In a cluster (options.node_id set): starts the lease renewal and listens on the bus for
  /// handoff requests and nodes coming back; announces this node. bus must outlive the manager.
  void join_cluster(ClusterBus& bus);
  bool clustered() const { return !options_.node_id.empty(); }
  /// A cluster's counters since start: sessions taken (first taken here, or from another node),
  /// given up (handoff, hand-back, lease found lost) and commits refused by a fence.
  struct OwnershipStats {
    std::uint64_t taken = 0, taken_from_other_node = 0, given_up = 0, fence_lost = 0;
  };
  OwnershipStats ownership_stats() const;
  const std::string& node_id() const { return options_.node_id; }

 private:
  struct Live;
  std::shared_ptr<Live> find(const std::string& id) const;
  /// The session rebuilt from storage: its checkpoint, then its epochs after it. `read`, when given,
  /// holds what rebuild_reads read for it (a takeover): used instead of reading them again.
  std::shared_ptr<Live> build(const SessionRecord& record, std::string& error, std::int64_t* replayed,
                              const SessionRebuildReads* read = nullptr);
  mutable std::atomic<int> smoothing_ = 0;  ///< places taken (take_smoothing_place)
  /// Stored epochs a replay reads at a time.
  static constexpr std::int64_t kReplayPage = 2000;
  /// A replay of this many stored epochs or more reads and decodes them in a thread of its own.
  static constexpr std::int64_t kReadAheadEpochs = 512;
  /// Decodes the session's stored epochs in processing order and hands each to `each` (the
  /// setup's anchor goes into the first; `each` may take the record's texts over); false with
  /// error if one does not decode.
  /// Before each epoch, `session` is switched to the rule base the epoch was judged by (from the
  /// stored switches; epochs before the first switch use the active rule base).
  /// The stored switches go to `switches` when given. after_n > 0: `session` stands after epoch
  /// after_n (a checkpoint); it is switched to the rule base in force there, and only the later
  /// epochs are replayed. `read` (see build): its switches, and its epochs as the first page when
  /// they follow after_n.
  bool replay_stored(const SessionRecord& record, const SessionSetup& setup, engine::Session& session,
                     std::string& error, const std::function<void(EpochRecord&, const engine::Epoch&)>& each,
                     std::vector<RuleSwitchRecord>* switches = nullptr, std::int64_t after_n = 0,
                     const SessionRebuildReads* read = nullptr) const;
  /// Restores the session's stored checkpoint (read's, when given) into `engine`; returns the epoch
  /// it stands after, or 0 (engine unchanged, a log line says why) when there is none or it is ignored.
  std::int64_t restore_checkpoint(const SessionRecord& record, engine::Session& engine,
                                  const SessionRebuildReads* read = nullptr) const;
  void reaper_loop();
  /// The session in memory, or in a cluster taken over from storage: its lease acquired (asking its
  /// holder to give it up, for up to handoff_wait_s) and its state rebuilt. Null with res's error.
  std::shared_ptr<Live> live_or_take(const std::string& id, SubmitResult& res);
  std::shared_ptr<Live> take(const SessionRecord& record, const LeaseResult& lease, const std::string& previous_holder,
                             SubmitResult& res, const SessionRebuildReads* read);
  /// Drops a session from memory after an epoch in flight, gives its lease up (when it still
  /// holds it) and tells the moved listener.
  void give_up(const std::string& id, bool release);
  void drop(const std::string& id, const std::shared_ptr<Live>& live, bool release);
  void lease_loop();
  /// A cluster: closes open sessions that no node runs and that have not changed for the idle
  /// timeout (opened and never streamed, or given up and not taken again), each under a lease taken
  /// for the close and released after it, at most kReapBatch per call; returns how many.
  int expire_unheld_idle();
  static constexpr int kReapBatch = 100;
  /// Renews this node's leases; drops the sessions whose lease another node took. true if any, or
  /// if the node's liveness in the store was lost since the last renewal and is held again (then
  /// the node announces itself). Renews nothing while the liveness is lost.
  bool renew_and_check();
  void on_handoff(const std::string& payload);
  void on_node_up(const std::string& payload);
  void on_erased(const std::string& payload);
  /// Runs fn on the cluster worker thread after delay_s (handoffs, hand-backs: never on the bus's thread).
  void defer(double delay_s, std::function<void()> fn);
  /// Runs a batch's new epochs (those without a stored answer) on a copy of the session's engine
  /// and commits them with the session's progress in one write; the copy replaces the engine only
  /// after the commit. fresh[i] gets epoch i's answer, plain the unexplained estimates for the
  /// listener. false with res's error if the write failed (nothing changed then).
  bool process_new_epochs(Live& live, const std::string& session_id, const std::vector<EpochInput>& epochs,
                          const std::vector<std::optional<std::string>>& stored_answer,
                          const std::vector<std::string>& content_sha256_hex, bool explain,
                          std::vector<std::string>& fresh, std::vector<std::string>& plain, SubmitResult& res);

  Storage& storage_;
  RuleBases& rules_;
  SessionManagerOptions options_;
  mutable std::shared_mutex map_mutex_;
  std::unordered_map<std::string, std::shared_ptr<Live>> live_;
  Listener listener_;
  EndListener end_listener_;
  std::mutex reaper_mutex_;
  std::condition_variable reaper_cv_;
  bool stopping_ = false;
  std::thread reaper_;
  MovedListener moved_listener_;
  // The cluster (join_cluster): the bus, the striped locks that keep two takeovers of one session
  // apart, and one worker thread for lease renewal and deferred work.
  ClusterBus* bus_ = nullptr;
  static constexpr std::size_t kTakeStripes = 64;
  std::mutex take_mutexes_[kTakeStripes];
  /// Requests that wait here for a live holder to give its session up (live_or_take), at most
  /// kMaxHandoffWaiters at once: the others are answered not_owner (retry) at once. A paused
  /// holder never answers, and a thousand of its walkers each waiting handoff_wait_s held every
  /// handler thread, so that /readyz went unanswered and HAProxy took the healthy nodes out.
  static constexpr int kMaxHandoffWaiters = 8;
  std::atomic<int> handoff_waiters_{0};
  struct Deferred {
    double at_s;
    std::function<void()> fn;
  };
  std::mutex cluster_mutex_;
  std::condition_variable cluster_cv_;
  std::vector<Deferred> deferred_;
  bool cluster_stopping_ = false;
  bool liveness_lost_ = false;  ///< the cluster worker's: seen lost at a renewal, not yet renewed again
  std::thread cluster_worker_;
  std::atomic<std::uint64_t> taken_{0}, taken_from_other_{0}, given_up_{0}, fence_lost_{0};
};

/// The engine options of a session from its stored setup; false with error if they are invalid.
/// A session opened in a building gets the building's levels, default floor height and the
/// characteristic that was active at open, from the snapshot in its setup (not from the building
/// tables), so a replay after a restart gives the same estimates whatever was calibrated since.
bool session_options_from(const SessionRecord& record, SessionSetup& setup, engine::SessionOptions& options,
                          std::string& error);

}  // namespace wikaf::app
