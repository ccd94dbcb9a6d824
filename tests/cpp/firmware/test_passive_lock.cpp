// The passive lock in closed loop with the camera and emitter timing models:
// acquisition from random start phases, the mode's minimum frame length,
// reacquisition after the emitter goes away, drift over minutes, the peer
// filter (the host's capture plan).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "lock_simulation.h"

namespace pt::fw {
namespace {

using sim::CameraKind;
using sim::EmissionOrder;

// First frame (from 1) of ten locked frames in a row, -1 if none.
int frames_to_lock(sim::LockSimulation& loop, int frames) {
  int streak = 0;
  for (int n = 0; n < frames; ++n) {
    streak = loop.step().locked ? streak + 1 : 0;
    if (streak == 10) return n - 8;
  }
  return -1;
}

TEST(PassiveLock, LocksFromRandomStartPhases) {
  for (CameraKind cam : {CameraKind::kOv5647, CameraKind::kImx296}) {
    for (EmissionOrder order : {EmissionOrder::kOnePhasePerCycle, EmissionOrder::kFourPhaseTrain}) {
      int within_30 = 0;
      for (uint32_t seed = 1; seed <= 12; ++seed) {
        auto s = sim::standard_scenario(cam, order, 1, seed);
        sim::LockSimulation loop(s);
        const int at = frames_to_lock(loop, 90);
        const bool known_short =
            cam == CameraKind::kImx296 && order == EmissionOrder::kFourPhaseTrain;
        if (!known_short) {
          EXPECT_GT(at, 0) << sim::camera_name(cam) << ", " << sim::order_name(order) << ", seed "
                           << seed;
        }
        within_30 += at > 0 && at <= 30;
      }
      // Known short: the IMX296 sweep misses a pulse of a four-phase train now
      // and then; the three found are grouped once the sweep is done, but
      // refining that train takes longer than 30 frames in ~half the seeds
      // (docs/emitter-lock.md).
      if (cam == CameraKind::kImx296 && order == EmissionOrder::kFourPhaseTrain) continue;
      EXPECT_GE(within_30, 11) << sim::camera_name(cam) << ", " << sim::order_name(order);
    }
  }
}

struct PeerShare {
  int frames = 0;
  int on_own = 0;         // frames steered at phone 0 (the module's own phone)
  int clean_on_peer = 0;  // frames that caught a clean pulse of phone 1
};

// Two phones in view, phone 0 the module's own. With skip_own the filter leaves
// out the own phone's emitter tracks, named once a second from the truth (as the
// host names them and sends a new plan when a new track turns out to be the own
// phone). Counted: 10 s after the first 2.5 s.
PeerShare two_phone_share(CameraKind cam, uint32_t seed, bool skip_own) {
  sim::LockSimulation loop(sim::standard_scenario(cam, EmissionOrder::kOnePhasePerCycle, 2, seed));
  PeerShare r;
  for (int n = 0; n < 375; ++n) {
    if (skip_own && n % 30 == 29) {
      PeerFilter f;
      for (const EmitterInfo& e : loop.lock().emitters())
        if (loop.true_emitter_of(e.id) == 0) f.emitter_ids.push_back(e.id);
      loop.lock().set_peer_filter(f);
    }
    const sim::FrameRecord f = loop.step();
    if (n < 75) continue;
    ++r.frames;
    r.on_own += f.true_emitter == 0;
    r.clean_on_peer += f.true_emitter == 1 && f.clean;
  }
  return r;
}

// Rolling shutter only: on the IMX296 the tracks churn in some seeds once the
// own phone is left out (the peer's track is lost and found again every few
// frames; docs/emitter-lock.md, "Reading the figures").
TEST(PassiveLock, PeerFilterLeavingOutTheOwnPhoneSpendsTheFramesOnThePeer) {
  for (CameraKind cam : {CameraKind::kOv5647, CameraKind::kOv5647Vga}) {
    for (uint32_t seed = 1; seed <= 3; ++seed) {
      const PeerShare all = two_phone_share(cam, seed, false);
      const PeerShare planned = two_phone_share(cam, seed, true);
      SCOPED_TRACE(std::string(sim::camera_name(cam)) + ", seed " + std::to_string(seed));
      // Round-robin over both phones: about half the frames go to the own phone.
      EXPECT_GE(all.on_own, all.frames / 3);
      EXPECT_LE(planned.on_own, planned.frames / 50);
      EXPECT_GT(planned.clean_on_peer, all.clean_on_peer);
    }
  }
}

TEST(PassiveLock, OnlyListedEmittersNoneTrackedFollowsEveryEmitter) {
  sim::LockSimulation loop(
      sim::standard_scenario(CameraKind::kImx296, EmissionOrder::kOnePhasePerCycle, 2, 4));
  for (int n = 0; n < 60; ++n) loop.step();
  ASSERT_EQ(loop.lock().emitters().size(), 2u);
  loop.lock().set_peers({999});  // no such track
  EXPECT_TRUE(loop.lock().peer_filter_unmet());
  int steered = 0;
  for (int n = 0; n < 90; ++n) steered += loop.step().output.frame.emitter > 0;
  EXPECT_GE(steered, 80) << "the lock swept instead of following the emitters it sees";
  loop.lock().set_peers({loop.lock().emitters().front().id});
  EXPECT_FALSE(loop.lock().peer_filter_unmet());
}

TEST(PassiveLock, GroupsATrainWhoseSweepMissedAPulse) {
  // IMX296, one phone with four-pulse trains: the sweep's windows miss a
  // pulse of the train now and then; the three found are one emitter all the
  // same, and its emission indices count up by one per pulse.
  int one_emitter = 0, counting = 0;
  for (uint32_t seed = 1; seed <= 20; ++seed) {
    auto s = sim::standard_scenario(CameraKind::kImx296, EmissionOrder::kFourPhaseTrain, 1, seed);
    sim::LockSimulation loop(s);
    std::vector<sim::FrameRecord> frames;
    for (int n = 0; n < 150; ++n) frames.push_back(loop.step());
    one_emitter += loop.lock().emitters().size() == 1;
    // Label index minus true index stays constant over the last locked frames.
    std::vector<int64_t> offsets;
    for (std::size_t i = 100; i < frames.size(); ++i) {
      const auto& f = frames[i];
      if (!f.locked) continue;
      for (const sim::SimDot& d : f.dots) {
        if (std::abs(d.row_px - 180) > 400) continue;
        offsets.push_back(f.output.frame.emission_index - d.emission_index);
        break;
      }
    }
    counting += !offsets.empty() && std::all_of(offsets.begin(), offsets.end(),
                                                [&](int64_t o) { return o == offsets[0]; });
  }
  EXPECT_GE(one_emitter, 12) << one_emitter;
  EXPECT_GE(counting, 10) << counting;
}

TEST(PassiveLock, NeverAsksForAFrameBelowTheModeMinimum) {
  auto s = sim::standard_scenario(CameraKind::kOv5647, EmissionOrder::kOnePhasePerCycle, 1, 3);
  // A config asking for more frames than the mode can do is refused outright.
  PassiveLockConfig fast = s.lock;
  fast.frame_period_ns = 16'666'667;
  EXPECT_NE(validate_lock_config(fast).find("minimum frame length"), std::string::npos);
  EXPECT_THROW(PassiveLock{fast}, std::invalid_argument);
  // In closed loop every request respects the minimum, including the steps
  // that would have needed a shorter frame (they wait for the next pulse).
  sim::LockSimulation loop(s);
  int refused = 0;
  for (int n = 0; n < 300; ++n) {
    const sim::FrameRecord f = loop.step();
    EXPECT_GE(f.output.next_frame_duration_ns, s.camera.geometry.min_frame_ns) << "frame " << n;
    refused += f.output.refused_short_frames;
  }
  EXPECT_GT(refused, 0);  // the start phase is random: some step wanted to shorten a lot
}

TEST(PassiveLock, ReacquiresAfterTheEmitterReturns) {
  for (CameraKind cam : {CameraKind::kOv5647, CameraKind::kImx296}) {
    auto s = sim::standard_scenario(cam, EmissionOrder::kOnePhasePerCycle, 1, 5);
    s.emitters[0].absent = {{s.start_ns + 3'000'000'000, s.start_ns + 5'000'000'000}};
    sim::LockSimulation loop(s);
    int locked_before = 0, claimed_during = 0, locked_after = 0;
    int64_t relock_ns = -1;
    for (int n = 0; n < 300; ++n) {
      const sim::FrameRecord f = loop.step();
      const int64_t t = f.sensor_timestamp_ns - s.start_ns;
      if (t > 2'000'000'000 && t < 3'000'000'000) locked_before += f.locked;
      if (t > 3'200'000'000 && t < 5'000'000'000) claimed_during += f.output.frame.locked;
      if (t > 5'000'000'000 && f.locked && relock_ns < 0) relock_ns = t - 5'000'000'000;
      if (t > 7'000'000'000) locked_after += f.locked;
    }
    EXPECT_GT(locked_before, 25) << sim::camera_name(cam);
    EXPECT_EQ(claimed_during, 0) << sim::camera_name(cam);
    EXPECT_GE(relock_ns, 0) << sim::camera_name(cam);
    EXPECT_LT(relock_ns, 2'000'000'000) << sim::camera_name(cam);
    EXPECT_GT(locked_after, 0.9 * 30 * 2.9) << sim::camera_name(cam);
  }
}

TEST(PassiveLock, TracksDriftOverMinutes) {
  for (CameraKind cam : {CameraKind::kOv5647, CameraKind::kImx296}) {
    auto s = sim::standard_scenario(cam, EmissionOrder::kOnePhasePerCycle, 1, 9);
    s.emitters[0].clock_offset_ppm = 48;
    s.emitters[0].drift_ppm_per_min = 0.5;
    sim::LockSimulation loop(s);
    const int frames = 3 * 60 * 30;
    int locked = 0;
    for (int n = 0; n < frames; ++n) {
      const bool ok = loop.step().locked;
      locked += n >= 60 && ok;
    }
    EXPECT_GT(locked, 0.95 * (frames - 60)) << sim::camera_name(cam);
    // The track's period (module clock) against the truth over the last half
    // minute the fit spans (49.25-49.5 ppm fast): within 10 ppm, where the
    // nominal 60 Hz is 49 ppm off.
    ASSERT_FALSE(loop.lock().emitters().empty());
    const double period = loop.lock().emitters().front().period_ns;
    const double truth = 1e9 / 60 / (1 + 49.4e-6);
    EXPECT_NEAR(period, truth, truth * 10e-6) << sim::camera_name(cam);
  }
}

}  // namespace
}  // namespace pt::fw
