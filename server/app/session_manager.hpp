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
enum class SubmitError { none, not_found, closed, time_backwards, seq_out_of_order, seq_reused, storage };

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
  std::int64_t checkpoint_every_epochs = 300;
  /// A checkpoint when this long has passed since the session's last one (or its start here), at
  /// its next epoch, s (0: not by time).
  double checkpoint_interval_s = 60.0;
};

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
  /// Closes an open session; false if it is not open.
  bool close(const std::string& session_id, const std::string& reason, std::string& error);
  /// Forgets an open session in memory (before its data is deleted; an epoch in flight finishes
  /// first) and tells the end listener why ("deleted", "erased", "expired").
  void forget(const std::string& session_id, const std::string& reason);
  /// Forgets every open session of the user in memory (before an erasure); returns their ids.
  std::vector<std::string> forget_user(const std::string& user, const std::string& reason);
  /// The session's track smoothed with the RTS smoother: its stored epochs replayed through a
  /// fresh engine session (deterministic) with history kept, smoothed, and returned as the stored
  /// records with estimate_json holding the smoothed estimate (without explanation). Open or closed
  /// sessions alike; nullopt with error if a stored epoch does not decode.
  std::optional<std::vector<EpochRecord>> smoothed_track(const SessionRecord& record, std::string& error) const;
  /// Rebuilds every open session from its checkpoint and the epochs stored after it; returns how
  /// many, or -1 with error. epochs_replayed counts the epochs run through the engines.
  int resume(std::string& error, std::int64_t* epochs_replayed = nullptr);
  /// Rebuilds one open session from storage (its checkpoint and the epochs stored after it) and
  /// puts it in place of this process's copy, if any: after a takeover, the stored epochs are the
  /// truth. An epoch in flight on the old copy finishes first; later ones run on the new copy.
  /// false with error if the session is not stored, is closed, or cannot be rebuilt.
  bool rebuild(const std::string& session_id, std::string& error, std::int64_t* epochs_replayed = nullptr);
  /// Closes sessions idle for longer than the timeout; returns how many.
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

 private:
  struct Live;
  std::shared_ptr<Live> find(const std::string& id) const;
  std::shared_ptr<Live> build(const SessionRecord& record, std::string& error, std::int64_t* replayed);
  /// Decodes the session's stored epochs in processing order and hands each to `each` (the
  /// setup's anchor goes into the first); false with error if one does not decode.
  /// Before each epoch, `session` is switched to the rule base the epoch was judged by (from the
  /// stored switches; epochs before the first switch use the active rule base).
  /// The stored switches go to `switches` when given. after_n > 0: `session` stands after epoch
  /// after_n (a checkpoint); it is switched to the rule base in force there, and only the later
  /// epochs are replayed.
  bool replay_stored(const SessionRecord& record, const SessionSetup& setup, engine::Session& session,
                     std::string& error, const std::function<void(const EpochRecord&, const engine::Epoch&)>& each,
                     std::vector<RuleSwitchRecord>* switches = nullptr, std::int64_t after_n = 0) const;
  /// Restores the session's stored checkpoint into `engine`; returns the epoch it stands after, or
  /// 0 (engine unchanged, a log line says why) when there is none or it is ignored.
  std::int64_t restore_checkpoint(const SessionRecord& record, engine::Session& engine) const;
  void reaper_loop();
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
};

/// The engine options of a session from its stored setup; false with error if they are invalid.
/// A session opened in a building gets the building's levels, default floor height and the
/// characteristic that was active at open, from the snapshot in its setup (not from the building
/// tables), so a replay after a restart gives the same estimates whatever was calibrated since.
bool session_options_from(const SessionRecord& record, SessionSetup& setup, engine::SessionOptions& options,
                          std::string& error);

}  // namespace wikaf::app
