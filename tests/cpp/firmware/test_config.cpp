// Config file: the shipped example parses and holds every key of the tables;
// typos, wrong types and values outside a table's limits are errors; the same
// limits check detector parameters from elsewhere.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>

#include "config.h"

namespace pt::fw {
namespace {

TEST(Config, ExampleParses) {
  const DaemonConfig c = load_config(PT_FIRMWARE_EXAMPLE_CONFIG);
  EXPECT_EQ(c.camera.sensor, "ov5647");
  EXPECT_EQ(c.camera.exposure_us, 1000u);
  EXPECT_EQ(c.camera.sensor_mode, "640x480:10");
  EXPECT_EQ(c.detector.tile_px, 32);
  EXPECT_EQ(c.slot.mode, SlotMode::kPhaseLock);
  EXPECT_TRUE(c.slot.schedule.valid());
  EXPECT_EQ(c.slot.schedule.slot_duration_ns, 16666667);
  ASSERT_TRUE(c.plane);
  EXPECT_NEAR(c.plane->n.norm(), 1.0, 1e-12);
  EXPECT_EQ(c.link.hid_report_bytes, 1024u);
}

TEST(Config, EmptyObjectGivesDefaults) {
  const DaemonConfig c = parse_config_text("{}", "t");
  EXPECT_EQ(c.slot.mode, SlotMode::kOff);
  EXPECT_FALSE(c.plane);
}

TEST(Config, ErrorsNameTheKey) {
  const std::pair<const char*, const char*> bad[] = {
      {"{", "not valid JSON"},
      {R"({"detector": {"threshold_sigm": 3}})", "detector.threshold_sigm: unknown key"},
      {R"({"detector": {"tile_px": "big"}})", "detector.tile_px: must be a number"},
      {R"({"detector": {"tile_px": 2}})", "detector.tile_px: must be in"},
      {R"({"camera": {"sensor": "imx219"}})", "camera.sensor"},
      {R"({"link": {"hid_report_bytes": 100}})", "link.hid_report_bytes"},
      {R"({"slot_clock": {"mode": "trigger"}})", "slot_clock.gpio_line"},
      {R"({"slot_clock": {"slot_count": 2, "capture_slot": 3, "slot_duration_us": 1000}})",
       "capture_slot"},
      {R"({"lifter": {"plane": {"n": [0, 0, 0], "d": 1}}})", "lifter.plane"},
      {R"({"log_level": "loud"})", "log_level"},
      {R"([1, 2])", "must be an object"},
      {R"({"max_dots": 1025})", "max_dots: must be in 1 .. 1024"},
      {R"({"detector": {"threshold_sigma": 0.3}})",
       "detector.threshold_sigma: must be in 0.5 .. 100"},
      {R"({"detector": {"min_area_px": 2.5}})", "detector.min_area_px: must be an integer"},
      {R"({"file": {"loop": 1}})", "file.loop: must be true or false"},
      {R"({"slot_clock": {"deadband_us": 0}})", "slot_clock.deadband_us: must be in 1 .. 1000000"},
  };
  for (const auto& [text, want] : bad) {
    try {
      parse_config_text(text, "config x.json");
      ADD_FAILURE() << "accepted: " << text;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(want), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("config x.json"), std::string::npos);
    }
  }
}

// Every key of the tables is in the shipped example, and it has no other key.
TEST(Config, ShippedExampleHoldsEveryKeyOfTheTables) {
  std::ifstream in(PT_FIRMWARE_EXAMPLE_CONFIG);
  const nlohmann::json j = nlohmann::json::parse(in);
  std::set<std::string> shipped;
  for (auto it = j.begin(); it != j.end(); ++it) {
    if (it->is_object()) {
      for (auto jt = it->begin(); jt != it->end(); ++jt) shipped.insert(it.key() + "." + jt.key());
    } else {
      shipped.insert(it.key());
    }
  }
  std::set<std::string> table;
  for (const ConfigKey& k : config_keys()) table.insert(k.key);
  EXPECT_EQ(shipped, table);
  EXPECT_GT(table.size(), 50u);
}

TEST(Config, TableDefaultsAreTheStructDefaults) {
  const DaemonConfig c = parse_config_text("{}", "t");
  auto key = [](const std::string& k) {
    for (const ConfigKey& row : config_keys()) {
      if (row.key == k) return row;
    }
    ADD_FAILURE() << "no row " << k;
    return ConfigKey{};
  };
  EXPECT_EQ(key("detector.threshold_sigma").default_text, "6");
  EXPECT_EQ(c.detector.threshold_sigma, 6.0);
  EXPECT_EQ(key("max_dots").default_text, std::to_string(c.max_dots));
  EXPECT_EQ(key("max_dots").limits, "1 .. 1024");
  EXPECT_EQ(key("slot_clock.min_frame_us").default_text, "16666.667");
  EXPECT_EQ(key("camera.sensor").default_text, "\"ov5647\"");
  EXPECT_EQ(key("camera.sensor").limits, "ov5647, imx296");
  EXPECT_EQ(key("file.loop").default_text, "false");
  // A value the file gives in microseconds lands in nanoseconds.
  const DaemonConfig d = parse_config_text(R"({"slot_clock": {"deadband_us": 2.5}})", "t");
  EXPECT_EQ(d.slot.deadband_ns, 2500);
  const std::string md = config_table_markdown();
  EXPECT_NE(md.find("| `detector.threshold_sigma` | `6` | 0.5 .. 100 |"), std::string::npos) << md;
}

TEST(Config, DetectorLimitsCheckParametersFromAnywhere) {
  DetectorParams p;
  std::string err;
  EXPECT_TRUE(check_detector_params(p, &err)) << err;
  p.threshold_sigma = 0.2;  // below the table: refused here and by Detector alike
  EXPECT_FALSE(check_detector_params(p, &err));
  EXPECT_NE(err.find("detector.threshold_sigma must be in 0.5 .. 100"), std::string::npos) << err;
  EXPECT_THROW(Detector{p}, std::invalid_argument);
  p = DetectorParams{};
  p.max_area_px = 0;
  EXPECT_FALSE(check_detector_params(p, &err));
  p = DetectorParams{};
  p.min_area_px = 10;
  p.max_area_px = 5;
  EXPECT_FALSE(check_detector_params(p, &err));
  EXPECT_NE(err.find("max_area_px"), std::string::npos) << err;
  p = DetectorParams{};
  p.noise_floor_dn = std::nan("");
  EXPECT_FALSE(check_detector_params(p, &err));
}

}  // namespace
}  // namespace pt::fw
