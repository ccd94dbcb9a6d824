// EmissionSceneSource: exposures composed from per-emission images by the camera
// and emitter timing models.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "monotonic_clock.h"
#include "sources/emission_scene_source.h"
#include "test_helpers.h"

namespace pt::fw {
namespace {

using nlohmann::json;

constexpr int kWidth = 64, kRows = 360;  // both presets used here stream 360 rows
constexpr int kBackgroundDn = 10;
constexpr double kFirstCycleS = 0.2;  // scene time of emission 0

// Phase p of emitter 1 lights block p (columns 8p .. 8p + 5) of every row by
// 10 (p + 1) DN at one full pulse; the background is flat.
void write_scene(const test::TempDir& d, const std::string& camera, int steps) {
  auto folder = [&](const std::string& name, const cv::Mat& image) {
    std::filesystem::create_directories(d.file(name + "/frames"));
    test::write_text(d.file(name + "/camera.json"), test::camera_json(kWidth, kRows));
    for (int k = 0; k < steps; ++k) {
      char stem[16];
      std::snprintf(stem, sizeof stem, "%06d", k);
      cv::imwrite(d.file(name + "/frames/" + stem + ".png"), image);
    }
  };
  folder("background", cv::Mat(kRows, kWidth, CV_8U, cv::Scalar(kBackgroundDn)));
  for (int p = 0; p < 4; ++p) {
    cv::Mat e(kRows, kWidth, CV_16U, cv::Scalar(0));
    e(cv::Rect(8 * p, 0, 6, kRows)).setTo(cv::Scalar(256 * 10 * (p + 1)));
    folder("emitter-1-phase-" + std::to_string(p), e);
  }
  json m = {{"camera", {{"model", camera}, {"exposure_us", 1000}, {"frame_duration_us", 33333}}},
            {"step_s", 0.5},
            {"steps", steps},
            {"start_lead_s", 0.05},
            {"emitters",
             {{{"id", 1},
               {"cycle_hz", 60},
               {"first_cycle_s", kFirstCycleS},
               {"pulse_us", 100},
               {"order", "one-phase-per-cycle"},
               {"phase_order", {0, 1, 2, 3}}}}},
            {"truth_log", d.file("truth.jsonl")}};
  test::write_text(d.file("manifest.json"), m.dump());
}

std::vector<json> truth_lines(const test::TempDir& d) {
  std::vector<json> out;
  std::ifstream in(d.file("truth.jsonl"));
  for (std::string line; std::getline(in, line);) out.push_back(json::parse(line));
  return out;
}

int64_t emission_start_ns(const EmissionSceneSource& s, int cycle) {
  return s.origin_ns() + static_cast<int64_t>((kFirstCycleS + cycle / 60.0) * 1e9);
}

TEST(EmissionSceneSource, ATriggeredExposureHoldsThePulseInsideItsWindowOnly) {
  test::TempDir d;
  write_scene(d, "imx296-trigger", 2);
  EmissionSceneSource src(d.path());
  src.start();
  // Cycle 2 (phase 2) in the middle of a 1 ms window; then a window between pulses.
  src.fire_at(emission_start_ns(src, 2) - 450'000, 1'000'000);
  src.fire_at(emission_start_ns(src, 3) + 5'000'000, 1'000'000);
  src.fire_at(monotonic_now_ns() - 1'000'000, 1'000'000);  // too late: skipped
  EXPECT_EQ(src.skipped_triggers(), 1u);

  SourceFrame f;
  std::string err;
  ASSERT_EQ(src.next(&f, 100, &err), NextStatus::kFrame) << err;
  // Handed out once its readout (16.1 ms after the 1 ms exposure) has ended, not before.
  EXPECT_GE(monotonic_now_ns(), f.timestamp_ns + 1'000'000 + 16'000'000);
  EXPECT_NEAR(static_cast<double>(f.timestamp_ns - emission_start_ns(src, 2)), -450'000, 300'000);
  for (int p = 0; p < 4; ++p) {
    const int expected = kBackgroundDn + (p == 2 ? 30 : 0);
    EXPECT_EQ(f.image.at(8 * p + 2, 0), expected) << "phase " << p;
    EXPECT_EQ(f.image.at(8 * p + 2, kRows - 1), expected) << "global shutter: every row";
  }
  EXPECT_EQ(f.image.at(7, 100), kBackgroundDn);

  ASSERT_EQ(src.next(&f, 100, &err), NextStatus::kFrame) << err;
  for (int p = 0; p < 4; ++p) EXPECT_EQ(f.image.at(8 * p + 2, 100), kBackgroundDn);
  // No trigger queued: the sensor waits, as a camera whose trigger never comes.
  EXPECT_EQ(src.next(&f, 10, &err), NextStatus::kTimeout);

  // A camera restart starts a new sensor stream; the phones keep their clocks.
  const int64_t origin = src.origin_ns();
  src.stop();
  src.start();
  EXPECT_EQ(src.origin_ns(), origin);
  src.fire_at(emission_start_ns(src, 8) - 450'000, 1'000'000);  // cycle 8: phase 0
  ASSERT_EQ(src.next(&f, 100, &err), NextStatus::kFrame) << err;
  EXPECT_EQ(f.sequence, 0u);
  EXPECT_EQ(f.image.at(2, 100), kBackgroundDn + 10);
  EXPECT_EQ(f.image.at(8 * 2 + 2, 100), kBackgroundDn);

  const auto truth = truth_lines(d);
  ASSERT_EQ(truth.size(), 3u);
  ASSERT_EQ(truth[0]["lit"].size(), 1u);
  EXPECT_EQ(truth[0]["lit"][0]["emitter"], 1);
  EXPECT_EQ(truth[0]["lit"][0]["index"], 2);
  EXPECT_EQ(truth[0]["lit"][0]["phase"], 2);
  EXPECT_DOUBLE_EQ(truth[0]["lit"][0]["weight"].get<double>(), 1.0);
  EXPECT_TRUE(truth[1]["lit"].empty());
  EXPECT_EQ(truth[2]["lit"][0]["index"], 8);
}

TEST(EmissionSceneSource, ARollingShutterFrameHoldsEachPulseInABandOfRows) {
  test::TempDir d;
  write_scene(d, "ov5647-1080p", 2);
  EmissionSceneSource src(d.path());
  src.start();
  SourceFrame f;
  std::string err;
  int bands = 0;
  for (int i = 0; i < 28; ++i) {
    const NextStatus st = src.next(&f, 100, &err);
    if (st == NextStatus::kEnd) break;
    ASSERT_EQ(st, NextStatus::kFrame) << err;
    const json line = truth_lines(d).back();
    ASSERT_EQ(line["timestamp_ns"].get<int64_t>(), f.timestamp_ns);
    std::vector<int> lit_phase(kRows, -1);  // rows inside a band (its edges hold little)
    std::vector<bool> touched(kRows, false);
    for (const json& e : line["lit"]) {
      const int r0 = e["rows"][0], r1 = e["rows"][1];
      // (1 ms exposure + 0.1 ms pulse) / (3 lines of 29.6 us per stream row): ~12 rows
      EXPECT_GE(r1 - r0 + 1, 9);
      EXPECT_LE(r1 - r0 + 1, 15);
      for (int r = r0; r <= r1; ++r) touched[r] = true;
      for (int r = r0 + 1; r < r1; ++r) lit_phase[r] = e["phase"];
      ++bands;
    }
    for (int r = 0; r < kRows; ++r) {
      for (int p = 0; p < 4; ++p) {
        const uint32_t v = f.image.at(8 * p + 2, r);
        if (lit_phase[r] == p) {
          EXPECT_GT(v, static_cast<uint32_t>(kBackgroundDn)) << "row " << r << " phase " << p;
        } else if (!touched[r]) {
          EXPECT_EQ(v, static_cast<uint32_t>(kBackgroundDn)) << "row " << r << " unlit";
        }
      }
    }
    src.release(0);
  }
  // 60 Hz pulses from 0.2 s on, frames of 33 ms for 0.75 s: two bands a frame.
  EXPECT_GE(bands, 20);
}

TEST(EmissionSceneSource, ABadManifestIsRefusedWithTheFieldAtFault) {
  test::TempDir d;
  write_scene(d, "ov9999", 1);
  EmissionSceneSource src(d.path());
  try {
    src.start();
    FAIL() << "started on an unknown camera";
  } catch (const SourceError& e) {
    EXPECT_NE(std::string(e.what()).find("camera.model 'ov9999'"), std::string::npos) << e.what();
  }
  SourceSpec spec;
  std::string err;
  ASSERT_TRUE(parse_source_spec("emissions:" + d.path(), &spec, &err));
  EXPECT_EQ(spec.kind, SourceSpec::Kind::kEmissions);
  EXPECT_EQ(spec.arg, d.path());
  EXPECT_FALSE(parse_source_spec("emissions:", &spec, &err));
}

}  // namespace
}  // namespace pt::fw
