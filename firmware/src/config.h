// DaemonConfig: everything patterntrackd's stages read from the JSON config
// file (--config FILE). Every key is optional; unknown keys and wrong types
// are errors (ConfigError names the file and the key), so typos are caught at
// start. Each section has one table (config.cpp) of its keys: member, limits
// and help, the default being the member's initial value below. The parser and
// the checks read it, `patterntrackd --print-config-table` prints it (the
// table of firmware/README.md), and firmware/system/patterntrackd.json holds
// every key of it (both compared in the tests).
#pragma once

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "detector.h"
#include "lifter.h"
#include "links/link.h"
#include "log.h"
#include "patterntrack/wire/messages.h"
#include "slot_clock.h"
#include "surface.h"

namespace pt::fw {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CameraSourceConfig {
  std::string camera_file = "/etc/patterntrack/camera.json";  // intrinsics of the IR camera
  std::string sensor = "ov5647";  // "ov5647" (rolling shutter) or "imx296" (global, trigger)
  int width = 640;
  int height = 360;
  uint32_t exposure_us = 2000;         // manual exposure
  double analogue_gain = 4.0;          // manual gain
  uint32_t frame_duration_us = 33333;  // fixed frame duration (FrameDurationLimits)
  int timeout_ms = 1000;               // no frame for this long: restart the camera
  int buffers = 4;
  std::string sensor_mode;  // "WxH:BITS" pinned mode, "auto", "" = the sensor's default
  std::string tuning_file;  // ISP tuning: path, "default", "" = the sensor's NoIR tuning
};

struct FileSourceConfig {
  double fps = 0;  // 0: as fast as possible; > 0: pace frames in real time
  bool loop = false;
};

struct SimSourceConfig {
  std::string dir;  // capture folder written by `patterntrack simulate`
  double fps = 30;  // real-time pacing; 0: as fast as the daemon takes frames
  // Paced: stream from the superframe start of the host's first slot schedule
  // (every module of a rig starting together) instead of at once.
  bool start_with_schedule = false;
};

// Free-running emitters (docs/emitter-lock.md): the passive lock finds the
// peers' pulses and steers the camera onto them instead of the slot clock.
struct EmitterLockConfig {
  std::string emitters = "controlled";  // "controlled" (slot clock) or "free-running"
  double line_us = 31.75;               // sensor line time (rolling shutter), us
  double sensor_rows_per_row = 0;       // sensor rows per stream row; 0: mode rows / height
  uint32_t max_frame_us = 100000;       // longest frame the lock may ask for
  uint32_t sweep_exposure_us = 1500;    // global shutter: exposure while sweeping
  double emitter_hz = 60;               // nominal emitter cycle of the phones
  double target_row = -1;               // rolling: row that catches the pulse; -1: middle
  bool free_running() const { return emitters == "free-running"; }
};

struct DaemonConfig {
  uint64_t module_id = 0;  // 0: derived from the SoC serial (or machine id)
  LogLevel log_level = LogLevel::kInfo;
  CameraSourceConfig camera;
  FileSourceConfig file;
  SimSourceConfig sim;
  std::string dark_frame;  // PNG taken with no peer emitting, subtracted before detection
  DetectorParams detector;
  LifterParams lifter;
  std::optional<Plane> plane;  // fixed surface until the host sends one
  LinkParams link;
  SlotClockConfig slot;
  EmitterLockConfig lock;
  std::string key_file;      // 32-byte pairing key (raw or 64 hex chars); "" = not paired
  std::string counter_file;  // last accepted auth counter, kept across restarts
  int status_period_ms = 1000;
  int max_dots = static_cast<int>(wire::kMaxDots);  // per frame on the wire
};

DaemonConfig load_config(const std::string& path);
DaemonConfig parse_config_text(const std::string& text, const std::string& origin);

// One key of the config file, as the tables define it.
struct ConfigKey {
  std::string key;           // dotted: "detector.threshold_sigma"
  std::string default_text;  // JSON of the default ("6", "\"info\"", "none")
  std::string limits;        // "0.5 .. 100", "ov5647 | imx296", "" for free text
  std::string help;
};
std::vector<ConfigKey> config_keys();  // every key, in table order
// The keys as a Markdown table (| Key | Default | Limits | Meaning |).
std::string config_table_markdown();

// The detector section's limits applied to parameters from anywhere (the
// config file, a host Config); false with *error naming the key.
bool check_detector_params(const DetectorParams& params, std::string* error);

}  // namespace pt::fw
