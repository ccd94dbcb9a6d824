// Control delay measured from the echoed FrameDuration, not assumed.
#include <gtest/gtest.h>

#include <random>

#include "control_delay_estimator.h"
#include "lock_simulation.h"

namespace pt::fw {
namespace {

TEST(ControlDelayEstimator, FindsTheDelayOfVaryingRequests) {
  for (int delay : {2, 5, 6, 7}) {
    ControlDelayEstimator est(12, 30'000);
    std::mt19937 rng(delay);
    std::uniform_int_distribution<int64_t> extra(0, 20);
    std::vector<int64_t> asked;
    for (uint32_t n = 0; n < 30; ++n) {
      // Frame n shows the request made after frame n - delay (nominal before any).
      const int64_t shown = n >= static_cast<uint32_t>(delay) ? asked[n - delay] : 33'333'000;
      est.on_frame(n, shown + 10'000);  // within the line rounding
      asked.push_back(33'333'000 + extra(rng) * 400'000);
      est.on_request(n, asked.back());
    }
    ASSERT_TRUE(est.delay_frames().has_value()) << delay;
    EXPECT_EQ(*est.delay_frames(), delay);
  }
}

TEST(ControlDelayEstimator, ConstantRequestsSayNothing) {
  ControlDelayEstimator est(12, 30'000);
  for (uint32_t n = 0; n < 40; ++n) {
    est.on_frame(n, 33'333'000);
    est.on_request(n, 33'333'000);
  }
  EXPECT_FALSE(est.delay_frames().has_value());
}

TEST(ControlDelayEstimator, ClosedLoopMeasuresFiveSixSeven) {
  for (int delay : {5, 6, 7}) {
    for (uint32_t seed = 1; seed <= 4; ++seed) {
      auto s = sim::standard_scenario(sim::CameraKind::kOv5647,
                                      sim::EmissionOrder::kOnePhasePerCycle, 1, seed);
      s.camera.control_delay_frames = delay;
      sim::LockSimulation loop(s);
      for (int n = 0; n < 40; ++n) loop.step();
      ASSERT_TRUE(loop.lock().control_delay_frames().has_value()) << delay << " seed " << seed;
      EXPECT_EQ(*loop.lock().control_delay_frames(), delay) << "seed " << seed;
    }
  }
}

}  // namespace
}  // namespace pt::fw
