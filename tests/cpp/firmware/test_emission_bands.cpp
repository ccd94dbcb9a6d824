// Emission bands: a rolling-shutter frame holding pulses of two emitters is
// cut into bands whose time bounds hold the true pulse starts, and the lock
// labels each band with the emitter whose dots fill it.
#include <gtest/gtest.h>

#include <random>

#include "emission_bands.h"
#include "lock_simulation.h"

namespace pt::fw {
namespace {

TEST(EmissionBands, TwoEmittersInOneRollingFrame) {
  const sim::CameraTimingParams cam = sim::ov5647_1080p_mode_for_640x360();
  const SensorGeometry& g = cam.geometry;
  FrameMetadata md{7, 2'000'000'000, 1'000'000, 33'333'333};
  // Pulses of 100 us at 6 ms and 15 ms after the first row's readout.
  const int64_t starts[2] = {md.sensor_timestamp_ns + 6'000'000,
                             md.sensor_timestamp_ns + 15'000'000};
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> row(0, g.stream_rows - 1);
  std::vector<double> rows;
  std::vector<int> truth;
  for (int e = 0; e < 2; ++e) {
    for (int i = 0; i < 300; ++i) {
      const double r = row(rng);
      const double w0 = static_cast<double>(md.sensor_timestamp_ns) + g.row_offset_ns(r) - 1e6;
      const double s = static_cast<double>(starts[e]);
      if (s >= w0 && s + 100'000 <= w0 + 1e6) rows.push_back(r), truth.push_back(e);
    }
  }
  ASSERT_GT(rows.size(), 10u);
  std::vector<int> order;
  const auto bands = find_emission_bands(md, g, rows, BandParams{}, &order);
  ASSERT_EQ(bands.size(), 2u);
  for (int b = 0; b < 2; ++b) {
    EXPECT_FALSE(bands[b].several);
    EXPECT_LE(bands[b].earliest_ns, starts[b]);
    EXPECT_GE(bands[b].latest_ns, starts[b]);
    EXPECT_LT(bands[b].latest_ns - bands[b].earliest_ns, 1'000'000);
    for (int i = bands[b].first_dot; i < bands[b].first_dot + bands[b].dots; ++i)
      EXPECT_EQ(truth[order[i]], b);
  }
  // A global-shutter frame is one band bounded by its exposure.
  SensorGeometry global = g;
  global.rolling_shutter = false;
  const auto one = find_emission_bands(md, global, rows, BandParams{});
  ASSERT_EQ(one.size(), 1u);
  EXPECT_EQ(one[0].latest_ns, md.sensor_timestamp_ns);
  EXPECT_EQ(one[0].dots, static_cast<int>(rows.size()));
}

TEST(EmissionBands, LockLabelsBandsOfTwoPhonesByEmitter) {
  auto s = sim::standard_scenario(sim::CameraKind::kOv5647, sim::EmissionOrder::kOnePhasePerCycle,
                                  2, 11);
  sim::LockSimulation loop(s);
  int labelled = 0, right = 0, bands = 0;
  for (int n = 0; n < 150; ++n) {
    const sim::FrameRecord f = loop.step();
    if (n < 60) continue;  // both phones tracked by then
    std::vector<double> rows;
    for (const auto& d : f.dots) rows.push_back(d.row_px);
    std::vector<int> order(rows.size());
    for (std::size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
    std::sort(order.begin(), order.end(), [&](int a, int b) { return rows[a] < rows[b]; });
    for (const BandLabel& b : f.output.bands) {
      ++bands;
      if (b.emitter < 0) continue;
      ++labelled;
      const int phone = loop.true_emitter_of(b.emitter);
      int agree = 0;
      for (int i = b.band.first_dot; i < b.band.first_dot + b.band.dots; ++i)
        agree += f.dots[order[i]].emitter == phone;
      right += 2 * agree > b.band.dots;
    }
  }
  ASSERT_EQ(loop.lock().emitters().size(), 2u);
  const int a = loop.true_emitter_of(loop.lock().emitters()[0].id);
  const int b = loop.true_emitter_of(loop.lock().emitters()[1].id);
  EXPECT_NE(a, b);
  ASSERT_GT(bands, 100);
  EXPECT_GT(labelled, bands * 9 / 10);
  EXPECT_GT(right, labelled * 95 / 100);
}

}  // namespace
}  // namespace pt::fw
