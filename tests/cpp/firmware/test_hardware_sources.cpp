// The hardware stages where this machine has no hardware: they must fail
// cleanly with a message that says what to check (the real runs are on the Pi).
#include <gtest/gtest.h>

#include "config.h"
#include "test_helpers.h"
#ifdef PT_HAVE_LIBCAMERA
#include "sources/libcamera_source.h"
#endif
#ifdef PT_HAVE_GPIOD
#include <mutex>
#include <thread>
#include <utility>
#include <vector>

#include "gpio_trigger.h"
#include "monotonic_clock.h"
#endif

namespace pt::fw {
namespace {

#ifdef PT_HAVE_LIBCAMERA
TEST(LibcameraSource, MissingIntrinsicsOrCameraIsAClearError) {
  CameraSourceConfig cfg;
  cfg.camera_file = "/nonexistent/camera.json";
  auto src = make_libcamera_source("", cfg, SlotClockConfig{});
  try {
    src->start();
    FAIL();
  } catch (const SourceError& e) {
    EXPECT_NE(std::string(e.what()).find("camera.json"), std::string::npos) << e.what();
  }
  test::TempDir d;
  test::write_text(d.file("camera.json"), test::camera_json(640, 360));
  cfg.camera_file = d.file("camera.json");
  src = make_libcamera_source("", cfg, SlotClockConfig{});
  try {
    src->start();
    // A camera is attached (a Pi): stream one frame instead.
    SourceFrame f;
    std::string err;
    EXPECT_EQ(src->next(&f, 2000, &err), NextStatus::kFrame) << err;
    src->release(0);
    src->stop();
  } catch (const SourceError& e) {
    EXPECT_NE(std::string(e.what()).find("no camera"), std::string::npos) << e.what();
  }
}
#endif

#ifdef PT_HAVE_GPIOD
TEST(GpioTrigger, MissingChipIsAClearError) {
  try {
    GpioTrigger t("/dev/nonexistent-gpiochip", 17, 1000000);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("nonexistent-gpiochip"), std::string::npos);
  }
}

TEST(GpioTrigger, XtrIdlesHighAndPulsesLowForTheExposure) {
  // The IMX296 exposes while XTR is low: the line must be high from the
  // start, fall at the slot's exposure start, rise exposure_ns later and be
  // left high when the trigger stops.
  std::mutex m;
  std::vector<std::pair<int64_t, int>> edges;  // (module clock ns, level)
  const int64_t exposure_ns = 2'000'000;
  SlotSchedule s;
  {
    GpioTrigger trigger(
        [&](int level) {
          std::lock_guard<std::mutex> lock(m);
          edges.emplace_back(monotonic_now_ns(), level);
          return 0;
        },
        exposure_ns);
    s.superframe_start_ns = monotonic_now_ns();
    s.slot_duration_ns = 10'000'000;
    s.slot_count = 2;
    s.capture_slot = 1;
    trigger.set_schedule(s);
    while (trigger.pulses() < 3) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::lock_guard<std::mutex> lock(m);
  ASSERT_GE(edges.size(), 7u);
  EXPECT_EQ(edges.front().second, kTriggerIdleLevel);
  EXPECT_EQ(kTriggerIdleLevel, 1);
  EXPECT_EQ(edges.back().second, 1);
  // Each pulse falls at or after its scheduled exposure start t (the slot's
  // centred window) and rises no earlier than t + exposure - 14.26 us. Times
  // are against t, not the falling edge, which a loaded machine may record late.
  const int64_t period = s.superframe_ns();
  const int64_t first = s.superframe_start_ns + s.capture_slot * s.slot_duration_ns +
                        (s.slot_duration_ns - exposure_ns) / 2;
  for (std::size_t i = 1; i + 1 < edges.size(); i += 2) {
    EXPECT_EQ(edges[i].second, 0) << "edge " << i;
    EXPECT_EQ(edges[i + 1].second, 1) << "edge " << i + 1;
    const int64_t t = first + (edges[i].first - first) / period * period;
    EXPECT_GE(edges[i + 1].first - t, exposure_ns - kTriggerExtraExposureNs);
  }
}

TEST(GpioTrigger, QueuedExposuresPulseOnTimeAndLateOnesAreSkipped) {
  // Free-running emitters: the lock queues single exposures; each pulse falls
  // at or after its start and lasts its own exposure; one already past when
  // its turn comes is never sent.
  std::mutex m;
  std::vector<std::pair<int64_t, int>> edges;
  GpioTrigger trigger(
      [&](int level) {
        std::lock_guard<std::mutex> lock(m);
        edges.emplace_back(monotonic_now_ns(), level);
        return 0;
      },
      1'000'000);
  const int64_t t0 = monotonic_now_ns();
  trigger.fire_at(t0 - 1'000'000, 500'000);  // already past
  trigger.fire_at(t0 + 20'000'000, 1'500'000);
  trigger.fire_at(t0 + 45'000'000, 700'000);
  while (trigger.pulses() < 2) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  EXPECT_EQ(trigger.late_pulses(), 1u);
  std::lock_guard<std::mutex> lock(m);
  ASSERT_EQ(edges.size(), 5u);  // idle, then two low-high pairs
  const int64_t starts[] = {t0 + 20'000'000, t0 + 45'000'000};
  const int64_t widths[] = {1'500'000, 700'000};
  for (int p = 0; p < 2; ++p) {
    const auto& fall = edges[1 + 2 * p];
    const auto& rise = edges[2 + 2 * p];
    EXPECT_EQ(fall.second, kTriggerExposeLevel);
    EXPECT_EQ(rise.second, kTriggerIdleLevel);
    EXPECT_GE(fall.first, starts[p]);
    EXPECT_GE(rise.first - starts[p], widths[p] - kTriggerExtraExposureNs);
  }
}
#endif

}  // namespace
}  // namespace pt::fw
