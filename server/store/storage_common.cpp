// What both Storage backends share; Storage::open picks the backend.
#include "server/store/storage_common.hpp"

#include <algorithm>

#include "server/store/text_compression.hpp"

namespace wikaf::app {

bool is_postgresql_url(const std::string& path) {
  return path.rfind("postgresql://", 0) == 0 || path.rfind("postgres://", 0) == 0;
}

std::unique_ptr<Storage> Storage::open(const StorageOptions& options, std::string& error) {
  return is_postgresql_url(options.path) ? open_postgres_storage(options, error) : open_sqlite_storage(options, error);
}

std::string prepare_batch(WriteBatch& batch) {
  // Compressed here, on each caller's thread, not on the one writer thread.
  for (auto& [id, e] : batch.insert_epochs) {
    if (e.raw_json.size() > kMaxStoredTextBytes || e.estimate_json.size() > kMaxStoredTextBytes)
      return "an epoch's text is over " + std::to_string(kMaxStoredTextBytes) + " bytes";
    e.raw_json = compress_text(TextKind::raw_epoch, e.raw_json);
    e.estimate_json = compress_text(TextKind::estimate, e.estimate_json);
  }
  for (const auto& [channel, payload] : batch.notify) {
    if (payload.size() > kMaxNotifyPayloadBytes)
      return "a notify payload is over " + std::to_string(kMaxNotifyPayloadBytes) + " bytes";
    if (channel.empty() || channel.size() > 63) return "a notify channel must have 1..63 characters";
  }
  return "";
}

bool batch_changes_keys(const WriteBatch& batch) {
  return !batch.insert_keys.empty() || !batch.revoke_keys.empty() || !batch.erase_users.empty();
}

std::optional<KeyRecord> KeyCache::get(Column column, const std::string& value, const Reader& read) {
  const std::string cache_key = (column == Column::kId ? "i:" : "h:") + value;
  const auto now = std::chrono::steady_clock::now();
  std::uint64_t generation;
  {
    std::lock_guard lock(mutex_);
    generation = generation_;
    auto it = entries_.find(cache_key);
    if (it != entries_.end() && std::chrono::duration<double>(now - it->second.read_at).count() < kKeyCacheTtl_s)
      return it->second.record;
  }
  std::optional<KeyRecord> rec = read(column, value);
  std::lock_guard lock(mutex_);
  if (generation != generation_) return rec;  // a key changed meanwhile: do not keep it
  if (!rec) {
    entries_.erase(cache_key);
  } else {
    if (entries_.size() >= kKeyCacheMax) entries_.clear();
    entries_[cache_key] = CachedKey{*rec, now};
  }
  return rec;
}

void KeyCache::clear() {
  std::lock_guard lock(mutex_);
  entries_.clear();
  ++generation_;
}

void GroupCommitQueue::start(int max_group, CommitGroup commit, AfterCommit after_commit) {
  max_group_ = std::max(1, max_group);
  commit_ = std::move(commit);
  after_commit_ = std::move(after_commit);
  writer_ = std::thread([this] { loop(); });
}

std::string GroupCommitQueue::submit(Item item) {
  auto pending = std::make_unique<Pending>();
  pending->item = std::move(item);
  auto done = pending->done.get_future();
  {
    std::lock_guard lock(mutex_);
    if (stopping_ || !writer_.joinable()) return "storage is shutting down";
    queue_.push_back(std::move(pending));
  }
  cv_.notify_one();
  return done.get();
}

void GroupCommitQueue::stop() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  cv_.notify_all();
  if (writer_.joinable()) writer_.join();
}

WriterStats GroupCommitQueue::stats() {
  std::lock_guard lock(mutex_);
  return stats_;
}

void GroupCommitQueue::loop() {
  for (;;) {
    std::vector<std::unique_ptr<Pending>> group;
    {
      std::unique_lock lock(mutex_);
      cv_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
      if (queue_.empty()) return;  // stopping and drained
      while (!queue_.empty() && static_cast<int>(group.size()) < max_group_) {
        group.push_back(std::move(queue_.front()));
        queue_.pop_front();
      }
    }
    std::vector<Item*> items;
    for (auto& p : group) items.push_back(&p->item);
    const auto begun = std::chrono::steady_clock::now();
    std::vector<std::string> results = commit_(items);
    results.resize(group.size(), "no result");
    {
      const auto committed = std::chrono::steady_clock::now();
      std::lock_guard lock(mutex_);
      ++stats_.commits;
      stats_.batches += group.size();
      stats_.commit.observe(std::chrono::duration<double>(committed - begun).count());
      for (const auto& p : group) stats_.wait.observe(std::chrono::duration<double>(committed - p->queued_at).count());
    }
    std::vector<const Item*> committed;
    for (std::size_t i = 0; i < group.size(); ++i)
      if (results[i].empty()) committed.push_back(items[i]);
    if (after_commit_ && !committed.empty()) after_commit_(committed);  // before anyone is told
    for (std::size_t i = 0; i < group.size(); ++i) group[i]->done.set_value(results[i]);
  }
}

void NotificationDispatcher::set(std::vector<std::string> channels, Storage::NotificationHandler handler) {
  {
    std::lock_guard lock(mutex_);
    if (handler_ || stopping_) return;  // set once
    channels_ = std::move(channels);
    handler_ = std::move(handler);
  }
  thread_ = std::thread([this] { loop(); });
}

void NotificationDispatcher::post(const std::string& channel, const std::string& payload) {
  {
    std::lock_guard lock(mutex_);
    if (!handler_ || stopping_) return;
    if (!channel.empty() && std::find(channels_.begin(), channels_.end(), channel) == channels_.end()) return;
    queue_.emplace_back(channel, payload);
  }
  cv_.notify_one();
}

void NotificationDispatcher::stop() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void NotificationDispatcher::loop() {
  for (;;) {
    std::pair<std::string, std::string> message;
    {
      std::unique_lock lock(mutex_);
      cv_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
      if (queue_.empty()) return;  // stopping and drained
      message = std::move(queue_.front());
      queue_.pop_front();
    }
    handler_(message.first, message.second);
  }
}

}  // namespace wikaf::app
