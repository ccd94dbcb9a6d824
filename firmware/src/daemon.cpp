#include "daemon.h"

#include <time.h>

#include <cmath>
#include <cstdio>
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
#include "sources/emission_scene_source.h"
#include "sources/file_source.h"
#ifdef PT_HAVE_LIBCAMERA
#include "sources/libcamera_source.h"
#endif
#ifdef PT_HAVE_GPIOD
#include "gpio_trigger.h"
#endif

namespace pt::fw {
namespace {

constexpr uint8_t kFwMajor = 0, kFwMinor = 1, kFwPatch = 0;
// Bad-frame log: the first few of every interval in full, then counts.
constexpr int kBadFrameBurst = 20;
constexpr int64_t kBadFrameIntervalNs = 10'000'000'000LL;
constexpr int64_t kSecondNs = 1'000'000'000LL;

std::unique_ptr<FrameEncoder> make_encoder(const LinkSpec& spec, const LinkParams& params) {
  switch (spec.kind) {
    case LinkKind::kJsonl:
      return make_jsonl_encoder();
    case LinkKind::kUdp:
      return make_wire_encoder(WireFraming::kDatagram, 0);
    case LinkKind::kSerial:
      return make_wire_encoder(WireFraming::kStream, 0);
    case LinkKind::kHid:
      return make_wire_encoder(WireFraming::kHid, params.hid_report_bytes);
  }
  throw StartError(2, "unknown link kind");
}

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
    case SourceSpec::Kind::kEmissions:
      return std::make_unique<EmissionSceneSource>(spec.arg);  // ends as its manifest says
    case SourceSpec::Kind::kLibcamera:
#ifdef PT_HAVE_LIBCAMERA
      return make_libcamera_source(spec.arg, cfg.camera, cfg.slot);
#else
      throw SourceError("this patterntrackd was built without libcamera; use file: or sim");
#endif
  }
  throw SourceError("unknown source");
}

wire::DeviceInfo device_info(const CameraModel& cam, const DaemonConfig& cfg, int max_dots) {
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
  d.max_dots = static_cast<uint16_t>(max_dots);
  return d;
}

}  // namespace

std::string usage() {
  return "usage: patterntrackd --source file:DIR|sim[:DIR]|emissions:DIR|libcamera[:ID]\n"
         "                     --link udp://HOST:PORT|serial:DEV|hid:DEV|jsonl:PATH|-\n"
         "                     [--config FILE] [--once] [--reset-auth-counter]\n"
         "       patterntrackd --print-config-table\n";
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
    } else if (a == "--reset-auth-counter") {
      out->reset_auth_counter = true;
    } else if (a == "--print-config-table") {
      out->print_config_table = true;
      return true;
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
  if (opt.print_config_table) {
    std::fputs(config_table_markdown().c_str(), stdout);
    return 0;
  }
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
  try {
    Daemon daemon(opt, std::move(cfg));
    return daemon.run(stop);
  } catch (const StartError& e) {
    PT_ERROR(e.what());
    return e.exit_code();
  }
}

Daemon::Daemon(const DaemonOptions& opt, DaemonConfig config)
    : Daemon(opt, std::move(config), nullptr) {}

Daemon::Daemon(const DaemonOptions& opt, DaemonConfig config, std::unique_ptr<FrameSource> source,
               TriggerSink* trigger)
    : opt_(opt),
      cfg_(std::move(config)),
      bad_frame_log_("bad frames", kBadFrameBurst, kBadFrameIntervalNs) {
  if (cfg_.module_id == 0) cfg_.module_id = default_module_id();
  std::string err;
  if ((!source && !parse_source_spec(opt_.source, &source_spec_, &err)) ||
      !parse_link_spec(opt_.link, &link_spec_, &err)) {
    throw StartError(2, err);
  }

  HostControlOptions hc;
  hc.module_id = cfg_.module_id;
  if (!cfg_.key_file.empty()) {
    wire::AuthKey k;
    if (!read_key_file(cfg_.key_file, &k, &err)) throw StartError(2, err);
    hc.key = k;
  }
  hc.counter_file = cfg_.counter_file;
  hc.reset_counter = opt_.reset_auth_counter;
  hc.free_running_lock = cfg_.lock.free_running();
  settings_.detector = cfg_.detector;
  settings_.max_dots = cfg_.max_dots;
  settings_.exposure_us = cfg_.camera.exposure_us;
  settings_.analogue_gain = cfg_.camera.analogue_gain;
  settings_.status_period_ms = cfg_.status_period_ms;
  hc.settings = settings_;
  try {
    host_ = std::make_unique<HostControl>(std::move(hc));
  } catch (const AuthCounterError& e) {
    throw StartError(2, e.what());
  }

  try {
    source_ = source ? std::move(source) : make_source(source_spec_, cfg_, opt_.once);
    source_->start();
  } catch (const SourceError& e) {
    throw StartError(1, "cannot start source " + opt_.source + ": " + e.what());
  }
  if (!source_->is_camera()) folder_source_ = dynamic_cast<FileSource*>(source_.get());
  PT_INFO("source " << source_->name() << ", camera " << source_->camera().width() << "x"
                    << source_->camera().height());

  try {
    proc_ = std::make_unique<FrameProcessor>(source_->camera(), cfg_.detector, cfg_.lifter,
                                             cfg_.max_dots);
    if (!cfg_.dark_frame.empty()) {
      dark_ = read_png_mono(cfg_.dark_frame);
      proc_->detector().set_dark_frame(dark_.view());
      PT_INFO("dark frame " << cfg_.dark_frame << " subtracted from every frame");
    }
  } catch (const std::exception& e) {
    throw StartError(2, std::string("cannot set up the detector: ") + e.what());
  }

  // A link that cannot be opened now fails the start (a wrong path, a missing
  // device) instead of a run that delivers nothing; later failures reconnect.
  {
    auto probe = make_transport(link_spec_, cfg_.link.write_timeout_ms, cfg_.link.hid_report_bytes);
    if (!probe->open(&err)) throw StartError(1, "cannot open link " + opt_.link + ": " + err);
    probe->close();
  }

  link_ = std::make_unique<Link>(link_spec_, cfg_.link, make_encoder(link_spec_, cfg_.link));
  HostControl* host = host_.get();
  Link* link = link_.get();
  link_->start([host, link](const uint8_t* m, std::size_t n, int64_t rx) {
    host->on_message(*link, m, n, rx);
  });
  PT_INFO("link " << link_->name() << ", module id " << std::hex << cfg_.module_id << std::dec);
  announce();

  const int64_t exposure_ns = static_cast<int64_t>(cfg_.camera.exposure_us) * 1000;
  phase_lock_ = std::make_unique<FramePhaseLock>(cfg_.slot, exposure_ns);
#ifdef PT_HAVE_GPIOD
  if (cfg_.slot.mode == SlotMode::kTrigger) {
    try {
      trigger_ =
          std::make_unique<GpioTrigger>(cfg_.slot.gpio_chip, cfg_.slot.gpio_line, exposure_ns);
      if (cfg_.slot.schedule.valid()) trigger_->set_schedule(cfg_.slot.schedule);
    } catch (const std::exception& e) {
      throw StartError(1, std::string("cannot start the GPIO trigger: ") + e.what());
    }
  }
#else
  if (cfg_.slot.mode == SlotMode::kTrigger) {
    throw StartError(1, "slot_clock.mode \"trigger\" needs libgpiod; this build has none");
  }
#endif

  // A simulated camera is its own trigger: the lock's exposures go to its model.
  if (!trigger) trigger = dynamic_cast<TriggerSink*>(source_.get());
  if (cfg_.lock.free_running()) start_emitter_lock(trigger);
  if (cfg_.plane) host_surface_.plane = cfg_.plane;
  frame_.module_id = cfg_.module_id;
  last_status_ns_ = rate_t0_ns_ = monotonic_now_ns();
  awaiting_schedule_ = source_spec_.kind == SourceSpec::Kind::kSim && cfg_.sim.fps > 0 &&
                       cfg_.sim.start_with_schedule;
  if (awaiting_schedule_) PT_INFO("waiting for the host's slot schedule to start streaming");
}

Daemon::~Daemon() = default;

void Daemon::start_emitter_lock(TriggerSink* injected) {
  try {
    DaemonConfig c = cfg_;  // the stream's rows are the source's
    c.camera.width = source_->camera().width();
    c.camera.height = source_->camera().height();
    emitter_lock_ = std::make_unique<EmitterLockStage>(c, settings_.exposure_us);
  } catch (const std::invalid_argument& e) {
    throw StartError(2, std::string("lock: ") + e.what());
  }
  const bool camera = source_->is_camera();
  if (!emitter_lock_->rolling_shutter() && camera) {
    trigger_sink_ = injected;
#ifdef PT_HAVE_GPIOD
    if (!trigger_sink_) {
      if (cfg_.slot.gpio_line < 0) {
        throw StartError(2,
                         "lock: free-running emitters on the imx296 need the trigger line "
                         "(slot_clock.gpio_line)");
      }
      try {
        trigger_ = std::make_unique<GpioTrigger>(cfg_.slot.gpio_chip, cfg_.slot.gpio_line,
                                                 int64_t{settings_.exposure_us} * 1000);
      } catch (const std::exception& e) {
        throw StartError(1, std::string("cannot start the GPIO trigger: ") + e.what());
      }
      trigger_sink_ = trigger_.get();
    }
#endif
    if (!trigger_sink_) {
      throw StartError(1,
                       "lock: free-running emitters on the imx296 need libgpiod for the "
                       "trigger; this build has none");
    }
    fire_start_triggers();
  }
  PT_INFO("free-running emitters: passive lock on, "
          << (!camera                            ? "labels only (the source cannot be steered)"
              : emitter_lock_->rolling_shutter() ? "steering frame durations"
                                                 : "steering trigger times"));
}

void Daemon::fire_start_triggers() {
  if (!trigger_sink_) return;
  for (const LockSteering& t : emitter_lock_->start_triggers(monotonic_now_ns() + kSecondNs / 20))
    trigger_sink_->fire_at(t.trigger_ns, t.trigger_exposure_ns);
}

void Daemon::restart_emitter_lock(uint32_t exposure_us) {
  emitter_lock_->restart(exposure_us);
  fire_start_triggers();
}

int64_t Daemon::steer_emitter_lock(const SourceFrame& f) {
  const LockSteering s = emitter_lock_->on_frame(f, &frame_);
  if (!source_->is_camera()) return 0;
  if (trigger_sink_ && s.trigger_ns > 0)
    trigger_sink_->fire_at(s.trigger_ns, s.trigger_exposure_ns);
  return s.frame_duration_ns;
}

void Daemon::announce() {
  std::string err;
  const wire::DeviceInfo info = device_info(source_->camera(), cfg_, settings_.max_dots);
  if (!link_->send_message(cfg_.module_id, info, &err)) PT_WARN(err);
}

int Daemon::run(const std::atomic<bool>& stop) {
  bool ended = false;  // the source ended (or --once took its frame): a finite run
  while (!stop.load()) {
    apply(host_->take());
    const int64_t now = monotonic_now_ns();
    host_->poll(now);
    bad_frame_log_.poll(now);
    if (awaiting_schedule_) {
      if (now - last_status_ns_ >= kSecondNs) {  // no status before streaming: announce
        last_status_ns_ = now;
        announce();
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
      continue;
    }
    SourceFrame f;
    std::string err;
    const NextStatus st = source_->next(&f, cfg_.camera.timeout_ms, &err);
    if (st == NextStatus::kEnd) {
      ended = true;
      break;
    }
    if (st == NextStatus::kBadFrame) {
      on_bad_frame(err, monotonic_now_ns());
      if (unreadable_) break;
      continue;
    }
    if (st == NextStatus::kTimeout) {
      on_timeout(stop);
      continue;
    }
    on_frame(f);
    on_tick(monotonic_now_ns());
    if (opt_.once && source_->is_camera()) {
      ended = true;
      break;
    }
  }
  return finish(ended || unreadable_);
}

void Daemon::apply(HostChanges ch) {
  if (ch.surface) {
    host_surface_ = *ch.surface;
    PT_INFO("surface from host: " << (host_surface_.depth ? "depth grid" : "plane"));
  }
  if (ch.schedule) {
    phase_lock_->set_schedule(*ch.schedule);
#ifdef PT_HAVE_GPIOD
    if (trigger_ && !emitter_lock_) trigger_->set_schedule(*ch.schedule);  // free-running: no slots
#endif
    PT_INFO("slot schedule: slot " << ch.schedule->capture_slot << " of " << ch.schedule->slot_count
                                   << ", " << ch.schedule->slot_duration_ns << " ns");
    if (awaiting_schedule_) {
      source_->start_stream_at(ch.schedule->superframe_start_ns);
      awaiting_schedule_ = false;
    }
  }
  if (ch.settings) {
    const HostSettings& s = *ch.settings;
    if (s.exposure_us != settings_.exposure_us || s.analogue_gain != settings_.analogue_gain) {
      source_->set_exposure(s.exposure_us, s.analogue_gain);
      phase_lock_->set_exposure_ns(int64_t{s.exposure_us} * 1000);
      if (emitter_lock_) restart_emitter_lock(s.exposure_us);
    }
    try {
      proc_->detector() = Detector(s.detector);
      if (!dark_.bytes.empty()) proc_->detector().set_dark_frame(dark_.view());
    } catch (const std::exception& e) {  // checked before the ack: not expected
      PT_ERROR("host config could not be applied to the detector: " << e.what());
    }
    proc_->set_max_dots(s.max_dots);
    cfg_.status_period_ms = s.status_period_ms;
    settings_ = s;
    PT_INFO("config from host applied");
  }
  // After the settings: an exposure change restarts the lock, which drops a plan.
  if (ch.capture_plan && emitter_lock_) emitter_lock_->set_capture_plan(*ch.capture_plan);
}

void Daemon::on_bad_frame(const std::string& error, int64_t now_ns) {
  ++bad_frames_;
  ++bad_in_a_row_;
  bad_frame_log_.event("bad frame", "skipping bad frame: " + error, now_ns);
  // A folder pass of nothing but bad frames: no frame will ever be good.
  if (folder_source_ && bad_in_a_row_ >= folder_source_->frames()) unreadable_ = true;
  on_tick(now_ns);
}

void Daemon::on_timeout(const std::atomic<bool>& stop) {
  source_ok_ = false;
  PT_WARN("no frame from " << source_->name() << " for " << cfg_.camera.timeout_ms
                           << " ms; restarting the camera");
  source_->stop();
  sequence_offset_ = next_sequence_;
  if (emitter_lock_) restart_emitter_lock(settings_.exposure_us);
  for (int attempt = 0; !stop.load(); ++attempt) {
    try {
      source_->start();
      ++restarts_;
      source_ok_ = true;
      break;
    } catch (const SourceError& e) {
      if (attempt == 0) PT_ERROR("camera restart failed: " << e.what() << "; retrying");
      std::this_thread::sleep_for(std::chrono::milliseconds(1000));
    }
  }
}

void Daemon::on_frame(SourceFrame& f) {
  ++captured_;
  bad_in_a_row_ = 0;
  if (source_->is_camera() && f.row_time_ns == 0) {
    f.row_time_ns = static_cast<uint32_t>(cfg_.slot.row_time_ns);
  }
  frame_.sequence = sequence_offset_ + f.sequence;
  if (frame_.sequence > next_sequence_) lost_frames_ += frame_.sequence - next_sequence_;
  next_sequence_ = frame_.sequence + 1;
  const SlotSchedule& schedule = phase_lock_->schedule();
  frame_.slot = static_cast<uint8_t>(schedule.valid() ? schedule.capture_slot : 0);
  try {
    proc_->process(f, host_surface_, &frame_);
  } catch (const std::exception& e) {
    ++unprocessed_;
    bad_frame_log_.event("not processed", "frame " + f.name + " not processed: " + e.what(),
                         monotonic_now_ns());
    source_->release(0);
    return;
  }
  int64_t duration = 0;
  if (emitter_lock_) {
    duration = steer_emitter_lock(f);
  } else if (cfg_.slot.mode == SlotMode::kPhaseLock && source_->is_camera()) {
    if (f.control_delay_frames >= 0) phase_lock_->set_control_delay_frames(f.control_delay_frames);
    duration = phase_lock_->on_frame(f.timestamp_ns);
  }
  source_->release(duration);
  if (settings_.stream_enabled && (settings_.send_unlifted || !(frame_.flags & kFrameNoSurface))) {
    std::string err;
    if (!link_->send_frame(frame_, &err)) {
      PT_WARN("frame " << frame_.sequence << " not sent: " << err);
    } else {
      ++frames_to_link_;
    }
  }
}

void Daemon::on_tick(int64_t now) {
  if (now - rate_t0_ns_ >= kSecondNs) {
    frame_rate_ = (captured_ - rate_n0_) * 1e9 / static_cast<double>(now - rate_t0_ns_);
    rate_t0_ns_ = now;
    rate_n0_ = captured_;
  }
  if (cfg_.status_period_ms > 0 && now - last_status_ns_ >= cfg_.status_period_ms * 1'000'000LL) {
    last_status_ns_ = now;
    send_status(now);
    if (++status_count_ % 10 == 0) announce();
  }
}

void Daemon::send_status(int64_t now) {
  const LinkStats ls = link_->stats();
  wire::Status s;
  s.module_time_ns = now;
  s.frames_captured = captured_;
  s.frames_sent = static_cast<uint32_t>(ls.sent);
  s.frames_dropped = static_cast<uint32_t>(ls.dropped);
  s.auth_rejects = static_cast<uint32_t>(host_->auth_rejects());
  s.frame_rate_hz = std::round(frame_rate_ * 1000) / 1000;
  if (emitter_lock_ ? emitter_lock_->locked() : phase_lock_->locked())
    s.flags |= wire::kStatusSlotLocked;
  if (host_surface_.plane || host_surface_.depth) s.flags |= wire::kStatusSurfaceSet;
  if (!cfg_.key_file.empty()) s.flags |= wire::kStatusPaired;
  if (host_->time_synced_recently(now)) s.flags |= wire::kStatusTimeSynced;
  if (!source_ok_) s.flags |= wire::kStatusCameraError;
  std::string err;
  if (!link_->send_message(cfg_.module_id, s, &err)) PT_WARN(err);
}

int Daemon::finish(bool finite) {
  source_->stop();
  link_->stop();
  const int64_t now = monotonic_now_ns();
  host_->flush_log(now);
  bad_frame_log_.flush(now);
  const LinkStats ls = link_->stats();
  const bool losses = bad_frames_ || unprocessed_ || lost_frames_ || ls.dropped;
  PT_LOG(losses ? LogLevel::kWarn : LogLevel::kInfo,
         "stopped: " << captured_ << " frames, " << bad_frames_ << " bad, " << unprocessed_
                     << " not processed, " << lost_frames_
                     << " skipped in the sequence (lost or bad), " << frames_to_link_
                     << " frames to the link, " << ls.sent << " messages sent, " << ls.dropped
                     << " dropped, " << ls.reconnects << " reconnects, " << restarts_
                     << " camera restarts");
  if (unreadable_) {
    PT_ERROR("nothing delivered: every frame of " << source_->name() << " is bad (" << bad_in_a_row_
                                                  << " in a row, the whole folder)");
    return 1;
  }
  if (!finite) return 0;  // stopped by a signal: nothing was left undone
  if (captured_ == 0) {
    PT_ERROR("nothing delivered: no frame of " << source_->name() << " could be read ("
                                               << bad_frames_ << " bad)");
    return 1;
  }
  if (frames_to_link_ > 0 && ls.sent == 0) {
    PT_ERROR("nothing delivered: " << link_->name() << " wrote none of the " << frames_to_link_
                                   << " frames (" << ls.dropped << " messages dropped)");
    return 1;
  }
  return 0;
}

}  // namespace pt::fw
