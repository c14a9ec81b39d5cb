#pragma once
// The stored epochs of one session as a replay reads them: in processing order, a page at a time
// from the storage, each decoded (the epoch's text, its stored prefilter decisions).
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <exception>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "engine/epoch.hpp"
#include "engine/prefilter.hpp"
#include "server/store/storage.hpp"

namespace wikaf::app {

/// One stored epoch, read and decoded.
struct ReadEpoch {
  EpochRecord record;
  engine::Epoch epoch;
  bool decodes = false;         ///< the stored text decodes to exactly one epoch
  bool decisions_play = false;  ///< record.decisions decode (`played`); else `why` says why
  engine::PrefilterOutput played;
  std::string why;
};

/// Reads a session's stored epochs after epoch after_n in processing order (pages of page_size
/// from the storage; first_page, when given, is the first of them, already read) and decodes each.
///
/// With read_ahead, a thread of its own reads and decodes ahead of the caller (up to about 600
/// epochs decoded, and the page they come from read): in a long replay the storage's reads and the
/// decoding cost about as much as the engine (docs/benchmarks.md, the smoothed track), and the two
/// then run side by side. That thread reads pages of at most kAheadPageEpochs: the caller's first
/// epoch is ready after a short read, and each later read takes less time than the caller takes
/// for the epochs decoded ahead of it. Without read_ahead, all of it happens in next(), a page of
/// page_size at a time. The epochs, their order and their decoding are the same either way.
///
/// A read that fails reads as the end of the epochs, as Storage::epoch_inputs answers it: the
/// caller compares the count with the session's record where that matters. A thread that cannot be
/// started (the process's limit) leaves the reading to next().
class StoredEpochReader {
 public:
  StoredEpochReader(Storage& storage, std::string session_id, std::int64_t after_n, std::int64_t page_size,
                    const std::vector<EpochRecord>* first_page, bool read_ahead);
  ~StoredEpochReader();  ///< stops the thread (if any) and waits for it
  /// The largest page that the read-ahead thread asks the storage for.
  static constexpr std::int64_t kAheadPageEpochs = 256;
  StoredEpochReader(const StoredEpochReader&) = delete;
  StoredEpochReader& operator=(const StoredEpochReader&) = delete;

  /// The next epoch (valid until the next call), or nullptr after the last one.
  ReadEpoch* next();

 private:
  /// Reads and decodes the next chunk of epochs into `out` (empty at the end). Only one thread
  /// calls it: the reader's own, or next()'s.
  void read_chunk(std::vector<ReadEpoch>& out);
  void run_ahead();

  Storage& storage_;
  const std::string session_id_;
  const std::int64_t page_size_;
  std::int64_t read_size_;  ///< the pages read from the storage: page_size_, or less when reading ahead
  const std::vector<EpochRecord>* first_page_;
  // The page being read (read_chunk's state).
  std::vector<EpochRecord> page_;
  std::size_t in_page_ = 0;
  std::int64_t after_ = 0;
  bool last_page_read_ = false;
  // What next() hands out.
  std::vector<ReadEpoch> current_;
  std::size_t in_current_ = 0;
  bool ended_ = false;
  // The read-ahead thread and its queue of decoded chunks (an empty chunk: the end).
  std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<std::vector<ReadEpoch>> ready_;
  /// Chunks the caller is done with, freed by the thread that allocated them (a free in another
  /// thread's malloc arena takes that arena's lock, which the reading thread holds as it decodes).
  std::vector<std::vector<ReadEpoch>> spent_;
  std::atomic<bool> stopping_ = false;  ///< also read between the epochs the thread decodes
  std::exception_ptr failure_;          ///< what the reader's thread threw: next() throws it
  std::thread ahead_;
};

}  // namespace wikaf::app
