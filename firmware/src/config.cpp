#include "config.h"

#include <cctype>
#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <utility>
#include <variant>

namespace pt::fw {
namespace {

using nlohmann::json;

// One key of a section whose values live in struct S. The default is the
// member's value in a default-constructed S. Numbers are checked against
// [lo, hi] in the file's unit; the member holds value * scale (microseconds in
// the file, nanoseconds in memory). `choices` ("a|b") limits a string.
template <typename S>
struct Field {
  using Member = std::variant<int S::*, uint32_t S::*, uint64_t S::*, int64_t S::*, double S::*,
                              bool S::*, std::string S::*>;
  const char* key;
  Member member;
  double lo;
  double hi;
  const char* help;
  double scale = 1;
  const char* choices = nullptr;
};

// A key read by hand (an enum or an object); its row documents it.
struct CustomKey {
  const char* key;
  const char* default_text;
  const char* limits;
  const char* help;
};

constexpr double kBig = 1e18;

const std::vector<Field<DaemonConfig>>& top_fields() {
  using C = DaemonConfig;
  static const std::vector<Field<C>> f = {
      {"module_id", &C::module_id, 0, 1.8e19,
       "0: from the SoC serial (`/proc/device-tree/serial-number`), else `/etc/machine-id`"},
      {"status_period_ms", &C::status_period_ms, 0, 3.6e6, "Status message period (0 = none)"},
      {"max_dots", &C::max_dots, 1, static_cast<double>(wire::kMaxDots),
       "dots per frame on the wire (the strongest are kept; `kFrameDotsTruncated`); at most "
       "the wire's maximum"},
      {"dark_frame", &C::dark_frame, 0, 0,
       "PNG taken with no peer emitting, subtracted before detection"},
      {"key_file", &C::key_file, 0, 0,
       "32-byte pairing key (raw or 64 hex digits); without it host changes are refused"},
      {"counter_file", &C::counter_file, 0, 0,
       "last accepted auth counter, made durable before a host change is acked (replay "
       "protection across restarts); unreadable: the daemon does not start (see "
       "`--reset-auth-counter`)"},
  };
  return f;
}
const CustomKey kLogLevel{"log_level", "\"info\"", "error, warn, info, debug",
                          "least severe message logged"};

const std::vector<Field<CameraSourceConfig>>& camera_fields() {
  using C = CameraSourceConfig;
  static const std::vector<Field<C>> f = {
      {"camera_file", &C::camera_file, 0, 0,
       "intrinsics (camera.json format) for the libcamera source"},
      {"sensor", &C::sensor, 0, 0, "reported in DeviceInfo; imx296 takes the GPIO trigger", 1,
       "ov5647|imx296"},
      {"width", &C::width, 16, 4096, "stream width (must match camera.json)"},
      {"height", &C::height, 16, 4096, "stream height (must match camera.json)"},
      {"exposure_us", &C::exposure_us, 1, 1e6, "manual exposure, us"},
      {"analogue_gain", &C::analogue_gain, 1, 64, "manual analogue gain"},
      {"frame_duration_us", &C::frame_duration_us, 1000, 1e7, "fixed frame duration, us"},
      {"timeout_ms", &C::timeout_ms, 50, 60000, "no frame this long: log and restart the camera"},
      {"buffers", &C::buffers, 2, 64,
       "dma-buf buffers: the frames a late daemon can still take (a 640 x 360 raw frame is "
       "288 KiB of CMA memory)"},
      {"sensor_mode", &C::sensor_mode, 0, 0,
       "sensor mode \"WxH:BITS\" pinned through SensorConfiguration; empty: the sensor's "
       "(OV5647 640x480:10, 16.0 ms shortest frame; unpinned, libcamera picks a 32.7 ms mode "
       "for 640 x 360), IMX296 1456x1088:10; \"auto\": libcamera chooses"},
      {"tuning_file", &C::tuning_file, 0, 0,
       "ISP tuning: empty: the OV5647's NoIR tuning (no IR-cut filter), else the IPA's; a "
       "path; \"default\": the IPA's choice"},
  };
  return f;
}

const std::vector<Field<FileSourceConfig>>& file_fields() {
  using C = FileSourceConfig;
  static const std::vector<Field<C>> f = {
      {"fps", &C::fps, 0, 1000, "capture-folder pacing (0 = as fast as possible)"},
      {"loop", &C::loop, 0, 0, "play the folder again and again (never with `--once`)"},
  };
  return f;
}

const std::vector<Field<SimSourceConfig>>& sim_fields() {
  using C = SimSourceConfig;
  static const std::vector<Field<C>> f = {
      {"dir", &C::dir, 0, 0, "capture folder of the `sim` source (`sim:DIR` wins)"},
      {"fps", &C::fps, 0, 1000, "real-time rate of the `sim` source (0: as fast as taken)"},
      {"start_with_schedule", &C::start_with_schedule, 0, 0,
       "paced: stream from the superframe start of the host's first slot schedule"},
  };
  return f;
}

const std::vector<Field<DetectorParams>>& detector_fields() {
  using C = DetectorParams;
  static const std::vector<Field<C>> f = {
      {"tile_px", &C::tile_px, 8, 1024, "noise-statistics tile, pixels"},
      {"smooth", &C::smooth, 0, 3, "3 binomial 3x3, 1 box 3x3, 2 box 5x5, 0 none"},
      {"background_radius", &C::background_radius, 1, 15,
       "half-size of the opening square (> dot radius), pixels"},
      {"background_smooth", &C::background_smooth, 0, 15,
       "box radius smoothing the opening (less background noise; +0.3-0.5 ms per frame here "
       "for ~+0.3 % recall at equal precision)"},
      {"threshold_sigma", &C::threshold_sigma, 0.5, 100,
       "threshold over the background in residual-noise sigmas"},
      {"threshold_dn", &C::threshold_dn, 0, 255,
       "> 0: fixed threshold over the background (8-bit DN) instead of sigmas; the host's "
       "Config sets it"},
      {"min_peak_snr", &C::min_peak_snr, 0, 1000, "extra cut on peak / noise"},
      {"min_area_px", &C::min_area_px, 1, 1e6, "smallest blob area, pixels"},
      {"max_area_px", &C::max_area_px, 1, 1e6, "largest blob area, pixels (>= min_area_px)"},
      {"max_eccentricity", &C::max_eccentricity, 0.01, 1,
       "from second moments, blobs of 6 px and more"},
      {"noise_floor_dn", &C::noise_floor_dn, 0.01, 255,
       "lower bound of the noise estimate (8-bit DN)"},
  };
  return f;
}

const std::vector<Field<LifterParams>>& lifter_fields() {
  using C = LifterParams;
  static const std::vector<Field<C>> f = {
      {"depth_window", &C::depth_window, 1, 8, "half-size of the depth window (depth pixels)"},
      {"min_depth_samples", &C::min_depth_samples, 3, 289, "fewer valid depth pixels: a hole"},
      {"edge_tolerance_m", &C::edge_tolerance_m, 1e-4, 10,
       "depth-edge test: fit residual in depth above (abs + rel x depth) / 2; abs part, m"},
      {"edge_tolerance_rel", &C::edge_tolerance_rel, 0, 1, "relative part of the edge test"},
      {"max_range_m", &C::max_range_m, 0.01, 1000, "farther intersections are rejected, m"},
  };
  return f;
}
const CustomKey kPlane{"lifter.plane", "none", "n non-zero",
                       "`{\"n\": [nx,ny,nz], \"d\": d}` fixed surface until the host sends one"};

const std::vector<Field<LinkParams>>& link_fields() {
  using C = LinkParams;
  static const std::vector<Field<C>> f = {
      {"queue_messages", &C::queue_messages, 1, 1024, "bounded queue (drop oldest), messages"},
      {"reconnect_ms", &C::reconnect_ms, 10, 60000,
       "reopen period while the device or host is away"},
      {"write_timeout_ms", &C::write_timeout_ms, 1, 60000,
       "a write blocked this long fails (host not reading)"},
      {"hid_report_bytes", &C::hid_report_bytes, 64, 1024,
       "1024 (high speed, the shipped gadget) or 64 (full speed), must match the gadget"},
  };
  return f;
}

const CustomKey kSlotMode{"slot_clock.mode", "\"off\"", "off, phase_lock, trigger",
                          "`phase_lock` (OV5647), `trigger` (IMX296 + GPIO)"};
const std::vector<Field<SlotSchedule>>& schedule_fields() {
  using C = SlotSchedule;
  static const std::vector<Field<C>> f = {
      {"slot_count", &C::slot_count, 0, static_cast<double>(wire::kMaxSlots),
       "slots per superframe, until the host sends a schedule (0: none)"},
      {"slot_duration_us", &C::slot_duration_ns, 0, 1e7, "slot length, us (0: no schedule)", 1e3},
      {"capture_slot", &C::capture_slot, 0, static_cast<double>(wire::kMaxSlots - 1),
       "the slot this module captures in (< slot_count)"},
      {"superframe_start_ns", &C::superframe_start_ns, -kBig, kBig,
       "a superframe start on the module clock, ns"},
  };
  return f;
}
const std::vector<Field<SlotClockConfig>>& slot_clock_fields() {
  using C = SlotClockConfig;
  static const std::vector<Field<C>> f = {
      {"control_delay_frames", &C::control_delay_frames, 0, 16,
       "frames until a frame-duration request takes effect, until the camera has measured it "
       "from its FrameDuration metadata (the shipped config starts at 6)"},
      {"deadband_us", &C::deadband_ns, 1, 1e6, "phase errors below this are not corrected, us",
       1e3},
      {"max_step_us", &C::max_step_ns, 100, 1e7, "largest one-shot lengthening, us", 1e3},
      {"min_frame_us", &C::min_frame_ns, 1000, 1e7,
       "shortest frame the sensor can do, us (checked at start against the mode's "
       "FrameDurationLimits)",
       1e3},
      {"row_time_us", &C::row_time_ns, 0, 1000,
       "rolling-shutter line time, us: the whole exposure window (exposure + (rows - 1) x "
       "row time) is centred in the slot and must fit in it (checked at start)",
       1e3},
      {"rows", &C::rows, 0, 8192, "rows read out (rolling shutter)"},
      {"line_us", &C::line_ns, 0, 1000,
       "frame durations are whole lines of this, us (requests rounded, remainder carried)", 1e3},
      {"gpio_chip", &C::gpio_chip, 0, 0, "trigger output chip (trigger mode)"},
      {"gpio_line", &C::gpio_line, -1, 4096, "trigger output line (trigger mode; -1 none)"},
  };
  return f;
}

const std::vector<Field<EmitterLockConfig>>& lock_fields() {
  using C = EmitterLockConfig;
  static const std::vector<Field<C>> f = {
      {"emitters", &C::emitters, 0, 0,
       "`free-running`: the phones' emitters keep their own clocks; the passive lock finds "
       "their pulses, steers the camera onto them (OV5647 frame durations, IMX296 trigger "
       "times) and labels every dot frame (wire version 2); needs `slot_clock.mode` off. "
       "`controlled`: emitters obey the host's slots",
       1, "controlled|free-running"},
      {"line_us", &C::line_us, 0.1, 1000,
       "sensor line time of the mode, us (rolling shutter; the OV5647's 640x480:10 mode: "
       "31.75)"},
      {"sensor_rows_per_row", &C::sensor_rows_per_row, 0, 64,
       "sensor rows per stream row (binning, ISP scaling); 0: the sensor mode's rows / "
       "`camera.height`"},
      {"max_frame_us", &C::max_frame_us, 1000, 1e7, "longest frame the lock may ask for, us"},
      {"sweep_exposure_us", &C::sweep_exposure_us, 10, 1e5,
       "global shutter: exposure of the sweep that finds the pulses, us"},
      {"emitter_hz", &C::emitter_hz, 1, 1000, "nominal emission cycle of the phones, Hz"},
      {"target_row", &C::target_row, -1, 8192,
       "rolling shutter: stream row whose exposure catches the chosen pulse (-1: middle)"},
  };
  return f;
}

std::string number_text(double v) {
  std::ostringstream ss;
  ss.precision(8);
  ss << v;
  return ss.str();
}

template <typename S>
std::string default_text(const Field<S>& f) {
  static const S defaults{};
  return std::visit(
      [&](auto m) -> std::string {
        using T = std::decay_t<decltype(defaults.*m)>;
        if constexpr (std::is_same_v<T, std::string>) {
          return json(defaults.*m).dump();
        } else if constexpr (std::is_same_v<T, bool>) {
          return defaults.*m ? "true" : "false";
        } else {
          return number_text(static_cast<double>(defaults.*m) / f.scale);
        }
      },
      f.member);
}

template <typename S>
std::string limits_text(const Field<S>& f) {
  if (f.choices) {
    std::string c = f.choices;
    std::string out;
    for (char ch : c) out += ch == '|' ? std::string(", ") : std::string(1, ch);
    return out;
  }
  return std::visit(
      [&](auto m) -> std::string {
        using T = std::decay_t<decltype(std::declval<S>().*m)>;
        if constexpr (std::is_same_v<T, std::string> || std::is_same_v<T, bool>) {
          return "";
        } else {
          return number_text(f.lo) + " .. " + number_text(f.hi);
        }
      },
      f.member);
}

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
  // Every field of the table into *out.
  template <typename S>
  void read(const std::vector<Field<S>>& fields, S* out) {
    for (const Field<S>& f : fields) {
      const json* v = get(f.key);
      if (!v) continue;
      std::visit([&](auto m) { read_value(f, *v, &(out->*m)); }, f.member);
    }
  }
  std::optional<Section> sub(const std::string& k) {
    const json* v = get(k);
    if (!v) return std::nullopt;
    return std::make_optional<Section>(*v, key(k), origin_);
  }

 private:
  template <typename S>
  void read_value(const Field<S>& f, const json& v, std::string* out) {
    if (!v.is_string()) fail(key(f.key), "must be a string");
    *out = v.get<std::string>();
    if (f.choices &&
        ("|" + std::string(f.choices) + "|").find("|" + *out + "|") == std::string::npos) {
      fail(key(f.key), "must be one of " + limits_text(f));
    }
  }
  template <typename S>
  void read_value(const Field<S>& f, const json& v, bool* out) {
    if (!v.is_boolean()) fail(key(f.key), "must be true or false");
    *out = v.get<bool>();
  }
  template <typename S, typename T>
  void read_value(const Field<S>& f, const json& v, T* out) {
    if (!v.is_number()) fail(key(f.key), "must be a number");
    const double d = v.get<double>();
    if (!std::isfinite(d) || d < f.lo || d > f.hi) {
      fail(key(f.key), "must be in " + number_text(f.lo) + " .. " + number_text(f.hi));
    }
    if constexpr (std::is_integral_v<T>) {
      if (f.scale != 1) {
        *out = static_cast<T>(std::llround(d * f.scale));
      } else if (!v.is_number_integer()) {
        fail(key(f.key), "must be an integer");
      } else if (v.is_number_unsigned()) {
        *out = static_cast<T>(v.get<unsigned long long>());
      } else {
        *out = static_cast<T>(v.get<long long>());
      }
    } else {
      *out = static_cast<T>(d * f.scale);
    }
  }

  const json& j_;
  std::string where_;
  std::string origin_;
  std::set<std::string> seen_;
};

template <typename S>
void add_keys(const std::string& section, const std::vector<Field<S>>& fields,
              std::vector<ConfigKey>* out) {
  for (const Field<S>& f : fields) {
    out->push_back(
        {section.empty() ? f.key : section + "." + f.key, default_text(f), limits_text(f), f.help});
  }
}
void add_key(const CustomKey& k, std::vector<ConfigKey>* out) {
  out->push_back({k.key, k.default_text, k.limits, k.help});
}

// Limits of the fields applied to a struct that did not come from a file.
template <typename S>
bool check_limits(const std::string& section, const std::vector<Field<S>>& fields, const S& s,
                  std::string* error) {
  for (const Field<S>& f : fields) {
    bool ok = true;
    std::visit(
        [&](auto m) {
          using T = std::decay_t<decltype(s.*m)>;
          if constexpr (!std::is_same_v<T, std::string> && !std::is_same_v<T, bool>) {
            const double v = static_cast<double>(s.*m) / f.scale;
            ok = std::isfinite(v) && v >= f.lo && v <= f.hi;
          }
        },
        f.member);
    if (!ok) {
      *error = section + "." + f.key + " must be in " + limits_text(f);
      return false;
    }
  }
  return true;
}

}  // namespace

std::vector<ConfigKey> config_keys() {
  std::vector<ConfigKey> k;
  add_keys("", top_fields(), &k);
  add_key(kLogLevel, &k);
  add_keys("camera", camera_fields(), &k);
  add_keys("file", file_fields(), &k);
  add_keys("sim", sim_fields(), &k);
  add_keys("detector", detector_fields(), &k);
  add_keys("lifter", lifter_fields(), &k);
  add_key(kPlane, &k);
  add_keys("link", link_fields(), &k);
  add_key(kSlotMode, &k);
  add_keys("slot_clock", schedule_fields(), &k);
  add_keys("slot_clock", slot_clock_fields(), &k);
  add_keys("lock", lock_fields(), &k);
  return k;
}

std::string config_table_markdown() {
  auto cell = [](std::string s) {
    if (s.empty()) return std::string();
    return s.front() == '"' || std::isdigit(static_cast<unsigned char>(s.front())) ||
                   s.front() == '-' || s == "true" || s == "false"
               ? "`" + s + "`"
               : s;
  };
  std::ostringstream out;
  out << "| Key | Default | Limits | Meaning |\n|---|---|---|---|\n";
  for (const ConfigKey& k : config_keys()) {
    out << "| `" << k.key << "` | " << cell(k.default_text) << " | " << k.limits << " | " << k.help
        << " |\n";
  }
  return out.str();
}

bool check_detector_params(const DetectorParams& p, std::string* error) {
  if (!check_limits("detector", detector_fields(), p, error)) return false;
  if (p.max_area_px < p.min_area_px) {
    *error = "detector.max_area_px must not be below min_area_px";
    return false;
  }
  return true;
}

DaemonConfig parse_config_text(const std::string& text, const std::string& origin) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    throw ConfigError(origin + ": not valid JSON (" + e.what() + ")");
  }
  DaemonConfig c;
  Section top(j, "", origin);
  top.read(top_fields(), &c);
  if (const json* v = top.get(kLogLevel.key)) {
    if (!v->is_string() || !parse_log_level(v->get<std::string>(), &c.log_level)) {
      top.fail(kLogLevel.key, "must be \"error\", \"warn\", \"info\" or \"debug\"");
    }
  }
  if (auto s = top.sub("camera")) {
    s->read(camera_fields(), &c.camera);
    s->done();
  }
  if (auto s = top.sub("file")) {
    s->read(file_fields(), &c.file);
    s->done();
  }
  if (auto s = top.sub("sim")) {
    s->read(sim_fields(), &c.sim);
    s->done();
  }
  if (auto s = top.sub("detector")) {
    s->read(detector_fields(), &c.detector);
    if (c.detector.max_area_px < c.detector.min_area_px) {
      s->fail(s->key("max_area_px"), "below min_area_px");
    }
    s->done();
  }
  if (auto s = top.sub("lifter")) {
    s->read(lifter_fields(), &c.lifter);
    if (auto p = s->sub("plane")) {
      Plane plane;
      const json* n = p->get("n");
      const json* d = p->get("d");
      if (!n || !n->is_array() || n->size() != 3 || !d || !d->is_number()) {
        p->fail(kPlane.key, "expected {\"n\": [nx, ny, nz], \"d\": d}");
      }
      for (int i = 0; i < 3; ++i) {
        if (!(*n)[i].is_number()) p->fail(std::string(kPlane.key) + ".n", "must hold numbers");
        plane.n[i] = (*n)[i].get<double>();
      }
      plane.d = d->get<double>();
      std::string err;
      if (!normalise_plane(&plane, &err)) p->fail(kPlane.key, err);
      c.plane = plane;
      p->done();
    }
    s->done();
  }
  if (auto s = top.sub("link")) {
    s->read(link_fields(), &c.link);
    if (c.link.hid_report_bytes != 64 && c.link.hid_report_bytes != 1024) {
      s->fail(s->key("hid_report_bytes"), "must be 64 or 1024");
    }
    s->done();
  }
  if (auto s = top.sub("slot_clock")) {
    SlotClockConfig& sc = c.slot;
    if (const json* v = s->get("mode")) {
      const std::string mode = v->is_string() ? v->get<std::string>() : "";
      if (mode == "off")
        sc.mode = SlotMode::kOff;
      else if (mode == "phase_lock")
        sc.mode = SlotMode::kPhaseLock;
      else if (mode == "trigger")
        sc.mode = SlotMode::kTrigger;
      else
        s->fail(kSlotMode.key, "must be \"off\", \"phase_lock\" or \"trigger\"");
    }
    s->read(schedule_fields(), &sc.schedule);
    s->read(slot_clock_fields(), &sc);
    if (sc.schedule.slot_duration_ns > 0 && !sc.schedule.valid()) {
      s->fail(s->key("capture_slot"), "must be below slot_count");
    }
    if (sc.mode == SlotMode::kTrigger && sc.gpio_line < 0) {
      s->fail(s->key("gpio_line"), "trigger mode needs the trigger GPIO line");
    }
    s->done();
  }
  if (auto s = top.sub("lock")) {
    s->read(lock_fields(), &c.lock);
    if (c.lock.free_running() && c.slot.mode != SlotMode::kOff) {
      s->fail(s->key("emitters"),
              "free-running emitters replace the slot clock: set slot_clock.mode \"off\"");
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
