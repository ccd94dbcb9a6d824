// ControlDelayEstimator: how many frames after a request its frame duration
// shows in the sensor's metadata.
//
// On a Pi with several requests queued, a FrameDuration handed back with the
// buffer of frame n is used by the sensor several frames later (5-7 with 3
// requests queued plus the sensor's own delay). The estimator records every
// request by the sequence of the frame after which it was made and matches
// the FrameDuration each frame echoes against the requests made d frames
// before, for every candidate d. It reports a delay only once requests that
// differ from each other have shown up unambiguously (constant requests say
// nothing about the delay).
#pragma once

#include <cstdint>
#include <deque>
#include <optional>

namespace pt::fw {

class ControlDelayEstimator {
 public:
  // tolerance_ns: how far an echoed duration may be from its request (line rounding).
  ControlDelayEstimator(int max_delay_frames, int64_t tolerance_ns);

  // The duration requested after the frame with this sequence (ns, > 0).
  void on_request(uint32_t after_sequence, int64_t frame_duration_ns);
  // A frame's echoed FrameDuration (ns; 0 = not reported, ignored).
  void on_frame(uint32_t sequence, int64_t echoed_frame_duration_ns);

  // The measured delay in frames (request after frame n is used by frame n + delay).
  std::optional<int> delay_frames() const { return delay_; }
  void reset();

 private:
  struct Request {
    uint32_t after_sequence;
    int64_t duration_ns;
  };
  struct Echo {
    uint32_t sequence;
    int64_t duration_ns;
  };
  std::optional<int64_t> request_after(uint32_t sequence) const;
  void estimate();

  int max_delay_;
  int64_t tolerance_ns_;
  std::deque<Request> requests_;
  std::deque<Echo> echoes_;
  std::optional<int> delay_;
};

}  // namespace pt::fw
