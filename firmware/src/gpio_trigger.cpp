#include "gpio_trigger.h"

#include <gpiod.h>
#include <time.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <optional>
#include <stdexcept>

#include "log.h"
#include "monotonic_clock.h"

namespace pt::fw {
namespace {
constexpr int64_t kWakeEarlyNs = 200'000;  // schedule each edge at least this far ahead
}  // namespace

GpioTrigger::GpioTrigger(const std::string& chip, int line, int64_t exposure_ns)
    : exposure_ns_(exposure_ns) {
  chip_ = ::gpiod_chip_open_lookup(chip.c_str());
  if (!chip_) {
    throw std::runtime_error("cannot open GPIO chip '" + chip + "': " + std::strerror(errno));
  }
  line_ = ::gpiod_chip_get_line(chip_, static_cast<unsigned>(line));
  // Claimed at the idle level, so the sensor sees no edge at start.
  if (!line_ || ::gpiod_line_request_output(line_, "patterntrackd", kTriggerIdleLevel) != 0) {
    const std::string why = std::strerror(errno);
    ::gpiod_chip_close(chip_);
    throw std::runtime_error("cannot claim GPIO line " + std::to_string(line) + " on '" + chip +
                             "' as output: " + why);
  }
  gpiod_line* claimed = line_;
  write_level_ = [claimed](int level) { return ::gpiod_line_set_value(claimed, level); };
  thread_ = std::thread(&GpioTrigger::run, this);
}

GpioTrigger::GpioTrigger(LevelWriter writer, int64_t exposure_ns)
    : write_level_(std::move(writer)), exposure_ns_(exposure_ns) {
  write_level_(kTriggerIdleLevel);
  thread_ = std::thread(&GpioTrigger::run, this);
}

GpioTrigger::~GpioTrigger() {
  stop_thread();
  write_level_(kTriggerIdleLevel);  // a pulse cut short ends high
  if (line_) ::gpiod_line_release(line_);
  if (chip_) ::gpiod_chip_close(chip_);
}

void GpioTrigger::stop_thread() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void GpioTrigger::set_schedule(const SlotSchedule& schedule) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    schedule_ = schedule;
  }
  cv_.notify_all();
}

void GpioTrigger::set_exposure_ns(int64_t exposure_ns) {
  std::lock_guard<std::mutex> lock(mutex_);
  exposure_ns_ = exposure_ns;
}

void GpioTrigger::fire_at(int64_t start_ns, int64_t exposure_ns) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    queued_.push_back({start_ns, exposure_ns});
  }
  cv_.notify_all();
}

void GpioTrigger::pulse(int64_t t, int64_t exposure) {
  sleep_until_ns(t);
  if (write_level_(kTriggerExposeLevel) != 0) {
    PT_WARN("GPIO trigger: cannot set the line: " << std::strerror(errno));
    return;
  }
  sleep_until_ns(t + std::max<int64_t>(exposure - kTriggerExtraExposureNs, 1000));
  write_level_(kTriggerIdleLevel);
  ++pulses_;
}

void GpioTrigger::run() {
  for (;;) {
    SlotSchedule s;
    int64_t exposure;
    std::optional<Pulse> queued;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait_for(lock, std::chrono::milliseconds(100),
                   [&] { return stop_ || schedule_.valid() || !queued_.empty(); });
      if (stop_) return;
      if (!queued_.empty()) {
        queued = queued_.front();
        queued_.pop_front();
      } else if (!schedule_.valid()) {
        continue;
      }
      s = schedule_;
      exposure = exposure_ns_;
    }
    if (queued) {
      if (queued->start_ns < monotonic_now_ns() + kWakeEarlyNs / 4) {
        ++late_;
        continue;
      }
      pulse(queued->start_ns, queued->exposure_ns);
      continue;
    }
    pulse(next_trigger_ns(s, monotonic_now_ns() + kWakeEarlyNs, exposure), exposure);
  }
}

}  // namespace pt::fw
