#pragma once
// What both Storage backends share (sqlite_storage.cpp, postgres_storage.cpp): the preparation of a
// batch on its caller's thread (the texts compressed, the limits checked), the group-commit queue
// with its one writer thread, the key cache, and the thread that hands notifications to the
// handler. Internal to server/store.
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <future>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include "server/store/storage.hpp"

namespace wikaf::app {

std::unique_ptr<Storage> open_sqlite_storage(const StorageOptions& options, std::string& error);
std::unique_ptr<Storage> open_postgres_storage(const StorageOptions& options, std::string& error);

/// Compresses the epochs' texts (text_compression) and checks the limits of texts and notify
/// payloads; "" or the error (the batch is then not written).
std::string prepare_batch(WriteBatch& batch);

/// Whether a committed batch changed keys (the key cache is then cleared before anyone is told).
bool batch_changes_keys(const WriteBatch& batch);

/// Known keys, by id and by hash, as last read. Every HTTP request and every WebSocket message checks
/// its key; a query each would make them wait behind any other read. A key written here (created or
/// revoked) clears the cache when its commit is done, so the node's own changes take effect at once;
/// a change made by another process (`wikaf keys revoke` on the file, another node) within
/// kKeyCacheTtl_s. Unknown keys are not cached: guessing costs a query, and cannot fill memory.
class KeyCache {
 public:
  static constexpr double kKeyCacheTtl_s = 1.0;
  static constexpr std::size_t kKeyCacheMax = 10000;
  enum class Column { kId, kHash };
  using Reader = std::function<std::optional<KeyRecord>(Column column, const std::string& value)>;

  /// The key whose id or hash is value, from the cache or else by read().
  std::optional<KeyRecord> get(Column column, const std::string& value, const Reader& read);
  void clear();

 private:
  struct CachedKey {
    KeyRecord record;
    std::chrono::steady_clock::time_point read_at;
  };
  std::mutex mutex_;
  std::unordered_map<std::string, CachedKey> entries_;  ///< by "i:" + id and "h:" + hash
  std::uint64_t generation_ = 0;                        ///< a read older than the last clear is not cached
};

/// The queue of write batches and the one writer thread that commits whatever is queued as one group
/// (at most max_group batches). The backend's commit function runs a group in one transaction, each
/// batch in a savepoint, and returns each batch's result ("" committed, else the error).
class GroupCommitQueue {
 public:
  struct Item {
    WriteBatch batch;
    /// Instead of the batch: an operation of the backend run in the group's transaction (SQLite's
    /// leases and nodes, which need the one writer connection).
    std::function<std::string()> op;
  };
  using CommitGroup = std::function<std::vector<std::string>(const std::vector<Item*>& group)>;
  /// After a group's commit, before its callers are told: the committed items (results "").
  using AfterCommit = std::function<void(const std::vector<const Item*>& committed)>;

  GroupCommitQueue() = default;
  GroupCommitQueue(const GroupCommitQueue&) = delete;
  GroupCommitQueue& operator=(const GroupCommitQueue&) = delete;
  ~GroupCommitQueue() { stop(); }

  void start(int max_group, CommitGroup commit, AfterCommit after_commit);
  /// Queues the item and waits for its group's commit; "" or the error.
  std::string submit(Item item);
  /// Drains the queue and joins the writer thread (no submit is accepted after).
  void stop();
  WriterStats stats();

 private:
  struct Pending {
    Item item;
    std::promise<std::string> done;
    std::chrono::steady_clock::time_point queued_at = std::chrono::steady_clock::now();
  };
  void loop();

  int max_group_ = 256;
  CommitGroup commit_;
  AfterCommit after_commit_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<std::unique_ptr<Pending>> queue_;
  bool stopping_ = false;
  WriterStats stats_;
  std::thread writer_;
};

/// Hands (channel, payload) messages to the handler on a thread of its own, in order; only the
/// channels given at set() (and ("", ...) messages) are handed on.
class NotificationDispatcher {
 public:
  NotificationDispatcher() = default;
  NotificationDispatcher(const NotificationDispatcher&) = delete;
  NotificationDispatcher& operator=(const NotificationDispatcher&) = delete;
  ~NotificationDispatcher() { stop(); }

  void set(std::vector<std::string> channels, Storage::NotificationHandler handler);
  void post(const std::string& channel, const std::string& payload);
  void stop();

 private:
  void loop();
  std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<std::string> channels_;
  Storage::NotificationHandler handler_;
  std::deque<std::pair<std::string, std::string>> queue_;
  bool stopping_ = false;
  std::thread thread_;
};

}  // namespace wikaf::app
