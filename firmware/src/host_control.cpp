#include "host_control.h"

#include <time.h>

#include <cctype>
#include <cmath>
#include <fstream>
#include <sstream>

#include "config.h"
#include "log.h"
#include "monotonic_clock.h"
#include "patterntrack/wire/codec.h"
#include "patterntrack/wire/time_sync.h"

namespace pt::fw {
namespace {
// Refusal log: per kind, the first few of every interval in full, then counts.
constexpr int kRefusalBurst = 5;
constexpr int64_t kRefusalIntervalNs = 10'000'000'000LL;
}  // namespace

bool settings_from_host_config(const wire::Config& c, const HostSettings& current,
                               const HostSettings& startup, HostSettings* out, std::string* error) {
  HostSettings s = current;
  if (c.exposure_us || c.analog_gain > 0) {
    s.exposure_us = c.exposure_us ? c.exposure_us : startup.exposure_us;
    s.analogue_gain = c.analog_gain > 0 ? c.analog_gain : startup.analogue_gain;
  }
  DetectorParams& dp = s.detector;
  if (c.min_area_px) dp.min_area_px = c.min_area_px;
  if (c.max_area_px) dp.max_area_px = std::max<int>(c.max_area_px, dp.min_area_px);
  dp.threshold_dn = c.threshold_dn;  // 0 = automatic (threshold_sigma)
  if (!check_detector_params(dp, error)) return false;
  if (c.max_dots) s.max_dots = std::min<int>(c.max_dots, static_cast<int>(wire::kMaxDots));
  if (c.status_period_ms) s.status_period_ms = c.status_period_ms;
  s.stream_enabled = (c.flags & wire::kConfigStreamEnabled) != 0;
  s.send_unlifted = (c.flags & wire::kConfigSendUnlifted) != 0;
  *out = s;
  return true;
}

bool read_key_file(const std::string& path, wire::AuthKey* key, std::string* error) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    *error = "key file " + path + ": cannot open";
    return false;
  }
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string bytes = ss.str();
  if (bytes.size() == key->size()) {
    for (std::size_t i = 0; i < key->size(); ++i) (*key)[i] = static_cast<uint8_t>(bytes[i]);
    return true;
  }
  std::string hex;
  for (char c : bytes) {
    if (!std::isspace(static_cast<unsigned char>(c))) hex.push_back(c);
  }
  if (hex.size() != 2 * key->size() ||
      hex.find_first_not_of("0123456789abcdefABCDEF") != std::string::npos) {
    *error = "key file " + path + ": expected 32 raw bytes or 64 hex digits";
    return false;
  }
  for (std::size_t i = 0; i < key->size(); ++i) {
    (*key)[i] = static_cast<uint8_t>(std::stoi(hex.substr(2 * i, 2), nullptr, 16));
  }
  return true;
}

bool surface_from_wire(const wire::Surface& in, Surface* out, std::string* error) {
  *out = Surface{};
  if (in.kind == wire::Surface::Kind::kPlane) {
    Plane p;
    p.n = Eigen::Vector3d(in.n[0], in.n[1], in.n[2]);
    p.d = in.d;
    if (!normalise_plane(&p, error)) return false;
    out->plane = p;
    return true;
  }
  if (in.cols < 2 || in.rows < 2 ||
      in.depth_m.size() != static_cast<std::size_t>(in.cols) * in.rows) {
    *error = "depth grid size does not match its samples";
    return false;
  }
  auto map = std::make_shared<DepthMap>();
  map->width = in.cols;
  map->height = in.rows;
  // The wire carries depth in 1/4096 m steps below 16 m: kept in those steps,
  // exactly. A sample that is not a depth in that range is a hole.
  map->step_m = 1.0f / 4096;
  map->z_steps.resize(in.depth_m.size());
  for (std::size_t k = 0; k < in.depth_m.size(); ++k) {
    const float steps = in.depth_m[k] * 4096.0f;  // NaN stays NaN
    map->z_steps[k] = steps > 0 && steps < 65535.5f ? static_cast<uint16_t>(std::lround(steps)) : 0;
  }
  out->depth = std::move(map);
  return true;
}

HostControl::HostControl(HostControlOptions options)
    : opt_(std::move(options)),
      refusals_("host messages refused", kRefusalBurst, kRefusalIntervalNs),
      current_(opt_.settings) {
  if (!opt_.key) return;
  uint64_t last = 0;
  const std::string key_id = auth_key_id(*opt_.key);
  if (opt_.counter_file.empty()) {
    PT_WARN(
        "no counter_file: the auth counter is not kept, so after a restart the module "
        "would accept again a signed message it accepted before");
  } else {
    counter_file_ = std::make_unique<AuthCounterFile>(opt_.counter_file);
    AuthCounterState st;
    std::string err;
    try {
      st = counter_file_->load();
    } catch (const AuthCounterError& e) {
      if (!opt_.reset_counter) {
        throw AuthCounterError(std::string(e.what()) +
                               "; refusing to start (replay protection would be lost). Start "
                               "once with --reset-auth-counter to retire the pairing key, "
                               "then pair again");
      }
      if (!counter_file_->store_retired(key_id, &err)) {
        throw AuthCounterError("cannot reset " + opt_.counter_file + ": " + err);
      }
      PT_WARN(e.what() << "; reset: pairing key " << key_id
                       << " retired, host changes are refused until the module is paired again");
      st.retired_key = key_id;
    }
    if (!st.retired_key.empty() && st.retired_key == key_id) {
      key_retired_ = true;
      PT_WARN("pairing key " << key_id << " was retired by a counter reset: host changes are "
                             << "refused until the module is paired again");
    } else if (!st.retired_key.empty()) {
      // A new key after a reset: its counter starts over, made durable now.
      if (!counter_file_->store(0, &err)) {
        PT_WARN("counter_file: " << err << "; host changes are refused until it can be written");
      }
    } else {
      last = st.last_counter;
      if (!counter_file_->store(last, &err)) {
        PT_WARN("counter_file: " << err << "; host changes are refused until it can be written");
      }
    }
  }
  verifier_ = std::make_unique<wire::AuthVerifier>(*opt_.key, opt_.module_id, last);
}

void HostControl::refuse(const std::string& kind, const std::string& message, int64_t now_ns) {
  refusals_.event(kind, message, now_ns);
}

void HostControl::on_message(Link& link, const uint8_t* data, std::size_t size, int64_t rx_ns) {
  const wire::DecodeResult r = wire::decode(data, size);
  std::string err;
  if (!r.ok()) {
    const std::string why = wire::error_name(r.error);
    refuse("undecodable (" + why + ")", link.name() + ": undecodable host message (" + why + ")",
           rx_ns);
    return;
  }
  const wire::MsgType type = r.message.type();
  if (const auto* req = std::get_if<wire::TimeSyncRequest>(&r.message.payload)) {
    const wire::TimeSyncResponse resp = wire::answer_time_sync(*req, rx_ns, monotonic_now_ns());
    if (!link.send_message(opt_.module_id, resp, &err)) PT_WARN(err);
    std::lock_guard<std::mutex> lock(mutex_);
    last_sync_ns_ = rx_ns;
    return;
  }
  if (!wire::requires_auth(type)) return;  // Acks and module -> host types: nothing to do
  const std::string tname = wire::type_name(type);
  auto ack = [&](wire::Error code) {
    wire::Ack a;
    a.acked_type = type;
    a.code = code;
    a.ref = r.message.authenticated ? r.message.auth.counter : 0;
    if (!link.send_message(opt_.module_id, a, &err)) PT_WARN(err);
  };
  if (!verifier_) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ++refused_unverified_;
    }
    refuse(tname + ": not paired",
           "refusing " + tname + " from host: module not paired (no key_file)", rx_ns);
    ack(wire::Error::kAuthMissing);
    return;
  }
  // Verified on a copy: the counter moves on only once it is durable.
  wire::Message msg;
  wire::AuthVerifier candidate = [&] {
    std::lock_guard<std::mutex> lock(mutex_);
    return *verifier_;
  }();
  wire::Error e = candidate.verify(data, size, &msg);
  if (e != wire::Error::kOk) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      *verifier_ = candidate;  // counts the reject
    }
    const std::string why = wire::error_name(e);
    refuse(tname + ": " + why, "refusing " + tname + " from host: " + why, rx_ns);
    ack(e);
    return;
  }
  auto count_refusal = [&] {
    std::lock_guard<std::mutex> lock(mutex_);
    ++refused_unverified_;
  };
  if (key_retired_) {
    count_refusal();
    refuse(tname + ": key retired",
           "refusing " + tname + " from host: its pairing key was retired by a counter " +
               "reset; pair the module again",
           rx_ns);
    ack(wire::Error::kRejected);
    return;
  }
  if (counter_file_ && !counter_file_->store(candidate.last_counter(), &err)) {
    count_refusal();
    refuse(tname + ": counter not durable",
           "refusing " + tname + " from host: its auth counter cannot be made durable (" + err +
               "), so a replay after a restart could not be refused",
           rx_ns);
    ack(wire::Error::kRejected);
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    *verifier_ = candidate;
  }
  std::string why;
  e = queue_change(msg, &why);
  if (e != wire::Error::kOk)
    refuse(tname + ": rejected", "host " + tname + " rejected: " + why, rx_ns);
  ack(e);
}

wire::Error HostControl::queue_change(const wire::Message& msg, std::string* why) {
  if (const auto* c = std::get_if<wire::Config>(&msg.payload)) {
    HostSettings s;
    if (!settings_from_host_config(*c, current_, opt_.settings, &s, why)) {
      return wire::Error::kRejected;
    }
    current_ = s;
    std::lock_guard<std::mutex> lock(mutex_);
    pending_.settings = std::move(s);
  } else if (const auto* sf = std::get_if<wire::Surface>(&msg.payload)) {
    Surface surface;
    if (!surface_from_wire(*sf, &surface, why)) return wire::Error::kRejected;
    std::lock_guard<std::mutex> lock(mutex_);
    pending_.surface = std::move(surface);
  } else if (const auto* sch = std::get_if<wire::SlotSchedule>(&msg.payload)) {
    SlotSchedule sl;
    sl.superframe_start_ns = sch->superframe_start_ns;
    sl.slot_duration_ns = sch->slot_duration_ns;
    sl.slot_count = sch->slot_count;
    sl.capture_slot = sch->capture_slot;
    if (!sl.valid()) {
      *why = "capture slot outside the schedule, or no slot duration";
      return wire::Error::kRejected;
    }
    std::lock_guard<std::mutex> lock(mutex_);
    pending_.schedule = sl;
  } else if (const auto* plan = std::get_if<wire::CapturePlan>(&msg.payload)) {
    if (!opt_.free_running_lock) {
      *why =
          "a capture plan needs lock.emitters \"free-running\" (this module has no emitter "
          "tracks to choose from)";
      return wire::Error::kRejected;
    }
    std::lock_guard<std::mutex> lock(mutex_);
    pending_.capture_plan = *plan;
  }
  return wire::Error::kOk;
}

HostChanges HostControl::take() {
  std::lock_guard<std::mutex> lock(mutex_);
  HostChanges out = std::move(pending_);
  pending_ = HostChanges{};
  return out;
}

uint64_t HostControl::auth_rejects() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return refused_unverified_ + (verifier_ ? verifier_->rejects() : 0);
}

bool HostControl::time_synced_recently(int64_t now) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return last_sync_ns_ != 0 && now - last_sync_ns_ < 10'000'000'000LL;
}

}  // namespace pt::fw
