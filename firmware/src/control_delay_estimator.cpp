#include "control_delay_estimator.h"

#include <cstdlib>
#include <vector>

namespace pt::fw {
namespace {
constexpr std::size_t kHistory = 48;    // frames of requests and echoes kept
constexpr int kMinDistinctMatches = 3;  // matched echoes that single out one delay
}  // namespace

ControlDelayEstimator::ControlDelayEstimator(int max_delay_frames, int64_t tolerance_ns)
    : max_delay_(max_delay_frames), tolerance_ns_(tolerance_ns) {}

void ControlDelayEstimator::reset() {
  requests_.clear();
  echoes_.clear();
  delay_.reset();
}

void ControlDelayEstimator::on_request(uint32_t after_sequence, int64_t frame_duration_ns) {
  if (frame_duration_ns <= 0) return;
  requests_.push_back({after_sequence, frame_duration_ns});
  if (requests_.size() > kHistory) requests_.pop_front();
}

void ControlDelayEstimator::on_frame(uint32_t sequence, int64_t echoed_frame_duration_ns) {
  if (echoed_frame_duration_ns <= 0) return;
  echoes_.push_back({sequence, echoed_frame_duration_ns});
  if (echoes_.size() > kHistory) echoes_.pop_front();
  estimate();
}

std::optional<int64_t> ControlDelayEstimator::request_after(uint32_t sequence) const {
  for (auto it = requests_.rbegin(); it != requests_.rend(); ++it) {
    if (it->after_sequence == sequence) return it->duration_ns;
  }
  return std::nullopt;
}

void ControlDelayEstimator::estimate() {
  // For each candidate delay: echoes explained by the request d frames before,
  // counting only echoes that no other candidate explains as well (a request
  // equal to its neighbours fits several delays and says nothing).
  std::vector<int> distinct(max_delay_ + 1, 0), mismatches(max_delay_ + 1, 0);
  for (const Echo& e : echoes_) {
    std::vector<int> fits;
    for (int d = 1; d <= max_delay_; ++d) {
      if (e.sequence < static_cast<uint32_t>(d)) continue;
      const auto asked = request_after(e.sequence - d);
      if (!asked) continue;
      if (std::llabs(*asked - e.duration_ns) <= tolerance_ns_) {
        fits.push_back(d);
      } else {
        ++mismatches[d];
      }
    }
    if (fits.size() == 1) ++distinct[fits.front()];
  }
  int best = 0;
  for (int d = 1; d <= max_delay_; ++d) {
    if (distinct[d] > distinct[best] && mismatches[d] == 0) best = d;
  }
  if (best > 0 && distinct[best] >= kMinDistinctMatches) delay_ = best;
  // A delay that no longer explains the echoes is dropped (camera restarted, queue changed).
  if (delay_ && mismatches[*delay_] > 1) delay_.reset();
}

}  // namespace pt::fw
