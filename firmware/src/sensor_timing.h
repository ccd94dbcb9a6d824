// Sensor timing as the firmware sees it: what one frame's metadata says and
// how the sensor mode maps stream rows to exposure times.
//
// Times are the module clock (CLOCK_MONOTONIC, ns). SensorTimestamp on a Pi
// marks the start of readout of the first row (frame start), not the start
// of exposure: row r (sensor rows) is exposed during
//   [sensor_timestamp + r * line - exposure, sensor_timestamp + r * line).
// A global shutter (line_ns = 0 for exposure purposes) exposes every row during
//   [sensor_timestamp - exposure, sensor_timestamp).
#pragma once

#include <cstdint>

namespace pt::fw {

// One frame's metadata as the camera echoes it (libcamera SensorTimestamp,
// ExposureTime, FrameDuration, the buffer's sequence).
struct FrameMetadata {
  uint32_t sequence = 0;
  int64_t sensor_timestamp_ns = 0;  // start of readout of the first row
  int64_t exposure_ns = 0;          // echoed ExposureTime (0: not reported)
  int64_t frame_duration_ns = 0;    // echoed FrameDuration (0: not reported)
};

// The sensor mode's timing and how the stream's rows sit on its rows.
struct SensorGeometry {
  bool rolling_shutter = true;
  int64_t line_ns = 0;                    // time between successive sensor rows' readout
  int stream_rows = 0;                    // rows of the image the detector sees
  double sensor_rows_per_stream_row = 1;  // vertical scaling (binning + ISP resize)
  int64_t min_frame_ns = 0;               // the mode's shortest frame
  int64_t max_frame_ns = 0;               // the longest frame the lock may ask for
  int frame_integration_diff_lines = 4;   // exposure <= frame length minus these lines

  // Sensor row (fractional) of the centre of a stream row.
  double sensor_row(double stream_row_px) const {
    return (stream_row_px + 0.5) * sensor_rows_per_stream_row - 0.5;
  }
  // Readout time of a stream row after the first row's readout, ns.
  double row_offset_ns(double stream_row_px) const {
    return rolling_shutter ? sensor_row(stream_row_px) * static_cast<double>(line_ns) : 0.0;
  }
  // Time from the first to the last stream row's readout, ns.
  double readout_ns() const { return row_offset_ns(stream_rows - 1); }
  bool valid() const {
    return stream_rows > 0 && sensor_rows_per_stream_row > 0 && min_frame_ns > 0 &&
           max_frame_ns >= min_frame_ns && (!rolling_shutter || line_ns > 0);
  }
};

}  // namespace pt::fw
