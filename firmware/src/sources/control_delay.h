// ControlDelayMeter: how many frames a camera control takes to show up,
// measured from each frame's metadata instead of assumed.
//
// With N requests queued and the sensor's own register latency, a frame
// duration asked for when frame k is released shows in the metadata of frame
// k + delay + 1 (the delay FramePhaseLock needs: ~5-7 frames on a Pi with
// 3-4 requests in flight). Each change of the requested value is remembered
// with the sequence of the frame it was requested on; the first later frame
// whose reported value matches it (and no longer the previous value) gives
// the delay. Values are in any one unit (ns of frame duration here).
#pragma once

#include <cstdint>
#include <deque>

namespace pt::fw {

class ControlDelayMeter {
 public:
  // tolerance: reported values within this of a request match it (the
  // sensor rounds frame durations to whole lines).
  explicit ControlDelayMeter(int64_t tolerance) : tolerance_(tolerance) {}

  // The request queued when frame `sequence` was released asks for `value`.
  void requested(uint32_t sequence, int64_t value);
  // Frame `sequence` reports `value`. Returns the delay this frame measured, or -1.
  int on_frame(uint32_t sequence, int64_t value);
  // The last delay measured, -1 before the first.
  int delay_frames() const { return delay_; }

  static constexpr uint32_t kGiveUpFrames = 32;  // a change never seen is dropped

 private:
  struct Change {
    uint32_t sequence;
    int64_t value, previous;
  };
  int64_t tolerance_;
  bool have_last_ = false;
  int64_t last_requested_ = 0;
  std::deque<Change> pending_;
  int delay_ = -1;
};

}  // namespace pt::fw
