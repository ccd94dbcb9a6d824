#include "camera_timing_model.h"

#include <algorithm>
#include <cmath>

namespace pt::sim {

CameraTimingParams ov5647_1080p_mode_for_640x360() {
  CameraTimingParams p;
  p.geometry.rolling_shutter = true;
  p.geometry.line_ns = 29'584;  // 2416 pixels per line at 81.67 MHz
  p.geometry.stream_rows = 360;
  p.geometry.sensor_rows_per_stream_row = 3;  // 1080 rows scaled to 360
  p.geometry.min_frame_ns = 32'660'000;       // 1104 lines
  p.geometry.max_frame_ns = 200'000'000;
  return p;
}

CameraTimingParams ov5647_vga_mode() {
  CameraTimingParams p = ov5647_1080p_mode_for_640x360();
  // 1852 pixels per line at 58.333 MHz (the kernel driver's VGA mode registers; its
  // PIXEL_RATE said 55 MHz, 33.67 us lines, until commit c063632b494b fixed it).
  p.geometry.line_ns = 31'749;
  p.geometry.stream_rows = 480;
  p.geometry.sensor_rows_per_stream_row = 1;
  p.geometry.min_frame_ns = 504 * p.geometry.line_ns;  // 504 lines: 16.0 ms
  return p;
}

CameraTimingParams imx296_trigger_mode() {
  CameraTimingParams p;
  p.geometry.rolling_shutter = false;
  p.geometry.line_ns = 14'815;  // 550 / 37.125 MHz
  p.geometry.stream_rows = 360;
  p.geometry.sensor_rows_per_stream_row = 1088.0 / 360.0;
  p.readout_ns = 1088 * p.geometry.line_ns;
  p.geometry.min_frame_ns = p.readout_ns + 2'500'000;  // readout + longest exposure + margin
  p.geometry.max_frame_ns = 200'000'000;
  p.control_delay_frames = 0;  // the trigger pulse sets start and length at once
  return p;
}

CameraTimingModel::CameraTimingModel(const CameraTimingParams& params, uint32_t seed)
    : params_(params), rng_(seed) {}

void CameraTimingModel::start(int64_t start_ns, int64_t duration_ns, int64_t exposure_ns) {
  next_ts_ = static_cast<double>(start_ns);
  current_ = {duration_ns, exposure_ns};
}

void CameraTimingModel::request(uint32_t after, int64_t duration_ns, int64_t exposure_ns) {
  scheduled_[after + static_cast<uint32_t>(params_.control_delay_frames)] = {duration_ns,
                                                                             exposure_ns};
}

SimFrame CameraTimingModel::next_frame() {
  const fw::SensorGeometry& g = params_.geometry;
  if (auto it = scheduled_.find(sequence_); it != scheduled_.end()) {
    current_ = it->second;
    scheduled_.erase(scheduled_.begin(), std::next(it));
  }
  const int64_t lines = std::max<int64_t>((current_.duration_ns + g.line_ns / 2) / g.line_ns,
                                          (g.min_frame_ns + g.line_ns - 1) / g.line_ns);
  const int64_t duration = std::min(lines * g.line_ns, g.max_frame_ns);
  const int64_t exposure =
      std::min(current_.exposure_ns, duration - g.frame_integration_diff_lines * g.line_ns);
  std::normal_distribution<double> jitter(0.0, params_.timestamp_jitter_ns);
  SimFrame f;
  const auto ts = static_cast<int64_t>(next_ts_);
  f.metadata.sequence = sequence_++;
  f.metadata.sensor_timestamp_ns = ts + static_cast<int64_t>(jitter(rng_));
  f.metadata.exposure_ns = exposure;
  f.metadata.frame_duration_ns = duration;
  f.first_row_exposure_start_ns = ts - exposure;
  f.exposure_ns = exposure;
  next_ts_ += static_cast<double>(duration) * (1 + params_.sensor_clock_ppm * 1e-6);
  return f;
}

SimFrame CameraTimingModel::trigger(int64_t trigger_ns, int64_t exposure_ns) {
  std::normal_distribution<double> gpio(0.0, params_.trigger_jitter_ns);
  std::normal_distribution<double> jitter(0.0, params_.timestamp_jitter_ns);
  const int64_t start =
      std::max(trigger_ns + static_cast<int64_t>(std::abs(gpio(rng_))), busy_until_ns_);
  const int64_t ts = start + exposure_ns;
  busy_until_ns_ = ts + params_.readout_ns;
  SimFrame f;
  f.metadata.sequence = sequence_++;
  f.metadata.sensor_timestamp_ns = ts + static_cast<int64_t>(jitter(rng_));
  f.metadata.exposure_ns = exposure_ns;
  f.metadata.frame_duration_ns = 0;
  f.first_row_exposure_start_ns = start;
  f.exposure_ns = exposure_ns;
  return f;
}

}  // namespace pt::sim
