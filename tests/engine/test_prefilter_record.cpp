// engine/prefilter_record: a prefilter's decisions as bytes and back, bit for bit, refused when
// damaged; and the prefilter that plays them back.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "engine/prefilter_record.hpp"

namespace wikaf::engine {
namespace {

std::uint64_t bits(double v) {
  std::uint64_t b = 0;
  std::memcpy(&b, &v, sizeof b);
  return b;
}

PrefilterOutput unusual_decisions() {
  PrefilterOutput d;
  d.gnss[0] = {Verdict::downweight, 4.123456789012345};
  d.gnss[1] = {Verdict::reject, std::numeric_limits<double>::denorm_min()};
  d.compass[0] = {Verdict::accept, -0.0};
  d.compass[1] = {Verdict::downweight, std::nextafter(0.1, 1.0)};
  d.pressure[0] = {Verdict::reject, 1e300};
  d.pressure[1] = {Verdict::accept, std::numeric_limits<double>::quiet_NaN()};
  d.steps = {Verdict::downweight, 0.35};
  d.situation = {GnssClass::little, true, true, Gait::running, Vertical::escalator};
  d.flags = {"GNSS_JUMP", "", std::string(3, '\0'), "STANDSTILL"};
  d.reasons.push_back({"GNSS_JUMP", "gnss-jump", "gnss[0]", "words are not recorded"});
  return d;
}

void expect_same(const PrefilterOutput& a, const PrefilterOutput& b) {
  const auto same = [](const ReadingDecision& x, const ReadingDecision& y) {
    EXPECT_EQ(x.verdict, y.verdict);
    EXPECT_EQ(bits(x.sigma), bits(y.sigma)) << x.sigma << " " << y.sigma;
  };
  for (int s = 0; s < kSensorSlots; ++s) {
    same(a.gnss[s], b.gnss[s]);
    same(a.compass[s], b.compass[s]);
    same(a.pressure[s], b.pressure[s]);
  }
  same(a.steps, b.steps);
  EXPECT_EQ(a.situation.gnss_class, b.situation.gnss_class);
  EXPECT_EQ(a.situation.magnetic_disturbance, b.situation.magnetic_disturbance);
  EXPECT_EQ(a.situation.standstill, b.situation.standstill);
  EXPECT_EQ(a.situation.gait, b.situation.gait);
  EXPECT_EQ(a.situation.vertical, b.situation.vertical);
  EXPECT_EQ(a.flags, b.flags);
}

TEST(PrefilterRecord, RoundTripsEveryDecisionBitForBitButNotTheReasons) {
  const PrefilterOutput d = unusual_decisions();
  const std::string bytes = encode_prefilter_record(d);
  PrefilterOutput back;
  std::string error;
  ASSERT_TRUE(decode_prefilter_record(bytes, back, error)) << error;
  expect_same(d, back);
  EXPECT_TRUE(back.reasons.empty());
  EXPECT_EQ(encode_prefilter_record(back), bytes);
  // The a priori decisions (nothing set) too, and they are small.
  const std::string plain = encode_prefilter_record(PrefilterOutput{});
  EXPECT_LT(plain.size(), 80u);
  ASSERT_TRUE(decode_prefilter_record(plain, back, error)) << error;
  expect_same(PrefilterOutput{}, back);
}

TEST(PrefilterRecord, DamagedBytesAreRefusedAndLeaveTheOutputAlone) {
  const std::string good = encode_prefilter_record(unusual_decisions());
  const auto refused = [](std::string bytes, const std::string& why) {
    PrefilterOutput out;
    out.flags = {"UNTOUCHED"};
    std::string error;
    EXPECT_FALSE(decode_prefilter_record(bytes, out, error)) << why;
    EXPECT_NE(error.find(why), std::string::npos) << error;
    EXPECT_EQ(out.flags, std::vector<std::string>{"UNTOUCHED"});
  };
  for (std::size_t n = 0; n < good.size(); ++n) refused(good.substr(0, n), "truncated");
  refused(good + "x", "bytes after the record");
  std::string b = good;
  b[0] = 3;
  refused(b, "format version 3");
  b = good;
  b[1] = 3;
  refused(b, "3 sensor slots");
  b = good;
  b[2] = 3;  // the first GNSS verdict
  refused(b, "verdict out of range");
  b = good;
  b[2 + 7 * 9] = 4;  // the GNSS class after the seven decisions
  refused(b, "GNSS class out of range");
  b = good;
  b[2 + 7 * 9 + 1] = 2;  // the magnetic-disturbance flag
  refused(b, "neither 0 nor 1");
  b = good;
  b[2 + 7 * 9 + 3] = 3;  // the gait
  refused(b, "gait out of range");
  b = good;
  b[2 + 7 * 9 + 4] = 4;  // the vertical situation
  refused(b, "vertical situation out of range");
}

TEST(PrefilterRecord, AFormat1RecordReadsAsLevel) {
  // Format 1 (stored before the vertical situation) is format 2 without its byte.
  const std::string v2 = encode_prefilter_record(unusual_decisions());
  ASSERT_EQ(v2[0], 2);
  std::string v1 = v2.substr(0, 2 + 7 * 9 + 4) + v2.substr(2 + 7 * 9 + 5);
  v1[0] = 1;
  PrefilterOutput back;
  std::string error;
  ASSERT_TRUE(decode_prefilter_record(v1, back, error)) << error;
  PrefilterOutput want = unusual_decisions();
  want.situation.vertical = Vertical::level;
  expect_same(want, back);
  // A format-2 record without its vertical byte is refused, not read as format 1.
  std::string cut = v1;
  cut[0] = 2;
  EXPECT_FALSE(decode_prefilter_record(cut, back, error));
}

TEST(RecordedPrefilter, PlaysBackWhatItWasGivenAndCountsWhatDidNotMatch) {
  RecordedPrefilter r;
  EXPECT_FALSE(r.reads_prediction());
  const std::vector<LocalFix> fixes;
  const Prediction prediction;
  const SessionKnowledge knowledge;
  const StochasticModel model;
  Epoch epoch;
  const PrefilterInput in{epoch, fixes, prediction, knowledge, model, 0.5};
  r.play(unusual_decisions());
  expect_same(r.assess(in), unusual_decisions());
  EXPECT_EQ(r.unplayed(), 0);
  EXPECT_EQ(r.unused(), 0);
  // Asked with nothing to play: the a priori decisions, counted.
  expect_same(r.assess(in), default_decisions(in));
  EXPECT_EQ(r.unplayed(), 1);
  // Given and never asked for: counted when the next is given or dropped.
  r.play(unusual_decisions());
  r.play(PrefilterOutput{});
  EXPECT_EQ(r.unused(), 1);
  r.drop();
  EXPECT_EQ(r.unused(), 2);
  r.drop();
  EXPECT_EQ(r.unused(), 2);
}

}  // namespace
}  // namespace wikaf::engine
