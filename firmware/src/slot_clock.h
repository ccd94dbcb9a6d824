// Slot clock: keeps the module's exposures inside the peer's emitter slot.
//
// Time is the module clock (CLOCK_MONOTONIC, ns), the clock libcamera's
// SensorTimestamp uses. A superframe of slot_count slots of slot_duration_ns
// repeats from superframe_start_ns; the module captures in capture_slot.
//
// FramePhaseLock (OV5647: no trigger input). The sensor free-runs at a fixed
// frame duration equal to the superframe. From each frame's SensorTimestamp
// (first row's exposure start) it measures the phase error against the
// target (the whole rolling-shutter exposure window centred in the slot) and
// applies a one-shot correction: one frame is lengthened or shortened by the
// error, then the frame duration returns to nominal. It waits
// control_delay_frames + 1 frames for a correction to show before the next;
// errors within deadband_ns (averaged over up to four frames, to beat
// timestamp jitter) are left alone. The sensor's rate error (its clock, and
// frame durations rounded to whole lines) is measured from each frame
// interval against the duration that was requested for it and divided out
// of every request, so corrections stay rare once locked.
//
// Trigger timing (IMX296 with external trigger, see gpio_trigger.h):
// next_trigger_ns() gives the exposure start that centres a global-shutter
// exposure in the slot.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace pt::fw {

struct SlotSchedule {
  int64_t superframe_start_ns = 0;
  int64_t slot_duration_ns = 0;
  int slot_count = 0;
  int capture_slot = 0;
  bool valid() const {
    return slot_duration_ns > 0 && slot_count >= 1 && slot_count <= 16 && capture_slot >= 0 &&
           capture_slot < slot_count;
  }
  int64_t superframe_ns() const { return slot_duration_ns * slot_count; }
};

enum class SlotMode { kOff, kPhaseLock, kTrigger };

struct SlotClockConfig {
  SlotMode mode = SlotMode::kOff;
  SlotSchedule schedule;            // until the host sends one (invalid = none)
  int control_delay_frames = 2;     // frames until a frame-duration request takes effect
  int64_t deadband_ns = 150000;     // phase errors below this are not corrected
  int64_t max_step_ns = 20000000;   // largest single lengthening of a frame
  int64_t min_frame_ns = 16666667;  // sensor's shortest frame in this mode
  int64_t row_time_ns = 0;          // rolling shutter line time (0 = global shutter)
  int64_t line_ns = 0;              // frame durations are whole lines of this (0 = any)
  int rows = 0;                     // rows read out
  std::string gpio_chip = "gpiochip0";
  int gpio_line = -1;  // trigger output line (kTrigger)
};

class FramePhaseLock {
 public:
  FramePhaseLock(const SlotClockConfig& config, int64_t exposure_ns);

  void set_schedule(const SlotSchedule& schedule);
  void set_exposure_ns(int64_t exposure_ns) { exposure_ns_ = exposure_ns; }
  // The camera's measured control delay replaces the configured one.
  void set_control_delay_frames(int frames) { config_.control_delay_frames = frames; }
  const SlotSchedule& schedule() const { return schedule_; }

  // Frame duration to request next (ns) after a frame whose first row started
  // exposing at sensor_ts_ns. Without a valid schedule: nominal duration.
  int64_t on_frame(int64_t sensor_ts_ns);

  // Nominal frame duration: the superframe (0 without a schedule).
  int64_t nominal_ns() const;
  // Signed phase error of the last frame, ns (exposure window centre - slot centre).
  int64_t phase_error_ns() const { return last_error_; }
  bool locked() const { return locked_; }
  // Exposure window length (first row start to last row end), ns.
  int64_t window_ns() const;

 private:
  SlotClockConfig config_;
  SlotSchedule schedule_;
  int64_t exposure_ns_;
  int64_t last_error_ = 0;
  int64_t last_ts_ = 0;
  bool have_last_ = false;
  int holdoff_ = 0;
  static constexpr std::size_t kRateWindow = 16;
  double rate_ = 1.0;                                   // measured / requested frame duration
  std::vector<std::pair<int64_t, int64_t>> intervals_;  // (measured, requested), ns
  double carry_ns_ = 0;                                 // rounding remainder of the last request
  std::vector<int64_t> requested_;                      // durations requested, newest last
  std::vector<int64_t> errors_;  // phase errors since the last correction took effect
  bool locked_ = false;
  int in_band_ = 0;
};

// Phase error of an exposure window starting at start_ns (ns, wrapped to
// (-superframe/2, superframe/2]): window centre minus capture-slot centre.
int64_t slot_phase_error_ns(const SlotSchedule& s, int64_t start_ns, int64_t window_ns);

// Earliest exposure start >= not_before_ns that centres a window of
// window_ns in the capture slot.
int64_t next_trigger_ns(const SlotSchedule& s, int64_t not_before_ns, int64_t window_ns);

}  // namespace pt::fw
