// Simulator: when a module camera's rows are exposed, and what its metadata says.
//
// Rolling shutter (OV5647), free running: frame n's first row is read out at
// ts_n, row r (sensor rows) is exposed during [ts_n + r line - E_n, ts_n + r line),
// ts_{n+1} = ts_n + D_n (1 + sensor_clock_ppm 1e-6). The controls (D, E) handed
// back after frame n apply from frame n + control_delay_frames (request queue
// plus the sensor's own delay); durations are whole lines, at least the mode's
// minimum frame. Metadata: SensorTimestamp = ts + jitter, the ExposureTime and
// FrameDuration the frame really used.
// Global shutter (IMX296), external trigger: exposure starts at the trigger
// edge (plus GPIO latency jitter) and lasts the pulse width; readout follows;
// a trigger before the previous readout is done is held until it is.
#pragma once

#include <cstdint>
#include <map>
#include <random>

#include "sensor_timing.h"

namespace pt::sim {

struct CameraTimingParams {
  fw::SensorGeometry geometry;
  int control_delay_frames = 6;
  double sensor_clock_ppm = 20;  // sensor crystal against the module clock
  double timestamp_jitter_ns = 30'000;
  double trigger_jitter_ns = 50'000;  // GPIO edge latency spread (global)
  int64_t readout_ns = 0;             // global: readout after the exposure
};

// Presets. Line times from the sensor modes: OV5647 1920x1080 (the mode libcamera
// picks for 640x360: 30.62 fps, 29.6 us lines, 1080 rows read in 32 ms) and
// 640x480 binned (62.5 fps, 31.75 us lines, 15.2 ms readout); IMX296 1456x1088
// (14.8 us lines, 16.1 ms readout, 60 fps).
CameraTimingParams ov5647_1080p_mode_for_640x360();
CameraTimingParams ov5647_vga_mode();
CameraTimingParams imx296_trigger_mode();

struct SimFrame {
  fw::FrameMetadata metadata;
  int64_t first_row_exposure_start_ns = 0;  // true
  int64_t exposure_ns = 0;
};

class CameraTimingModel {
 public:
  CameraTimingModel(const CameraTimingParams& params, uint32_t seed);
  // Rolling: the next frame (the first starts at start_ns).
  void start(int64_t start_ns, int64_t frame_duration_ns, int64_t exposure_ns);
  SimFrame next_frame();
  // Rolling: controls handed back with frame `after_sequence`.
  void request(uint32_t after_sequence, int64_t frame_duration_ns, int64_t exposure_ns);
  // Global: a frame triggered at trigger_ns.
  SimFrame trigger(int64_t trigger_ns, int64_t exposure_ns);
  const CameraTimingParams& params() const { return params_; }

 private:
  struct Controls {
    int64_t duration_ns;
    int64_t exposure_ns;
  };
  CameraTimingParams params_;
  std::mt19937 rng_;
  std::map<uint32_t, Controls> scheduled_;
  Controls current_{0, 0};
  uint32_t sequence_ = 0;
  double next_ts_ = 0;
  int64_t busy_until_ns_ = 0;
};

}  // namespace pt::sim
