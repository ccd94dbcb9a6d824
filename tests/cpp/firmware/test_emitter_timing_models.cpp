// The simulator's timing models: emitter cycles on a drifting phone clock and
// the camera's control delay, timestamp meaning and frame-length bounds.
#include <gtest/gtest.h>

#include "camera_timing_model.h"
#include "emitter_timing_model.h"

namespace pt::sim {
namespace {

TEST(EmitterTimingModel, CycleFollowsClockOffsetAndDrift) {
  EmitterTimingParams p;
  p.clock_offset_ppm = 40;
  p.first_cycle_ns = 1'000'000'000;
  EmitterTimingModel steady(0, p);
  // 60000 cycles of a 40 ppm fast clock: 1000 s less 40 ms.
  EXPECT_NEAR(steady.cycle_start_ns(60000) - steady.cycle_start_ns(0), 1e12 / (1 + 40e-6), 1e3);
  p.drift_ppm_per_min = 1.0;
  EmitterTimingModel drifting(0, p);
  // After ten minutes the offset is 50 ppm: the cycle there is shorter than at the start.
  const double early = drifting.cycle_start_ns(1) - drifting.cycle_start_ns(0);
  const double late = drifting.cycle_start_ns(36001) - drifting.cycle_start_ns(36000);
  EXPECT_NEAR(early, 1e9 / 60 / (1 + 40e-6), 2.0);
  EXPECT_NEAR(late, 1e9 / 60 / (1 + 50e-6), 2.0);
}

TEST(EmitterTimingModel, RotationTrainAndAbsence) {
  EmitterTimingParams p;
  p.phase_order = {2, 3, 0, 1};
  EmitterTimingModel rotation(3, p);
  const auto r = rotation.emissions_overlapping(0, 70'000'000);  // cycles 0-4
  ASSERT_EQ(r.size(), 5u);
  for (std::size_t i = 0; i < r.size(); ++i) {
    EXPECT_EQ(r[i].phase, p.phase_order[i % 4]);
    EXPECT_EQ(r[i].index, static_cast<int64_t>(i));
    EXPECT_EQ(r[i].emitter, 3);
  }
  p.order = EmissionOrder::kFourPhaseTrain;
  p.absent = {{16'000'000, 30'000'000}};
  EmitterTimingModel train(0, p);
  const auto t = train.emissions_overlapping(0, 50'000'000);  // cycles 0, 1 (absent), 2
  ASSERT_EQ(t.size(), 8u);
  EXPECT_EQ(t[1].start_ns - t[0].start_ns, p.train_spacing_ns);
  EXPECT_EQ(t[3].phase, 1);
  EXPECT_EQ(t[4].index, 8);  // cycle 2's first pulse
}

TEST(CameraTimingModel, ControlsShowAfterTheDelayAndTimestampIsReadoutStart) {
  for (int delay : {5, 6, 7}) {
    CameraTimingParams p = ov5647_1080p_mode_for_640x360();
    p.control_delay_frames = delay;
    p.timestamp_jitter_ns = 0;
    p.sensor_clock_ppm = 0;
    CameraTimingModel cam(p, 1);
    cam.start(0, 33'333'333, 1'000'000);
    SimFrame f = cam.next_frame();
    EXPECT_EQ(f.first_row_exposure_start_ns, f.metadata.sensor_timestamp_ns - 1'000'000);
    cam.request(f.metadata.sequence, 40'000'000, 2'000'000);
    for (int n = 1; n < delay; ++n) {
      f = cam.next_frame();
      EXPECT_NEAR(f.metadata.frame_duration_ns, 33'333'333, p.geometry.line_ns);
    }
    f = cam.next_frame();
    EXPECT_EQ(f.metadata.sequence, static_cast<uint32_t>(delay));
    EXPECT_NEAR(f.metadata.frame_duration_ns, 40'000'000, p.geometry.line_ns);
    EXPECT_EQ(f.metadata.exposure_ns, 2'000'000);
    // Below the mode's minimum: the sensor runs at the minimum.
    cam.request(f.metadata.sequence, 20'000'000, 1'000'000);
    for (int n = 0; n < delay; ++n) f = cam.next_frame();
    EXPECT_GE(f.metadata.frame_duration_ns, p.geometry.min_frame_ns);
  }
}

TEST(CameraTimingModel, TriggerWaitsForTheReadout) {
  CameraTimingParams p = imx296_trigger_mode();
  p.trigger_jitter_ns = 0;
  p.timestamp_jitter_ns = 0;
  CameraTimingModel cam(p, 1);
  const SimFrame a = cam.trigger(1'000'000'000, 1'000'000);
  EXPECT_EQ(a.first_row_exposure_start_ns, 1'000'000'000);
  EXPECT_EQ(a.metadata.sensor_timestamp_ns, 1'001'000'000);
  const SimFrame b = cam.trigger(1'005'000'000, 1'000'000);  // during a's readout
  EXPECT_EQ(b.first_row_exposure_start_ns, a.metadata.sensor_timestamp_ns + p.readout_ns);
}

}  // namespace
}  // namespace pt::sim
