// The dot frame's lock label (wire version 2): round trip, the version rules, and the
// label's malformed forms (each a clear error, never a crash or a half-read frame).
#include <gtest/gtest.h>

#include <cstring>

#include "patterntrack/wire.h"
#include "wire_test_util.h"

namespace pt::wire {
namespace {

using test::fix_crcs;
using test::sample_frame;

// Payload offset of the label in a frame of n dots.
std::size_t label_at(std::size_t n) { return kHeaderBytes + kDotFrameFixedBytes + n * kDotBytes; }

DotFrame labelled_frame() {
  DotFrame f = sample_frame(5);
  const float rows[] = {40.0f, 52.5f, 60.0f, 200.25f, 215.0f};
  for (std::size_t i = 0; i < 5; ++i) f.dots[i].v_px = rows[i];
  LockLabel l;
  l.emitter = 4;
  l.emission_index = 77;
  l.predicted_start_ns = 1234568000000ll;
  l.caught = true;
  l.locked = true;
  l.bands.push_back({40.0f, 60.0f, 4, 77, false});
  l.bands.push_back({200.25f, 215.0f, 9, 12, true});
  f.lock = l;
  return f;
}

std::vector<uint8_t> encoded(const DotFrame& f) {
  std::vector<uint8_t> b;
  EXPECT_EQ(encode_dot_frame(f, b), Error::kOk);
  return b;
}

TEST(WireLockLabel, LabelledFrameIsVersion2AndRoundTrips) {
  const DotFrame f = labelled_frame();
  const auto b = encoded(f);
  EXPECT_EQ(b[2], kLockLabelVersion);
  EXPECT_EQ(b.size(), labelled_dot_frame_message_bytes(5, 2));
  const DecodeResult r = decode(b);
  ASSERT_TRUE(r.ok()) << error_name(r.error);
  const auto& g = std::get<DotFrame>(r.message.payload);
  ASSERT_TRUE(g.lock.has_value());
  EXPECT_EQ(g.lock->emitter, 4u);
  EXPECT_EQ(g.lock->emission_index, 77);
  EXPECT_EQ(g.lock->predicted_start_ns, 1234568000000ll);
  EXPECT_TRUE(g.lock->caught);
  EXPECT_TRUE(g.lock->locked);
  ASSERT_EQ(g.lock->bands.size(), 2u);
  EXPECT_EQ(g.lock->bands[1].first_row_px, 200.25f);
  EXPECT_EQ(g.lock->bands[1].emitter, 9u);
  EXPECT_EQ(g.lock->bands[1].emission_index, 12);
  EXPECT_TRUE(g.lock->bands[1].several);
  EXPECT_FALSE(g.lock->bands[0].several);
  // Every dot falls in its band by its row.
  const int want[] = {0, 0, 0, 1, 1};
  for (std::size_t i = 0; i < 5; ++i) EXPECT_EQ(band_of_row(*g.lock, g.dots[i].v_px), want[i]);
  EXPECT_EQ(encoded(g), b);
}

TEST(WireLockLabel, FrameWithoutLabelStaysVersion1) {
  const auto b = encoded(sample_frame(3));
  EXPECT_EQ(b[2], kBaseVersion);
  EXPECT_EQ(b.size(), dot_frame_message_bytes(3));
  const DecodeResult r = decode(b);
  ASSERT_TRUE(r.ok());
  EXPECT_FALSE(std::get<DotFrame>(r.message.payload).lock.has_value());
}

TEST(WireLockLabel, SweepingFrameCarriesAnEmptyLabel) {
  DotFrame f = sample_frame(2);
  f.lock = LockLabel{};
  const auto b = encoded(f);
  EXPECT_EQ(b.size(), labelled_dot_frame_message_bytes(2, 0));
  const DecodeResult r = decode(b);
  ASSERT_TRUE(r.ok());
  const auto& g = std::get<DotFrame>(r.message.payload);
  ASSERT_TRUE(g.lock.has_value());
  EXPECT_EQ(g.lock->emitter, 0u);
  EXPECT_TRUE(g.lock->bands.empty());
}

TEST(WireLockLabel, EncoderRefusesLabelsTheWireCannotCarry) {
  auto refused = [](const LockLabel& l) {
    DotFrame f = sample_frame(1);
    f.lock = l;
    std::vector<uint8_t> b{9};
    const Error e = encode_dot_frame(f, b);
    EXPECT_EQ(b.size(), 1u);  // nothing written
    return e;
  };
  LockLabel l;
  l.caught = true;  // caught with no emitter
  EXPECT_EQ(refused(l), Error::kOutOfRange);
  l = LockLabel{};
  l.emitter = 1;
  l.locked = true;  // locked but not caught
  EXPECT_EQ(refused(l), Error::kOutOfRange);
  l = LockLabel{};
  l.bands.push_back({10, 5, 0, 0, false});  // last row above first
  EXPECT_EQ(refused(l), Error::kOutOfRange);
  l.bands = {{10, 20, 0, 0, false}, {20, 30, 0, 0, false}};  // overlapping
  EXPECT_EQ(refused(l), Error::kOutOfRange);
  l.bands = {{10, 20, 0, 3, false}};  // unexplained band with an index
  EXPECT_EQ(refused(l), Error::kOutOfRange);
  l.bands = {{-1, 20, 0, 0, false}};
  EXPECT_EQ(refused(l), Error::kOutOfRange);
  l.bands.clear();
  for (std::size_t i = 0; i <= kMaxLockBands; ++i) {
    const float r = 2.0f * static_cast<float>(i);
    l.bands.push_back({r, r + 1, 0, 0, false});
  }
  EXPECT_EQ(refused(l), Error::kOutOfRange);
  l.bands.pop_back();
  DotFrame f = sample_frame(1);
  f.lock = l;
  std::vector<uint8_t> b;
  EXPECT_EQ(encode_dot_frame(f, b), Error::kOk);
}

TEST(WireLockLabel, MalformedLabelsAreClearErrors) {
  const auto base = encoded(labelled_frame());
  const std::size_t at = label_at(5), band1 = at + kLockLabelBytes + kLockBandBytes;
  auto with = [&](std::size_t off, std::initializer_list<uint8_t> bytes) {
    std::vector<uint8_t> m = base;
    std::size_t i = off;
    for (uint8_t v : bytes) m[i++] = v;
    fix_crcs(m);
    return decode(m).error;
  };
  EXPECT_EQ(with(at, {0x04 | 0x03}), Error::kBadField);  // unknown lock flag
  EXPECT_EQ(with(at, {0x02}), Error::kBadField);         // locked, not caught
  EXPECT_EQ(with(at + 1, {3}), Error::kBadLength);       // more bands announced than sent
  EXPECT_EQ(with(at + 1, {1}), Error::kBadLength);       // fewer
  EXPECT_EQ(with(at + 1, {kMaxLockBands + 1}), Error::kBadField);
  EXPECT_EQ(with(at + 2, {1}), Error::kBadField);                  // reserved
  EXPECT_EQ(with(at + 4, {0, 0, 0, 0}), Error::kBadField);         // no emitter, index set
  EXPECT_EQ(with(band1, {0x00, 0x07}), Error::kBadField);          // 2nd band inside the 1st
  EXPECT_EQ(with(band1 + 2, {0x00, 0x00}), Error::kBadField);      // last row above first
  EXPECT_EQ(with(band1 + 4, {0x02}), Error::kBadField);            // unknown band flag
  EXPECT_EQ(with(band1 + 5, {1}), Error::kBadField);               // reserved
  EXPECT_EQ(with(band1 + 8, {0, 0, 0, 0}), Error::kBadField);      // unexplained, index set
  EXPECT_EQ(with(2, {kBaseVersion}), Error::kBadLength);           // label sent as version 1
  EXPECT_EQ(with(2, {kProtocolVersion + 1}), Error::kBadVersion);  // unknown version
  // A version 2 frame cut short inside the label (length and CRCs consistent).
  for (std::size_t cut = 1; cut < kLockLabelBytes + 2 * kLockBandBytes; ++cut) {
    std::vector<uint8_t> m(base.begin(), base.end() - static_cast<std::ptrdiff_t>(cut + 4));
    const uint16_t len = static_cast<uint16_t>(m.size() - kHeaderBytes);
    m[6] = static_cast<uint8_t>(len);
    m[7] = static_cast<uint8_t>(len >> 8);
    m.resize(m.size() + 4);
    fix_crcs(m);
    const Error e = decode(m).error;
    EXPECT_TRUE(e == Error::kBadLength) << cut << " " << error_name(e);
  }
}

TEST(WireLockLabel, OnlyDotFramesHaveAVersion2) {
  Status s;
  std::vector<uint8_t> m;
  ASSERT_EQ(encode(7, Payload{s}, m), Error::kOk);
  EXPECT_EQ(m[2], kBaseVersion);
  m[2] = kLockLabelVersion;
  fix_crcs(m);
  EXPECT_EQ(decode(m).error, Error::kBadVersion);
  // A version 1 frame relabelled version 2 lacks its label.
  auto f = encoded(sample_frame(3));
  f[2] = kLockLabelVersion;
  fix_crcs(f);
  EXPECT_EQ(decode(f).error, Error::kBadLength);
}

}  // namespace
}  // namespace pt::wire
