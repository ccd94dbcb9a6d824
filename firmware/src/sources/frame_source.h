// FrameSource: where frames come from (camera, capture folder, simulator).
//
// Source specs (patterntrackd --source):
//   file:DIR        a capture folder, frames in order (once with --once, else per config)
//   sim[:DIR]       a simulator capture folder replayed in real time, looping
//   emissions:DIR   a simulated camera watching free-running emitters, in real time
//                   (sources/emission_scene_source.h)
//   libcamera[:ID]  the module's camera (ID: libcamera camera id or index; default first)
//
// next() hands out one frame; its image stays valid until release(). The
// timestamp is the first row's exposure start on the module clock
// (CLOCK_MONOTONIC ns; for a capture folder the recorded one if present).
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>

#include "image.h"
#include "patterntrack/camera_model.h"
#include "surface.h"

namespace pt::fw {

class SourceError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct SourceFrame {
  ImageView image;
  int64_t timestamp_ns = 0;
  // The source's frame counter (a sensor's frame sequence, a capture stream's
  // position): a gap is frames the source had but nobody took in time.
  uint32_t sequence = 0;
  uint32_t exposure_us = 0;
  uint32_t row_time_ns = 0;
  // The frame's own duration as the sensor echoes it (libcamera FrameDuration),
  // ns; 0 not reported (capture folders).
  int64_t frame_duration_ns = 0;
  // Frames until a frame-duration request shows, as measured by a camera
  // from its frames' metadata; -1 not known (yet).
  int control_delay_frames = -1;
  Surface surface;   // from the capture folder; empty for a camera
  std::string name;  // for log lines
};

enum class NextStatus {
  kFrame,     // *frame filled
  kTimeout,   // no frame within the timeout (camera stalled)
  kBadFrame,  // this frame could not be read (*error says why); the next one may work
  kEnd,       // no more frames (capture folder played once)
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual std::string name() const = 0;
  // Opens the device or folder; throws SourceError with a clear message.
  virtual void start() = 0;
  virtual void stop() = 0;
  virtual NextStatus next(SourceFrame* frame, int timeout_ms, std::string* error) = 0;
  // Returns the frame's buffer. frame_duration_ns > 0 requests that duration
  // for the next frame the sensor starts (one-shot phase corrections); 0 keeps it.
  virtual void release(int64_t frame_duration_ns) = 0;
  virtual const CameraModel& camera() const = 0;
  // Manual exposure and gain (host Config); sources without a sensor ignore them.
  virtual void set_exposure(uint32_t exposure_us, double analogue_gain) {
    (void)exposure_us;
    (void)analogue_gain;
  }
  virtual bool is_camera() const { return false; }
  // A paced stream that has not handed out a frame yet: its first frame is due
  // at this module-clock time (ns). Sources that are not paced ignore it.
  virtual void start_stream_at(int64_t module_ns) { (void)module_ns; }
};

struct SourceSpec {
  enum class Kind { kFile, kSim, kEmissions, kLibcamera } kind = Kind::kFile;
  std::string arg;  // DIR or camera id
};
bool parse_source_spec(const std::string& text, SourceSpec* spec, std::string* error);

}  // namespace pt::fw
