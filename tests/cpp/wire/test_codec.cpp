#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>

#include "patterntrack/wire.h"
#include "wire_test_util.h"

namespace pt::wire {
namespace {

using test::fix_crcs;
using test::sample_frame;

TEST(WireCrc, CheckValues) {
  const uint8_t s[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  EXPECT_EQ(crc16_ccitt(s, sizeof s), 0x29B1);
  EXPECT_EQ(crc32c(s, sizeof s), 0xE3069283u);
}

TEST(WireCodec, DotFrameSizeAndRoundTrip) {
  const DotFrame f = sample_frame(144);
  std::vector<uint8_t> b;
  ASSERT_EQ(encode_dot_frame(f, b), Error::kOk);
  EXPECT_EQ(kDotBytes, 12u);
  EXPECT_EQ(b.size(), dot_frame_message_bytes(144));
  EXPECT_EQ(b.size(), 1782u);
  EXPECT_LE(b.size(), 2048u);

  const DecodeResult r = decode(b);
  ASSERT_TRUE(r.ok()) << error_name(r.error);
  ASSERT_EQ(r.message.type(), MsgType::kDotFrame);
  const auto& g = std::get<DotFrame>(r.message.payload);
  EXPECT_EQ(g.module_id, f.module_id);
  EXPECT_EQ(g.sequence, f.sequence);
  EXPECT_EQ(g.slot, f.slot);
  EXPECT_EQ(g.exposure_start_ns, f.exposure_start_ns);
  EXPECT_EQ(g.row_time_ns, f.row_time_ns);
  EXPECT_EQ(g.exposure_us, f.exposure_us);
  EXPECT_EQ(g.flags, f.flags);
  EXPECT_EQ(g.width_px, 640);
  ASSERT_EQ(g.dots.size(), f.dots.size());
  for (std::size_t i = 0; i < f.dots.size(); ++i) {
    const Dot &a = f.dots[i], &c = g.dots[i];
    EXPECT_LE(std::abs(a.u_px - c.u_px), 1.0f / 64 + 1e-4f);
    EXPECT_LE(std::abs(a.v_px - c.v_px), 1.0f / 64 + 1e-4f);
    for (int k = 0; k < 3; ++k)
      EXPECT_LE(std::abs(a.point_m[k] - c.point_m[k]), 1.0f / 8192 + 1e-6f);
    EXPECT_EQ(c.area_px, a.area_px);
    EXPECT_EQ(c.quality, a.quality);
    // Log code: relative error at most half a step (2^(1/16) - 1 = 4.4 %) plus the +1 offset.
    EXPECT_LE(std::abs(c.intensity - a.intensity), 0.045f * (a.intensity + 1)) << a.intensity;
  }
  // Decoding then encoding reproduces the bytes.
  std::vector<uint8_t> again;
  ASSERT_EQ(encode_dot_frame(g, again), Error::kOk);
  EXPECT_EQ(again, b);
}

TEST(WireCodec, UnliftableValuesAndSaturation) {
  DotFrame f = sample_frame(4);
  f.dots[0].point_m = {5.0f, 0, 1};  // |x| >= 4 m
  f.dots[1].point_m = {0, 0, std::numeric_limits<float>::quiet_NaN()};
  f.dots[2].area_px = 1000;
  f.dots[2].intensity = 1e9f;
  f.dots[3].quality = kDotSaturated;  // not lifted: the point is not sent
  std::vector<uint8_t> b;
  ASSERT_EQ(encode_dot_frame(f, b), Error::kOk);
  const auto g = std::get<DotFrame>(decode(b).message.payload);
  EXPECT_FALSE(g.dots[0].quality & kDotLifted);
  EXPECT_EQ(g.dots[0].point_m[0], 0.0f);
  EXPECT_FALSE(g.dots[1].quality & kDotLifted);
  EXPECT_EQ(g.dots[2].area_px, 127);
  EXPECT_NEAR(g.dots[2].intensity, std::exp2(127.0 / 8) - 1, 1.0);
  EXPECT_EQ(g.dots[3].quality, kDotSaturated);
  EXPECT_EQ(g.dots[3].point_m[2], 0.0f);
}

TEST(WireCodec, EncoderRejectsWhatTheWireCannotCarry) {
  std::vector<uint8_t> b = {9, 9};
  DotFrame f = sample_frame(3);
  f.dots[1].u_px = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(encode_dot_frame(f, b), Error::kOutOfRange);
  f.dots[1].u_px = 2048.0f;
  EXPECT_EQ(encode_dot_frame(f, b), Error::kOutOfRange);
  f.dots[1].u_px = -1.0f;
  EXPECT_EQ(encode_dot_frame(f, b), Error::kOutOfRange);
  f = sample_frame(kMaxDots + 1);
  EXPECT_EQ(encode_dot_frame(f, b), Error::kOutOfRange);
  EXPECT_EQ(b, (std::vector<uint8_t>{9, 9}));  // left unchanged
  f = sample_frame(kMaxDots);
  EXPECT_EQ(encode_dot_frame(f, b), Error::kOk);
  EXPECT_EQ(b.size(), 2 + dot_frame_message_bytes(kMaxDots));

  DeviceInfo di;
  di.camera_model = std::string(25, 'a');
  EXPECT_EQ(encode(1, di, b), Error::kOutOfRange);
  di.camera_model = "bad\x01";
  EXPECT_EQ(encode(1, di, b), Error::kOutOfRange);
  Surface s;
  s.n = {0, 0, 0};
  EXPECT_EQ(encode(1, s, b), Error::kOutOfRange);
  s.kind = Surface::Kind::kDepthGrid;
  s.cols = 100;
  s.rows = 100;  // 10 000 cells > 8000
  s.image_w = 640;
  s.image_h = 360;
  s.depth_m.assign(10000, 1.0f);
  EXPECT_EQ(encode(1, s, b), Error::kOutOfRange);
  SlotSchedule sch;
  sch.slot_count = 4;
  sch.capture_slot = 4;
  sch.slot_owner.assign(4, 0);
  EXPECT_EQ(encode(1, sch, b), Error::kOutOfRange);

  const std::vector<uint8_t> before = b;
  CapturePlan plan{CapturePlan::Mode::kAllExcept, {3, 0}};  // id 0 is "sweeping"
  EXPECT_EQ(encode(1, plan, b), Error::kOutOfRange);
  plan.emitter_tracks = {3, 5, 3};  // repeated
  EXPECT_EQ(encode(1, plan, b), Error::kOutOfRange);
  plan.emitter_tracks.assign(kMaxPlanTracks + 1, 0);
  for (std::size_t i = 0; i < plan.emitter_tracks.size(); ++i)
    plan.emitter_tracks[i] = static_cast<uint32_t>(i + 1);
  EXPECT_EQ(encode(1, plan, b), Error::kOutOfRange);
  plan.emitter_tracks.pop_back();
  plan.mode = CapturePlan::Mode::kOnly;
  EXPECT_EQ(encode(1, plan, b), Error::kOk);  // 32 tracks: the most
  b = before;
  plan.emitter_tracks.clear();  // "only" with none listed has no meaning
  EXPECT_EQ(encode(1, plan, b), Error::kOutOfRange);
  plan.mode = static_cast<CapturePlan::Mode>(2);
  plan.emitter_tracks = {1};
  EXPECT_EQ(encode(1, plan, b), Error::kOutOfRange);
  EXPECT_EQ(b, before);
}

TEST(WireCodec, CapturePlanLayoutAndStrictDecode) {
  std::vector<uint8_t> b;
  const CapturePlan plan{CapturePlan::Mode::kOnly, {2, 0x0102u}};
  ASSERT_EQ(encode(9, plan, b), Error::kOk);
  ASSERT_EQ(b.size(), kHeaderBytes + 4 + 8 + kCrcBytes);
  EXPECT_EQ(b[3], 0x14);  // type
  EXPECT_EQ(b[2], kBaseVersion);
  const std::vector<uint8_t> payload(b.begin() + kHeaderBytes, b.end() - kCrcBytes);
  EXPECT_EQ(payload, (std::vector<uint8_t>{1, 2, 0, 0, 2, 0, 0, 0, 2, 1, 0, 0}));
  EXPECT_TRUE(requires_auth(MsgType::kCapturePlan));
  const DecodeResult r = decode(b);
  ASSERT_TRUE(r.ok());
  const auto& got = std::get<CapturePlan>(r.message.payload);
  EXPECT_EQ(got.mode, CapturePlan::Mode::kOnly);
  EXPECT_EQ(got.emitter_tracks, plan.emitter_tracks);
  auto broken = [&](std::size_t at, uint8_t value) {
    auto c = b;
    c[kHeaderBytes + at] = value;
    fix_crcs(c);
    return decode(c).error;
  };
  EXPECT_EQ(broken(0, 2), Error::kBadField);   // mode
  EXPECT_EQ(broken(1, 3), Error::kBadLength);  // 3 announced, 2 sent
  EXPECT_EQ(broken(1, 33), Error::kBadField);  // over the maximum
  EXPECT_EQ(broken(3, 1), Error::kBadField);   // reserved
  EXPECT_EQ(broken(9, 0), Error::kBadField);   // the second id repeats the first (2)
  EXPECT_EQ(broken(4, 0), Error::kBadField);   // first id 0
}

std::vector<Payload> one_of_each() {
  DeviceInfo di;
  di.fw_major = 1;
  di.fw_minor = 2;
  di.fw_patch = 3;
  di.camera_model = "ov9281-940nm";
  di.width_px = 640;
  di.height_px = 360;
  di.fx = 480.25;
  di.fy = 480.5;
  di.cx = 319.5;
  di.cy = 179.5;
  di.dist = {-0.125, 0.0625, 0.0, 0.0, -0.015625};
  di.max_dots = 512;
  Status st;
  st.module_time_ns = 99999999999;
  st.frames_captured = 1000;
  st.frames_sent = 990;
  st.frames_dropped = 10;
  st.auth_rejects = 2;
  st.frame_rate_hz = 29.97;
  st.temperature_c = 51.25;
  st.temperature_valid = true;
  st.flags = kStatusSlotLocked | kStatusPaired;
  Ack ack{MsgType::kConfig, Error::kAuthReplay, 77};
  TimeSyncResponse tr{5, 100, 20000100, 20000300};
  Config c;
  c.exposure_us = 700;
  c.frame_rate_hz = 30;
  c.analog_gain = 2.5;
  c.max_dots = 300;
  c.threshold_dn = 20;
  c.min_area_px = 2;
  c.max_area_px = 200;
  c.status_period_ms = 1000;
  c.flags = kConfigStreamEnabled;
  Surface plane;
  plane.surface_id = 9;
  plane.n = {0.0, -0.6, 0.8};
  plane.d = 1.25;
  Surface grid;
  grid.kind = Surface::Kind::kDepthGrid;
  grid.surface_id = 10;
  grid.cols = 4;
  grid.rows = 3;
  grid.image_w = 640;
  grid.image_h = 360;
  grid.depth_m = {0, 1, 1.5, 2, 0.25, 0.5, 0.75, 1, 15.5, 3, 2, 1};
  SlotSchedule sch;
  sch.superframe_start_ns = 5000000000;
  sch.slot_duration_ns = 33333333;
  sch.slot_count = 3;
  sch.capture_slot = 1;
  sch.slot_owner = {0xAA, 0xBB, 0};
  TimeSyncRequest rq{5, 100};
  CapturePlan skip_own{CapturePlan::Mode::kAllExcept, {4}};
  CapturePlan every{CapturePlan::Mode::kAllExcept, {}};
  CapturePlan only{CapturePlan::Mode::kOnly, {7, 2, 0xFFFFFFFFu}};
  return {di, sample_frame(10), st, ack, tr, c, plane, grid, sch, rq, skip_own, every, only};
}

TEST(WireCodec, EveryTypeRoundTripsExactly) {
  for (const Payload& p : one_of_each()) {
    std::vector<uint8_t> b;
    ASSERT_EQ(encode(0xABCDEF, p, b), Error::kOk) << p.index();
    const DecodeResult r = decode(b);
    ASSERT_TRUE(r.ok()) << p.index() << " " << error_name(r.error);
    EXPECT_EQ(r.message.module_id, 0xABCDEFu);
    EXPECT_EQ(r.message.payload.index(), p.index());
    EXPECT_FALSE(r.message.authenticated);
    std::vector<uint8_t> again;
    ASSERT_EQ(encode(0xABCDEF, r.message.payload, again), Error::kOk);
    EXPECT_EQ(again, b) << type_name(r.message.type());
  }
}

TEST(WireCodec, ValuesSurviveExactly) {
  const auto all = one_of_each();
  std::vector<uint8_t> b;
  ASSERT_EQ(encode(1, all[0], b), Error::kOk);
  const auto di = std::get<DeviceInfo>(decode(b).message.payload);
  EXPECT_EQ(di.camera_model, "ov9281-940nm");
  EXPECT_EQ(di.fx, 480.25);
  EXPECT_EQ(di.cy, 179.5);
  ASSERT_EQ(di.dist.size(), 5u);
  EXPECT_EQ(di.dist[0], -0.125);
  b.clear();
  ASSERT_EQ(encode(1, all[2], b), Error::kOk);
  const auto st = std::get<Status>(decode(b).message.payload);
  EXPECT_NEAR(st.frame_rate_hz, 29.97, 1e-9);
  EXPECT_EQ(st.temperature_c, 51.25);
  EXPECT_TRUE(st.temperature_valid);
  b.clear();
  ASSERT_EQ(encode(1, all[6], b), Error::kOk);
  const auto pl = std::get<Surface>(decode(b).message.payload);
  EXPECT_NEAR(pl.n[1], -0.6, 1e-9);
  EXPECT_NEAR(pl.d, 1.25, 1e-9);
  b.clear();
  ASSERT_EQ(encode(1, all[7], b), Error::kOk);
  const auto gr = std::get<Surface>(decode(b).message.payload);
  EXPECT_EQ(gr.depth_m, (std::get<Surface>(all[7]).depth_m));
}

TEST(WireDecode, TruncationAtEveryLength) {
  std::vector<uint8_t> b;
  ASSERT_EQ(encode_dot_frame(sample_frame(5), b), Error::kOk);
  for (std::size_t n = 0; n < b.size(); ++n) {
    const DecodeResult r = decode(b.data(), n);
    EXPECT_EQ(r.error, n < kHeaderBytes ? Error::kTruncated : Error::kTruncated) << n;
  }
  EXPECT_EQ(decode(nullptr, 10).error, Error::kTruncated);
  b.push_back(0);
  EXPECT_EQ(decode(b).error, Error::kTooLarge);
}

TEST(WireDecode, EverySingleBitFlipIsCaught) {
  std::vector<uint8_t> b;
  ASSERT_EQ(encode(7, one_of_each()[5], b), Error::kOk);
  for (std::size_t i = 0; i < b.size() * 8; ++i) {
    auto c = b;
    c[i / 8] ^= static_cast<uint8_t>(1u << (i % 8));
    EXPECT_NE(decode(c).error, Error::kOk) << "bit " << i;
  }
}

TEST(WireDecode, StructuralErrorsWithValidCrcs) {
  std::vector<uint8_t> b;
  ASSERT_EQ(encode_dot_frame(sample_frame(3), b), Error::kOk);
  {
    auto c = b;
    c[2] = kProtocolVersion + 1;  // a version this codec does not know
    fix_crcs(c);
    EXPECT_EQ(decode(c).error, Error::kBadVersion);
  }
  {
    auto c = b;
    c[3] = 0x7F;  // type
    fix_crcs(c);
    EXPECT_EQ(decode(c).error, Error::kUnknownType);
  }
  {
    auto c = b;
    c[4] = 0x80;  // unknown flag
    fix_crcs(c);
    EXPECT_EQ(decode(c).error, Error::kBadField);
  }
  {
    auto c = b;
    c[18 + 28] = 4;  // dot count 4 but 3 dots present
    fix_crcs(c);
    EXPECT_EQ(decode(c).error, Error::kBadLength);
  }
  {
    auto c = b;
    c[18 + 28] = 0xFF;  // dot count 0x03FF... over the limit
    c[18 + 29] = 0xFF;
    fix_crcs(c);
    EXPECT_EQ(decode(c).error, Error::kBadField);
  }
  {
    auto c = b;
    c[18 + 5] = 1;  // reserved
    fix_crcs(c);
    EXPECT_EQ(decode(c).error, Error::kBadField);
  }
  {
    auto c = b;
    // Unlifted dot with a non-zero point.
    c[18 + 32 + 4] = 1;
    c[18 + 32 + 9] = static_cast<uint8_t>(c[18 + 32 + 9] & ~(1u << 5));  // clear lifted bit 45
    fix_crcs(c);
    EXPECT_EQ(decode(c).error, Error::kBadField);
  }
  {
    auto c = b;
    c[0] = 'Q';
    EXPECT_EQ(decode(c).error, Error::kBadMagic);
  }
  {
    auto c = b;
    c[6] = 0xFF;  // payload length over the maximum
    c[7] = 0xFF;
    fix_crcs(c);
    EXPECT_EQ(decode(c).error, Error::kTooLarge);
  }
}

TEST(WireDecode, RandomBytesNeverCrash) {
  std::mt19937 rng(7);
  int ok = 0;
  for (int i = 0; i < 20000; ++i) {
    std::vector<uint8_t> b(rng() % 300);
    for (auto& x : b) x = static_cast<uint8_t>(rng());
    if (b.size() >= 2 && i % 2) {
      b[0] = 'P';
      b[1] = 'T';
    }
    if (decode(b).ok()) ++ok;
  }
  EXPECT_EQ(ok, 0);
}

}  // namespace
}  // namespace pt::wire
