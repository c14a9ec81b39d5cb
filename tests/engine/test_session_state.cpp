// Session checkpoints (engine/session_state): a session checkpointed after epoch k and restored
// into a new Session continues with every later estimate bit for bit equal to the uninterrupted
// run, for the vienna-tg2 scenario (several seeds, both motion models, with and without floors,
// with and without the smoother's history) and IPIN 2023 dev walks (the phone profile), under the
// knowledge base and pass-through; bytes of another version, other options or corrupt ones are
// refused. Reads the shared data by path (../shared/data).
#include <gtest/gtest.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "clients/import/getsensordata.hpp"
#include "clients/import/phone_adapter.hpp"
#include "engine/clips/clips_prefilter.hpp"
#include "engine/device_profile.hpp"
#include "engine/session.hpp"
#include "engine/session_state.hpp"
#include "server/codec/scenario_json.hpp"
#include "sim/evaluation.hpp"
#include "sim/simulator.hpp"

namespace wikaf::engine {
namespace {

const std::filesystem::path kSharedData = WIKAF_SHARED_DATA_DIR;

/// Every field of an estimate, doubles as their bits.
std::string fingerprint(const Estimate& e) {
  std::ostringstream o;
  const auto bits = [&](double v) {
    std::uint64_t b = 0;
    std::memcpy(&b, &v, sizeof b);
    o << std::hex << b << std::dec << ' ';
  };
  bits(e.t_s);
  o << e.seq << ' ' << e.valid << ' ';
  for (double v : {e.lat_deg, e.lon_deg, e.y_east_m, e.x_north_m, e.cov_yy_m2, e.cov_yx_m2, e.cov_xx_m2, e.sigma_m,
                   e.heading_rad, e.heading_sigma_rad, e.speed_mps, e.speed_sigma_mps, e.floor_probability})
    bits(v);
  if (e.height_m) bits(*e.height_m);
  o << (e.floor ? std::to_string(*e.floor) : "-") << ' ' << static_cast<int>(e.mode) << ' '
    << static_cast<int>(e.situation.gnss_class) << e.situation.magnetic_disturbance << e.situation.standstill
    << static_cast<int>(e.situation.gait) << '|';
  for (const auto& f : e.flags) o << f << ',';
  o << '|';
  for (const auto& r : e.readings) {
    o << r.reading << ':' << static_cast<int>(r.verdict) << ':' << r.used << ':'
      << (r.update ? static_cast<int>(*r.update) : -1) << ':';
    bits(r.sigma);
    bits(r.test_statistic);
  }
  o << '|';
  for (const auto& r : e.reasons) o << r.code << ';' << r.rule << ';' << r.reading << ';' << r.text << ';';
  return o.str();
}

/// The knowledge base, with a deadline per epoch far beyond any epoch's run time: the default 50 ms
/// can pass on a loaded machine, and a RULE_ERROR epoch would differ between two runs of one walk.
const Prefilter& clips() {
  static const clips::ClipsPrefilter pf(WIKAF_SOURCE_RULES_DIR, [] {
    clips::ClipsPrefilter::Options o;
    o.epoch_deadline_s = 60.0;
    return o;
  }());
  return pf;
}
const Prefilter& pass_through() {
  static const PassThroughPrefilter pf;
  return pf;
}

/// Runs the epochs once uninterrupted, then for each k checkpoints a second run after epoch k,
/// restores into a new Session and continues: every later estimate and the final state equal.
void expect_resumes_identically(const SessionOptions& options, const Prefilter& prefilter,
                                const std::vector<Epoch>& epochs, const std::vector<std::size_t>& ks,
                                const std::string& what) {
  Session whole(options, prefilter);
  std::vector<std::string> expected;
  expected.reserve(epochs.size());
  for (const Epoch& e : epochs) expected.push_back(fingerprint(whole.process(e)));
  const std::string final_state = encode_session_state(whole);
  for (const std::size_t k : ks) {
    ASSERT_LT(k, epochs.size()) << what;
    Session first(options, prefilter);
    for (std::size_t i = 0; i < k; ++i) first.process(epochs[i]);
    const std::string bytes = encode_session_state(first);
    Session resumed(options, prefilter);
    std::string error;
    ASSERT_TRUE(decode_session_state(bytes, resumed, error)) << what << " k=" << k << ": " << error;
    EXPECT_TRUE(encode_session_state(resumed) == bytes) << "state re-encoded differs: " << what << " k=" << k;
    std::size_t mismatches = 0;
    for (std::size_t i = k; i < epochs.size(); ++i) {
      const std::string got = fingerprint(resumed.process(epochs[i]));
      if (got != expected[i] && ++mismatches == 1)
        ADD_FAILURE() << what << " k=" << k << ": estimate " << i << " differs after the restore\n  got      " << got
                      << "\n  expected " << expected[i];
    }
    EXPECT_EQ(mismatches, 0u) << what << " k=" << k;
    EXPECT_TRUE(encode_session_state(resumed) == final_state) << "final state differs: " << what << " k=" << k;
  }
}

Scenario vienna() {
  std::ifstream in(kSharedData / "vienna-tg2" / "scenario.json");
  std::stringstream text;
  text << in.rdbuf();
  Scenario s;
  const auto error = app::decode_scenario(text.str(), s);
  if (error) ADD_FAILURE() << "vienna-tg2: " << error->text();
  return s;
}

std::vector<Epoch> simulated_epochs(const Scenario& s, std::uint64_t seed) {
  SimulationOptions so;
  so.seed = seed;
  std::vector<Epoch> out;
  for (const SimEpoch& e : simulate(s, so)) out.push_back(e.epoch);
  return out;
}

TEST(SessionState, ViennaResumesBitForBit) {
  const Scenario s = vienna();
  for (const MotionModelKind model : {MotionModelKind::causal, MotionModelKind::circular})
    for (const std::uint64_t seed : {1u, 7u, 74u})
      for (const bool floors : {true, false}) {
        SessionOptions o;
        o.motion_model = model;
        o.origin = s.origin;
        o.track_floor = floors;
        o.keep_history = seed == 7;  // the smoother's history too, once per model
        const std::vector<Epoch> epochs = simulated_epochs(s, seed);
        ASSERT_GT(epochs.size(), 200u);
        const std::vector<std::size_t> ks = {1, 2, 37, epochs.size() / 2, epochs.size() - 1};
        const std::string what = std::string("vienna ") + to_string(model) + " seed " + std::to_string(seed) +
                                 (floors ? " floors" : " no floors");
        expect_resumes_identically(o, clips(), epochs, ks, what + " clips");
        if (seed == 1) expect_resumes_identically(o, pass_through(), epochs, ks, what + " pass-through");
      }
}

TEST(SessionState, IpinWalksResumeBitForBit) {
  for (const char* name :
       {"IPIN2023_T3_TrainingTrial01_repetition01.txt", "IPIN2023_T3_TrainingTrial22_repetition01.txt"}) {
    const std::filesystem::path path = kSharedData / "ipin2023" / "dev" / name;
    std::string error;
    const auto log = import::load_getsensordata(path, {}, &error);
    ASSERT_TRUE(log) << path << ": " << error;
    const import::AdaptedLog adapted = import::adapt_phone_log(*log);
    ASSERT_TRUE(adapted.start_landmark) << name;
    ASSERT_GT(adapted.epochs.size(), 100u) << name;
    std::printf("[session state] %s: %zu epochs\n", name, adapted.epochs.size());
    for (const MotionModelKind model : {MotionModelKind::causal, MotionModelKind::circular}) {
      SessionOptions o = session_options_for(DeviceProfile::phone, model);
      o.origin = GeoPoint{adapted.start_landmark->lat_deg, adapted.start_landmark->lon_deg, 0.0};
      const std::size_t n = adapted.epochs.size();
      expect_resumes_identically(o, clips(), adapted.epochs, {3, n / 3, 2 * n / 3}, std::string(name) + " clips");
      if (model == MotionModelKind::causal)
        expect_resumes_identically(o, pass_through(), adapted.epochs, {n / 2}, std::string(name) + " pass-through");
    }
  }
}

TEST(SessionState, ResumesBitForBitOnStairs) {
  // Walk 52 goes down and up two floors four times: checkpoints in the middle of three flights
  // carry the floor tracker's averaged vertical speed and the stairs situation.
  const std::filesystem::path path = kSharedData / "ipin2023" / "dev" / "IPIN2023_T3_TrainingTrial52_repetition01.txt";
  std::string error;
  const auto log = import::load_getsensordata(path, {}, &error);
  ASSERT_TRUE(log) << path << ": " << error;
  const import::AdaptedLog adapted = import::adapt_phone_log(*log);
  ASSERT_TRUE(adapted.start_landmark);
  SessionOptions o = session_options_for(DeviceProfile::phone, MotionModelKind::causal);
  o.origin = GeoPoint{adapted.start_landmark->lat_deg, adapted.start_landmark->lon_deg, 0.0};
  Session probe(o, clips());
  std::vector<std::size_t> ks;
  std::size_t run = 0;  // stairs epochs in a row
  for (std::size_t i = 0; i < adapted.epochs.size(); ++i) {
    const Estimate e = probe.process(adapted.epochs[i]);
    // After the tenth stairs epoch of a flight (the previous checkpoint 60 epochs back at least).
    run = e.situation.vertical == Vertical::stairs ? run + 1 : 0;
    if (run == 10 && ks.size() < 3 && (ks.empty() || i > ks.back() + 60)) ks.push_back(i + 1);
  }
  ASSERT_EQ(ks.size(), 3u) << "walk 52 has fewer stairs flights than expected";
  expect_resumes_identically(o, clips(), adapted.epochs, ks, "walk 52 on stairs");
}

/// A session some way into the vienna walk, and its bytes.
struct Checkpointed {
  SessionOptions options;
  std::string bytes;
};
Checkpointed checkpointed(int epochs, bool keep_history) {
  const Scenario s = vienna();
  Checkpointed c;
  c.options.origin = s.origin;
  c.options.keep_history = keep_history;
  Session session(c.options, pass_through());
  const std::vector<Epoch> all = simulated_epochs(s, 3);
  for (int i = 0; i < epochs; ++i) session.process(all[static_cast<std::size_t>(i)]);
  c.bytes = encode_session_state(session);
  return c;
}

TEST(SessionState, RefusesAnotherVersionOtherOptionsAndCorruptBytes) {
  const Checkpointed c = checkpointed(60, true);
  std::string error;
  ASSERT_EQ(session_state_format_version(c.bytes), kSessionStateFormatVersion);
  {
    Session ok(c.options, pass_through());
    ASSERT_TRUE(decode_session_state(c.bytes, ok, error)) << error;
  }
  const auto refused = [&](const std::string& bytes, const SessionOptions& options, const char* expect) {
    Session fresh(options, pass_through());
    const std::string before = encode_session_state(fresh);
    error.clear();
    EXPECT_FALSE(decode_session_state(bytes, fresh, error)) << expect;
    EXPECT_NE(error.find(expect), std::string::npos) << error;
    EXPECT_TRUE(encode_session_state(fresh) == before) << "a refused blob changed the session";
  };
  std::string other_version = c.bytes;
  other_version[4] = 3;
  refused(other_version, c.options, "format version 3");
  SessionOptions other = c.options;
  other.gate_probability = 0.99;
  refused(c.bytes, other, "other session options");
  other = c.options;
  other.floor.levels.push_back({1, 3.5});
  refused(c.bytes, other, "other session options");
  other = c.options;
  other.stochastic.magnetic.correlation_length_m += 1.0;
  refused(c.bytes, other, "other session options");
  refused(c.bytes.substr(0, c.bytes.size() - 1), c.options, "body length");
  refused(c.bytes + "x", c.options, "body length");
  refused(c.bytes.substr(0, 10), c.options, "truncated");
  refused("", c.options, "no header");
  std::string flipped = c.bytes;
  flipped[flipped.size() / 2] ^= 0x10;
  refused(flipped, c.options, "checksum");
}

TEST(SessionState, RefusesABodyThatDoesNotParseEvenWithAValidChecksum) {
  // The checksum is not a guard against a crafted blob: the body's values are checked one by one.
  const Checkpointed c = checkpointed(60, false);
  const auto reseal = [](std::string b) {
    std::uint64_t h = 0xcbf29ce484222325ULL;
    for (std::size_t i = 0; i + 8 < b.size(); ++i) {
      h ^= static_cast<unsigned char>(b[i]);
      h *= 0x100000001b3ULL;
    }
    for (int i = 0; i < 8; ++i)
      b[b.size() - 8 + static_cast<std::size_t>(i)] = static_cast<char>((h >> (8 * i)) & 0xff);
    return b;
  };
  ASSERT_TRUE(reseal(c.bytes) == c.bytes);
  constexpr std::size_t kBody = 24;
  // The first body field is the layout's y index (0): any other value is refused.
  std::string b = c.bytes;
  b[kBody] = 5;
  Session s(c.options, pass_through());
  std::string error;
  EXPECT_FALSE(decode_session_state(reseal(b), s, error));
  EXPECT_NE(error.find("layout"), std::string::npos) << error;
  // Every single-byte change of the body either is refused or restores a session that runs on.
  const Scenario sc = vienna();
  const std::vector<Epoch> more = simulated_epochs(sc, 3);
  int refused = 0, accepted = 0;
  for (std::size_t i = kBody; i + 8 < c.bytes.size(); i += 3) {
    std::string m = c.bytes;
    m[i] = static_cast<char>(m[i] ^ 0xff);
    Session t(c.options, pass_through());
    if (decode_session_state(reseal(m), t, error)) {
      ++accepted;
      for (std::size_t k = 60; k < 63; ++k) t.process(more[k]);
    } else {
      ++refused;
    }
  }
  EXPECT_GT(refused, 0);
  EXPECT_GT(accepted, 0);  // doubles may take any bits
}

}  // namespace
}  // namespace wikaf::engine
