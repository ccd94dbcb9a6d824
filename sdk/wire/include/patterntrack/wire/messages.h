// Wire protocol v2: message types, error codes and the in-memory form of every message.
//
// The byte layout of each message is in sdk/wire/PROTOCOL.md; this header holds the
// decoded (SI unit) form. Module -> host: DeviceInfo, DotFrame (pt::DotFrame), Status,
// TimeSyncResponse, Ack. Host -> module: Config, Surface, SlotSchedule, CapturePlan
// (authenticated), TimeSyncRequest, Ack. Times are nanoseconds of the sender's monotonic clock.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <variant>
#include <vector>

#include "patterntrack/dot_frame.h"

namespace pt::wire {

// Version 2 adds the lock label to dot_frame; every other type keeps its version 1
// layout and is sent as version 1. A dot frame without a label goes out as version 1
// too, so a version 1 reader keeps working with a module that does not lock.
inline constexpr uint8_t kProtocolVersion = 2;          // highest version this codec reads
inline constexpr uint8_t kBaseVersion = 1;              // every type's first layout
inline constexpr uint8_t kLockLabelVersion = 2;         // dot_frame with the lock label
inline constexpr std::size_t kHeaderBytes = 18;         // magic .. header CRC-16
inline constexpr std::size_t kCrcBytes = 4;             // CRC-32C trailer
inline constexpr std::size_t kAuthBytes = 40;           // counter (8) + HMAC-SHA256 tag (32)
inline constexpr std::size_t kMaxMessageBytes = 16384;  // whole message, header to CRC
inline constexpr std::size_t kMinMessageBytes = kHeaderBytes + kCrcBytes;
inline constexpr std::size_t kMaxPayloadBytes =
    kMaxMessageBytes - kHeaderBytes - kAuthBytes - kCrcBytes;
inline constexpr std::size_t kDotBytes = 12;            // one dot on the wire
inline constexpr std::size_t kDotFrameFixedBytes = 32;  // dot frame payload before the dots
inline constexpr std::size_t kMaxDots = 1024;           // dots one frame may carry
inline constexpr std::size_t kLockLabelBytes = 24;      // lock label before its bands
inline constexpr std::size_t kLockBandBytes = 20;       // one band of the lock label
inline constexpr std::size_t kMaxLockBands = 32;        // bands one lock label may carry
inline constexpr std::size_t kMaxDistortion = 8;        // distortion coefficients in DeviceInfo
inline constexpr std::size_t kCameraModelChars = 24;    // NUL-padded ASCII
inline constexpr std::size_t kMaxSlots = 16;            // slots in a superframe
inline constexpr std::size_t kMaxPlanTracks = 32;       // emitter tracks one capture plan lists
inline constexpr std::size_t kMaxDepthCells = 8000;     // depth grid cells (cols * rows)
inline constexpr uint16_t kMaxImageDim = 2048;          // pixel coordinates are < 2048

// Header flag bits.
inline constexpr uint8_t kFlagAuthenticated = 1u << 0;  // counter + HMAC tag follow the payload

enum class MsgType : uint8_t {
  kDeviceInfo = 0x01,
  kDotFrame = 0x02,
  kStatus = 0x03,
  kAck = 0x04,
  kTimeSyncResponse = 0x05,
  kConfig = 0x10,
  kSurface = 0x11,
  kSlotSchedule = 0x12,
  kTimeSyncRequest = 0x13,
  kCapturePlan = 0x14,
};

// True for the host -> module types that change the module and so must be authenticated.
bool requires_auth(MsgType t);
const char* type_name(MsgType t);

// Every failure the codec reports. Values are also the Ack `code` on the wire.
enum class Error : uint8_t {
  kOk = 0,
  kTruncated = 1,    // fewer bytes than the header says / than a header needs
  kTooLarge = 2,     // message longer than kMaxMessageBytes, or trailing bytes
  kBadMagic = 3,     // not "PT"
  kBadVersion = 4,   // version byte unknown, or not one this type is sent with
  kUnknownType = 5,  // well-formed message of a type this codec does not know
  kBadLength = 6,    // payload length does not match the type / counts
  kBadHeaderCrc = 7,
  kBadCrc = 8,        // CRC-32C over the message
  kBadField = 9,      // reserved bits set, count over a limit, string not ASCII, ...
  kOutOfRange = 10,   // encoder: a value the wire cannot carry (NaN, pixel >= 2048, ...)
  kAuthMissing = 11,  // a message that changes the module carries no tag
  kAuthBadTag = 12,
  kAuthReplay = 13,   // counter not above the last accepted one
  kWrongModule = 14,  // addressed to another module id
  kFragment = 15,     // HID fragment lost, out of order or malformed
  kRejected = 16,     // Ack: valid message the module could not apply
};
const char* error_name(Error e);

struct DeviceInfo {
  uint8_t fw_major = 0, fw_minor = 0, fw_patch = 0;
  std::string camera_model;  // ASCII, at most kCameraModelChars, e.g. "ov9281"
  uint16_t width_px = 0, height_px = 0;
  bool fisheye = false;  // camera.json "model": false = "pinhole", true = "fisheye"
  double fx = 0, fy = 0, cx = 0, cy = 0;  // pixels
  std::vector<double> dist;               // at most kMaxDistortion coefficients, as in camera.json
  uint16_t max_dots = 0;                  // most dots the module puts in one frame
};

// Status bits.
enum StatusFlags : uint16_t {
  kStatusSlotLocked = 1u << 0,   // frame-phase lock on the peer's emitter slot
  kStatusSurfaceSet = 1u << 1,   // a plane or depth grid is loaded for lifting
  kStatusPaired = 1u << 2,       // a pairing key is stored
  kStatusTimeSynced = 1u << 3,   // a time sync request was answered recently
  kStatusCameraError = 1u << 4,  // the camera source failed
};

struct Status {
  int64_t module_time_ns = 0;    // module clock when the status was taken
  uint32_t frames_captured = 0;  // since boot, wraps
  uint32_t frames_sent = 0;
  uint32_t frames_dropped = 0;  // captured but not sent (link busy, queue full)
  uint32_t auth_rejects = 0;    // host messages rejected by authentication
  double frame_rate_hz = 0;     // measured, 0.001 Hz resolution
  double temperature_c = 0;     // SoC temperature, 0.01 C resolution
  bool temperature_valid = false;
  uint16_t flags = 0;  // StatusFlags
};

struct Ack {
  MsgType acked_type = MsgType::kAck;  // type of the message answered
  Error code = Error::kOk;             // kOk = applied; anything else = why not
  uint64_t ref = 0;                    // auth counter of the answered message (0 if none)
};

struct Config {
  uint32_t exposure_us = 0;  // 0 = automatic
  double frame_rate_hz = 0;  // capture rate, 0.001 Hz resolution; 0 = keep
  double analog_gain = 0;    // 1/256 resolution; 0 = automatic
  uint16_t max_dots = 0;     // 0 = module default
  uint8_t threshold_dn = 0;  // detector threshold above background, 8-bit DN; 0 = auto
  uint8_t min_area_px = 0;
  uint16_t max_area_px = 0;
  uint16_t status_period_ms = 0;  // 0 = no periodic Status
  uint16_t flags = 0;             // ConfigFlags
};
enum ConfigFlags : uint16_t {
  kConfigStreamEnabled = 1u << 0,  // send dot frames
  kConfigSendUnlifted = 1u << 1,   // send dots even when no surface is set
};

struct Surface {
  enum class Kind : uint8_t { kPlane = 1, kDepthGrid = 2 };
  Kind kind = Kind::kPlane;
  uint32_t surface_id = 0;  // host's counter, echoed nowhere; lets logs tie frames to surfaces
  // Plane n . x = d in the module's IR camera frame, |n| = 1, d in metres.
  std::array<double, 3> n{{0, 0, 1}};
  double d = 0;
  // Depth grid: cols x rows samples of z (metres, IR camera frame) at pixel
  // u = (i + 0.5) * image_w / cols - 0.5, v = (j + 0.5) * image_h / rows - 0.5;
  // row-major; 0 = no depth. Resolution 1/4096 m, range < 16 m.
  uint16_t cols = 0, rows = 0, image_w = 0, image_h = 0;
  std::vector<float> depth_m;
};

struct SlotSchedule {
  int64_t superframe_start_ns = 0;   // module clock: start of slot 0 of some superframe
  uint32_t slot_duration_ns = 0;     // slot k starts at start + k * slot_duration
  uint8_t slot_count = 0;            // 1 .. kMaxSlots slots per superframe
  uint8_t capture_slot = 0;          // slot whose emitter this module captures
  std::vector<uint64_t> slot_owner;  // slot_count device ids, 0 = slot unused
};

// Which emitters a module locked on to free-running emitters spends its frames on.
// Ids are the module's own emitter tracks (its dot frames' lock labels, >= 1).
struct CapturePlan {
  enum class Mode : uint8_t {
    kAllExcept = 0,  // every emitter the module sees except the listed (none listed: all)
    kOnly = 1,       // only the listed ones (at least one listed)
  };
  Mode mode = Mode::kAllExcept;
  std::vector<uint32_t> emitter_tracks;  // at most kMaxPlanTracks, each >= 1, no repeats
};

struct TimeSyncRequest {
  uint32_t request_id = 0;
  int64_t t1_host_ns = 0;  // host clock when the request left
};

struct TimeSyncResponse {
  uint32_t request_id = 0;
  int64_t t1_host_ns = 0;    // echoed from the request
  int64_t t2_module_ns = 0;  // module clock when the request arrived
  int64_t t3_module_ns = 0;  // module clock when the response left
};

using Payload = std::variant<DeviceInfo, DotFrame, Status, Ack, TimeSyncResponse, Config, Surface,
                             SlotSchedule, TimeSyncRequest, CapturePlan>;

struct AuthTrailer {
  uint64_t counter = 0;
  std::array<uint8_t, 32> tag{};
};

// One decoded message. For a DotFrame payload, module_id is also copied into it.
struct Message {
  uint64_t module_id = 0;  // module -> host: the sender; host -> module: the addressee
  Payload payload;
  bool authenticated = false;  // an auth trailer was present (verify it with AuthVerifier)
  AuthTrailer auth;
  MsgType type() const;
};

}  // namespace pt::wire
