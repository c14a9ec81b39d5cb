#include "server/app/smoothed_encoder.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <system_error>

#include "server/codec/json_codec.hpp"

namespace wikaf::app {

SmoothedEncoder::SmoothedEncoder(std::vector<EpochRecord>& records, bool in_thread)
    : records_(records), final_from_(records.size()), encoded_from_(records.size()), woken_at_(records.size()) {
  if (!in_thread) return;
  try {
    thread_ = std::thread([this] { run(); });
  } catch (const std::system_error&) {  // no thread to be had: finish() encodes them all
  }
}

SmoothedEncoder::~SmoothedEncoder() {
  if (!thread_.joinable()) return;
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  changed_.notify_all();
  thread_.join();
}

namespace {

void check_sizes(std::size_t records, std::size_t estimates) {
  if (records != estimates)
    throw std::invalid_argument("SmoothedEncoder: " + std::to_string(estimates) + " estimates for " +
                                std::to_string(records) + " records");
}

}  // namespace

void SmoothedEncoder::progress(std::size_t first, std::span<engine::Estimate> estimates) {
  check_sizes(records_.size(), estimates.size());
  if (!thread_.joinable()) return;
  bool wake = false;
  {
    std::lock_guard lock(mutex_);
    first = std::min(first, final_from_);
    estimates_ = estimates;
    final_from_ = first;
    if (first == 0 || woken_at_ - first >= kWakeEvery) {
      wake = true;
      woken_at_ = first;
    }
  }
  if (wake) changed_.notify_all();
}

void SmoothedEncoder::finish(std::span<engine::Estimate> estimates) {
  check_sizes(records_.size(), estimates.size());
  std::size_t to = records_.size();
  if (thread_.joinable()) {
    progress(0, estimates);
    std::unique_lock lock(mutex_);
    changed_.wait(lock, [&] { return encoded_from_ == 0 || failure_; });
    if (failure_) std::rethrow_exception(failure_);
    to = 0;
  }
  encode(estimates, 0, to);
}

void SmoothedEncoder::run() {
  try {
    std::unique_lock lock(mutex_);
    for (;;) {
      changed_.wait(lock, [&] { return stopping_ || final_from_ < encoded_from_; });
      if (stopping_) return;
      const std::size_t from = final_from_, to = encoded_from_;
      const std::span<engine::Estimate> estimates = estimates_;
      lock.unlock();
      encode(estimates, from, to);
      lock.lock();
      encoded_from_ = from;
      if (from == 0) {
        changed_.notify_all();
        return;
      }
    }
  } catch (...) {  // finish() throws it in the caller's thread, where the same encoding would have thrown it
    std::lock_guard lock(mutex_);
    failure_ = std::current_exception();
    changed_.notify_all();
  }
}

void SmoothedEncoder::encode(std::span<engine::Estimate> estimates, std::size_t from, std::size_t to) {
  for (std::size_t i = to; i-- > from && !stopping_;) {
    engine::Estimate& est = estimates[i];  // final: the backward pass writes it no more
    est.flags.push_back("SMOOTHED");
    records_[i].estimate_json = encode_estimate(est, false);
  }
}

}  // namespace wikaf::app
