#include "log.h"

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <iomanip>
#include <mutex>

#include "monotonic_clock.h"

namespace pt::fw {
namespace {
std::atomic<int> g_level{static_cast<int>(LogLevel::kInfo)};
std::mutex g_mutex;
const char* name(LogLevel level) {
  switch (level) {
    case LogLevel::kError:
      return "error";
    case LogLevel::kWarn:
      return "warning";
    case LogLevel::kInfo:
      return "info";
    case LogLevel::kDebug:
      return "debug";
  }
  return "?";
}
}  // namespace

void set_log_level(LogLevel level) { g_level = static_cast<int>(level); }
LogLevel log_level() { return static_cast<LogLevel>(g_level.load()); }

bool parse_log_level(const std::string& text, LogLevel* level) {
  if (text == "error")
    *level = LogLevel::kError;
  else if (text == "warn" || text == "warning")
    *level = LogLevel::kWarn;
  else if (text == "info")
    *level = LogLevel::kInfo;
  else if (text == "debug")
    *level = LogLevel::kDebug;
  else
    return false;
  return true;
}

void log_line(LogLevel level, const std::string& message) {
  std::lock_guard<std::mutex> lock(g_mutex);
  std::fprintf(stderr, "patterntrackd: %s: %s\n", name(level), message.c_str());
  std::fflush(stderr);
}

LogLimiter::LogLimiter(std::string label, int burst, int64_t interval_ns, Sink sink)
    : label_(std::move(label)),
      burst_(burst < 1 ? 1 : burst),
      interval_ns_(interval_ns),
      sink_(sink ? std::move(sink)
                 : Sink([](const std::string& m) { log_line(LogLevel::kWarn, m); })) {}

LogLimiter::~LogLimiter() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (window_open_) summarise(std::max(monotonic_now_ns(), window_start_ns_));
}

void LogLimiter::event(const std::string& kind, const std::string& message, int64_t now_ns) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (window_open_ && now_ns - window_start_ns_ >= interval_ns_) summarise(now_ns);
  if (!window_open_) {
    window_open_ = true;
    window_start_ns_ = now_ns;
  }
  int& n = logged_[kind];
  if (n < burst_) {
    ++n;
    sink_(message);
    return;
  }
  ++held_back_[kind];
  ++suppressed_;
}

void LogLimiter::poll(int64_t now_ns) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (window_open_ && now_ns - window_start_ns_ >= interval_ns_) summarise(now_ns);
}

void LogLimiter::flush(int64_t now_ns) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (window_open_) summarise(now_ns);
}

uint64_t LogLimiter::suppressed() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return suppressed_;
}

void LogLimiter::summarise(int64_t now_ns) {
  uint64_t total = 0;
  std::ostringstream kinds;
  for (const auto& [kind, n] : held_back_) {
    kinds << (total ? ", " : "") << kind << ": " << n;
    total += n;
  }
  if (total > 0) {
    std::ostringstream line;
    line << label_ << ": suppressed " << total << " similar message" << (total == 1 ? "" : "s")
         << " in the last " << std::fixed << std::setprecision(1)
         << static_cast<double>(now_ns - window_start_ns_) * 1e-9 << " s (" << kinds.str() << ")";
    sink_(line.str());
  }
  window_open_ = false;
  logged_.clear();
  held_back_.clear();
}

}  // namespace pt::fw
