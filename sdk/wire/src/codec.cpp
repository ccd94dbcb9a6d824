#include "patterntrack/wire/codec.h"

#include <cmath>
#include <cstring>
#include <limits>
#include <type_traits>

#include "bytes.h"
#include "codec_internal.h"
#include "fixed_point.h"
#include "patterntrack/wire/auth.h"
#include "patterntrack/wire/crc.h"

namespace pt::wire {

using detail::Reader;
using detail::to_fixed;
using detail::Writer;

bool requires_auth(MsgType t) {
  return t == MsgType::kConfig || t == MsgType::kSurface || t == MsgType::kSlotSchedule ||
         t == MsgType::kCapturePlan;
}

const char* type_name(MsgType t) {
  switch (t) {
    case MsgType::kDeviceInfo:
      return "device_info";
    case MsgType::kDotFrame:
      return "dot_frame";
    case MsgType::kStatus:
      return "status";
    case MsgType::kAck:
      return "ack";
    case MsgType::kTimeSyncResponse:
      return "time_sync_response";
    case MsgType::kConfig:
      return "config";
    case MsgType::kSurface:
      return "surface";
    case MsgType::kSlotSchedule:
      return "slot_schedule";
    case MsgType::kTimeSyncRequest:
      return "time_sync_request";
    case MsgType::kCapturePlan:
      return "capture_plan";
  }
  return "unknown";
}

const char* error_name(Error e) {
  switch (e) {
    case Error::kOk:
      return "ok";
    case Error::kTruncated:
      return "truncated";
    case Error::kTooLarge:
      return "too_large";
    case Error::kBadMagic:
      return "bad_magic";
    case Error::kBadVersion:
      return "bad_version";
    case Error::kUnknownType:
      return "unknown_type";
    case Error::kBadLength:
      return "bad_length";
    case Error::kBadHeaderCrc:
      return "bad_header_crc";
    case Error::kBadCrc:
      return "bad_crc";
    case Error::kBadField:
      return "bad_field";
    case Error::kOutOfRange:
      return "out_of_range";
    case Error::kAuthMissing:
      return "auth_missing";
    case Error::kAuthBadTag:
      return "auth_bad_tag";
    case Error::kAuthReplay:
      return "auth_replay";
    case Error::kWrongModule:
      return "wrong_module";
    case Error::kFragment:
      return "fragment";
    case Error::kRejected:
      return "rejected";
  }
  return "unknown_error";
}

namespace {

constexpr MsgType kTypeOfIndex[] = {
    MsgType::kDeviceInfo,       MsgType::kDotFrame,   MsgType::kStatus,  MsgType::kAck,
    MsgType::kTimeSyncResponse, MsgType::kConfig,     MsgType::kSurface, MsgType::kSlotSchedule,
    MsgType::kTimeSyncRequest,  MsgType::kCapturePlan};
static_assert(std::variant_size_v<Payload> == sizeof(kTypeOfIndex) / sizeof(kTypeOfIndex[0]));

// ---- dots -------------------------------------------------------------------------------

constexpr int kCoordBits = 15;
constexpr int64_t kCoordMin = -(int64_t{1} << (kCoordBits - 1));
constexpr int64_t kCoordMax = (int64_t{1} << (kCoordBits - 1)) - 1;
constexpr int64_t kDepthMax = (int64_t{1} << kCoordBits) - 1;
constexpr uint64_t kCoordMask = (uint64_t{1} << kCoordBits) - 1;
constexpr uint8_t kQualityMask = 0x1F;
constexpr uint16_t kAreaMax = 127;
constexpr int kIntensityMax = 127;

uint8_t intensity_code(float dn) {
  if (!(dn > 0)) return 0;
  const double c = std::nearbyint(detail::kIntensityCodeScale * std::log2(1.0 + double(dn)));
  return static_cast<uint8_t>(c > kIntensityMax ? kIntensityMax : c);
}
float intensity_value(unsigned code) {
  return static_cast<float>(std::exp2(code / detail::kIntensityCodeScale) - 1.0);
}

Error write_dot(Writer& w, const Dot& d) {
  int64_t u = 0, v = 0;
  if (!to_fixed(d.u_px, detail::kPixelScale, 0, 0xFFFF, u) ||
      !to_fixed(d.v_px, detail::kPixelScale, 0, 0xFFFF, v) || std::isnan(d.intensity))
    return Error::kOutOfRange;
  uint8_t quality = d.quality & kQualityMask;
  int64_t x = 0, y = 0, z = 0;
  if (quality & kDotLifted) {
    // A point the wire cannot carry goes out as "not lifted" (PROTOCOL.md, dot record).
    if (!to_fixed(d.point_m[0], detail::kPointScale, kCoordMin, kCoordMax, x) ||
        !to_fixed(d.point_m[1], detail::kPointScale, kCoordMin, kCoordMax, y) ||
        !to_fixed(d.point_m[2], detail::kPointScale, 0, kDepthMax, z)) {
      quality = static_cast<uint8_t>(quality & ~kDotLifted);
      x = y = z = 0;
    }
  }
  const uint64_t area = d.area_px > kAreaMax ? kAreaMax : d.area_px;
  const uint64_t packed = (static_cast<uint64_t>(x) & kCoordMask) |
                          ((static_cast<uint64_t>(y) & kCoordMask) << 15) |
                          (static_cast<uint64_t>(z) << 30) | (uint64_t{quality} << 45) |
                          (area << 50) | (uint64_t{intensity_code(d.intensity)} << 57);
  w.u16(static_cast<uint16_t>(u));
  w.u16(static_cast<uint16_t>(v));
  w.u64(packed);
  return Error::kOk;
}

int64_t sign_extend15(uint64_t raw) {
  const int64_t v = static_cast<int64_t>(raw & kCoordMask);
  return (v & (int64_t{1} << 14)) ? v - (int64_t{1} << 15) : v;
}

Error read_dot(Reader& r, Dot& d) {
  d.u_px = static_cast<float>(r.u16() / detail::kPixelScale);
  d.v_px = static_cast<float>(r.u16() / detail::kPixelScale);
  const uint64_t p = r.u64();
  const int64_t x = sign_extend15(p), y = sign_extend15(p >> 15);
  const int64_t z = static_cast<int64_t>((p >> 30) & kCoordMask);
  d.quality = static_cast<uint8_t>((p >> 45) & kQualityMask);
  d.area_px = static_cast<uint16_t>((p >> 50) & 0x7F);
  d.intensity = intensity_value(static_cast<unsigned>(p >> 57));
  if (!(d.quality & kDotLifted) && (x | y | z) != 0) return Error::kBadField;
  d.point_m = {static_cast<float>(x / detail::kPointScale),
               static_cast<float>(y / detail::kPointScale),
               static_cast<float>(z / detail::kPointScale)};
  return Error::kOk;
}

// ---- lock label (dot_frame, version 2) -------------------------------------------------

constexpr uint8_t kLockCaught = 1u << 0;
constexpr uint8_t kLockLocked = 1u << 1;
constexpr uint8_t kBandSeveral = 1u << 0;

Error write_lock_label(Writer& w, const LockLabel& l) {
  if (l.bands.size() > kMaxLockBands) return Error::kOutOfRange;
  const bool steered = l.emitter != 0;
  if (!steered && (l.emission_index != 0 || l.predicted_start_ns != 0 || l.caught || l.locked))
    return Error::kOutOfRange;
  if (l.locked && !l.caught) return Error::kOutOfRange;
  int64_t first[kMaxLockBands], last[kMaxLockBands];
  for (std::size_t i = 0; i < l.bands.size(); ++i) {
    const LockBand& b = l.bands[i];
    if (!to_fixed(b.first_row_px, detail::kPixelScale, 0, 0xFFFF, first[i]) ||
        !to_fixed(b.last_row_px, detail::kPixelScale, 0, 0xFFFF, last[i]) || last[i] < first[i] ||
        (i > 0 && first[i] <= last[i - 1]) || (b.emitter == 0 && b.emission_index != 0))
      return Error::kOutOfRange;
  }
  w.u8(static_cast<uint8_t>((l.caught ? kLockCaught : 0) | (l.locked ? kLockLocked : 0)));
  w.u8(static_cast<uint8_t>(l.bands.size()));
  w.u16(0);
  w.u32(l.emitter);
  w.i64(l.emission_index);
  w.i64(l.predicted_start_ns);
  for (std::size_t i = 0; i < l.bands.size(); ++i) {
    const LockBand& b = l.bands[i];
    w.u16(static_cast<uint16_t>(first[i]));
    w.u16(static_cast<uint16_t>(last[i]));
    w.u8(b.several ? kBandSeveral : 0);
    w.u8(0);
    w.u16(0);
    w.u32(b.emitter);
    w.i64(b.emission_index);
  }
  return Error::kOk;
}

// Reads the label that follows the dots; r spans exactly the rest of the payload.
Error read_lock_label(Reader& r, LockLabel& l) {
  const uint8_t flags = r.u8();
  const uint8_t n_bands = r.u8();
  const uint16_t reserved = r.u16();
  l.emitter = r.u32();
  l.emission_index = r.i64();
  l.predicted_start_ns = r.i64();
  if (r.failed()) return Error::kBadLength;
  l.caught = flags & kLockCaught;
  l.locked = flags & kLockLocked;
  if ((flags & ~(kLockCaught | kLockLocked)) != 0 || reserved != 0 || n_bands > kMaxLockBands ||
      (l.locked && !l.caught))
    return Error::kBadField;
  if (l.emitter == 0 && (flags != 0 || l.emission_index != 0 || l.predicted_start_ns != 0))
    return Error::kBadField;
  if (r.remaining() != std::size_t{n_bands} * kLockBandBytes) return Error::kBadLength;
  l.bands.resize(n_bands);
  uint16_t prev_last = 0;
  for (std::size_t i = 0; i < l.bands.size(); ++i) {
    LockBand& b = l.bands[i];
    const uint16_t first = r.u16(), last = r.u16();
    const uint8_t band_flags = r.u8(), res8 = r.u8();
    const uint16_t res16 = r.u16();
    b.emitter = r.u32();
    b.emission_index = r.i64();
    if ((band_flags & ~kBandSeveral) != 0 || res8 != 0 || res16 != 0 || last < first ||
        (i > 0 && first <= prev_last) || (b.emitter == 0 && b.emission_index != 0))
      return Error::kBadField;
    prev_last = last;
    b.first_row_px = static_cast<float>(first / detail::kPixelScale);
    b.last_row_px = static_cast<float>(last / detail::kPixelScale);
    b.several = band_flags & kBandSeveral;
  }
  return Error::kOk;
}

// ---- payload writers --------------------------------------------------------------------

Error write_payload(Writer& w, const DeviceInfo& m) {
  if (m.camera_model.size() > kCameraModelChars || m.dist.size() > kMaxDistortion ||
      m.width_px > kMaxImageDim || m.height_px > kMaxImageDim)
    return Error::kOutOfRange;
  for (char c : m.camera_model)
    if (c < 0x20 || c > 0x7E) return Error::kOutOfRange;
  int64_t k[4];
  const double in[4] = {m.fx, m.fy, m.cx, m.cy};
  for (int i = 0; i < 4; ++i)
    if (!to_fixed(in[i], detail::kIntrinsicScale, 0, 0xFFFFFFFFll, k[i])) return Error::kOutOfRange;
  int64_t dist[kMaxDistortion];
  for (std::size_t i = 0; i < m.dist.size(); ++i)
    if (!to_fixed(m.dist[i], detail::kDistortionScale, std::numeric_limits<int32_t>::min(),
                  std::numeric_limits<int32_t>::max(), dist[i]))
      return Error::kOutOfRange;
  w.u8(m.fw_major);
  w.u8(m.fw_minor);
  w.u8(m.fw_patch);
  w.u8(m.fisheye ? 1 : 0);
  uint8_t name[kCameraModelChars] = {};
  std::memcpy(name, m.camera_model.data(), m.camera_model.size());
  w.bytes(name, kCameraModelChars);
  w.u16(m.width_px);
  w.u16(m.height_px);
  for (int64_t v : k) w.u32(static_cast<uint32_t>(v));
  w.u16(m.max_dots);
  w.u8(static_cast<uint8_t>(m.dist.size()));
  w.u8(0);
  for (std::size_t i = 0; i < m.dist.size(); ++i) w.i32(static_cast<int32_t>(dist[i]));
  return Error::kOk;
}

Error write_payload(Writer& w, const DotFrame& f) {
  if (f.dots.size() > kMaxDots || f.width_px > kMaxImageDim || f.height_px > kMaxImageDim)
    return Error::kOutOfRange;
  w.u32(f.sequence);
  w.u8(f.slot);
  w.u8(0);
  w.u16(f.flags);
  w.i64(f.exposure_start_ns);
  w.u32(f.row_time_ns);
  w.u32(f.exposure_us);
  w.u16(f.width_px);
  w.u16(f.height_px);
  w.u16(static_cast<uint16_t>(f.dots.size()));
  w.u16(0);
  for (const Dot& d : f.dots)
    if (Error e = write_dot(w, d); e != Error::kOk) return e;
  if (f.lock) return write_lock_label(w, *f.lock);
  return Error::kOk;
}

Error write_payload(Writer& w, const Status& s) {
  int64_t rate = 0, temp = std::numeric_limits<int16_t>::min();
  if (!to_fixed(s.frame_rate_hz, detail::kMilliHz, 0, 0xFFFFFFFFll, rate))
    return Error::kOutOfRange;
  if (s.temperature_valid &&
      !to_fixed(s.temperature_c, detail::kCentiC, std::numeric_limits<int16_t>::min() + 1,
                std::numeric_limits<int16_t>::max(), temp))
    return Error::kOutOfRange;
  w.i64(s.module_time_ns);
  w.u32(s.frames_captured);
  w.u32(s.frames_sent);
  w.u32(s.frames_dropped);
  w.u32(s.auth_rejects);
  w.u32(static_cast<uint32_t>(rate));
  w.i16(static_cast<int16_t>(temp));
  w.u16(s.flags);
  return Error::kOk;
}

Error write_payload(Writer& w, const Ack& a) {
  if (static_cast<uint8_t>(a.code) > static_cast<uint8_t>(Error::kRejected))
    return Error::kOutOfRange;
  w.u8(static_cast<uint8_t>(a.acked_type));
  w.u8(static_cast<uint8_t>(a.code));
  w.u16(0);
  w.u64(a.ref);
  return Error::kOk;
}

Error write_payload(Writer& w, const TimeSyncResponse& r) {
  w.u32(r.request_id);
  w.u32(0);
  w.i64(r.t1_host_ns);
  w.i64(r.t2_module_ns);
  w.i64(r.t3_module_ns);
  return Error::kOk;
}

Error write_payload(Writer& w, const TimeSyncRequest& r) {
  w.u32(r.request_id);
  w.u32(0);
  w.i64(r.t1_host_ns);
  return Error::kOk;
}

Error write_payload(Writer& w, const Config& c) {
  int64_t rate = 0, gain = 0;
  if (!to_fixed(c.frame_rate_hz, detail::kMilliHz, 0, 0xFFFFFFFFll, rate) ||
      !to_fixed(c.analog_gain, detail::kGainScale, 0, 0xFFFF, gain))
    return Error::kOutOfRange;
  w.u32(c.exposure_us);
  w.u32(static_cast<uint32_t>(rate));
  w.u16(static_cast<uint16_t>(gain));
  w.u16(c.max_dots);
  w.u8(c.threshold_dn);
  w.u8(c.min_area_px);
  w.u16(c.max_area_px);
  w.u16(c.status_period_ms);
  w.u16(c.flags);
  return Error::kOk;
}

Error write_payload(Writer& w, const Surface& s) {
  if (s.kind == Surface::Kind::kPlane) {
    int64_t n[3], d = 0;
    for (int i = 0; i < 3; ++i)
      if (!to_fixed(s.n[i], detail::kNormalScale, -(int64_t{1} << 30), int64_t{1} << 30, n[i]))
        return Error::kOutOfRange;
    const double norm2 = s.n[0] * s.n[0] + s.n[1] * s.n[1] + s.n[2] * s.n[2];
    if (!(norm2 > 0.98 && norm2 < 1.02) ||
        !to_fixed(s.d, detail::kPlaneDScale, std::numeric_limits<int32_t>::min(),
                  std::numeric_limits<int32_t>::max(), d))
      return Error::kOutOfRange;
    w.u8(static_cast<uint8_t>(s.kind));
    w.u8(0);
    w.u16(0);
    w.u32(s.surface_id);
    for (int64_t v : n) w.i32(static_cast<int32_t>(v));
    w.i32(static_cast<int32_t>(d));
    return Error::kOk;
  }
  if (s.kind != Surface::Kind::kDepthGrid) return Error::kOutOfRange;
  const std::size_t cells = std::size_t{s.cols} * s.rows;
  if (s.cols == 0 || s.rows == 0 || cells > kMaxDepthCells || s.depth_m.size() != cells ||
      s.image_w == 0 || s.image_h == 0 || s.image_w > kMaxImageDim || s.image_h > kMaxImageDim)
    return Error::kOutOfRange;
  w.u8(static_cast<uint8_t>(s.kind));
  w.u8(0);
  w.u16(0);
  w.u32(s.surface_id);
  w.u16(s.cols);
  w.u16(s.rows);
  w.u16(s.image_w);
  w.u16(s.image_h);
  for (float z : s.depth_m) {
    int64_t q = 0;
    if (std::isnan(z))
      q = 0;  // NaN = no depth, like 0
    else if (!to_fixed(z, detail::kDepthScale, 0, 0xFFFF, q))
      return Error::kOutOfRange;
    w.u16(static_cast<uint16_t>(q));
  }
  return Error::kOk;
}

Error write_payload(Writer& w, const SlotSchedule& s) {
  if (s.slot_count < 1 || s.slot_count > kMaxSlots || s.capture_slot >= s.slot_count ||
      s.slot_owner.size() != s.slot_count)
    return Error::kOutOfRange;
  w.i64(s.superframe_start_ns);
  w.u32(s.slot_duration_ns);
  w.u8(s.slot_count);
  w.u8(s.capture_slot);
  w.u16(0);
  for (uint64_t id : s.slot_owner) w.u64(id);
  return Error::kOk;
}

// The rules a capture plan's fields must meet (PROTOCOL.md, capture_plan).
bool valid_capture_plan(uint8_t mode, const std::vector<uint32_t>& ids) {
  if (mode > static_cast<uint8_t>(CapturePlan::Mode::kOnly) || ids.size() > kMaxPlanTracks)
    return false;
  if (mode == static_cast<uint8_t>(CapturePlan::Mode::kOnly) && ids.empty()) return false;
  for (std::size_t i = 0; i < ids.size(); ++i) {
    if (ids[i] == 0) return false;
    for (std::size_t j = 0; j < i; ++j)
      if (ids[j] == ids[i]) return false;
  }
  return true;
}

Error write_payload(Writer& w, const CapturePlan& p) {
  const auto mode = static_cast<uint8_t>(p.mode);
  if (!valid_capture_plan(mode, p.emitter_tracks)) return Error::kOutOfRange;
  w.u8(mode);
  w.u8(static_cast<uint8_t>(p.emitter_tracks.size()));
  w.u16(0);
  for (uint32_t id : p.emitter_tracks) w.u32(id);
  return Error::kOk;
}

// ---- payload readers (r spans exactly the payload) -----------------------------------

Error finish(const Reader& r) {
  if (r.failed()) return Error::kBadLength;
  return r.remaining() == 0 ? Error::kOk : Error::kBadLength;
}

Error read_payload(Reader& r, DeviceInfo& m) {
  m.fw_major = r.u8();
  m.fw_minor = r.u8();
  m.fw_patch = r.u8();
  const uint8_t kind = r.u8();
  const uint8_t* name = r.take(kCameraModelChars);
  m.width_px = r.u16();
  m.height_px = r.u16();
  const double fx = r.u32(), fy = r.u32(), cx = r.u32(), cy = r.u32();
  m.max_dots = r.u16();
  const uint8_t ndist = r.u8();
  const uint8_t reserved = r.u8();
  if (r.failed()) return Error::kBadLength;
  if (kind > 1 || reserved != 0 || ndist > kMaxDistortion || m.width_px > kMaxImageDim ||
      m.height_px > kMaxImageDim)
    return Error::kBadField;
  if (r.remaining() != 4u * ndist) return Error::kBadLength;
  m.fisheye = kind == 1;
  std::size_t len = 0;
  while (len < kCameraModelChars && name[len] != 0) {
    if (name[len] < 0x20 || name[len] > 0x7E) return Error::kBadField;
    ++len;
  }
  for (std::size_t i = len; i < kCameraModelChars; ++i)
    if (name[i] != 0) return Error::kBadField;
  m.camera_model.assign(reinterpret_cast<const char*>(name), len);
  m.fx = fx / detail::kIntrinsicScale;
  m.fy = fy / detail::kIntrinsicScale;
  m.cx = cx / detail::kIntrinsicScale;
  m.cy = cy / detail::kIntrinsicScale;
  m.dist.resize(ndist);
  for (auto& c : m.dist) c = r.i32() / detail::kDistortionScale;
  return finish(r);
}

Error read_dot_frame(Reader& r, uint8_t version, DotFrame& f) {
  f.sequence = r.u32();
  f.slot = r.u8();
  const uint8_t reserved = r.u8();
  f.flags = r.u16();
  f.exposure_start_ns = r.i64();
  f.row_time_ns = r.u32();
  f.exposure_us = r.u32();
  f.width_px = r.u16();
  f.height_px = r.u16();
  const uint16_t count = r.u16();
  const uint16_t reserved2 = r.u16();
  if (r.failed()) return Error::kBadLength;
  if (reserved != 0 || reserved2 != 0 || count > kMaxDots || f.width_px > kMaxImageDim ||
      f.height_px > kMaxImageDim)
    return Error::kBadField;
  const std::size_t dot_bytes = std::size_t{count} * kDotBytes;
  if (version == kBaseVersion ? r.remaining() != dot_bytes
                              : r.remaining() < dot_bytes + kLockLabelBytes)
    return Error::kBadLength;
  f.dots.resize(count);
  for (Dot& d : f.dots)
    if (Error e = read_dot(r, d); e != Error::kOk) return e;
  if (version == kLockLabelVersion) {
    f.lock.emplace();
    if (Error e = read_lock_label(r, *f.lock); e != Error::kOk) return e;
  }
  return finish(r);
}

Error read_payload(Reader& r, Status& s) {
  s.module_time_ns = r.i64();
  s.frames_captured = r.u32();
  s.frames_sent = r.u32();
  s.frames_dropped = r.u32();
  s.auth_rejects = r.u32();
  s.frame_rate_hz = r.u32() / detail::kMilliHz;
  const int16_t temp = r.i16();
  s.flags = r.u16();
  s.temperature_valid = temp != std::numeric_limits<int16_t>::min();
  s.temperature_c = s.temperature_valid ? temp / detail::kCentiC : 0.0;
  return finish(r);
}

Error read_payload(Reader& r, Ack& a) {
  a.acked_type = static_cast<MsgType>(r.u8());
  const uint8_t code = r.u8();
  const uint16_t reserved = r.u16();
  a.ref = r.u64();
  if (r.failed()) return Error::kBadLength;
  if (reserved != 0 || code > static_cast<uint8_t>(Error::kRejected)) return Error::kBadField;
  a.code = static_cast<Error>(code);
  return finish(r);
}

Error read_payload(Reader& r, TimeSyncResponse& m) {
  m.request_id = r.u32();
  const uint32_t reserved = r.u32();
  m.t1_host_ns = r.i64();
  m.t2_module_ns = r.i64();
  m.t3_module_ns = r.i64();
  if (r.failed()) return Error::kBadLength;
  if (reserved != 0) return Error::kBadField;
  return finish(r);
}

Error read_payload(Reader& r, TimeSyncRequest& m) {
  m.request_id = r.u32();
  const uint32_t reserved = r.u32();
  m.t1_host_ns = r.i64();
  if (r.failed()) return Error::kBadLength;
  if (reserved != 0) return Error::kBadField;
  return finish(r);
}

Error read_payload(Reader& r, Config& c) {
  c.exposure_us = r.u32();
  c.frame_rate_hz = r.u32() / detail::kMilliHz;
  c.analog_gain = r.u16() / detail::kGainScale;
  c.max_dots = r.u16();
  c.threshold_dn = r.u8();
  c.min_area_px = r.u8();
  c.max_area_px = r.u16();
  c.status_period_ms = r.u16();
  c.flags = r.u16();
  return finish(r);
}

Error read_payload(Reader& r, Surface& s) {
  const uint8_t kind = r.u8();
  const uint8_t res1 = r.u8();
  const uint16_t res2 = r.u16();
  s.surface_id = r.u32();
  if (r.failed()) return Error::kBadLength;
  if (res1 != 0 || res2 != 0) return Error::kBadField;
  if (kind == static_cast<uint8_t>(Surface::Kind::kPlane)) {
    s.kind = Surface::Kind::kPlane;
    int64_t raw[3];
    for (int i = 0; i < 3; ++i) raw[i] = r.i32();
    const int32_t d = r.i32();
    if (r.failed()) return Error::kBadLength;
    double norm2 = 0;
    for (int i = 0; i < 3; ++i) {
      if (raw[i] < -(int64_t{1} << 30) || raw[i] > (int64_t{1} << 30)) return Error::kBadField;
      s.n[i] = raw[i] / detail::kNormalScale;
      norm2 += s.n[i] * s.n[i];
    }
    if (!(norm2 > 0.98 && norm2 < 1.02)) return Error::kBadField;
    s.d = d / detail::kPlaneDScale;
    return finish(r);
  }
  if (kind != static_cast<uint8_t>(Surface::Kind::kDepthGrid)) return Error::kBadField;
  s.kind = Surface::Kind::kDepthGrid;
  s.cols = r.u16();
  s.rows = r.u16();
  s.image_w = r.u16();
  s.image_h = r.u16();
  if (r.failed()) return Error::kBadLength;
  const std::size_t cells = std::size_t{s.cols} * s.rows;
  if (s.cols == 0 || s.rows == 0 || cells > kMaxDepthCells || s.image_w == 0 || s.image_h == 0 ||
      s.image_w > kMaxImageDim || s.image_h > kMaxImageDim)
    return Error::kBadField;
  if (r.remaining() != 2 * cells) return Error::kBadLength;
  s.depth_m.resize(cells);
  for (float& z : s.depth_m) z = static_cast<float>(r.u16() / detail::kDepthScale);
  return finish(r);
}

Error read_payload(Reader& r, SlotSchedule& s) {
  s.superframe_start_ns = r.i64();
  s.slot_duration_ns = r.u32();
  s.slot_count = r.u8();
  s.capture_slot = r.u8();
  const uint16_t reserved = r.u16();
  if (r.failed()) return Error::kBadLength;
  if (reserved != 0 || s.slot_count < 1 || s.slot_count > kMaxSlots ||
      s.capture_slot >= s.slot_count)
    return Error::kBadField;
  if (r.remaining() != 8u * s.slot_count) return Error::kBadLength;
  s.slot_owner.resize(s.slot_count);
  for (uint64_t& id : s.slot_owner) id = r.u64();
  return finish(r);
}

Error read_payload(Reader& r, CapturePlan& p) {
  const uint8_t mode = r.u8();
  const uint8_t count = r.u8();
  const uint16_t reserved = r.u16();
  if (r.failed()) return Error::kBadLength;
  if (reserved != 0 || count > kMaxPlanTracks) return Error::kBadField;
  if (r.remaining() != 4u * count) return Error::kBadLength;
  p.emitter_tracks.resize(count);
  for (uint32_t& id : p.emitter_tracks) id = r.u32();
  if (!valid_capture_plan(mode, p.emitter_tracks)) return Error::kBadField;
  p.mode = static_cast<CapturePlan::Mode>(mode);
  return finish(r);
}

template <std::size_t I = 0>
Error read_typed(uint8_t type, uint8_t version, Reader& r, Payload& out) {
  if constexpr (I == std::variant_size_v<Payload>) {
    (void)type;
    (void)version;
    (void)r;
    (void)out;
    return Error::kUnknownType;
  } else {
    if (static_cast<uint8_t>(kTypeOfIndex[I]) == type) {
      out.emplace<I>();
      if constexpr (std::is_same_v<std::variant_alternative_t<I, Payload>, DotFrame>) {
        return read_dot_frame(r, version, std::get<I>(out));
      } else {
        if (version != kBaseVersion) return Error::kBadVersion;
        return read_payload(r, std::get<I>(out));
      }
    }
    return read_typed<I + 1>(type, version, r, out);
  }
}

}  // namespace

MsgType Message::type() const { return kTypeOfIndex[payload.index()]; }

Error parse_header(const uint8_t* data, std::size_t size, HeaderView& out) {
  if (size < kHeaderBytes) return Error::kTruncated;
  if (data[0] != 'P' || data[1] != 'T') return Error::kBadMagic;
  if (crc16_ccitt(data, 16) != detail::load_u16(data + 16)) return Error::kBadHeaderCrc;
  out.version = data[2];
  out.type = data[3];
  out.flags = data[4];
  out.payload_len = detail::load_u16(data + 6);
  out.module_id = detail::load_u64(data + 8);
  if (out.payload_len > kMaxPayloadBytes) return Error::kTooLarge;
  out.message_bytes = kHeaderBytes + out.payload_len +
                      ((out.flags & kFlagAuthenticated) ? kAuthBytes : 0) + kCrcBytes;
  return Error::kOk;
}

DecodeResult decode(const uint8_t* data, std::size_t size) {
  DecodeResult res;
  HeaderView h;
  if (data == nullptr) size = 0;
  if (Error e = parse_header(data, size, h); e != Error::kOk) {
    res.error = e;
    return res;
  }
  if (size < h.message_bytes) {
    res.error = Error::kTruncated;
    return res;
  }
  if (size > h.message_bytes) {
    res.error = Error::kTooLarge;
    return res;
  }
  const std::size_t crc_at = size - kCrcBytes;
  if (crc32c(data, crc_at) != detail::load_u32(data + crc_at)) {
    res.error = Error::kBadCrc;
    return res;
  }
  if (h.version < kBaseVersion || h.version > kProtocolVersion) {
    res.error = Error::kBadVersion;
    return res;
  }
  if ((h.flags & ~kFlagAuthenticated) != 0 || data[5] != 0) {
    res.error = Error::kBadField;
    return res;
  }
  Reader r(data + kHeaderBytes, h.payload_len);
  res.message.module_id = h.module_id;
  res.error = read_typed(h.type, h.version, r, res.message.payload);
  if (res.error != Error::kOk) return res;
  if (auto* f = std::get_if<DotFrame>(&res.message.payload)) f->module_id = h.module_id;
  if (h.flags & kFlagAuthenticated) {
    const uint8_t* t = data + kHeaderBytes + h.payload_len;
    res.message.authenticated = true;
    res.message.auth.counter = detail::load_u64(t);
    std::memcpy(res.message.auth.tag.data(), t + 8, 32);
  }
  return res;
}

namespace detail {

Error encode_message(uint64_t module_id, const Payload& payload, const AuthKey* key,
                     uint64_t counter, std::vector<uint8_t>& out) {
  const std::size_t start = out.size();
  Writer w(out);
  w.u8('P');
  w.u8('T');
  const auto* frame = std::get_if<DotFrame>(&payload);
  w.u8(frame && frame->lock ? kLockLabelVersion : kBaseVersion);
  w.u8(static_cast<uint8_t>(kTypeOfIndex[payload.index()]));
  w.u8(key ? kFlagAuthenticated : 0);
  w.u8(0);
  w.u16(0);  // payload length, patched below
  w.u64(module_id);
  w.u16(0);  // header CRC, patched below
  const Error e = std::visit([&w](const auto& p) { return write_payload(w, p); }, payload);
  const std::size_t payload_len = out.size() - start - kHeaderBytes;
  if (e != Error::kOk || payload_len > kMaxPayloadBytes) {
    out.resize(start);
    return e != Error::kOk ? e : Error::kOutOfRange;
  }
  uint8_t* h = out.data() + start;
  store_u16(h + 6, static_cast<uint16_t>(payload_len));
  store_u16(h + 16, crc16_ccitt(h, 16));
  if (key) {
    w.u64(counter);
    const auto tag = hmac_sha256(*key, out.data() + start, out.size() - start);
    w.bytes(tag.data(), tag.size());
  }
  const uint32_t crc = crc32c(out.data() + start, out.size() - start);
  w.u32(crc);
  return Error::kOk;
}

}  // namespace detail

Error encode(uint64_t module_id, const Payload& payload, std::vector<uint8_t>& out) {
  return detail::encode_message(module_id, payload, nullptr, 0, out);
}

Error encode_dot_frame(const DotFrame& frame, std::vector<uint8_t>& out) {
  return encode(frame.module_id, Payload{frame}, out);
}

}  // namespace pt::wire
