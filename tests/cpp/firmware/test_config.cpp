// Config file: the shipped example parses; typos and wrong types are errors.
#include <gtest/gtest.h>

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

}  // namespace
}  // namespace pt::fw
