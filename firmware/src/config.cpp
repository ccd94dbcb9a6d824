#include "config.h"

#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

namespace pt::fw {
namespace {

using nlohmann::json;

// Reads one JSON object, checking types and rejecting keys nobody reads.
class Section {
 public:
  Section(const json& j, std::string where, std::string origin)
      : j_(j), where_(std::move(where)), origin_(std::move(origin)) {
    if (!j_.is_object()) fail(where_, "must be an object");
  }
  // Call after reading: rejects keys nobody read.
  void done() const {
    for (auto it = j_.begin(); it != j_.end(); ++it) {
      if (!seen_.count(it.key())) fail(key(it.key()), "unknown key");
    }
  }
  [[noreturn]] void fail(const std::string& k, const std::string& what) const {
    throw ConfigError(origin_ + ": " + k + ": " + what);
  }
  std::string key(const std::string& k) const { return where_.empty() ? k : where_ + "." + k; }
  const json* get(const std::string& k) {
    seen_.insert(k);
    auto it = j_.find(k);
    return it == j_.end() ? nullptr : &*it;
  }
  template <typename T>
  void number(const std::string& k, T* out, double lo, double hi) {
    const json* v = get(k);
    if (!v) return;
    if (!v->is_number()) fail(key(k), "must be a number");
    const double d = v->get<double>();
    if (!std::isfinite(d) || d < lo || d > hi) {
      std::ostringstream ss;
      ss << "must be in " << lo << " .. " << hi;
      fail(key(k), ss.str());
    }
    if constexpr (std::is_integral_v<T>) {
      if (!v->is_number_integer()) fail(key(k), "must be an integer");
      *out = static_cast<T>(v->get<long long>());
    } else {
      *out = static_cast<T>(d);
    }
  }
  void string(const std::string& k, std::string* out) {
    const json* v = get(k);
    if (!v) return;
    if (!v->is_string()) fail(key(k), "must be a string");
    *out = v->get<std::string>();
  }
  void boolean(const std::string& k, bool* out) {
    const json* v = get(k);
    if (!v) return;
    if (!v->is_boolean()) fail(key(k), "must be true or false");
    *out = v->get<bool>();
  }
  std::optional<Section> sub(const std::string& k) {
    const json* v = get(k);
    if (!v) return std::nullopt;
    return std::make_optional<Section>(*v, key(k), origin_);
  }
  const std::string& origin() const { return origin_; }

 private:
  const json& j_;
  std::string where_;
  std::string origin_;
  std::set<std::string> seen_;
};

constexpr double kBig = 1e15;

}  // namespace

DaemonConfig parse_config_text(const std::string& text, const std::string& origin) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    throw ConfigError(origin + ": not valid JSON (" + e.what() + ")");
  }
  DaemonConfig c;
  Section top(j, "", origin);
  top.number("module_id", &c.module_id, 0, 1.8e19);
  if (const json* v = top.get("log_level")) {
    if (!v->is_string() || !parse_log_level(v->get<std::string>(), &c.log_level)) {
      top.fail("log_level", "must be \"error\", \"warn\", \"info\" or \"debug\"");
    }
  }
  top.number("status_period_ms", &c.status_period_ms, 0, 3.6e6);
  top.number("max_dots", &c.max_dots, 1, 1024);
  top.string("dark_frame", &c.dark_frame);
  top.string("key_file", &c.key_file);
  top.string("counter_file", &c.counter_file);
  if (auto s = top.sub("camera")) {
    s->string("camera_file", &c.camera.camera_file);
    s->string("sensor", &c.camera.sensor);
    if (c.camera.sensor != "ov5647" && c.camera.sensor != "imx296") {
      s->fail(s->key("sensor"), "must be \"ov5647\" or \"imx296\"");
    }
    s->number("width", &c.camera.width, 16, 4096);
    s->number("height", &c.camera.height, 16, 4096);
    s->number("exposure_us", &c.camera.exposure_us, 1, 1e6);
    s->number("analogue_gain", &c.camera.analogue_gain, 1, 64);
    s->number("frame_duration_us", &c.camera.frame_duration_us, 1000, 1e7);
    s->number("timeout_ms", &c.camera.timeout_ms, 50, 60000);
    s->number("buffers", &c.camera.buffers, 2, 64);
    s->string("sensor_mode", &c.camera.sensor_mode);
    s->string("tuning_file", &c.camera.tuning_file);
    s->done();
  }
  if (auto s = top.sub("file")) {
    s->number("fps", &c.file.fps, 0, 1000);
    s->boolean("loop", &c.file.loop);
    s->done();
  }
  if (auto s = top.sub("sim")) {
    s->string("dir", &c.sim.dir);
    s->number("fps", &c.sim.fps, 0, 1000);
    s->boolean("start_with_schedule", &c.sim.start_with_schedule);
    s->done();
  }
  if (auto s = top.sub("detector")) {
    DetectorParams& d = c.detector;
    s->number("tile_px", &d.tile_px, 8, 1024);
    s->number("smooth", &d.smooth, 0, 3);
    s->number("background_radius", &d.background_radius, 1, 15);
    s->number("background_smooth", &d.background_smooth, 0, 15);
    s->number("threshold_sigma", &d.threshold_sigma, 0.5, 100);
    s->number("threshold_dn", &d.threshold_dn, 0, 255);
    s->number("min_peak_snr", &d.min_peak_snr, 0, 1000);
    s->number("min_area_px", &d.min_area_px, 1, 1e6);
    s->number("max_area_px", &d.max_area_px, 1, 1e6);
    s->number("max_eccentricity", &d.max_eccentricity, 0.01, 1);
    s->number("noise_floor_dn", &d.noise_floor_dn, 0.01, 255);
    if (d.max_area_px < d.min_area_px) s->fail(s->key("max_area_px"), "below min_area_px");
    s->done();
  }
  if (auto s = top.sub("lifter")) {
    LifterParams& l = c.lifter;
    s->number("depth_window", &l.depth_window, 1, 8);
    s->number("min_depth_samples", &l.min_depth_samples, 3, 289);
    s->number("edge_tolerance_m", &l.edge_tolerance_m, 1e-4, 10);
    s->number("edge_tolerance_rel", &l.edge_tolerance_rel, 0, 1);
    s->number("max_range_m", &l.max_range_m, 0.01, 1000);
    if (auto p = s->sub("plane")) {
      Plane plane;
      const json* n = p->get("n");
      const json* d = p->get("d");
      if (!n || !n->is_array() || n->size() != 3 || !d || !d->is_number()) {
        p->fail(s->key("plane"), "expected {\"n\": [nx, ny, nz], \"d\": d}");
      }
      for (int i = 0; i < 3; ++i) {
        if (!(*n)[i].is_number()) p->fail(s->key("plane.n"), "must hold numbers");
        plane.n[i] = (*n)[i].get<double>();
      }
      plane.d = d->get<double>();
      std::string err;
      if (!normalise_plane(&plane, &err)) p->fail(s->key("plane"), err);
      c.plane = plane;
      p->done();
    }
    s->done();
  }
  if (auto s = top.sub("link")) {
    s->number("queue_messages", &c.link.queue_messages, 1, 1024);
    s->number("reconnect_ms", &c.link.reconnect_ms, 10, 60000);
    s->number("write_timeout_ms", &c.link.write_timeout_ms, 1, 60000);
    s->number("hid_report_bytes", &c.link.hid_report_bytes, 8, 1024);
    if (c.link.hid_report_bytes != 64 && c.link.hid_report_bytes != 1024) {
      s->fail(s->key("hid_report_bytes"), "must be 64 or 1024");
    }
    s->done();
  }
  if (auto s = top.sub("slot_clock")) {
    SlotClockConfig& sc = c.slot;
    std::string mode = "off";
    s->string("mode", &mode);
    if (mode == "off")
      sc.mode = SlotMode::kOff;
    else if (mode == "phase_lock")
      sc.mode = SlotMode::kPhaseLock;
    else if (mode == "trigger")
      sc.mode = SlotMode::kTrigger;
    else
      s->fail(s->key("mode"), "must be \"off\", \"phase_lock\" or \"trigger\"");
    double slot_us = 0, deadband_us = 150, max_step_us = 20000, min_frame_us = 16666.667,
           row_time_us = 0;
    s->number("slot_duration_us", &slot_us, 0, 1e7);
    sc.schedule.slot_duration_ns = static_cast<int64_t>(std::llround(slot_us * 1e3));
    s->number("slot_count", &sc.schedule.slot_count, 1, 16);
    s->number("capture_slot", &sc.schedule.capture_slot, 0, 15);
    s->number("superframe_start_ns", &sc.schedule.superframe_start_ns, -kBig * 1e3, kBig * 1e3);
    s->number("control_delay_frames", &sc.control_delay_frames, 0, 16);
    s->number("deadband_us", &deadband_us, 1, 1e6);
    s->number("max_step_us", &max_step_us, 100, 1e7);
    s->number("min_frame_us", &min_frame_us, 1000, 1e7);
    s->number("row_time_us", &row_time_us, 0, 1000);
    s->number("rows", &sc.rows, 0, 8192);
    double line_us = 0;
    s->number("line_us", &line_us, 0, 1000);
    sc.line_ns = static_cast<int64_t>(std::llround(line_us * 1e3));
    s->string("gpio_chip", &sc.gpio_chip);
    s->number("gpio_line", &sc.gpio_line, -1, 4096);
    sc.deadband_ns = static_cast<int64_t>(deadband_us * 1e3);
    sc.max_step_ns = static_cast<int64_t>(max_step_us * 1e3);
    sc.min_frame_ns = static_cast<int64_t>(min_frame_us * 1e3);
    sc.row_time_ns = static_cast<int64_t>(row_time_us * 1e3);
    if (sc.schedule.slot_duration_ns > 0 && !sc.schedule.valid()) {
      s->fail(s->key("capture_slot"), "must be below slot_count");
    }
    if (sc.mode == SlotMode::kTrigger && sc.gpio_line < 0) {
      s->fail(s->key("gpio_line"), "trigger mode needs the trigger GPIO line");
    }
    s->done();
  }
  top.done();
  return c;
}

DaemonConfig load_config(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigError("config " + path + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_config_text(ss.str(), "config " + path);
}

}  // namespace pt::fw
