// GpioTrigger: drives the IMX296's external trigger from a GPIO (libgpiod 1.x).
//
// The IMX296's XTR input idles high; in external-trigger mode the exposure
// starts on the falling edge and lasts as long as the line is held low. A
// thread sleeps (CLOCK_MONOTONIC, absolute) until each capture-slot exposure
// start from next_trigger_ns() and pulls the line low for exposure_ns less the
// 14.26 us the sensor adds to the pulse width (hardware/wiring.md), so a
// global-shutter exposure is centred in the peer's emitter slot every
// superframe. The line is high from the moment it is claimed until it is
// released. No schedule: no pulses. Opening a missing chip or a busy line
// throws std::runtime_error.
// Free-running emitters (passive_lock.h): fire_at() queues single exposures
// the lock planned instead; a pulse whose start has passed (or is less than
// 50 us away) when its turn comes is skipped (late_pulses()), never sent
// late. While queued pulses wait, the slot schedule sends none.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <string>
#include <thread>

#include "slot_clock.h"
#include "trigger_sink.h"

struct gpiod_chip;
struct gpiod_line;

namespace pt::fw {

// XTR levels (IMX296 data sheet: low-active trigger input).
constexpr int kTriggerIdleLevel = 1;
constexpr int kTriggerExposeLevel = 0;
// The IMX296 exposes for the low pulse's width plus this (Raspberry Pi's GS camera notes).
constexpr int64_t kTriggerExtraExposureNs = 14'260;

class GpioTrigger : public TriggerSink {
 public:
  // Sets the line to a level, 0 on success (errno set on failure).
  using LevelWriter = std::function<int(int level)>;

  GpioTrigger(const std::string& chip, int line, int64_t exposure_ns);
  // The same pulses through any level writer (a test's recorder); the
  // writer is set to the idle level at once.
  GpioTrigger(LevelWriter writer, int64_t exposure_ns);
  ~GpioTrigger();
  GpioTrigger(const GpioTrigger&) = delete;
  GpioTrigger& operator=(const GpioTrigger&) = delete;

  void set_schedule(const SlotSchedule& schedule);
  void set_exposure_ns(int64_t exposure_ns);
  void fire_at(int64_t start_ns, int64_t exposure_ns) override;
  uint64_t pulses() const { return pulses_.load(); }
  uint64_t late_pulses() const { return late_.load(); }

 private:
  struct Pulse {
    int64_t start_ns, exposure_ns;
  };
  void run();
  void stop_thread();
  void pulse(int64_t start_ns, int64_t exposure_ns);

  gpiod_chip* chip_ = nullptr;
  gpiod_line* line_ = nullptr;
  LevelWriter write_level_;
  std::mutex mutex_;
  std::condition_variable cv_;
  SlotSchedule schedule_;
  int64_t exposure_ns_;
  std::deque<Pulse> queued_;  // fire_at(), oldest first
  bool stop_ = false;
  std::atomic<uint64_t> pulses_{0};
  std::atomic<uint64_t> late_{0};
  std::thread thread_;
};

}  // namespace pt::fw
