// EmitterLockStage: the passive lock (passive_lock.h) inside patterntrackd.
//
// With lock.emitters "free-running" the daemon hands every processed frame
// here. The lock's inputs come from the source's per-frame metadata:
// SensorTimestamp (readout start of the first row) = the frame's first-row
// exposure start + its exposure, the echoed ExposureTime and FrameDuration,
// and the detected dots' rows. Its outputs: the label of the dot frame (wire
// version 2: emitter track, emission index, caught/locked, every band) and
// the steering of the camera: the frame duration to request with this
// frame's buffer (rolling shutter, OV5647) or the next exposure to trigger
// (global shutter, IMX296). A source that cannot be steered (a capture
// folder) still gets its frames' bands labelled once the lock tracks pulses;
// its frames stay "sweeping" (emitter 0), as nothing can aim them.
//
// The host's capture plan (wire capture_plan) picks the emitters the lock
// interleaves: every one seen but the listed (the module's own phone), or
// only the listed. Its ids are the labels' emitter tracks. A lock restart
// (camera restart, exposure change) starts new tracks, so it drops the plan;
// labels then count on from the highest id sent before (an id never names
// two emitters in one run), and the host names the new tracks again.
#pragma once

#include <cstdint>
#include <memory>

#include "config.h"
#include "passive_lock.h"
#include "patterntrack/dot_frame.h"
#include "patterntrack/wire/messages.h"
#include "sources/frame_source.h"

namespace pt::fw {

// The lock's configuration from the daemon's (camera, slot_clock.min_frame_us, lock).
PassiveLockConfig passive_lock_config(const DaemonConfig& config, uint32_t exposure_us);

// The lock's view of one source frame.
FrameMetadata lock_metadata(const SourceFrame& frame);

// The wire form of the lock's output: ids -1 become 0, others id_base added,
// at most wire::kMaxLockBands bands (the fullest kept), bands whose rows touch
// merged.
LockLabel wire_lock_label(const LockOutput& output, uint32_t id_base = 0);

struct LockSteering {
  int64_t frame_duration_ns = 0;  // rolling: request with this frame's buffer (0: none)
  int64_t trigger_ns = 0;         // global: next exposure start (0: none)
  int64_t trigger_exposure_ns = 0;
};

class EmitterLockStage {
 public:
  // Throws std::invalid_argument when the lock cannot work with this config.
  EmitterLockStage(const DaemonConfig& config, uint32_t exposure_us);

  bool rolling_shutter() const { return config_.geometry.rolling_shutter; }
  // Global shutter: the exposures to trigger before the first frame arrives.
  std::vector<LockSteering> start_triggers(int64_t now_ns);
  // Labels *frame (its dots detected) and plans the steering.
  LockSteering on_frame(const SourceFrame& source_frame, DotFrame* frame);
  // The camera restarted (its sequence starts again) or the exposure changed.
  void restart(uint32_t exposure_us);
  // Follows the host's plan from the next planned frame on; nothing is kept
  // beyond this lock (a restart follows every emitter again).
  void set_capture_plan(const wire::CapturePlan& plan);
  // "Only the listed" and none of them is tracked: every emitter is followed.
  bool plan_unmet() const { return lock_->peer_filter_unmet(); }
  bool locked() const { return locked_; }
  const PassiveLock& lock() const { return *lock_; }

 private:
  void log_plan_state();

  PassiveLockConfig config_;
  std::unique_ptr<PassiveLock> lock_;
  std::vector<double> rows_;
  bool locked_ = false;
  uint32_t id_base_ = 0;     // wire id = lock id + id_base_ (grows at each restart)
  uint32_t highest_id_ = 0;  // highest wire id labelled so far
  bool logged_unmet_ = false;
};

}  // namespace pt::fw
