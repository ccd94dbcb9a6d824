#include "host_control.h"

#include <time.h>

#include <cctype>
#include <cmath>
#include <fstream>
#include <sstream>

#include "log.h"
#include "monotonic_clock.h"
#include "patterntrack/wire/codec.h"
#include "patterntrack/wire/time_sync.h"

namespace pt::fw {
namespace {
uint64_t read_counter(const std::string& path) {
  if (path.empty()) return 0;
  std::ifstream in(path);
  uint64_t v = 0;
  if (in >> v) return v;
  return 0;
}
void write_counter(const std::string& path, uint64_t v) {
  if (path.empty()) return;
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << v << "\n";
    if (!out) {
      PT_WARN("cannot write auth counter to " << tmp);
      return;
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) PT_WARN("cannot replace " << path);
}
}  // namespace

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

HostControl::HostControl(uint64_t module_id, std::optional<wire::AuthKey> key,
                         std::string counter_file)
    : module_id_(module_id), counter_file_(std::move(counter_file)) {
  if (key) {
    verifier_ = std::make_unique<wire::AuthVerifier>(*key, module_id, read_counter(counter_file_));
  }
}

void HostControl::on_message(Link& link, const uint8_t* data, std::size_t size, int64_t rx_ns) {
  const wire::DecodeResult r = wire::decode(data, size);
  std::string err;
  if (!r.ok()) {
    PT_WARN(link.name() << ": undecodable host message (" << wire::error_name(r.error) << ")");
    return;
  }
  const wire::MsgType type = r.message.type();
  if (const auto* req = std::get_if<wire::TimeSyncRequest>(&r.message.payload)) {
    const wire::TimeSyncResponse resp = wire::answer_time_sync(*req, rx_ns, monotonic_now_ns());
    if (!link.send_message(module_id_, resp, &err)) PT_WARN(err);
    std::lock_guard<std::mutex> lock(mutex_);
    last_sync_ns_ = rx_ns;
    return;
  }
  if (!wire::requires_auth(type)) return;  // Acks and module -> host types: nothing to do
  auto ack = [&](wire::Error code) {
    wire::Ack a;
    a.acked_type = type;
    a.code = code;
    a.ref = r.message.authenticated ? r.message.auth.counter : 0;
    if (!link.send_message(module_id_, a, &err)) PT_WARN(err);
  };
  if (!verifier_) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ++unpaired_rejects_;
    }
    PT_WARN("refusing " << wire::type_name(type) << " from host: module not paired (no key_file)");
    ack(wire::Error::kAuthMissing);
    return;
  }
  wire::Message msg;
  wire::Error e;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    e = verifier_->verify(data, size, &msg);
  }
  if (e != wire::Error::kOk) {
    PT_WARN("refusing " << wire::type_name(type) << " from host: " << wire::error_name(e));
    ack(e);
    return;
  }
  write_counter(counter_file_, verifier_->last_counter());
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (const auto* c = std::get_if<wire::Config>(&msg.payload)) {
      pending_.config = *c;
    } else if (const auto* s = std::get_if<wire::Surface>(&msg.payload)) {
      Surface surface;
      if (!surface_from_wire(*s, &surface, &err)) {
        PT_WARN("host surface rejected: " << err);
        e = wire::Error::kRejected;
      } else {
        pending_.surface = std::move(surface);
      }
    } else if (const auto* sch = std::get_if<wire::SlotSchedule>(&msg.payload)) {
      SlotSchedule sl;
      sl.superframe_start_ns = sch->superframe_start_ns;
      sl.slot_duration_ns = sch->slot_duration_ns;
      sl.slot_count = sch->slot_count;
      sl.capture_slot = sch->capture_slot;
      if (!sl.valid()) {
        e = wire::Error::kRejected;
      } else {
        pending_.schedule = sl;
      }
    }
  }
  ack(e);
}

HostChanges HostControl::take() {
  std::lock_guard<std::mutex> lock(mutex_);
  HostChanges out = std::move(pending_);
  pending_ = HostChanges{};
  return out;
}

uint64_t HostControl::auth_rejects() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return unpaired_rejects_ + (verifier_ ? verifier_->rejects() : 0);
}

bool HostControl::time_synced_recently(int64_t now) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return last_sync_ns_ != 0 && now - last_sync_ns_ < 10'000'000'000LL;
}

}  // namespace pt::fw
