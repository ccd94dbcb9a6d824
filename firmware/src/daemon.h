// The patterntrackd event loop: command line, stage set-up, frame loop.
//
// patterntrackd --source file:DIR|sim[:DIR]|libcamera[:ID]
//               --link udp://HOST:PORT|serial:DEV|hid:DEV|jsonl:PATH|-
//               [--config FILE] [--once] [--reset-auth-counter]
// patterntrackd --print-config-table
// --once: one pass over the source (every frame of a capture folder once,
// one frame from a camera), then exit after the link has written it.
// Exit codes: 0 done; 1 could not start (source or link cannot be opened) or a
// finite run delivered nothing (every frame bad, the link wrote nothing); 2 bad
// usage, config or auth counter file (the message says why).
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "config.h"
#include "emitter_lock_stage.h"
#include "host_control.h"
#include "links/link.h"
#include "log.h"
#include "pipeline.h"
#include "slot_clock.h"
#include "sources/frame_source.h"
#include "trigger_sink.h"

namespace pt::fw {

struct DaemonOptions {
  std::string source;
  std::string link;
  std::string config;
  bool once = false;
  bool reset_auth_counter = false;  // an unreadable counter_file retires the key (auth_counter.h)
  bool print_config_table = false;  // print the config keys (Markdown) and exit
};

// Parses argv; false with *error (or *help set for --help).
bool parse_args(const std::vector<std::string>& args, DaemonOptions* out, bool* help,
                std::string* error);
std::string usage();

// Runs until the source ends (file, --once) or *stop becomes true; the exit code.
int run_daemon(const DaemonOptions& options, const std::atomic<bool>& stop);

// This module's id: the SoC serial (/proc/device-tree/serial-number or
// /proc/cpuinfo "Serial"), else a hash of /etc/machine-id, else 1.
uint64_t default_module_id();

// A stage that cannot be set up: the exit code and the message.
class StartError : public std::runtime_error {
 public:
  StartError(int exit_code, const std::string& message)
      : std::runtime_error(message), exit_code_(exit_code) {}
  int exit_code() const { return exit_code_; }

 private:
  int exit_code_;
};

class GpioTrigger;
class FileSource;

// The daemon's stages and the handlers of the loop, all on the processing
// thread: apply() host changes between frames, on_frame() for each frame,
// on_bad_frame(), on_timeout() when the camera stalls, on_tick() for the timers.
class Daemon {
 public:
  // Sets every stage up; throws StartError.
  Daemon(const DaemonOptions& options, DaemonConfig config);
  // The same with a source made elsewhere (options.source is then only its
  // name; a test's camera model) and, for a global-shutter lock, where its
  // trigger times go (else the GPIO trigger of slot_clock.gpio_chip/line).
  Daemon(const DaemonOptions& options, DaemonConfig config, std::unique_ptr<FrameSource> source,
         TriggerSink* trigger = nullptr);
  ~Daemon();
  Daemon(const Daemon&) = delete;
  Daemon& operator=(const Daemon&) = delete;

  // The loop, until the source ends or *stop; the exit code.
  int run(const std::atomic<bool>& stop);

  void apply(HostChanges changes);
  void on_frame(SourceFrame& frame);
  void on_bad_frame(const std::string& error, int64_t now_ns);
  void on_timeout(const std::atomic<bool>& stop);
  void on_tick(int64_t now_ns);

 private:
  void announce();
  void send_status(int64_t now_ns);
  void start_emitter_lock(TriggerSink* injected);
  void fire_start_triggers();  // global-shutter lock: the trigger train's first exposures
  void restart_emitter_lock(uint32_t exposure_us);
  // The lock's steering for this frame: the frame duration to request (0: none).
  int64_t steer_emitter_lock(const SourceFrame& f);
  // Stops the stages and logs the summary; the exit code (a finite run that
  // delivered nothing: 1).
  int finish(bool finite);

  DaemonOptions opt_;
  DaemonConfig cfg_;
  SourceSpec source_spec_;
  LinkSpec link_spec_;
  std::unique_ptr<FrameSource> source_;
  FileSource* folder_source_ = nullptr;  // source_ when it plays a capture folder
  std::unique_ptr<FrameProcessor> proc_;
  Image dark_;  // kept: the detector is rebuilt when the host changes its parameters
  std::unique_ptr<HostControl> host_;
  std::unique_ptr<Link> link_;
  std::unique_ptr<FramePhaseLock> phase_lock_;
#ifdef PT_HAVE_GPIOD
  std::unique_ptr<GpioTrigger> trigger_;
#endif
  std::unique_ptr<EmitterLockStage> emitter_lock_;  // lock.emitters "free-running"
  TriggerSink* trigger_sink_ = nullptr;             // global-shutter lock: its exposures
  LogLimiter bad_frame_log_;

  HostSettings settings_;
  Surface host_surface_;
  DotFrame frame_;
  // DotFrame.sequence: the source's frame counter, offset so that it keeps
  // counting up across camera restarts (a sensor starts again at 0).
  uint32_t sequence_offset_ = 0, next_sequence_ = 0;
  uint32_t captured_ = 0, bad_frames_ = 0, unprocessed_ = 0;
  uint64_t frames_to_link_ = 0;  // frames handed to the link
  uint64_t bad_in_a_row_ = 0;    // bad frames since the last good one
  uint64_t lost_frames_ = 0;     // sequence gaps: frames the source had that were not taken
  int64_t last_status_ns_ = 0;
  int64_t rate_t0_ns_ = 0;
  uint32_t rate_n0_ = 0;
  double frame_rate_ = 0;
  int restarts_ = 0;
  uint32_t status_count_ = 0;
  bool source_ok_ = true;
  bool awaiting_schedule_ = false;  // a paced sim source waiting for the host's schedule
  bool unreadable_ = false;         // a whole pass of the folder was bad frames
};

}  // namespace pt::fw
