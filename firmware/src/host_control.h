// HostControl: the host -> module messages (pt_wire), checked and queued for
// the processing thread.
//
// TimeSyncRequest is answered at once (t2 = reception, t3 = reply, module
// clock). Config, Surface, SlotSchedule and CapturePlan must carry a valid
// HMAC tag from the pairing key with a counter above the last accepted one
// (AuthVerifier).
// The new counter is made durable in counter_file (auth_counter.h) before the
// change is queued and acked: a change whose counter cannot be stored is
// refused (Ack kRejected), so a replay after a restart is always refused.
// A host Config is turned into the module settings it asks for and checked
// before it is acked. A CapturePlan is refused (kRejected, the reason logged)
// unless the module locks on to free-running emitters; nothing of it is kept
// across restarts. Every authenticated message gets an Ack (applied or why
// not). Refused and undecodable messages are logged at a bounded rate with
// counts (LogLimiter). Accepted changes wait in a mutex-protected mailbox until
// take() on the processing thread.
#pragma once

#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "auth_counter.h"
#include "detector.h"
#include "links/link.h"
#include "log.h"
#include "patterntrack/wire/auth.h"
#include "patterntrack/wire/messages.h"
#include "slot_clock.h"
#include "surface.h"

namespace pt::fw {

// The module settings a host Config changes.
struct HostSettings {
  DetectorParams detector;
  int max_dots = static_cast<int>(wire::kMaxDots);  // per frame on the wire
  uint32_t exposure_us = 2000;
  double analogue_gain = 4.0;
  int status_period_ms = 1000;
  bool stream_enabled = true;  // send dot frames at all
  bool send_unlifted = true;   // send frames that have no surface to lift on
};

// The settings a host Config asks for, from the current ones. A zero field keeps
// the current value, except: exposure 0 and gain 0 mean "automatic", which on
// this module is the start-up value (`startup`) when the other one is given;
// threshold_dn 0 is the automatic threshold (threshold_sigma); max_dots is
// capped at the wire's maximum; max_area_px is raised to min_area_px. False
// with *error when the result is outside the detector table's limits (config.h).
bool settings_from_host_config(const wire::Config& config, const HostSettings& current,
                               const HostSettings& startup, HostSettings* out, std::string* error);

struct HostChanges {
  std::optional<HostSettings> settings;
  std::optional<Surface> surface;
  std::optional<SlotSchedule> schedule;
  std::optional<wire::CapturePlan> capture_plan;  // the latest one
};

// Reads a 32-byte key: raw bytes, or 64 hex digits (whitespace ignored).
bool read_key_file(const std::string& path, wire::AuthKey* key, std::string* error);

struct HostControlOptions {
  uint64_t module_id = 0;
  std::optional<wire::AuthKey> key;  // none: the module is not paired (changes are refused)
  std::string counter_file;          // "": the counter is not kept across restarts
  // The counter file exists but cannot be read: retire the key (auth_counter.h)
  // instead of refusing to start.
  bool reset_counter = false;
  HostSettings settings;  // the start-up settings
  // lock.emitters "free-running": the passive lock runs, a CapturePlan applies.
  bool free_running_lock = false;
};

class HostControl {
 public:
  // Throws AuthCounterError when the counter file cannot be read (and no
  // reset was asked for) or a reset cannot be stored.
  explicit HostControl(HostControlOptions options);

  // Handler for Link::start: one complete message.
  void on_message(Link& link, const uint8_t* data, std::size_t size, int64_t rx_ns);
  // Logs the counts of refusals held back by the rate limit once their interval is over.
  void poll(int64_t now_ns) { refusals_.poll(now_ns); }
  void flush_log(int64_t now_ns) { refusals_.flush(now_ns); }

  HostChanges take();
  uint64_t auth_rejects() const;
  uint64_t refusals_suppressed() const { return refusals_.suppressed(); }
  bool key_retired() const { return key_retired_; }
  bool time_synced_recently(int64_t now_ns) const;

 private:
  // The change a verified message asks for: kOk and queued, or why not.
  wire::Error queue_change(const wire::Message& msg, std::string* why);
  void refuse(const std::string& kind, const std::string& message, int64_t now_ns);

  HostControlOptions opt_;
  std::unique_ptr<AuthCounterFile> counter_file_;
  std::unique_ptr<wire::AuthVerifier> verifier_;
  bool key_retired_ = false;
  LogLimiter refusals_;
  mutable std::mutex mutex_;
  HostChanges pending_;
  HostSettings current_;             // settings after the last accepted Config (I/O thread)
  uint64_t refused_unverified_ = 0;  // unpaired, retired key, counter not durable
  int64_t last_sync_ns_ = 0;
};

// Converts a wire surface (plane or depth grid) into the lifter's form.
bool surface_from_wire(const wire::Surface& in, Surface* out, std::string* error);

}  // namespace pt::fw
