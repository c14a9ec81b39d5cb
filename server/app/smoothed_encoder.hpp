#pragma once
// The encoding of a smoothed track's estimates beside the backward pass that writes them.
#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <exception>
#include <mutex>
#include <span>
#include <thread>
#include <vector>

#include "engine/estimate.hpp"
#include "server/store/storage.hpp"

namespace wikaf::app {

/// Writes each smoothed estimate, flagged SMOOTHED and encoded without its explanation, into the
/// estimate_json of the record with the same index. progress() is engine::smoothed_estimates's
/// SmoothingProgress: a thread of its own encodes the estimates as they become final, from the
/// last one down, while the backward pass writes the earlier ones; finish() waits for it. Without a
/// thread (in_thread false, for a short track where starting one costs more than it saves, or the
/// process's limit), finish() encodes them all. The records come out the same either way.
class SmoothedEncoder {
 public:
  SmoothedEncoder(std::vector<EpochRecord>& records, bool in_thread);
  ~SmoothedEncoder();  ///< stops the thread (if any) and waits for it
  SmoothedEncoder(const SmoothedEncoder&) = delete;
  SmoothedEncoder& operator=(const SmoothedEncoder&) = delete;

  /// estimates[first..] are final. `estimates` has one estimate per record (else invalid_argument).
  void progress(std::size_t first, std::span<engine::Estimate> estimates);
  /// After the backward pass: every record has its estimate (rethrows what the thread threw).
  void finish(std::span<engine::Estimate> estimates);
  /// Whether a thread of its own encodes (in_thread, and one could be started).
  bool threaded() const { return thread_.joinable(); }

  /// Final estimates the thread is woken for at once: fewer wait for more, or for the end.
  static constexpr std::size_t kWakeEvery = 64;

 private:
  void run();
  void encode(std::span<engine::Estimate> estimates, std::size_t from, std::size_t to);  ///< [from, to)

  std::vector<EpochRecord>& records_;
  std::mutex mutex_;
  std::condition_variable changed_;
  std::span<engine::Estimate> estimates_;  // guarded by mutex_, as are the three below
  std::size_t final_from_;                 ///< estimates_[final_from_..] are final
  std::size_t encoded_from_;               ///< records_[encoded_from_..] are encoded (by the thread)
  std::atomic<bool> stopping_ = false;     ///< also read between two estimates, without the lock
  std::size_t woken_at_;                   ///< final_from_ at the last wake (progress's own)
  std::exception_ptr failure_;
  std::thread thread_;
};

}  // namespace wikaf::app
