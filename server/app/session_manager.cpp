#include "server/app/session_manager.hpp"
#include "server/app/session_live.hpp"
#include "server/app/stored_epoch_reader.hpp"
#include "server/app/smoothed_encoder.hpp"

#include <cmath>

#include "engine/prefilter_record.hpp"
#include "engine/session_state.hpp"
#include "engine/smoother.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>

#include "server/app/crypto.hpp"
#include "server/codec/json_codec.hpp"
#include "server/obs/log.hpp"
#include "engine/device_profile.hpp"
#include "server/app/prefilters.hpp"

namespace wikaf::app {

bool session_options_from(const SessionRecord& record, SessionSetup& setup, engine::SessionOptions& options,
                          std::string& error) {
  if (auto e = decode_session_setup(record.setup_json, setup)) {
    error = "session " + record.id + ": stored setup: " + e->text();
    return false;
  }
  if (!parse_motion_model(record.motion_model, options.motion_model, error)) return false;
  // The device profile's stochastic model: the paper's instruments, or a handheld phone (the same
  // options as `wikaf eval LOG --profile phone`).
  if (setup.device_profile == "phone")
    options = engine::session_options_for(engine::DeviceProfile::phone, options.motion_model);
  options.origin = setup.origin;
  if (setup.building) {  // the building as it stood when the session was opened (its snapshot)
    options.floor.levels = setup.building->levels;
    options.floor.default_floor_height_m = setup.building->default_floor_height_m;
    options.floor.characteristic = setup.building->characteristic;
  }
  return true;
}

SessionManager::SessionManager(Storage& storage, RuleBases& rules, SessionManagerOptions options)
    : storage_(storage), rules_(rules), options_(options) {
  reaper_ = std::thread([this] { reaper_loop(); });
}

SessionManager::~SessionManager() {
  {
    std::lock_guard lock(reaper_mutex_);
    stopping_ = true;
  }
  reaper_cv_.notify_all();
  if (reaper_.joinable()) reaper_.join();
  {
    std::lock_guard lock(cluster_mutex_);
    cluster_stopping_ = true;
  }
  cluster_cv_.notify_all();
  if (cluster_worker_.joinable()) cluster_worker_.join();
}

void SessionManager::reaper_loop() {
  std::unique_lock lock(reaper_mutex_);
  while (!stopping_) {
    reaper_cv_.wait_for(lock, std::chrono::duration<double>(options_.reap_interval_s));
    if (stopping_) break;
    lock.unlock();
    expire_idle();
    lock.lock();
  }
}

void SessionManager::set_listener(Listener l) {
  std::unique_lock lock(map_mutex_);
  listener_ = std::move(l);
}

std::shared_ptr<SessionManager::Live> SessionManager::find(const std::string& id) const {
  std::shared_lock lock(map_mutex_);
  auto it = live_.find(id);
  return it == live_.end() ? nullptr : it->second;
}

std::optional<std::pair<std::string, std::string>> SessionManager::open_session_owner(
    const std::string& session_id) const {
  auto live = find(session_id);
  if (!live) return std::nullopt;
  return std::make_pair(live->owner, live->org);
}

std::size_t SessionManager::open_count() const {
  std::shared_lock lock(map_mutex_);
  return live_.size();
}

std::shared_ptr<SessionManager::Live> SessionManager::build(const SessionRecord& record, std::string& error,
                                                            std::int64_t* replayed, const SessionRebuildReads* read) {
  auto live = std::make_shared<Live>(record.user, record.org);
  live->record = record;
  engine::SessionOptions options;
  if (!session_options_from(record, live->setup, options, error)) return nullptr;
  const ActiveRuleBase active = rules_.active();
  live->engine = std::make_unique<engine::Session>(options, *active.prefilter);
  live->rule_version = active.version;
  live->last_activity_s = steady_now_s();
  // The checkpoint, if there is a usable one, then the stored epochs after it in processing order.
  const std::int64_t after_n = record.epochs > 0 ? restore_checkpoint(record, *live->engine, read) : 0;
  live->checkpoint_after_n = after_n;
  live->checkpoint_at_s = live->last_activity_s;
  std::vector<RuleSwitchRecord> switches;
  std::int64_t n = 0;
  const bool ok = replay_stored(
      record, live->setup, *live->engine, error,
      [&](const EpochRecord&, const engine::Epoch& epoch) {
        live->engine->process(epoch);
        ++n;
      },
      &switches, after_n, read);
  if (!ok) return nullptr;
  live->engine->record_decisions(true);  // from here on each epoch's decisions are stored with it
  if (replayed) *replayed += n;
  // A read that failed part-way reads as the end of the epochs: the record's count tells.
  if (after_n + n != record.epochs) {
    error = "session " + record.id + ": " + std::to_string(after_n + n) + " of its " + std::to_string(record.epochs) +
            " stored epochs could be read";
    return nullptr;
  }
  if (!switches.empty()) {
    live->rule_switch_stored = true;
    live->rule_version = switches.back().version;  // where the session stands now
  }
  return live;
}

std::int64_t SessionManager::restore_checkpoint(const SessionRecord& record, engine::Session& engine,
                                                const SessionRebuildReads* read) const {
  const std::optional<CheckpointRecord> cp = read ? read->checkpoint : storage_.checkpoint(record.id);
  if (!cp) return 0;
  std::string why;
  if (cp->format_version != engine::kSessionStateFormatVersion)
    why = "format version " + std::to_string(cp->format_version) + ", this engine writes version " +
          std::to_string(engine::kSessionStateFormatVersion);
  else if (cp->after_n < 1 || cp->after_n > record.epochs)
    why = "it stands after epoch " + std::to_string(cp->after_n) + " of " + std::to_string(record.epochs);
  else if (!engine::decode_session_state(cp->state, engine, why) && why.empty())
    why = "it does not decode";
  if (why.empty()) return cp->after_n;
  log_event("warn", "checkpoint_ignored",
            {LogField::str("session_id", record.id), LogField::num("after_n", static_cast<double>(cp->after_n)),
             LogField::str("reason", why + "; replayed from the start")});
  return 0;
}

bool SessionManager::replay_stored(const SessionRecord& record, const SessionSetup& setup, engine::Session& session,
                                   std::string& error,
                                   const std::function<void(EpochRecord&, const engine::Epoch&)>& each,
                                   std::vector<RuleSwitchRecord>* switches_out, std::int64_t after_n,
                                   const SessionRebuildReads* read) const {
  const std::vector<RuleSwitchRecord> switches = read ? read->switches : storage_.rule_switches(record.id);
  if (switches_out) *switches_out = switches;
  std::size_t next_switch = 0;
  // An epoch stored with its prefilter decisions is replayed on them (played back by `recorded`);
  // one stored without (before migration 0012) is judged again by the rule base in force then.
  const engine::Prefilter* in_force = &session.prefilter();
  engine::RecordedPrefilter recorded;
  // However the replay ends, the session is left with the rule base in force, never with
  // `recorded`, which ends with this call.
  struct LeaveInForce {
    engine::Session& session;
    const engine::Prefilter*& in_force;
    ~LeaveInForce() { session.set_prefilter(*in_force); }
  } leave{session, in_force};
  bool warned = false;
  // From a checkpoint: the rule base in force after epoch after_n is the last switch up to it.
  for (; next_switch < switches.size() && switches[next_switch].from_n <= after_n; ++next_switch)
    if (next_switch + 1 == switches.size() || switches[next_switch + 1].from_n > after_n) {
      auto prefilter = rules_.by_version(switches[next_switch].version, error);
      if (!prefilter) {
        error = "session " + record.id + " after its checkpoint at epoch " + std::to_string(after_n) + ": " + error;
        return false;
      }
      in_force = &*prefilter;  // kept alive by the rule bases' cache
      session.set_prefilter(*in_force);
    }
  // The first page as read with the checkpoint, when the replay starts where that checkpoint stands.
  const bool prefetched = read && after_n == (read->checkpoint ? read->checkpoint->after_n : 0);
  // A long replay reads and decodes ahead in a thread of its own, beside the engine.
  StoredEpochReader reader(storage_, record.id, after_n, kReplayPage, prefetched ? &read->epochs : nullptr,
                           record.epochs - after_n >= kReadAheadEpochs);
  while (ReadEpoch* r = reader.next()) {
    EpochRecord& e = r->record;  // `each` may take its texts over; its number stays
    if (!r->decodes) {
      error = "session " + record.id + " epoch " + std::to_string(e.n) + ": stored epoch does not decode";
      return false;
    }
    if (e.n == 1 && setup.anchor && !r->epoch.anchor) r->epoch.anchor = setup.anchor;
    for (; next_switch < switches.size() && switches[next_switch].from_n <= e.n; ++next_switch) {
      auto prefilter = rules_.by_version(switches[next_switch].version, error);
      if (!prefilter) {
        error = "session " + record.id + " epoch " + std::to_string(e.n) + ": " + error;
        return false;
      }
      in_force = &*prefilter;  // kept alive by the rule bases' cache
    }
    if (!e.decisions.empty() && !r->decisions_play && !warned) {  // a damaged row: its rule base judges it again
      log_event("warn", "stored_decisions_ignored",
                {LogField::str("session_id", record.id), LogField::num("n", static_cast<double>(e.n)),
                 LogField::str("reason", r->why + "; judged again by its rule base")});
      warned = true;
    }
    if (r->decisions_play) recorded.play(std::move(r->played));
    session.set_prefilter(r->decisions_play ? static_cast<const engine::Prefilter&>(recorded) : *in_force);
    each(e, r->epoch);
    recorded.drop();
    if (recorded.unplayed() > 0 || recorded.unused() > 0) {
      error = "session " + record.id + " epoch " + std::to_string(e.n) +
              ": the replay did not ask the prefilter what the live run asked it (stored decisions " +
              (recorded.unused() > 0 ? "unused" : "missing") + ")";
      return false;
    }
  }
  return true;
}

std::optional<SessionManager::SmoothingPlace> SessionManager::take_smoothing_place() const {
  for (int now = smoothing_.load(); now < kSmoothedTracksAtOnce;)
    if (smoothing_.compare_exchange_weak(now, now + 1)) return SmoothingPlace(smoothing_);
  return std::nullopt;
}

std::optional<std::vector<EpochRecord>> SessionManager::smoothed_track(const SessionRecord& record,
                                                                       const SmoothingPlace&,
                                                                       std::string& error) const {
  SessionSetup setup;
  engine::SessionOptions options;
  if (!session_options_from(record, setup, options, error)) return std::nullopt;
  options.keep_history = true;
  engine::Session session(options, *rules_.active().prefilter);
  std::vector<EpochRecord> records;
  std::vector<engine::Estimate> estimates;
  const auto stored = static_cast<std::size_t>(std::max<std::int64_t>(0, record.epochs));
  session.reserve_history(stored);
  records.reserve(stored);
  estimates.reserve(stored);
  const bool ok = replay_stored(record, setup, session, error, [&](EpochRecord& e, const engine::Epoch& epoch) {
    estimates.push_back(session.process(epoch));
    EpochRecord& r = records.emplace_back();  // what a track item reads: the estimate is set below
    r.n = e.n, r.seq = e.seq, r.t_s = e.t_s, r.raw_json = std::move(e.raw_json), r.received_unix_s = e.received_unix_s;
  });
  if (!ok) return std::nullopt;
  // A read that failed part-way reads as the end of the epochs (epoch_inputs), and so do epochs
  // deleted while they were read: a shorter track is an error, not an answer. More than the record
  // counts: epochs stored since it was read.
  if (static_cast<std::int64_t>(records.size()) < record.epochs) {
    error = "session " + record.id + ": " + std::to_string(records.size()) + " of its " +
            std::to_string(record.epochs) + " stored epochs could be read";
    return std::nullopt;
  }
  // A long track's estimates are encoded beside the backward pass, as they become final (a short
  // one's after it, as its replay reads without a thread). The encoder goes before `estimates` and
  // `records` (declared after them): its thread stops before they do, also when the pass throws.
  SmoothedEncoder encoder(records, static_cast<std::int64_t>(records.size()) >= kReadAheadEpochs);
  engine::smooth_in_place(session, estimates,
                          [&](std::size_t first, std::span<engine::Estimate> all) { encoder.progress(first, all); });
  encoder.finish(estimates);
  return records;
}

int SessionManager::resume(std::string& error, std::int64_t* epochs_replayed) {
  int n = 0;
  if (clustered()) return 0;  // a cluster's sessions are taken on demand, by the node a request reaches
  for (const SessionRecord& r : storage_.open_sessions()) {
    std::string why;
    auto live = build(r, why, epochs_replayed);
    if (!live) {
      // One session that cannot be rebuilt (a stored epoch that no longer decodes, a rule base
      // that is gone) must not keep the service and every other session from starting: it is
      // closed (reason resume_failed; the log's session_resume_failed event says why), and its
      // epochs stay stored.
      log_event("error", "session_resume_failed", {LogField::str("session_id", r.id), LogField::str("error", why)});
      WriteBatch b;
      b.close_sessions.push_back({r.id, "resume_failed", unix_now_s()});
      if (std::string e = storage_.write(std::move(b)); !e.empty()) {
        error = "session " + r.id + " could not be rebuilt (" + why + ") nor closed: " + e;
        return -1;
      }
      continue;
    }
    std::unique_lock lock(map_mutex_);
    live_[r.id] = live;
    ++n;
  }
  return n;
}

bool SessionManager::rebuild(const std::string& session_id, std::string& error, std::int64_t* epochs_replayed) {
  const std::shared_ptr<Live> old = find(session_id);
  std::unique_lock<std::mutex> old_lock;
  if (old) old_lock = std::unique_lock(old->mutex);  // an epoch in flight here commits first
  const std::optional<SessionRecord> record = storage_.session(session_id);
  if (!record) {
    error = "no session " + session_id;
    return false;
  }
  if (record->state != "open") {
    error = "session " + session_id + " is closed";
    return false;
  }
  auto live = build(*record, error, epochs_replayed);
  if (!live) return false;
  std::unique_lock lock(map_mutex_);
  live_[session_id] = live;
  if (old) old->superseded = true;
  return true;
}

std::optional<SessionRecord> SessionManager::open(const SessionSetup& setup, const std::string& user,
                                                  const std::string& key_id, std::string& error,
                                                  const std::string& org) {
  SessionRecord r;
  r.id = "s_" + to_hex(random_bytes(12));
  r.user = user;
  r.org = org;
  r.key_id = key_id;
  r.device_profile = setup.device_profile;
  r.motion_model = setup.motion_model;
  SessionSetup stored = setup;
  stored.user = user;
  r.setup_json = encode_session_setup(stored);
  r.created_unix_s = r.updated_unix_s = unix_now_s();
  auto live = build(r, error, nullptr);
  if (!live) return std::nullopt;
  WriteBatch b;
  b.insert_sessions.push_back(r);
  if (std::string e = storage_.write(std::move(b)); !e.empty()) {
    error = e;
    return std::nullopt;
  }
  if (clustered()) return r;  // no lease yet: the first request takes it where the hash sends it
  std::unique_lock lock(map_mutex_);
  live_[r.id] = live;
  return r;
}

namespace {

/// A batch's epochs that were stored before (answered from storage) and its new ones by seq.
struct BatchPlan {
  std::vector<std::optional<std::string>> stored_answer;     ///< per epoch: the stored estimate
  std::vector<std::string> content_sha256_hex;               ///< per epoch: of its canonical text
  std::unordered_map<std::int64_t, std::size_t> new_by_seq;  ///< seq -> index of the new epoch in the batch
};

std::string time_backwards_detail(const std::string& where, double t_s, double last_t_s) {
  char buf[160];
  std::snprintf(buf, sizeof buf, ": t_s %.6g is before the session's last epoch at t_s %.6g", t_s, last_t_s);
  return where + buf;
}

/// The hash a stored epoch's content is compared by: its own, or for a row stored before the hash
/// was kept, the hash of its raw text decoded again; empty if that text does not decode.
std::string stored_content_hash(const EpochRecord& rec) {
  if (!rec.content_sha256_hex.empty()) return rec.content_sha256_hex;
  std::vector<engine::Epoch> decoded;
  if (decode_epochs(rec.raw_json, decoded, nullptr, SeqRule::optional) || decoded.size() != 1) return "";
  return sha256_hex(canonical_epoch_text(decoded[0]));
}

bool seq_reused(const std::string& where, std::int64_t seq, SubmitResult& res) {
  res.error = SubmitError::seq_reused;
  res.detail = where + ": seq " + std::to_string(seq) +
               " was sent before with other content (a retry resends the same epoch; a new epoch takes a new seq); "
               "nothing of the batch was stored";
  return false;
}

/// Validates a whole batch against the session's progress: which epochs are resent (their stored
/// answers; the same seq with other content is refused), and that the new ones keep time and seq
/// order. false with res's error on the first epoch that does not: then nothing of the batch is run.
bool plan_batch(Storage& storage, const std::string& session_id, const SessionRecord& record,
                const std::vector<EpochInput>& epochs, BatchPlan& plan, SubmitResult& res) {
  plan.stored_answer.assign(epochs.size(), std::nullopt);
  plan.content_sha256_hex.clear();
  plan.content_sha256_hex.reserve(epochs.size());
  for (const EpochInput& in : epochs) plan.content_sha256_hex.push_back(sha256_hex(canonical_epoch_text(in.epoch)));
  std::int64_t last_seq = record.last_seq;
  std::optional<double> last_t = record.last_t_s;
  for (std::size_t i = 0; i < epochs.size(); ++i) {
    const engine::Epoch& e = epochs[i].epoch;
    const auto where = [&] {
      return "epoch " + std::to_string(i) + (e.seq >= 0 ? " (seq " + std::to_string(e.seq) + ")" : "");
    };
    if (e.seq >= 0 && e.seq <= last_seq) {
      if (auto first = plan.new_by_seq.find(e.seq); first != plan.new_by_seq.end()) {
        // repeated within the batch: answered with the first, if it is the same epoch
        if (plan.content_sha256_hex[first->second] != plan.content_sha256_hex[i])
          return seq_reused(where(), e.seq, res);
        continue;
      }
      auto rec = storage.epoch_by_seq(session_id, e.seq);
      if (!rec) {
        if (last_t && e.t_s < *last_t) {
          res.error = SubmitError::time_backwards;
          res.detail = time_backwards_detail(where(), e.t_s, *last_t);
        } else {
          res.error = SubmitError::seq_out_of_order;
          res.detail = where() + ": seq must increase (last seq " + std::to_string(last_seq) + ")";
        }
        return false;
      }
      const std::string stored_hash = stored_content_hash(*rec);
      if (!stored_hash.empty() && stored_hash != plan.content_sha256_hex[i]) return seq_reused(where(), e.seq, res);
      plan.stored_answer[i] = rec->estimate_json;
      continue;
    }
    if (last_t && e.t_s < *last_t) {
      res.error = SubmitError::time_backwards;
      res.detail = time_backwards_detail(where(), e.t_s, *last_t);
      return false;
    }
    if (e.seq >= 0) {
      last_seq = e.seq;
      plan.new_by_seq[e.seq] = i;
    }
    last_t = e.t_s;
  }
  return true;
}

/// The answers in input order: stored ones (replayed), fresh ones, and a seq repeated within the
/// batch with its first occurrence's answer.
void answer_in_order(const std::vector<EpochInput>& epochs, const BatchPlan& plan,
                     const std::vector<std::string>& fresh, bool explain, SubmitResult& res) {
  for (std::size_t i = 0; i < epochs.size(); ++i) {
    if (plan.stored_answer[i]) {
      res.estimates.push_back(explain ? *plan.stored_answer[i] : strip_explanation(*plan.stored_answer[i]));
      ++res.replayed;
    } else if (!fresh[i].empty()) {
      res.estimates.push_back(fresh[i]);
    } else {
      const std::size_t first = plan.new_by_seq.at(epochs[i].epoch.seq);
      res.estimates.push_back(fresh[first]);
      ++res.replayed;
    }
  }
}

}  // namespace

SubmitResult SessionManager::submit(const std::string& session_id, const std::vector<EpochInput>& epochs,
                                    bool explain) {
  SubmitResult res;
  std::shared_ptr<Live> live;
  std::unique_lock<std::mutex> lock;
  for (;;) {  // a session rebuilt meanwhile is found again
    live = live_or_take(session_id, res);
    if (!live) return res;
    lock = std::unique_lock(live->mutex);
    if (!live->superseded) break;
    lock.unlock();
  }
  if (live->moved) {
    res.error = SubmitError::not_owner;
    res.detail = "session " + session_id + " has moved to another node; retry";
    return res;
  }
  if (live->closed) {
    res.error = SubmitError::closed;
    res.detail = "session " + session_id + " is closed";
    return res;
  }
  // 1. Validate the whole batch: which epochs are resent, and that the new ones keep time order.
  BatchPlan plan;
  if (!plan_batch(storage_, session_id, live->record, epochs, plan, res)) return res;
  // 2. Process the new epochs on a copy of the engine (kept only if the commit succeeds).
  std::vector<std::string> fresh(epochs.size());
  std::vector<std::string> plain;  // for the listener
  if (!process_new_epochs(*live, session_id, epochs, plan.stored_answer, plan.content_sha256_hex, explain, fresh, plain,
                          res))
    return res;
  live->last_activity_s = steady_now_s();
  // 3. Answer in input order.
  answer_in_order(epochs, plan, fresh, explain, res);
  if (listener_)
    for (const std::string& p : plain) listener_(session_id, live->record.user, live->org, p);
  return res;
}

bool SessionManager::process_new_epochs(Live& live, const std::string& session_id,
                                        const std::vector<EpochInput>& epochs,
                                        const std::vector<std::optional<std::string>>& stored_answer,
                                        const std::vector<std::string>& content_sha256_hex, bool explain,
                                        std::vector<std::string>& fresh, std::vector<std::string>& plain,
                                        SubmitResult& res) {
  auto work = std::make_unique<engine::Session>(*live.engine);
  SessionRecord progress = live.record;
  WriteBatch batch;
  // A rule-base swap takes effect here, at the epoch boundary, and is stored with the epochs.
  const ActiveRuleBase rules = rules_.active();
  const bool rule_switch = rules.version != live.rule_version || !live.rule_switch_stored;
  if (rule_switch) {
    work->set_prefilter(*rules.prefilter);
    batch.insert_rule_switches.push_back(RuleSwitchRecord{session_id, progress.epochs + 1, rules.version});
  }
  const double now = unix_now_s();
  for (std::size_t i = 0; i < epochs.size(); ++i) {
    if (stored_answer[i]) continue;
    const engine::Epoch& in = epochs[i].epoch;
    if (in.seq >= 0 && in.seq <= progress.last_seq) continue;  // a repeat of a new epoch in this batch
    engine::Epoch e = in;
    if (progress.epochs == 0 && live.setup.anchor && !e.anchor) e.anchor = live.setup.anchor;
    const engine::Estimate est = work->process(e);
    rules_.count_firings(rules.version, est.reasons);
    EpochRecord rec;
    rec.n = ++progress.epochs;
    rec.seq = in.seq;
    rec.t_s = in.t_s;
    rec.raw_json = epochs[i].raw_json;
    EncodedEstimate encoded = encode_estimate_both(est, true);
    rec.estimate_json = std::move(encoded.with_explanation);
    rec.received_unix_s = now;
    rec.content_sha256_hex = content_sha256_hex[i];
    rec.decisions = work->take_last_decisions();
    fresh[i] = explain ? rec.estimate_json : encoded.plain;
    if (listener_) plain.push_back(std::move(encoded.plain));
    if (in.seq >= 0) progress.last_seq = in.seq;
    progress.last_t_s = in.t_s;
    batch.insert_epochs.emplace_back(session_id, std::move(rec));
    ++res.processed;
  }
  if (res.processed == 0) return true;
  progress.updated_unix_s = now;
  batch.update_progress.push_back(progress);
  // A checkpoint when due, in the same write as the epochs that make it due (atomic with them).
  const double steady_s = steady_now_s();
  const std::int64_t since = progress.epochs - live.checkpoint_after_n;
  const bool checkpoint =
      (options_.checkpoint_every_epochs > 0 && since >= options_.checkpoint_every_epochs) ||
      (options_.checkpoint_interval_s > 0 && steady_s - live.checkpoint_at_s >= options_.checkpoint_interval_s);
  if (checkpoint)
    batch.put_checkpoints.push_back(CheckpointRecord{session_id, progress.epochs, engine::kSessionStateFormatVersion,
                                                     engine::encode_session_state(*work), now});
  if (clustered()) batch.fences.push_back({session_id, options_.node_id, live.token});
  if (std::string err = storage_.write(std::move(batch)); !err.empty()) {
    if (err == kFenceLost) {  // another node holds the session now: nothing was stored or answered
      ++fence_lost_;
      live.moved = true;
      if (auto self = find(session_id); self.get() == &live)
        defer(0.0, [this, session_id, self] { drop(session_id, self, false); });
      res.error = SubmitError::not_owner;
      res.detail = "session " + session_id + " has moved to another node; retry";
      return false;
    }
    res.error = SubmitError::storage;
    res.detail = err;
    return false;
  }
  if (checkpoint) {
    live.checkpoint_after_n = progress.epochs;
    live.checkpoint_at_s = steady_s;
  }
  live.engine = std::move(work);
  live.record = progress;
  live.rule_version = rules.version;
  live.rule_switch_stored = true;
  return true;
}

bool SessionManager::close(const std::string& session_id, const std::string& reason, std::string& error, bool* moving) {
  SubmitResult taken;
  auto live = reason == "idle" ? find(session_id) : live_or_take(session_id, taken);
  if (moving) *moving = taken.error == SubmitError::not_owner;
  if (!live) {
    error = taken.error == SubmitError::not_owner ? taken.detail : "session " + session_id + " is not open";
    return false;
  }
  std::lock_guard lock(live->mutex);
  if (live->moved) {
    if (moving) *moving = true;
    error = "session " + session_id + " has moved to another node; retry";
    return false;
  }
  if (live->closed) {
    error = "session " + session_id + " is not open";
    return false;
  }
  WriteBatch b;
  b.close_sessions.push_back({session_id, reason, unix_now_s()});
  if (clustered()) b.fences.push_back({session_id, options_.node_id, live->token});
  if (std::string e = storage_.write(std::move(b)); !e.empty()) {
    if (e == kFenceLost) {
      ++fence_lost_;
      if (moving) *moving = true;
      live->moved = true;
      defer(0.0, [this, session_id, live] { drop(session_id, live, false); });
      error = "session " + session_id + " has moved to another node; retry";
      return false;
    }
    error = e;
    return false;
  }
  live->closed = true;
  if (clustered()) storage_.release_lease(session_id, options_.node_id, live->token);
  std::unique_lock map_lock(map_mutex_);
  live_.erase(session_id);
  return true;
}

void SessionManager::forget(const std::string& session_id, const std::string& reason) {
  auto live = find(session_id);
  if (!live) return;
  {
    std::lock_guard lock(live->mutex);
    if (live->closed) return;
    live->closed = true;
    std::unique_lock map_lock(map_mutex_);
    live_.erase(session_id);
  }
  EndListener told;
  {
    std::shared_lock lock(map_mutex_);
    told = end_listener_;
  }
  if (told) told(session_id, live->org, reason);
}

std::vector<std::string> SessionManager::forget_user(const std::string& user, const std::string& reason) {
  std::vector<std::string> ids;
  {
    std::shared_lock lock(map_mutex_);
    for (const auto& [id, live] : live_)
      if (live->owner == user) ids.push_back(id);
  }
  for (const std::string& id : ids) forget(id, reason);
  return ids;
}

void SessionManager::set_end_listener(EndListener l) {
  std::unique_lock lock(map_mutex_);
  end_listener_ = std::move(l);
}

int SessionManager::expire_idle() {
  std::vector<std::string> idle;
  const double now = steady_now_s();
  {
    std::shared_lock lock(map_mutex_);
    for (const auto& [id, live] : live_) {
      std::unique_lock session_lock(live->mutex, std::try_to_lock);
      if (session_lock.owns_lock() && now - live->last_activity_s > options_.idle_timeout_s) idle.push_back(id);
    }
  }
  int n = 0;
  std::string error;
  for (const auto& id : idle) n += close(id, "idle", error);
  if (clustered()) n += expire_unheld_idle();
  return n;
}

}  // namespace wikaf::app
