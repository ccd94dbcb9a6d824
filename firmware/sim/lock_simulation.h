// Simulator: a module camera, the phones it sees and the passive lock, in a
// closed loop, with the truth kept per frame for tests and the benchmark.
//
// Dots: each emitter's phase lights dots_per_phase dots of the frame at rows
// drawn once per (emitter, phase) uniformly over the stream (a tilted lattice
// seen on a surface); a dot is detected when at least min_overlap of its
// pulse falls inside its row's exposure window.
#pragma once

#include <cstdint>
#include <map>
#include <vector>

#include "camera_timing_model.h"
#include "emitter_timing_model.h"
#include "passive_lock.h"

namespace pt::sim {

struct LockScenario {
  CameraTimingParams camera;
  std::vector<EmitterTimingParams> emitters;
  fw::PassiveLockConfig lock;
  int dots_per_phase = 100;
  double min_overlap = 0.5;
  double row_noise_px = 0.3;
  int64_t start_ns = 10'000'000'000;
  uint32_t seed = 1;
};

struct SimDot {
  double row_px;
  int emitter;
  int64_t emission_index;
};

struct FrameRecord {
  uint32_t sequence = 0;
  int64_t sensor_timestamp_ns = 0;
  fw::LockOutput output;
  int true_emitter = -1;       // the phone the label's emitter track follows (-1: unknown)
  double timing_error_ns = 0;  // predicted - true start of the nearest pulse of that phone
  bool inside = false;         // that pulse lay whole inside the target exposure window
  bool clean = false;          // and nothing else overlapped that window
  bool locked = false;         // inside and |timing error| <= 0.5 ms
  std::vector<SimDot> dots;
};

enum class CameraKind { kOv5647, kOv5647Vga, kImx296 };
const char* camera_name(CameraKind kind);
const char* order_name(EmissionOrder order);

// A room: `phones` free-running emitters (clock offsets uniform in +-50 ppm,
// drifting up to +-0.5 ppm a minute, random start phases, rotation order
// starting at a random phase), the camera's preset and the lock's defaults.
LockScenario standard_scenario(CameraKind camera, EmissionOrder order, int phones, uint32_t seed);

class LockSimulation {
 public:
  explicit LockSimulation(const LockScenario& scenario);
  FrameRecord step();
  fw::PassiveLock& lock() { return lock_; }
  const CameraTimingModel& camera() const { return camera_; }
  // The phone an emitter track follows (majority of its bands' dots), -1 unknown.
  int true_emitter_of(int emitter_track) const;

 private:
  std::vector<SimDot> observe(const SimFrame& f) const;
  void score(const SimFrame& f, FrameRecord* r) const;

  LockScenario scenario_;
  fw::PassiveLock lock_;
  CameraTimingModel camera_;
  std::vector<EmitterTimingModel> emitters_;
  std::map<std::pair<int, int>, std::vector<double>> dot_rows_;  // (emitter, phase) -> rows
  std::map<std::pair<int, int>, int> votes_;                     // (track emitter, phone) -> dots
  mutable std::mt19937 rng_;
  std::vector<int64_t> pending_triggers_;
  std::vector<int64_t> pending_exposures_;
};

}  // namespace pt::sim
