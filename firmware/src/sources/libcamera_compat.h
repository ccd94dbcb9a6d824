// The few places where Debian's libcamera (0.0.3, this build machine) and
// Raspberry Pi's current libcamera (0.3 .. 0.5+) differ, in one file.
//
//  - Manual exposure/gain: before 0.5 "AeEnable = false"; from 0.5 AeEnable
//    is gone and ExposureTimeMode / AnalogueGainMode = Manual select it.
//  - Pinning the sensor mode: CameraConfiguration::sensorConfig from 0.2;
//    older releases cannot (the pipeline picks the mode).
//  - Everything else the firmware uses (FrameDurationLimits as a two-element
//    span, SensorTimestamp, Request::reuse, FrameBuffer planes with SharedFD,
//    generateConfiguration with a std::vector of roles) is common to both.
#pragma once

#include <libcamera/camera.h>
#include <libcamera/control_ids.h>
#include <libcamera/controls.h>
#include <libcamera/version.h>

#include <cstdint>

#define PT_LIBCAMERA_VERSION \
  (LIBCAMERA_VERSION_MAJOR * 10000 + LIBCAMERA_VERSION_MINOR * 100 + LIBCAMERA_VERSION_PATCH)

namespace pt::fw::lc {

// Manual exposure (us) and analogue gain on a control list.
inline void set_manual_exposure(libcamera::ControlList& c, int32_t exposure_us, float gain) {
#if PT_LIBCAMERA_VERSION >= 500
  c.set(libcamera::controls::ExposureTimeMode, libcamera::controls::ExposureTimeModeManual);
  c.set(libcamera::controls::AnalogueGainMode, libcamera::controls::AnalogueGainModeManual);
#else
  c.set(libcamera::controls::AeEnable, false);
#endif
  c.set(libcamera::controls::ExposureTime, exposure_us);
  c.set(libcamera::controls::AnalogueGain, gain);
}

// Fixed frame duration (ns): min = max.
inline void set_frame_duration(libcamera::ControlList& c, int64_t duration_ns) {
  const int64_t us = duration_ns / 1000;  // the control is in microseconds
  c.set(libcamera::controls::FrameDurationLimits, {us, us});
}

// Asks for the sensor mode with this output size and bit depth; false when
// this libcamera cannot pin a mode.
inline bool set_sensor_mode(libcamera::CameraConfiguration& c, unsigned width, unsigned height,
                            unsigned bit_depth) {
#if PT_LIBCAMERA_VERSION >= 200
  libcamera::SensorConfiguration sensor;
  sensor.bitDepth = bit_depth;
  sensor.outputSize = libcamera::Size(width, height);
  c.sensorConfig = sensor;
  return true;
#else
  (void)c, (void)width, (void)height, (void)bit_depth;
  return false;
#endif
}

}  // namespace pt::fw::lc
