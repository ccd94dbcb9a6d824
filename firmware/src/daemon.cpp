#include "daemon.h"

#include <time.h>

#include <cmath>
#include <fstream>
#include <memory>
#include <sstream>
#include <thread>

#include "config.h"
#include "host_control.h"
#include "links/link.h"
#include "log.h"
#include "monotonic_clock.h"
#include "pipeline.h"
#include "png_io.h"
#include "slot_clock.h"
#include "sources/file_source.h"
#include "sources/frame_source.h"
#ifdef PT_HAVE_LIBCAMERA
#include "sources/libcamera_source.h"
#endif
#ifdef PT_HAVE_GPIOD
#include "gpio_trigger.h"
#endif

namespace pt::fw {
namespace {

constexpr uint8_t kFwMajor = 0, kFwMinor = 1, kFwPatch = 0;

std::unique_ptr<FrameSource> make_source(const SourceSpec& spec, const DaemonConfig& cfg,
                                         bool once) {
  switch (spec.kind) {
    case SourceSpec::Kind::kFile:
      return std::make_unique<FileSource>(spec.arg, cfg.file.fps, cfg.file.loop && !once, false);
    case SourceSpec::Kind::kSim: {
      const std::string dir = spec.arg.empty() ? cfg.sim.dir : spec.arg;
      if (dir.empty()) {
        throw SourceError(
            "sim source needs a capture folder: use sim:DIR or set sim.dir in the config "
            "(write one with `patterntrack simulate --out DIR`)");
      }
      auto sim = std::make_unique<FileSource>(dir, cfg.sim.fps, !once, true);
      sim->set_drop_after_frames(cfg.camera.buffers);  // as a camera with that many buffers
      return sim;
    }
    case SourceSpec::Kind::kLibcamera:
#ifdef PT_HAVE_LIBCAMERA
      return make_libcamera_source(spec.arg, cfg.camera, cfg.slot);
#else
      throw SourceError("this patterntrackd was built without libcamera; use file: or sim");
#endif
  }
  throw SourceError("unknown source");
}

wire::DeviceInfo device_info(const CameraModel& cam, const DaemonConfig& cfg) {
  wire::DeviceInfo d;
  d.fw_major = kFwMajor;
  d.fw_minor = kFwMinor;
  d.fw_patch = kFwPatch;
  d.camera_model = cfg.camera.sensor;
  d.width_px = static_cast<uint16_t>(cam.width());
  d.height_px = static_cast<uint16_t>(cam.height());
  d.fisheye = cam.model() == LensModel::kFisheye;
  d.fx = cam.fx();
  d.fy = cam.fy();
  d.cx = cam.cx();
  d.cy = cam.cy();
  d.dist = cam.dist();
  d.max_dots = static_cast<uint16_t>(cfg.max_dots);
  return d;
}

}  // namespace

std::string usage() {
  return "usage: patterntrackd --source file:DIR|sim[:DIR]|libcamera[:ID]\n"
         "                     --link udp://HOST:PORT|serial:DEV|hid:DEV|jsonl:PATH|-\n"
         "                     [--config FILE] [--once]\n";
}

bool parse_args(const std::vector<std::string>& args, DaemonOptions* out, bool* help,
                std::string* error) {
  *help = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&](std::string* dst) {
      if (i + 1 >= args.size()) {
        *error = a + " needs a value";
        return false;
      }
      *dst = args[++i];
      return true;
    };
    if (a == "--help" || a == "-h") {
      *help = true;
      return true;
    } else if (a == "--source") {
      if (!value(&out->source)) return false;
    } else if (a == "--link") {
      if (!value(&out->link)) return false;
    } else if (a == "--config") {
      if (!value(&out->config)) return false;
    } else if (a == "--once") {
      out->once = true;
    } else {
      *error = "unknown argument '" + a + "'";
      return false;
    }
  }
  if (out->source.empty() || out->link.empty()) {
    *error = "--source and --link are required";
    return false;
  }
  return true;
}

uint64_t default_module_id() {
  auto from_hex = [](const std::string& s, uint64_t* v) {
    std::string hex;
    for (char c : s) {
      if (std::isxdigit(static_cast<unsigned char>(c))) hex.push_back(c);
    }
    if (hex.empty()) return false;
    if (hex.size() > 16) hex = hex.substr(hex.size() - 16);
    *v = std::stoull(hex, nullptr, 16);
    return *v != 0;
  };
  uint64_t v = 0;
  {
    std::ifstream in("/proc/device-tree/serial-number");
    std::string s;
    if (std::getline(in, s, '\0') && from_hex(s, &v)) return v;
  }
  {
    std::ifstream in("/proc/cpuinfo");
    std::string line;
    while (std::getline(in, line)) {
      if (line.rfind("Serial", 0) == 0) {
        const auto colon = line.find(':');
        if (colon != std::string::npos && from_hex(line.substr(colon + 1), &v)) return v;
      }
    }
  }
  {
    std::ifstream in("/etc/machine-id");
    std::string s;
    if (std::getline(in, s)) {
      uint64_t h = 1469598103934665603ULL;  // FNV-1a
      for (char c : s) h = (h ^ static_cast<uint8_t>(c)) * 1099511628211ULL;
      if (h) return h;
    }
  }
  return 1;
}

int run_daemon(const DaemonOptions& opt, const std::atomic<bool>& stop) {
  DaemonConfig cfg;
  if (!opt.config.empty()) {
    try {
      cfg = load_config(opt.config);
    } catch (const ConfigError& e) {
      PT_ERROR(e.what());
      return 2;
    }
  }
  set_log_level(cfg.log_level);
  if (cfg.module_id == 0) cfg.module_id = default_module_id();

  SourceSpec sspec;
  LinkSpec lspec;
  std::string err;
  if (!parse_source_spec(opt.source, &sspec, &err) || !parse_link_spec(opt.link, &lspec, &err)) {
    PT_ERROR(err);
    return 2;
  }

  std::unique_ptr<FrameSource> source;
  try {
    source = make_source(sspec, cfg, opt.once);
    source->start();
  } catch (const SourceError& e) {
    PT_ERROR("cannot start source " << opt.source << ": " << e.what());
    return 1;
  }
  PT_INFO("source " << source->name() << ", camera " << source->camera().width() << "x"
                    << source->camera().height());

  std::unique_ptr<FrameProcessor> proc;
  Image dark;  // kept: the detector is rebuilt when the host changes its parameters
  try {
    proc =
        std::make_unique<FrameProcessor>(source->camera(), cfg.detector, cfg.lifter, cfg.max_dots);
    if (!cfg.dark_frame.empty()) {
      dark = read_png_mono(cfg.dark_frame);
      proc->detector().set_dark_frame(dark.view());
      PT_INFO("dark frame " << cfg.dark_frame << " subtracted from every frame");
    }
  } catch (const std::exception& e) {
    PT_ERROR("cannot set up the detector: " << e.what());
    return 2;
  }

  std::optional<wire::AuthKey> key;
  if (!cfg.key_file.empty()) {
    wire::AuthKey k;
    if (!read_key_file(cfg.key_file, &k, &err)) {
      PT_ERROR(err);
      return 2;
    }
    key = k;
  }
  HostControl host(cfg.module_id, key, cfg.counter_file);

  std::unique_ptr<FrameEncoder> encoder;
  switch (lspec.kind) {
    case LinkKind::kJsonl:
      encoder = make_jsonl_encoder();
      break;
    case LinkKind::kUdp:
      encoder = make_wire_encoder(WireFraming::kDatagram, 0);
      break;
    case LinkKind::kSerial:
      encoder = make_wire_encoder(WireFraming::kStream, 0);
      break;
    case LinkKind::kHid:
      encoder = make_wire_encoder(WireFraming::kHid, cfg.link.hid_report_bytes);
      break;
  }
  Link link(lspec, cfg.link, std::move(encoder));
  link.start([&](const uint8_t* m, std::size_t n, int64_t rx) { host.on_message(link, m, n, rx); });
  PT_INFO("link " << link.name() << ", module id " << std::hex << cfg.module_id << std::dec);
  // DeviceInfo: at start, then now and then for a host that connected late.
  auto announce = [&] {
    if (!link.send_message(cfg.module_id, device_info(source->camera(), cfg), &err)) {
      PT_WARN(err);
    }
  };
  announce();

  // Slot clock.
  const int64_t exposure_ns = static_cast<int64_t>(cfg.camera.exposure_us) * 1000;
  FramePhaseLock phase_lock(cfg.slot, exposure_ns);
#ifdef PT_HAVE_GPIOD
  std::unique_ptr<GpioTrigger> trigger;
  if (cfg.slot.mode == SlotMode::kTrigger) {
    try {
      trigger = std::make_unique<GpioTrigger>(cfg.slot.gpio_chip, cfg.slot.gpio_line, exposure_ns);
      if (cfg.slot.schedule.valid()) trigger->set_schedule(cfg.slot.schedule);
    } catch (const std::exception& e) {
      PT_ERROR("cannot start the GPIO trigger: " << e.what());
      return 1;
    }
  }
#else
  if (cfg.slot.mode == SlotMode::kTrigger) {
    PT_ERROR("slot_clock.mode \"trigger\" needs libgpiod; this build has none");
    return 1;
  }
#endif

  Surface host_surface;
  if (cfg.plane) host_surface.plane = cfg.plane;
  bool stream_enabled = true;
  bool send_unlifted = true;
  // DotFrame.sequence: the source's frame counter, offset so that it keeps
  // counting up across camera restarts (a sensor starts again at 0).
  uint32_t sequence_offset = 0, next_sequence = 0;
  uint32_t captured = 0, sent_frames = 0, bad_frames = 0;
  uint64_t lost_frames = 0;  // sequence gaps: frames the source had that were not taken
  int64_t last_status = monotonic_now_ns();
  int64_t rate_t0 = last_status;
  uint32_t rate_n0 = 0;
  double frame_rate = 0;
  int restarts = 0;
  uint32_t status_count = 0;
  bool source_ok = true;
  int exit_code = 0;
  DotFrame frame;
  frame.module_id = cfg.module_id;
  // A paced sim source may wait for the host's slot schedule to start streaming.
  bool awaiting_schedule =
      sspec.kind == SourceSpec::Kind::kSim && cfg.sim.fps > 0 && cfg.sim.start_with_schedule;
  if (awaiting_schedule) PT_INFO("waiting for the host's slot schedule to start streaming");

  while (!stop.load()) {
    // Host changes, applied between frames on this thread.
    HostChanges ch = host.take();
    if (ch.surface) {
      host_surface = *ch.surface;
      PT_INFO("surface from host: " << (host_surface.depth ? "depth grid" : "plane"));
    }
    if (ch.schedule) {
      phase_lock.set_schedule(*ch.schedule);
#ifdef PT_HAVE_GPIOD
      if (trigger) trigger->set_schedule(*ch.schedule);
#endif
      PT_INFO("slot schedule: slot " << ch.schedule->capture_slot << " of "
                                     << ch.schedule->slot_count << ", "
                                     << ch.schedule->slot_duration_ns << " ns");
      if (awaiting_schedule) {
        source->start_stream_at(ch.schedule->superframe_start_ns);
        awaiting_schedule = false;
      }
    }
    if (ch.config) {
      const wire::Config& c = *ch.config;
      if (c.exposure_us || c.analog_gain > 0) {
        source->set_exposure(c.exposure_us ? c.exposure_us : cfg.camera.exposure_us,
                             c.analog_gain > 0 ? c.analog_gain : cfg.camera.analogue_gain);
        if (c.exposure_us) phase_lock.set_exposure_ns(int64_t{c.exposure_us} * 1000);
      }
      DetectorParams dp = proc->detector().params();
      if (c.min_area_px) dp.min_area_px = c.min_area_px;
      if (c.max_area_px) dp.max_area_px = std::max<int>(c.max_area_px, dp.min_area_px);
      dp.threshold_dn = c.threshold_dn;  // 0 = automatic (threshold_sigma)
      try {
        proc->detector() = Detector(dp);
        if (!dark.bytes.empty()) proc->detector().set_dark_frame(dark.view());
      } catch (const std::exception& e) {
        PT_WARN("host config rejected: " << e.what());
      }
      if (c.max_dots) proc->set_max_dots(std::min<int>(c.max_dots, 1024));
      if (c.status_period_ms) cfg.status_period_ms = c.status_period_ms;
      stream_enabled = (c.flags & wire::kConfigStreamEnabled) != 0;
      send_unlifted = (c.flags & wire::kConfigSendUnlifted) != 0;
      PT_INFO("config from host applied");
    }

    if (awaiting_schedule) {
      const int64_t now = monotonic_now_ns();
      if (now - last_status >= 1'000'000'000LL) {  // no status before streaming: announce
        last_status = now;
        announce();
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
      continue;
    }
    SourceFrame f;
    err.clear();
    const NextStatus st = source->next(&f, cfg.camera.timeout_ms, &err);
    if (st == NextStatus::kEnd) break;
    if (st == NextStatus::kBadFrame) {
      ++bad_frames;
      PT_WARN("skipping bad frame: " << err);
      continue;
    }
    if (st == NextStatus::kTimeout) {
      source_ok = false;
      PT_WARN("no frame from " << source->name() << " for " << cfg.camera.timeout_ms
                               << " ms; restarting the camera");
      source->stop();
      sequence_offset = next_sequence;
      for (int attempt = 0; !stop.load(); ++attempt) {
        try {
          source->start();
          ++restarts;
          source_ok = true;
          break;
        } catch (const SourceError& e) {
          if (attempt == 0) PT_ERROR("camera restart failed: " << e.what() << "; retrying");
          std::this_thread::sleep_for(std::chrono::milliseconds(1000));
        }
      }
      continue;
    }
    ++captured;
    if (source->is_camera() && f.row_time_ns == 0) {
      f.row_time_ns = static_cast<uint32_t>(cfg.slot.row_time_ns);
    }
    frame.sequence = sequence_offset + f.sequence;
    if (frame.sequence > next_sequence) lost_frames += frame.sequence - next_sequence;
    next_sequence = frame.sequence + 1;
    frame.slot = static_cast<uint8_t>(
        phase_lock.schedule().valid() ? phase_lock.schedule().capture_slot : 0);
    try {
      proc->process(f, host_surface, &frame);
    } catch (const std::exception& e) {
      PT_WARN("frame " << f.name << " not processed: " << e.what());
      source->release(0);
      continue;
    }
    int64_t duration = 0;
    if (cfg.slot.mode == SlotMode::kPhaseLock && source->is_camera()) {
      if (f.control_delay_frames >= 0) phase_lock.set_control_delay_frames(f.control_delay_frames);
      duration = phase_lock.on_frame(f.timestamp_ns);
    }
    source->release(duration);
    if (stream_enabled && (send_unlifted || !(frame.flags & kFrameNoSurface))) {
      if (!link.send_frame(frame, &err)) {
        PT_WARN("frame " << frame.sequence << " not sent: " << err);
      } else {
        ++sent_frames;
      }
    }
    const int64_t now = monotonic_now_ns();
    if (now - rate_t0 >= 1'000'000'000LL) {
      frame_rate = (captured - rate_n0) * 1e9 / static_cast<double>(now - rate_t0);
      rate_t0 = now;
      rate_n0 = captured;
    }
    if (cfg.status_period_ms > 0 && now - last_status >= cfg.status_period_ms * 1'000'000LL) {
      last_status = now;
      const LinkStats ls = link.stats();
      wire::Status s;
      s.module_time_ns = now;
      s.frames_captured = captured;
      s.frames_sent = static_cast<uint32_t>(ls.sent);
      s.frames_dropped = static_cast<uint32_t>(ls.dropped);
      s.auth_rejects = static_cast<uint32_t>(host.auth_rejects());
      s.frame_rate_hz = std::round(frame_rate * 1000) / 1000;
      if (phase_lock.locked()) s.flags |= wire::kStatusSlotLocked;
      if (host_surface.plane || host_surface.depth) s.flags |= wire::kStatusSurfaceSet;
      if (key) s.flags |= wire::kStatusPaired;
      if (host.time_synced_recently(now)) s.flags |= wire::kStatusTimeSynced;
      if (!source_ok) s.flags |= wire::kStatusCameraError;
      if (!link.send_message(cfg.module_id, s, &err)) PT_WARN(err);
      if (++status_count % 10 == 0) announce();
    }
    if (opt.once && source->is_camera()) break;
  }
  source->stop();
  link.stop();
  const LinkStats ls = link.stats();
  PT_INFO("stopped: " << captured << " frames, " << bad_frames << " bad, " << lost_frames
                      << " skipped in the sequence (lost or bad), " << ls.sent << " messages sent, "
                      << ls.dropped << " dropped, " << ls.reconnects << " reconnects, " << restarts
                      << " camera restarts");
  (void)sent_frames;
  return exit_code;
}

}  // namespace pt::fw
