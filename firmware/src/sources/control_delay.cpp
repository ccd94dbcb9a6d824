#include "sources/control_delay.h"

#include <cstdlib>

namespace pt::fw {

void ControlDelayMeter::requested(uint32_t sequence, int64_t value) {
  if (have_last_ && std::llabs(value - last_requested_) > tolerance_) {
    pending_.push_back({sequence, value, last_requested_});
    if (pending_.size() > 16) pending_.pop_front();
  }
  have_last_ = true;
  last_requested_ = value;
}

int ControlDelayMeter::on_frame(uint32_t sequence, int64_t value) {
  while (!pending_.empty() && sequence - pending_.front().sequence > kGiveUpFrames) {
    pending_.pop_front();
  }
  if (pending_.empty()) return -1;
  const Change& c = pending_.front();
  if (sequence <= c.sequence) return -1;
  const bool shows_new = std::llabs(value - c.value) <= tolerance_;
  const bool shows_old = std::llabs(value - c.previous) <= tolerance_;
  if (!shows_new || shows_old) return -1;
  delay_ = static_cast<int>(sequence - c.sequence) - 1;
  pending_.pop_front();
  return delay_;
}

}  // namespace pt::fw
