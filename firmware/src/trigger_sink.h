// TriggerSink: where the passive lock's global-shutter exposures go.
//
// The IMX296's exposure starts on its trigger edge; the lock plans each
// exposure (start on the module clock, CLOCK_MONOTONIC ns, and length) and
// hands it here: the GPIO trigger on a module, a camera model in a test.
#pragma once

#include <cstdint>

namespace pt::fw {

class TriggerSink {
 public:
  virtual ~TriggerSink() = default;
  // One exposure of exposure_ns starting at start_ns; calls come in time order.
  virtual void fire_at(int64_t start_ns, int64_t exposure_ns) = 0;
};

}  // namespace pt::fw
