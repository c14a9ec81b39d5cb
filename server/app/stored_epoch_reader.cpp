#include "server/app/stored_epoch_reader.hpp"

#include <algorithm>

#include <system_error>
#include <utility>

#include "engine/prefilter_record.hpp"
#include "server/codec/json_codec.hpp"

namespace wikaf::app {

namespace {
/// Epochs decoded at a time, and chunks read ahead at most: the reader's lead over the caller.
constexpr std::size_t kChunkEpochs = 64;
constexpr std::size_t kChunksAhead = 8;
}  // namespace

StoredEpochReader::StoredEpochReader(Storage& storage, std::string session_id, std::int64_t after_n,
                                     std::int64_t page_size, const std::vector<EpochRecord>* first_page,
                                     bool read_ahead)
    : storage_(storage),
      session_id_(std::move(session_id)),
      page_size_(page_size),
      read_size_(page_size),
      first_page_(first_page),
      after_(after_n) {
  if (!read_ahead) return;
  read_size_ = std::min(page_size_, kAheadPageEpochs);
  try {
    ahead_ = std::thread([this] { run_ahead(); });
  } catch (const std::system_error&) {  // no thread to be had: next() reads, as without read_ahead
    read_size_ = page_size_;
  }
}

StoredEpochReader::~StoredEpochReader() {
  if (!ahead_.joinable()) return;
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  changed_.notify_all();
  ahead_.join();
}

void StoredEpochReader::read_chunk(std::vector<ReadEpoch>& out) {
  out.clear();
  while (out.size() < kChunkEpochs && !stopping_) {
    if (in_page_ == page_.size()) {  // the next page, if there is one
      if (last_page_read_) return;
      std::int64_t asked = read_size_;
      if (first_page_) {  // read as a page of page_size_
        page_ = *first_page_;
        first_page_ = nullptr;
        asked = page_size_;
      } else {
        page_ = storage_.epoch_inputs(session_id_, after_, read_size_);
      }
      in_page_ = 0;
      last_page_read_ = static_cast<std::int64_t>(page_.size()) < asked;
      if (page_.empty()) return;
      after_ = page_.back().n;
    }
    ReadEpoch& r = out.emplace_back();
    r.record = std::move(page_[in_page_++]);
    std::vector<engine::Epoch> decoded;
    r.decodes = !decode_epochs(r.record.raw_json, decoded, nullptr, SeqRule::optional) && decoded.size() == 1;
    if (r.decodes) r.epoch = std::move(decoded[0]);
    if (!r.record.decisions.empty())
      r.decisions_play = engine::decode_prefilter_record(r.record.decisions, r.played, r.why);
  }
}

void StoredEpochReader::run_ahead() {
  try {
    std::vector<std::vector<ReadEpoch>> spent;
    for (;;) {
      spent.clear();
      std::vector<ReadEpoch> chunk;
      read_chunk(chunk);
      const bool end = chunk.empty();
      std::unique_lock lock(mutex_);
      changed_.wait(lock, [&] { return stopping_ || ready_.size() < kChunksAhead; });
      if (stopping_) return;
      ready_.push_back(std::move(chunk));
      spent.swap(spent_);
      lock.unlock();
      changed_.notify_all();
      if (end) return;
    }
  } catch (...) {  // next() throws it in the caller's thread, where the same read would have thrown it
    std::lock_guard lock(mutex_);
    failure_ = std::current_exception();
    changed_.notify_all();
  }
}

ReadEpoch* StoredEpochReader::next() {
  if (in_current_ < current_.size()) return &current_[in_current_++];
  if (ended_) return nullptr;
  if (!ahead_.joinable()) {
    current_.clear();  // a read that throws leaves nothing half-read to hand out
    std::vector<ReadEpoch> chunk;
    read_chunk(chunk);
    current_ = std::move(chunk);
  } else {
    std::unique_lock lock(mutex_);
    changed_.wait(lock, [&] { return !ready_.empty() || failure_; });
    if (ready_.empty()) std::rethrow_exception(failure_);
    if (!current_.empty()) spent_.push_back(std::move(current_));  // freed by the reading thread
    current_ = std::move(ready_.front());
    ready_.pop_front();
    lock.unlock();
    changed_.notify_all();
  }
  in_current_ = 0;
  if (current_.empty()) {
    ended_ = true;
    return nullptr;
  }
  return &current_[in_current_++];
}

}  // namespace wikaf::app
