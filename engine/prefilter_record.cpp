#include "engine/prefilter_record.hpp"

#include <algorithm>
#include <utility>

#include "engine/byte_codec.hpp"

namespace wikaf::engine {

namespace {

constexpr std::size_t kMaxFlagBytes = 255;
constexpr std::size_t kMaxFlags = 255;

void put(bytes::Writer& w, const ReadingDecision& d) {
  w.u8(static_cast<std::uint8_t>(d.verdict));
  w.f64(d.sigma);
}

ReadingDecision get_decision(bytes::Reader& r) {
  ReadingDecision d;
  const std::uint8_t v = r.u8();
  if (r.ok() && v > static_cast<std::uint8_t>(Verdict::reject)) r.fail("a verdict out of range");
  d.verdict = static_cast<Verdict>(std::min<std::uint8_t>(v, static_cast<std::uint8_t>(Verdict::reject)));
  d.sigma = r.f64();  // as the live prefilter gave it: a replay takes what the live run took
  return d;
}

}  // namespace

std::string encode_prefilter_record(const PrefilterOutput& d) {
  bytes::Writer w;
  w.u8(kPrefilterRecordFormatVersion);
  w.u8(kSensorSlots);
  for (const ReadingDecision& g : d.gnss) put(w, g);
  for (const ReadingDecision& c : d.compass) put(w, c);
  for (const ReadingDecision& p : d.pressure) put(w, p);
  put(w, d.steps);
  w.u8(static_cast<std::uint8_t>(d.situation.gnss_class));
  w.flag(d.situation.magnetic_disturbance);
  w.flag(d.situation.standstill);
  w.u8(static_cast<std::uint8_t>(d.situation.gait));
  w.u8(static_cast<std::uint8_t>(d.situation.vertical));
  const std::size_t flags = std::min(d.flags.size(), kMaxFlags);
  w.u8(static_cast<std::uint8_t>(flags));
  for (std::size_t i = 0; i < flags; ++i) {
    const std::size_t n = std::min(d.flags[i].size(), kMaxFlagBytes);
    w.u8(static_cast<std::uint8_t>(n));
    w.bytes().append(d.flags[i], 0, n);
  }
  return std::move(w.bytes());
}

bool decode_prefilter_record(std::string_view in, PrefilterOutput& out, std::string& error) {
  bytes::Reader r(in);
  PrefilterOutput d;
  const int version = r.u8();
  if (r.ok() && version != 1 && version != kPrefilterRecordFormatVersion)
    r.fail("format version " + std::to_string(version) + ", this engine reads versions 1 to " +
           std::to_string(kPrefilterRecordFormatVersion));
  if (const int slots = r.u8(); r.ok() && slots != kSensorSlots)
    r.fail(std::to_string(slots) + " sensor slots, this engine has " + std::to_string(kSensorSlots));
  for (ReadingDecision& g : d.gnss) g = get_decision(r);
  for (ReadingDecision& c : d.compass) c = get_decision(r);
  for (ReadingDecision& p : d.pressure) p = get_decision(r);
  d.steps = get_decision(r);
  const std::uint8_t gnss_class = r.u8();
  if (r.ok() && gnss_class > static_cast<std::uint8_t>(GnssClass::none)) r.fail("a GNSS class out of range");
  d.situation.gnss_class = r.ok() ? static_cast<GnssClass>(gnss_class) : GnssClass::none;
  d.situation.magnetic_disturbance = r.flag();
  d.situation.standstill = r.flag();
  const std::uint8_t gait = r.u8();
  if (r.ok() && gait > static_cast<std::uint8_t>(Gait::running)) r.fail("a gait out of range");
  d.situation.gait = r.ok() ? static_cast<Gait>(gait) : Gait::walking;
  // Format 1 has no vertical situation: its rule bases knew none (level).
  const std::uint8_t vertical = version == 1 ? 0 : r.u8();
  if (r.ok() && vertical > static_cast<std::uint8_t>(Vertical::escalator)) r.fail("a vertical situation out of range");
  d.situation.vertical = r.ok() ? static_cast<Vertical>(vertical) : Vertical::level;
  const std::uint8_t flags = r.u8();
  for (std::uint8_t i = 0; r.ok() && i < flags; ++i) {
    const std::uint8_t n = r.u8();
    if (r.ok() && r.remaining() < n) r.fail("truncated");
    if (!r.ok()) break;
    d.flags.emplace_back(in.substr(in.size() - r.remaining(), n));
    r.skip(n);
  }
  if (!r.finish("bytes after the record", "prefilter record: ", error)) return false;
  out = std::move(d);
  return true;
}

PrefilterOutput RecordedPrefilter::assess(const PrefilterInput& in) const {
  if (!armed_) {
    ++unplayed_;
    return default_decisions(in);
  }
  armed_ = false;
  return std::move(next_);
}

}  // namespace wikaf::engine
