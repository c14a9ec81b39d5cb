#pragma once
// A prefilter's decisions on one epoch as bytes, and a prefilter that plays them back.
//
// The service stores each epoch's decisions with the epoch, so that a replay (a restart's or a
// takeover's rebuild, the smoothed track) runs the filter on exactly the decisions that were made
// live, without running the knowledge base again: the same estimates bit for bit, whatever the
// rule base or the machine's load would make of the epoch now, and without its cost.
//
// Recorded: every reading's verdict and sigma, the situation and the flags, which is everything of
// a PrefilterOutput that the session reads; not the reasons (the stored estimate keeps them in
// words). Pure: no I/O.
//
// Layout (engine/byte_codec.hpp): u8 format version | u8 sensor slots | per slot the GNSS
// decision, per slot the compass decision, per slot the pressure decision, the steps decision,
// each as u8 verdict and f64 sigma | u8 GNSS class | flag magnetic disturbance | flag standstill |
// u8 gait | u8 vertical situation (format 2; format 1, without it, reads as level) | u8 number of
// flags, each as u8 length and its bytes.
#include <cstdint>
#include <string>
#include <string_view>

#include "engine/prefilter.hpp"

namespace wikaf::engine {

/// The format of encode_prefilter_record's bytes; a change of the layout increments it.
inline constexpr int kPrefilterRecordFormatVersion = 2;

/// The decisions as bytes. A flag longer than 255 bytes, or more than 255 flags, is cut there (the
/// prefilters' flags are short codes, a handful an epoch).
std::string encode_prefilter_record(const PrefilterOutput& decisions);

/// Reads encode_prefilter_record's bytes into `out` (reasons empty); false with `error` for bytes of
/// another format, truncated or trailing bytes, or a value out of its range.
bool decode_prefilter_record(std::string_view bytes, PrefilterOutput& out, std::string& error);

/// Plays back recorded decisions: play() gives the next epoch's, and assess() returns them. Unlike
/// the other prefilters it holds state (the next decisions), so one instance serves one replay on
/// one thread. An assess() with nothing to play returns the a priori decisions and is counted in
/// unplayed(); decisions that no assess() took are counted in unused(): either means that the
/// replay did not take the path of the live run.
class RecordedPrefilter final : public Prefilter {
 public:
  void play(PrefilterOutput decisions) {
    if (armed_) ++unused_;
    next_ = std::move(decisions);
    armed_ = true;
  }
  /// Decisions given by play() that are still waiting for an assess(): counted as unused.
  void drop() {
    if (armed_) ++unused_;
    armed_ = false;
  }
  PrefilterOutput assess(const PrefilterInput& in) const override;
  std::string name() const override { return "recorded"; }
  bool reads_prediction() const override { return false; }
  std::int64_t unplayed() const { return unplayed_; }
  std::int64_t unused() const { return unused_; }

 private:
  mutable PrefilterOutput next_;
  mutable bool armed_ = false;
  mutable std::int64_t unplayed_ = 0;
  std::int64_t unused_ = 0;
};

}  // namespace wikaf::engine
