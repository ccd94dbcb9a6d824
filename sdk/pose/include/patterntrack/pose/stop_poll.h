// StopPoll: lets a long call end early at a caller's request.
//
// The caller hands a predicate (for example one that checks for a pending
// Ctrl-C, or a deadline); the call asks stopped() between units of work
// (candidate squares, refinements). The predicate runs at most once per
// period of wall time, so a costly one (taking a lock) does not slow the work;
// once it answers true, stopped() stays true.
#pragma once

#include <chrono>
#include <functional>

namespace pt::pose {

using StopRequested = std::function<bool()>;

class StopPoll {
 public:
  explicit StopPoll(const StopRequested& stop, double period_s = 0.01)
      : stop_(stop),
        period_(std::chrono::duration_cast<std::chrono::steady_clock::duration>(
            std::chrono::duration<double>(period_s))),
        next_(std::chrono::steady_clock::now() + period_) {}

  bool stopped() {
    if (stopped_ || !stop_) return stopped_;
    const auto now = std::chrono::steady_clock::now();
    if (now < next_) return false;
    next_ = now + period_;
    stopped_ = stop_();
    return stopped_;
  }

 private:
  const StopRequested& stop_;
  std::chrono::steady_clock::duration period_;
  std::chrono::steady_clock::time_point next_;
  bool stopped_ = false;
};

}  // namespace pt::pose
