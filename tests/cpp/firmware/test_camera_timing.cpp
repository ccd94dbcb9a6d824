// Camera timing checks at start (exposure window vs slot, sensor mode frame
// limits) and the control delay measured from frame metadata.
#include <gtest/gtest.h>

#include <deque>

#include "config.h"
#include "sources/camera_timing.h"
#include "sources/control_delay.h"

namespace pt::fw {
namespace {

TEST(CameraTiming, ShippedConfigFitsItsSlot) {
  const DaemonConfig c = load_config(PT_FIRMWARE_EXAMPLE_CONFIG);
  EXPECT_EQ(exposure_window_problem(c.camera, c.slot), "");
  SensorMode mode;
  std::string err;
  ASSERT_TRUE(parse_sensor_mode(c.camera.sensor_mode, c.camera.sensor, &mode, &err)) << err;
  EXPECT_EQ(mode.text(), "640x480:10");
  // The pinned OV5647 mode's shortest frame: 504 lines of 1852 px at 58.333 MHz.
  const int64_t mode_min_us = 504LL * 1852 * 1000000 / 58333000;
  EXPECT_EQ(frame_timing_problem(mode_min_us, 1000000, c.camera, c.slot), "");
}

TEST(CameraTiming, WindowLongerThanTheSlotIsRefused) {
  // The earlier shipped values: 9 ms exposure + 359 rows x 20 us in 8.33 ms slots.
  DaemonConfig c = load_config(PT_FIRMWARE_EXAMPLE_CONFIG);
  c.camera.exposure_us = 9000;
  c.slot.rows = 360;
  c.slot.row_time_ns = 20000;
  c.slot.schedule.slot_count = 4;
  c.slot.schedule.slot_duration_ns = 8333333;
  const std::string why = exposure_window_problem(c.camera, c.slot);
  EXPECT_NE(why.find("does not fit the capture slot"), std::string::npos) << why;
  EXPECT_NE(why.find("16180 us"), std::string::npos) << why;
  c.camera.exposure_us = 1000;  // 8.18 ms: fits
  EXPECT_EQ(exposure_window_problem(c.camera, c.slot), "");
  c.slot.mode = SlotMode::kOff;  // no slot claimed: nothing to fit
  c.camera.exposure_us = 9000;
  EXPECT_EQ(exposure_window_problem(c.camera, c.slot), "");
}

TEST(CameraTiming, RollingShutterNeedsItsReadout) {
  DaemonConfig c = load_config(PT_FIRMWARE_EXAMPLE_CONFIG);
  c.slot.rows = 0;
  EXPECT_NE(exposure_window_problem(c.camera, c.slot).find("rolling-shutter"), std::string::npos);
}

TEST(CameraTiming, ModeSlowerThanTheSlotClockIsRefused) {
  // The 1080p mode libcamera picks for 640x360 unpinned: 32.7 ms shortest frame.
  const DaemonConfig c = load_config(PT_FIRMWARE_EXAMPLE_CONFIG);
  const std::string why = frame_timing_problem(32660, 1000000, c.camera, c.slot);
  EXPECT_NE(why.find("slot_clock.min_frame_us 16100 us is below"), std::string::npos) << why;
  EXPECT_NE(why.find("camera.sensor_mode"), std::string::npos) << why;
  CameraSourceConfig cam = c.camera;
  cam.frame_duration_us = 20000;
  SlotClockConfig off;
  EXPECT_NE(frame_timing_problem(32660, 1000000, cam, off).find("frame_duration_us"),
            std::string::npos);
}

TEST(CameraTiming, SensorModeText) {
  SensorMode m;
  std::string err;
  ASSERT_TRUE(parse_sensor_mode("1296x972:10", "ov5647", &m, &err));
  EXPECT_EQ(m.width, 1296u);
  EXPECT_EQ(m.bit_depth, 10u);
  ASSERT_TRUE(parse_sensor_mode("auto", "ov5647", &m, &err));
  EXPECT_TRUE(m.empty());
  ASSERT_TRUE(parse_sensor_mode("", "imx296", &m, &err));
  EXPECT_EQ(m.text(), "1456x1088:10");
  for (const char* bad : {"640x480", "640x480:9", "x:10", "640x480:10x", "big"}) {
    EXPECT_FALSE(parse_sensor_mode(bad, "ov5647", &m, &err)) << bad;
  }
}

// A camera pipeline whose frame durations take `delay` frames to apply: the
// request made on frame k shows in frame k + delay + 1's metadata.
TEST(ControlDelayMeter, MeasuresThePipelineDelay) {
  for (int delay : {0, 2, 6}) {
    ControlDelayMeter meter(100'000);
    const int64_t nominal = 33'333'000;
    std::deque<int64_t> in_flight(static_cast<std::size_t>(delay + 1), nominal);
    int measured = -1;
    for (uint32_t seq = 0; seq < 60; ++seq) {
      const int64_t applied = in_flight.front();
      in_flight.pop_front();
      const int got = meter.on_frame(seq, applied);
      if (got >= 0) measured = got;
      // One-shot corrections every 20 frames, nominal otherwise.
      const int64_t ask = seq % 20 == 10 ? nominal + 1'500'000 : nominal;
      meter.requested(seq, ask);
      in_flight.push_back(ask);
    }
    EXPECT_EQ(measured, delay);
    EXPECT_EQ(meter.delay_frames(), delay);
  }
}

TEST(ControlDelayMeter, UnchangedOrUnseenRequestsMeasureNothing) {
  ControlDelayMeter meter(100'000);
  for (uint32_t seq = 0; seq < 10; ++seq) {
    meter.requested(seq, 33'333'000);
    EXPECT_EQ(meter.on_frame(seq + 1, 33'333'000), -1);
  }
  meter.requested(10, 35'000'000);  // the sensor clamps it: never reported
  for (uint32_t seq = 11; seq < 11 + ControlDelayMeter::kGiveUpFrames + 5; ++seq) {
    EXPECT_EQ(meter.on_frame(seq, 33'333'000), -1);
  }
  EXPECT_EQ(meter.delay_frames(), -1);
}

}  // namespace
}  // namespace pt::fw
