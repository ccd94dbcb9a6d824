// DotFrame: what the module sends for one captured frame, in memory.
//
// The firmware fills it (detector + lifter); the wire codec (sdk/wire) encodes it
// in fixed point; the host decodes it back into this struct. Units are SI except
// where a field name says otherwise (pixels, nanoseconds, microseconds).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <vector>

namespace pt {

// Per-dot quality bits.
enum DotQuality : uint8_t {
  kDotLifted = 1u << 0,       // point_m is valid (the ray met the surface)
  kDotFromDepth = 1u << 1,    // lifted on the phone's depth map (else on the plane)
  kDotSaturated = 1u << 2,    // brightest pixel hit the sensor's full scale
  kDotDepthEdge = 1u << 3,    // depth lookup straddled an edge or hole: point less sure
  kDotImageBorder = 1u << 4,  // blob touches the image border: centroid may be biased
};

struct Dot {
  float u_px = 0;                  // sub-pixel centroid, image x; pixel centres at integers
  float v_px = 0;                  // sub-pixel centroid, image y
  std::array<float, 3> point_m{};  // 3D point in the module's IR camera frame, metres
  float intensity = 0;             // integrated intensity above background, DN (8-bit scale)
  uint16_t area_px = 0;            // blob area, pixels
  uint8_t quality = 0;             // DotQuality bits
};

// Per-frame flag bits.
enum FrameFlags : uint16_t {
  kFramePartial = 1u << 0,             // the emitter pulse covered only part of the rows
  kFrameCollisionSuspected = 1u << 1,  // too many dots or two lattices: slot collision
  kFrameNoSurface = 1u << 2,           // no plane or depth for lifting: points not lifted
  kFrameSaturated = 1u << 3,           // many dots saturated: exposure too long
  kFrameDotsTruncated = 1u << 4,       // more dots found than the frame may carry
};

// One emission band of a rolling-shutter frame (a global-shutter frame is one
// band): the rows one pulse lit, and which tracked emitter fired it.
struct LockBand {
  float first_row_px = 0;      // v of the band's first and last dots (stream rows)
  float last_row_px = 0;       // a dot whose v lies in [first, last] belongs to the band
  uint32_t emitter = 0;        // emitter track id; 0: no tracked emitter explains the band
  int64_t emission_index = 0;  // that emitter's emission (0 when emitter is 0)
  bool several = false;        // too tall for one pulse: two or more emissions lit it
};

// What the passive lock says of a frame of free-running emitters: the emitter
// track the exposure was steered at and which of its emissions. Ids and
// indices are the module's own: an emitter id stays while its track lives;
// consecutive emissions of one emitter count up by one.
struct LockLabel {
  uint32_t emitter = 0;            // track steered at; 0: sweeping (nothing else is set)
  int64_t emission_index = 0;      // the emission aimed at
  int64_t predicted_start_ns = 0;  // module clock: when the lock expected that pulse
  bool caught = false;             // a band of the frame holds that pulse
  bool locked = false;             // caught, and the track's timing is sharp
  std::vector<LockBand> bands;     // in row order, disjoint
};

// Index into label.bands of the band holding row v_px, or -1.
inline int band_of_row(const LockLabel& label, float v_px) {
  for (std::size_t i = 0; i < label.bands.size(); ++i) {
    if (v_px >= label.bands[i].first_row_px && v_px <= label.bands[i].last_row_px)
      return static_cast<int>(i);
  }
  return -1;
}

struct DotFrame {
  uint64_t module_id = 0;         // the module's unique id (from its SoC serial)
  uint32_t sequence = 0;          // frame counter, wraps
  uint8_t slot = 0;               // superframe slot the exposure was aimed at
  int64_t exposure_start_ns = 0;  // module clock (CLOCK_MONOTONIC), first row's exposure start
  uint32_t row_time_ns = 0;       // rolling-shutter line time (0 for a global shutter)
  uint32_t exposure_us = 0;       // exposure time per row
  uint16_t flags = 0;             // FrameFlags bits
  uint16_t width_px = 0;          // image size the pixel coordinates refer to
  uint16_t height_px = 0;
  std::vector<Dot> dots;
  std::optional<LockLabel> lock;  // set when the module locks on to free-running emitters
};

}  // namespace pt
