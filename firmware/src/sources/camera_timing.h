// Camera timing checks made before the camera streams, and the sensor mode.
//
// A camera config claims to capture the peer's emitter slot: the whole
// exposure window (exposure + rolling-shutter readout of the rows used) must
// fit in one slot, and the sensor mode must do the frame durations the slot
// clock asks for. Configs that cannot are refused at start with what to
// change, instead of streaming frames that miss the dots.
#pragma once

#include <cstdint>
#include <string>

#include "config.h"
#include "slot_clock.h"

namespace pt::fw {

// A sensor readout mode as libcamera's SensorConfiguration names it: output
// size on the sensor's CSI-2 port and bit depth. Empty: libcamera chooses.
struct SensorMode {
  unsigned width = 0, height = 0, bit_depth = 0;
  bool empty() const { return width == 0; }
  std::string text() const;
};

// camera.sensor_mode: "WxH:BITS" (e.g. "640x480:10"), "auto" (libcamera
// chooses) or "" (the sensor's default below). False + *error on bad text.
bool parse_sensor_mode(const std::string& text, const std::string& sensor, SensorMode* mode,
                       std::string* error);

// The mode this firmware pins per sensor (kernel driver mode tables):
//  ov5647 640x480:10  2x2 binned full field, 58.333 MHz pixel rate, 1852-pixel
//                     lines (31.75 us), 504 lines minimum: 16.0 ms frames (Linux
//                     ov5647.c; kernels before commit c063632b494b, "Fix
//                     PIXEL_RATE value for VGA mode", report 55 MHz: 33.67 us
//                     lines, 58.92 fps, though the registers give 58.333 MHz)
//  imx296 1456x1088:10 the sensor's only mode
SensorMode default_sensor_mode(const std::string& sensor);

// Exposure window (ns) of a frame: exposure + (rows - 1) row times.
int64_t exposure_window_ns(uint32_t exposure_us, const SlotClockConfig& slot);

// "" when the exposure window fits the capture slot and the slot clock's
// frame durations are possible; else the problem and what to change.
std::string exposure_window_problem(const CameraSourceConfig& camera, const SlotClockConfig& slot);

// After configure: the mode's frame-duration range (us, libcamera's
// FrameDurationLimits) against what the config asks. "" when it can.
std::string frame_timing_problem(int64_t mode_min_frame_us, int64_t mode_max_frame_us,
                                 const CameraSourceConfig& camera, const SlotClockConfig& slot);

}  // namespace pt::fw
