// Simulator: when a free-running phone emitter fires (module clock, ns).
//
// A phone's LiDAR emitter cycles at about 60 Hz on the phone's own clock:
// cycle_hz * (1 + (clock_offset_ppm + drift_ppm_per_min * minutes) 1e-6) on
// the module clock. Which of its four phases fires when is not published;
// two hypotheses are parameters: one phase per cycle in a fixed rotation, or
// all four in quick succession (a train: pulse spacing, order) every cycle.
// Pulse length, spacing and order are guesses, not measurements.
#pragma once

#include <array>
#include <cstdint>
#include <utility>
#include <vector>

namespace pt::sim {

enum class EmissionOrder { kOnePhasePerCycle, kFourPhaseTrain };

struct EmitterTimingParams {
  double cycle_hz = 60.0;
  double clock_offset_ppm = 0;   // phone clock against module clock
  double drift_ppm_per_min = 0;  // slow change of that offset
  int64_t first_cycle_ns = 0;    // module-clock start of cycle 0's first pulse
  EmissionOrder order = EmissionOrder::kOnePhasePerCycle;
  int64_t pulse_ns = 100'000;
  int64_t train_spacing_ns = 2'000'000;  // start to start within a train
  std::array<int, 4> phase_order{0, 1, 2, 3};
  std::vector<std::pair<int64_t, int64_t>> absent;  // [from, to) when the emitter is off
};

struct Emission {
  int64_t start_ns = 0;
  int64_t duration_ns = 0;
  int phase = 0;      // 0..3
  int64_t index = 0;  // consecutive pulses count up by one
  int emitter = 0;
};

class EmitterTimingModel {
 public:
  EmitterTimingModel(int emitter_id, const EmitterTimingParams& params);
  // Module-clock start of cycle c.
  double cycle_start_ns(int64_t cycle) const;
  // Emissions overlapping [t0_ns, t1_ns).
  std::vector<Emission> emissions_overlapping(int64_t t0_ns, int64_t t1_ns) const;
  const EmitterTimingParams& params() const { return params_; }

 private:
  double cycles_at(double t_ns) const;  // cycles elapsed since first_cycle_ns
  int id_;
  EmitterTimingParams params_;
};

}  // namespace pt::sim
