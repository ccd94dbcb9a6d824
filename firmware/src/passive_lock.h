// PassiveLock: locks the module's exposures on to free-running emitters.
//
// The phones' LiDAR emitters free-run at about 60 Hz on their own clocks; no
// one tells them when to fire. Each frame the lock is handed the frame's
// metadata (sensor_timing.h) and its dots' rows; it
//   1. cuts the dots into emission bands (emission_bands.h),
//   2. discovers pulses nobody tracks yet (emitter_discovery.h) and follows
//      each with an EmitterTrack (phase, period, drift),
//   3. groups tracks into emitters: four pulses evenly spaced within
//      train_max_span_ns are one phone's four-phase train (three with one
//      missing too, once the cycle was swept), any other pulse is a phone of
//      its own,
//   4. plans a later frame: which peer it should catch (peers interleaved
//      round-robin, as the peer filter allows) and the control that puts
//      that peer's pulse in the exposure: the frame duration to request with
//      this frame's buffer (rolling shutter, OV5647: the request shows
//      control delay frames later, measured from the echoed FrameDuration) or
//      the next exposure start for the trigger (global shutter, IMX296),
//   5. labels the frame: the emitter track and emission index the frame was
//      steered at, whether it caught it, and every band's emitter.
// Until tracks exist the lock sweeps: pseudo-random frame-duration offsets
// (rolling: they also measure the control delay) or trigger steps of 0.8
// sweep exposure (global), so every phase of the cycle is looked at.
// The lock never asks for a frame shorter than the mode's minimum.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "control_delay_estimator.h"
#include "emission_bands.h"
#include "emitter_discovery.h"
#include "emitter_track.h"
#include "sensor_timing.h"

namespace pt::fw {

struct PassiveLockConfig {
  SensorGeometry geometry;
  int64_t frame_period_ns = 33'333'333;   // the stream's nominal frame period (30 FPS)
  int64_t exposure_ns = 1'000'000;        // exposure while tracking
  int64_t sweep_exposure_ns = 1'500'000;  // global shutter: exposure while sweeping (its step too)
  double emitter_cycle_hz = 60.0;         // nominal emitter cycle on the phones' clocks
  double target_row_px = -1;  // rolling: row whose window catches the pulse (-1: middle)
  int max_control_delay_frames = 12;
  int trigger_lead_frames = 1;        // global: frames already triggered when a result arrives
  int64_t refine_sigma_ns = 150'000;  // global: split the histogram when it is wider
  int scan_every_frames = 60;         // global, tracking: one sweep frame in this many (0 never)
  int64_t train_max_span_ns = 8'000'000;  // a four-pulse train spans at most this
  int64_t train_spacing_tolerance_ns = 150'000;
  int64_t locked_sigma_ns = 250'000;  // a track this sharp can be called locked
  uint32_t sweep_seed = 1;
  TrackParams track;
  BandParams bands;
  DiscoveryParams discovery;
};

// Empty when the configuration can work, else what is wrong.
std::string validate_lock_config(const PassiveLockConfig& config);

// One emitter: a phase-per-cycle phone (one slot) or a four-pulse train (four
// slots). A train found with one pulse missing (three pulses at multiples of
// one spacing) is grouped at once; its missing slot waits for a track at the
// expected offset (either end of the train when the three are consecutive).
struct EmitterInfo {
  int id = 0;                  // emitter track id (stable while tracked)
  std::vector<int> track_ids;  // tracks by train slot in emission order; -1: slot not followed yet
  // Each slot's pulse after slot 0's in the same train, ns, in [0, cycle): a
  // slot emitted just before slot 0 sits at cycle - spacing, so emission
  // indices (4 x train + slot) count up in time.
  std::vector<double> slot_offset_ns;
  double alt_missing_offset_ns = -1;  // the missing slot's other possible offset (-1: none)
  double period_ns = 0;               // cycle period on the module clock
};

// The label a later wire change carries to the SDK for one frame.
struct FrameLabel {
  int emitter = -1;             // emitter track the frame was steered at (-1: sweeping)
  int64_t emission_index = -1;  // relative: consecutive pulses of that emitter count up by one
  double predicted_start_ns = 0;
  bool caught = false;  // a band of the frame holds that pulse
  bool locked = false;  // caught, and the track's timing is sharp
};

struct BandLabel {
  EmissionBand band;
  int emitter = -1;  // -1: no tracked emitter explains it
  int64_t emission_index = -1;
};

// Which emitters the lock interleaves (round-robin), by emitter id.
struct PeerFilter {
  bool only_listed = false;      // false: every emitter seen except the listed
  std::vector<int> emitter_ids;  // ids not (or no longer) tracked are not followed
};

struct LockOutput {
  int64_t next_frame_duration_ns = 0;  // rolling: request with this frame's buffer (0: none)
  int64_t next_exposure_ns = 0;        // exposure to request / to trigger
  int64_t next_trigger_ns = 0;         // global: exposure start of the next untriggered frame
  FrameLabel frame;
  std::vector<BandLabel> bands;
  int refused_short_frames = 0;  // steps that would have needed a frame below the minimum
};

class PassiveLock {
 public:
  // Throws std::invalid_argument when validate_lock_config() finds fault.
  explicit PassiveLock(const PassiveLockConfig& config);

  // Rolling shutter: call with each frame; request next_frame_duration_ns
  // (and next_exposure_ns) with that frame's buffer.
  // Global shutter: first_trigger_ns() starts the trigger train; every
  // frame's output adds the next trigger.
  LockOutput on_frame(const FrameMetadata& md, const std::vector<double>& dot_rows_px);
  int64_t first_trigger_ns(int64_t now_ns);

  // Which emitters to interleave. "Only the listed" with none of them tracked
  // follows every emitter seen instead (peer_filter_unmet()), so the frames
  // still catch pulses; with no emitter to follow the lock sweeps.
  void set_peer_filter(PeerFilter filter) { filter_ = std::move(filter); }
  // Only these emitter ids (empty: every emitter seen).
  void set_peers(std::vector<int> emitter_ids) {
    set_peer_filter({!emitter_ids.empty(), std::move(emitter_ids)});
  }
  const PeerFilter& peer_filter() const { return filter_; }
  // The filter lists only emitters none of which is tracked now.
  bool peer_filter_unmet() const;
  const std::vector<EmitterInfo>& emitters() const { return emitters_; }
  const EmitterTrack* track(int id) const;
  std::optional<int> control_delay_frames() const { return delay_.delay_frames(); }
  const PassiveLockConfig& config() const { return config_; }

 private:
  struct Plan {
    int emitter = -1;
    int track = -1;
    int64_t track_index = 0;
    int64_t emission_index = -1;
    double predicted_ns = 0;
  };
  struct Trigger {
    int64_t start_ns;
    int64_t exposure_ns;
    Plan plan;
  };
  void update_tracks(const FrameCoverage& coverage, const std::vector<EmissionBand>& bands);
  void regroup();
  // Three ungrouped pulses (phases sorted, within one span) that fit a train
  // with one slot missing: the emitter, else nothing.
  std::optional<EmitterInfo> partial_train(const double phase[3], const int ids[3]) const;
  const EmitterTrack* slot_track(const EmitterInfo& e, std::size_t slot) const;
  template <typename PhaseOf>
  bool crowded_train(const EmitterInfo& e, const PhaseOf& phase_of) const;
  int64_t emission_index(const EmitterInfo& e, int track_id, int64_t track_index) const;
  std::vector<int> active_peers() const;
  int pick_track(const EmitterInfo& e) const;
  // Rolling: duration to request now; plans the frame it steers.
  int64_t plan_rolling(const FrameMetadata& md, int* refused);
  // Global: the trigger after last_trigger_.
  Trigger plan_trigger();
  double row_target_offset_ns() const;
  double sweep_fraction();

  PassiveLockConfig config_;
  double cycle_ns_;
  EmitterDiscovery discovery_;
  ControlDelayEstimator delay_;
  std::vector<EmitterTrack> tracks_;
  std::vector<EmitterInfo> emitters_;
  PeerFilter filter_;
  int next_track_id_ = 1;
  uint64_t plans_ = 0;    // frames planned (interleaving counter)
  uint32_t sweep_state_;  // xorshift state of the sweep offsets
  double rate_ = 1.0;     // measured / echoed frame interval (sensor clock vs module clock)
  std::vector<std::pair<double, double>> intervals_;  // (measured, echoed), ns
  std::optional<FrameMetadata> last_md_;
  double carry_ns_ = 0;                     // line rounding remainder
  std::map<uint32_t, int64_t> requests_;    // duration requested after frame (sequence)
  std::map<uint32_t, Plan> rolling_plans_;  // by the sequence of the frame steered
  std::vector<Trigger> triggers_;           // issued, oldest first, not yet matched
  int64_t last_trigger_ns_ = 0;
  int frames_since_scan_ = 0;
};

}  // namespace pt::fw
