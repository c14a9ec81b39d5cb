// Fuzz target: session checkpoints (engine/session_state) as the service reads them back from
// storage. The input is tried twice: as a whole blob, and as edits of a valid checkpoint's body
// (pairs of bytes: an offset step and an XOR mask) sealed again with a correct header and
// checksum, so that the fuzzer reaches the body's checks rather than stopping at the checksum.
// A blob is refused with an error, or restores a session that processes further epochs; never UB.
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "engine/session.hpp"
#include "engine/session_state.hpp"

namespace {

using namespace wikaf::engine;

Epoch epoch_at(int k) {
  Epoch e;
  e.t_s = 100.0 + k;
  e.seq = k;
  GnssFix f;
  f.receiver = k % 2;
  f.lat_deg = 48.2 + 1e-5 * k;
  f.lon_deg = 16.37 + 2e-5 * k;
  f.accuracy_m = 3.0;
  e.gnss.push_back(f);
  e.compass.push_back({0, 0.3 + 0.01 * k, std::nullopt});
  e.pressure.push_back({0, 1013.0 - 0.01 * k, std::nullopt});
  e.steps = StepReading{2 * k, std::nullopt};
  return e;
}

SessionOptions fuzz_options() {
  SessionOptions o;
  o.origin = GeoPoint{48.2, 16.37, 180.0};
  o.keep_history = true;
  return o;
}

std::uint64_t fnv1a(const std::string& b, std::size_t n) {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (std::size_t i = 0; i < n; ++i) {
    h ^= static_cast<unsigned char>(b[i]);
    h *= 0x100000001b3ULL;
  }
  return h;
}

void put_u64(std::string& b, std::size_t at, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) b[at + static_cast<std::size_t>(i)] = static_cast<char>((v >> (8 * i)) & 0xff);
}

void try_blob(const std::string& blob) {
  static const PassThroughPrefilter prefilter;
  Session session(fuzz_options(), prefilter);
  std::string error;
  if (!decode_session_state(blob, session, error)) {
    if (error.empty()) std::abort();  // every refusal says why
    return;
  }
  for (int k = 20; k < 23; ++k) session.process(epoch_at(k));
  (void)encode_session_state(session);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::string valid = [] {
    static const PassThroughPrefilter prefilter;
    Session s(fuzz_options(), prefilter);
    for (int k = 0; k < 20; ++k) s.process(epoch_at(k));
    return encode_session_state(s);
  }();
  try_blob(std::string(reinterpret_cast<const char*>(data), size));
  constexpr std::size_t kHeader = 24;
  std::string edited = valid;
  std::size_t at = kHeader;
  for (std::size_t i = 0; i + 1 < size; i += 2) {
    at += data[i];
    if (at + 8 >= edited.size()) break;
    edited[at] = static_cast<char>(edited[at] ^ data[i + 1]);
  }
  put_u64(edited, edited.size() - 8, fnv1a(edited, edited.size() - 8));
  try_blob(edited);
  return 0;
}
