#include "server/app/retention.hpp"

#include <algorithm>
#include <chrono>

#include "server/obs/clock.hpp"
#include "server/obs/log.hpp"

namespace wikaf::app {

Retention::Retention(Storage& storage, SessionManager& sessions, RetentionOptions options)
    : storage_(storage), sessions_(sessions), options_(std::move(options)) {
  if (!options_.now_unix_s) options_.now_unix_s = unix_now_s;
  if (options_.retention_days > 0 && options_.background) thread_ = std::thread([this] { loop(); });
}

Retention::~Retention() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void Retention::loop() {
  std::unique_lock lock(mutex_);
  while (!stopping_) {
    lock.unlock();
    sweep();
    lock.lock();
    cv_.wait_for(lock, std::chrono::duration<double>(options_.sweep_interval_s), [this] { return stopping_; });
  }
}

int Retention::delete_session(const std::string& id) {
  sessions_.forget(id, "expired");  // an open session leaves memory first: no epoch is stored after
  const auto rec = storage_.session(id);
  if (!rec) return 0;  // deleted meanwhile
  for (std::int64_t left = rec->epochs; left > 0; left -= kRetentionEpochsPerWrite) {
    WriteBatch b;
    b.trim_epochs.push_back({id, kRetentionEpochsPerWrite});
    if (!storage_.write(std::move(b)).empty()) return -1;
    epochs_deleted_ += static_cast<std::uint64_t>(std::min(left, kRetentionEpochsPerWrite));
    std::lock_guard lock(mutex_);
    if (stopping_) return 0;  // the rest at the next start
  }
  WriteBatch b;
  b.delete_sessions.push_back(id);  // with any epochs left (none, unless stored meanwhile)
  sessions_.notify_session_deleted(b, id, "expired");
  if (!storage_.write(std::move(b)).empty()) return -1;
  ++sessions_deleted_;
  return 1;
}

long long Retention::sweep() {
  if (!(options_.retention_days > 0)) return 0;
  ++sweeps_;
  const double cutoff_unix_s = options_.now_unix_s() - options_.retention_days * 86400.0;
  long long deleted = 0;
  for (;;) {
    const std::vector<std::string> ids = storage_.sessions_changed_before(cutoff_unix_s, kRetentionSessionsPerStep);
    if (ids.empty()) break;
    for (const std::string& id : ids) {
      const int done = delete_session(id);
      if (done < 0) {
        ++errors_;
        log_event("error", "retention_failed", {LogField::str("session_id", id)});
        return -1;
      }
      deleted += done;
      std::lock_guard lock(mutex_);
      if (stopping_) return deleted;
    }
  }
  if (deleted > 0)
    log_event("info", "retention_sweep",
              {LogField::num("sessions_deleted", static_cast<double>(deleted)),
               LogField::num("retention_days", options_.retention_days)});
  return deleted;
}

RetentionStats Retention::stats() const { return {sweeps_, sessions_deleted_, epochs_deleted_, errors_}; }

}  // namespace wikaf::app
