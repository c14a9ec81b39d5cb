// SessionManager's part in a cluster: leases, takeovers, handoffs and hand-backs (see the
// Ownership paragraph of session_manager.hpp).
#include <algorithm>
#include <thread>
#include <utility>

#include "server/app/cluster_bus.hpp"
#include "server/app/session_live.hpp"
#include "server/app/session_manager.hpp"
#include "server/obs/log.hpp"

namespace wikaf::app {

namespace {
/// How often a waiting request tries the lease again while the holder gives the session up.
constexpr double kTakePoll_s = 0.02;
/// How often it asks the holder again.
constexpr double kAskAgain_s = 0.5;
}  // namespace

void SessionManager::set_moved_listener(MovedListener l) {
  std::unique_lock lock(map_mutex_);
  moved_listener_ = std::move(l);
}

std::shared_ptr<SessionManager::Live> SessionManager::live_or_take(const std::string& id, SubmitResult& res) {
  if (auto live = find(id); live && !live->moved) return live;
  const auto not_open = [&](const std::optional<SessionRecord>& stored) {
    res.error = stored ? SubmitError::closed : SubmitError::not_found;
    res.detail = stored ? "session " + id + " is closed" : "no session " + id;
    return nullptr;
  };
  if (!clustered()) return not_open(storage_.session(id));
  if (!storage_.node_liveness().held) {  // other nodes see this one as gone: a lease here would not hold
    res.error = SubmitError::not_owner;
    res.detail = "session " + id + " cannot be taken while this node reconnects to the store; retry";
    return nullptr;
  }
  // One takeover of a session at a time in this process; other sessions' takeovers run beside it.
  std::lock_guard take_lock(take_mutexes_[std::hash<std::string>{}(id) % kTakeStripes]);
  if (auto live = find(id); live && !live->moved) return live;
  const double deadline_s = steady_now_s() + options_.handoff_wait_s;
  double asked_s = -1e300;
  std::string holder;    // the node that held the session before: a released lease no longer names it
  bool waiting = false;  // counted in handoff_waiters_
  struct Uncount {
    std::atomic<int>& n;
    const bool& counted;
    ~Uncount() {
      if (counted) --n;
    }
  } uncount{handoff_waiters_, waiting};
  for (;;) {
    const LeaseResult lease = storage_.acquire_lease(id, options_.node_id, options_.lease_s);
    if (!lease.previous_node_id.empty()) holder = lease.previous_node_id;
    // The record (with the lease: what a rebuild reads, at once), read after the lease: once the
    // lease is ours no other node commits to it. An unknown session gets no lease (its row
    // refers to the session) and no record.
    SessionRebuildReads read;
    if (lease.acquired) {
      read = storage_.rebuild_reads(id, kReplayPage);
      if (!read.ok) {
        storage_.release_lease(id, options_.node_id, lease.lease.token);
        res.error = SubmitError::storage;
        res.detail = "session " + id + " could not be read to take it over; retry";
        return nullptr;
      }
    } else {
      read.record = storage_.session(id);
    }
    const std::optional<SessionRecord>& stored = read.record;
    if (!stored || stored->state != "open") {
      if (lease.acquired) storage_.release_lease(id, options_.node_id, lease.lease.token);
      return not_open(stored);
    }
    if (lease.acquired) return take(*stored, lease, holder == options_.node_id ? "" : holder, res, &read);
    if (!waiting) {  // the first wait: kMaxHandoffWaiters at once
      if (++handoff_waiters_ > kMaxHandoffWaiters) {
        --handoff_waiters_;
        res.error = SubmitError::not_owner;
        res.detail = "session " + id + " is being moved between nodes; retry";
        return nullptr;
      }
      waiting = true;
    }
    if (steady_now_s() - asked_s >= kAskAgain_s) {  // asked again: a message can be missed
      if (bus_) bus_->send(kChannelHandoff, id + " " + options_.node_id);
      asked_s = steady_now_s();
    }
    if (steady_now_s() >= deadline_s) {
      res.error = SubmitError::not_owner;
      res.detail = "session " + id + " is being moved between nodes; retry";
      return nullptr;
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(kTakePoll_s));
  }
}

std::shared_ptr<SessionManager::Live> SessionManager::take(const SessionRecord& record, const LeaseResult& lease,
                                                           const std::string& previous_holder, SubmitResult& res,
                                                           const SessionRebuildReads* read) {
  std::string error;
  std::int64_t replayed = 0;
  const double started_s = steady_now_s();
  auto live = build(record, error, &replayed, read);
  if (!live) {
    storage_.release_lease(record.id, options_.node_id, lease.lease.token);
    res.error = SubmitError::storage;
    res.detail = "session " + record.id + " could not be rebuilt: " + error;
    log_event("error", "session_take_failed", {LogField::str("session_id", record.id), LogField::str("error", error)});
    return nullptr;
  }
  live->token = lease.lease.token;
  live->taken_from = previous_holder;
  ++taken_;
  if (!previous_holder.empty()) ++taken_from_other_;
  log_event("info", "session_taken",
            {LogField::str("session_id", record.id), LogField::str("from_node", previous_holder),
             LogField::num("token", static_cast<double>(lease.lease.token)),
             LogField::num("replayed_epochs", static_cast<double>(replayed)),
             LogField::num("duration_ms", (steady_now_s() - started_s) * 1e3)});
  std::unique_lock lock(map_mutex_);
  live_[record.id] = live;
  return live;
}

void SessionManager::give_up(const std::string& id, bool release) {
  if (auto live = find(id)) drop(id, live, release);
}

void SessionManager::drop(const std::string& id, const std::shared_ptr<Live>& live, bool release) {
  std::int64_t token = 0;
  {
    std::lock_guard lock(live->mutex);  // after the epoch in flight
    if (live->closed) return;
    release = release && !live->moved;  // a session found moved has no lease here to give up
    live->moved = true;
    token = live->token;
    std::unique_lock map_lock(map_mutex_);
    if (auto it = live_.find(id); it != live_.end() && it->second == live) live_.erase(it);
  }
  if (release) storage_.release_lease(id, options_.node_id, token);
  ++given_up_;
  log_event("info", "session_given_up",
            {LogField::str("session_id", id), LogField::str("released", release ? "yes" : "no")});
  MovedListener told;
  {
    std::shared_lock lock(map_mutex_);
    told = moved_listener_;
  }
  if (told) told(id);
}

int SessionManager::expire_unheld_idle() {
  if (!storage_.node_liveness().held) return 0;
  const double cutoff_unix_s = unix_now_s() - options_.idle_timeout_s;
  int n = 0;
  for (const std::string& id : storage_.unheld_open_sessions_changed_before(cutoff_unix_s, kReapBatch)) {
    // Apart from a takeover of the same session here; one in memory here is closed by expire_idle.
    std::lock_guard take_lock(take_mutexes_[std::hash<std::string>{}(id) % kTakeStripes]);
    if (find(id)) continue;
    const LeaseResult lease = storage_.acquire_lease(id, options_.node_id, options_.lease_s);
    if (!lease.acquired) continue;  // another node runs it now
    // Read again under the lease: no node commits to it meanwhile, so it is still idle or it is not.
    const std::optional<SessionRecord> stored = storage_.session(id);
    std::string error = "changed since";
    if (stored && stored->state == "open" && stored->updated_unix_s < cutoff_unix_s) {
      WriteBatch b;
      b.close_sessions.push_back({id, "idle", unix_now_s()});
      b.fences.push_back({id, options_.node_id, lease.lease.token});
      error = storage_.write(std::move(b));
    }
    storage_.release_lease(id, options_.node_id, lease.lease.token);
    if (!error.empty()) continue;
    ++n;
    log_event("info", "session_expired_unheld",
              {LogField::str("session_id", id), LogField::num("epochs", static_cast<double>(stored->epochs))});
  }
  return n;
}

SessionManager::OwnershipStats SessionManager::ownership_stats() const {
  return {taken_.load(), taken_from_other_.load(), given_up_.load(), fence_lost_.load()};
}

void SessionManager::join_cluster(ClusterBus& bus) {
  if (!clustered() || bus_) return;
  bus_ = &bus;
  bus.on(kChannelHandoff, [this](const std::string& p) { on_handoff(p); });
  bus.on(kChannelNodes, [this](const std::string& p) { on_node_up(p); });
  bus.on(kChannelErased, [this](const std::string& p) { on_erased(p); });
  cluster_worker_ = std::thread([this] { lease_loop(); });
}

void SessionManager::on_handoff(const std::string& payload) {
  const auto space = payload.find(' ');
  if (space == std::string::npos) return;
  std::string id = payload.substr(0, space);
  if (payload.substr(space + 1) == options_.node_id || !find(id)) return;
  defer(0.0, [this, id] { give_up(id, true); });
}

void SessionManager::notify_session_deleted(WriteBatch& batch, const std::string& session_id,
                                            const std::string& reason) const {
  if (clustered()) batch.notify.emplace_back(kChannelErased, "session " + session_id + " " + reason);
}

void SessionManager::notify_user_erased(WriteBatch& batch, const std::string& user) const {
  if (clustered()) batch.notify.emplace_back(kChannelErased, "user " + user);
}

void SessionManager::on_erased(const std::string& payload) {
  // The deleting node forgot the session before its write; this one forgets it (after an epoch in
  // flight, whose commit the deletion's fence refuses anyway) and tells its streams.
  if (payload.starts_with("user ")) {
    std::string user = payload.substr(5);
    defer(0.0, [this, user] { forget_user(user, "erased"); });
    return;
  }
  if (!payload.starts_with("session ")) return;
  const auto space = payload.find(' ', 8);
  if (space == std::string::npos) return;
  std::string id = payload.substr(8, space - 8), reason = payload.substr(space + 1);
  if (reason != "deleted" && reason != "expired") return;
  if (!find(id)) return;
  defer(0.0, [this, id, reason] { forget(id, reason); });
}

void SessionManager::on_node_up(const std::string& payload) {
  if (!payload.starts_with("up ")) return;
  const std::string node = payload.substr(3);
  if (node == options_.node_id) return;
  std::vector<std::string> taken;
  {
    std::shared_lock lock(map_mutex_);
    for (const auto& [id, live] : live_)
      if (live->taken_from == node) taken.push_back(id);
  }
  if (taken.empty()) return;
  log_event("info", "node_back",
            {LogField::str("node", node), LogField::num("sessions", static_cast<double>(taken.size()))});
  defer(options_.handback_delay_s, [this, taken] {
    for (const std::string& id : taken) give_up(id, true);
  });
}

void SessionManager::defer(double delay_s, std::function<void()> fn) {
  {
    std::lock_guard lock(cluster_mutex_);
    deferred_.push_back({steady_now_s() + delay_s, std::move(fn)});
  }
  cluster_cv_.notify_all();
}

bool SessionManager::renew_and_check() {
  // Without its liveness this node claims nothing (others may take its sessions at once); once it is
  // taken again, the leases are renewed, the lost ones found, and the node announces itself.
  if (!storage_.node_liveness().held) {
    liveness_lost_ = true;
    return false;
  }
  const bool back = std::exchange(liveness_lost_, false);
  const std::int64_t held = storage_.renew_leases(options_.node_id, options_.lease_s);
  if (held < 0 || static_cast<std::size_t>(held) >= open_count()) return back;
  // Fewer leases than sessions in memory: some were taken while this node could not renew (a
  // pause, a lost connection). Those are another node's now.
  std::vector<std::pair<std::string, std::int64_t>> mine;
  {
    std::shared_lock lock(map_mutex_);
    for (const auto& [id, live] : live_) mine.emplace_back(id, live->token);
  }
  bool lost = back;
  for (const auto& [id, token] : mine) {
    const auto lease = storage_.lease(id);
    if (lease && lease->node_id == options_.node_id && lease->token == token) continue;
    give_up(id, false);
    lost = true;
  }
  return lost;
}

void SessionManager::lease_loop() {
  if (bus_) bus_->send(kChannelNodes, "up " + options_.node_id);
  double next_renew_s = steady_now_s() + options_.lease_s / 3;
  std::unique_lock lock(cluster_mutex_);
  while (!cluster_stopping_) {
    double wake_s = next_renew_s;
    for (const Deferred& d : deferred_) wake_s = std::min(wake_s, d.at_s);
    cluster_cv_.wait_for(lock, std::chrono::duration<double>(std::max(0.0, wake_s - steady_now_s())));
    if (cluster_stopping_) break;
    const double now_s = steady_now_s();
    std::vector<std::function<void()>> due;
    for (auto it = deferred_.begin(); it != deferred_.end();) {
      if (it->at_s <= now_s) {
        due.push_back(std::move(it->fn));
        it = deferred_.erase(it);
      } else {
        ++it;
      }
    }
    const bool renew = now_s >= next_renew_s;
    lock.unlock();
    for (auto& fn : due) fn();
    if (renew) {
      if (renew_and_check() && bus_) bus_->send(kChannelNodes, "up " + options_.node_id);
      next_renew_s = steady_now_s() + options_.lease_s / 3;
    }
    lock.lock();
  }
}

}  // namespace wikaf::app
