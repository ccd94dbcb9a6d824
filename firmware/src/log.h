// Log: one line per event on stderr, "patterntrackd: <level>: <message>".
//
// Thread-safe. The level is set once from the config ("error", "warn",
// "info", "debug"). On the Pi the systemd journal collects stderr.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <sstream>
#include <string>

namespace pt::fw {

enum class LogLevel { kError = 0, kWarn = 1, kInfo = 2, kDebug = 3 };

void set_log_level(LogLevel level);
LogLevel log_level();
// Parses "error" | "warn" | "info" | "debug"; false on anything else.
bool parse_log_level(const std::string& text, LogLevel* level);
void log_line(LogLevel level, const std::string& message);

// LogLimiter: warnings of one family (refused host messages, bad frames) at a
// bounded rate, with counts. Events are grouped by kind (a short key such as
// "config: auth_bad_tag"); the first `burst` events of each kind in an interval
// are logged in full, the rest are counted, and when the interval is over (at
// the next event or poll()) one line says what was held back:
//   "<label>: suppressed 5994 similar messages in the last 10.0 s (undecodable: 5994)".
// Thread-safe; times are module-clock nanoseconds.
class LogLimiter {
 public:
  using Sink = std::function<void(const std::string&)>;  // default: log as a warning
  LogLimiter(std::string label, int burst, int64_t interval_ns, Sink sink = nullptr);
  ~LogLimiter();  // logs what is still held back

  void event(const std::string& kind, const std::string& message, int64_t now_ns);
  // Ends the interval if it is over: logs the summary of what it held back.
  void poll(int64_t now_ns);
  // Logs the summary of what is held back now, whether or not the interval is over.
  void flush(int64_t now_ns);
  uint64_t suppressed() const;  // events not logged in full, all intervals

 private:
  void summarise(int64_t now_ns);  // mutex_ held
  std::string label_;
  int burst_;
  int64_t interval_ns_;
  Sink sink_;
  mutable std::mutex mutex_;
  int64_t window_start_ns_ = 0;
  bool window_open_ = false;
  std::map<std::string, int> logged_;          // per kind, this interval
  std::map<std::string, uint64_t> held_back_;  // per kind, this interval
  uint64_t suppressed_ = 0;
};

}  // namespace pt::fw

#define PT_LOG(level, expr)                                                   \
  do {                                                                        \
    if (static_cast<int>(level) <= static_cast<int>(::pt::fw::log_level())) { \
      std::ostringstream pt_log_ss_;                                          \
      pt_log_ss_ << expr;                                                     \
      ::pt::fw::log_line(level, pt_log_ss_.str());                            \
    }                                                                         \
  } while (0)
#define PT_ERROR(expr) PT_LOG(::pt::fw::LogLevel::kError, expr)
#define PT_WARN(expr) PT_LOG(::pt::fw::LogLevel::kWarn, expr)
#define PT_INFO(expr) PT_LOG(::pt::fw::LogLevel::kInfo, expr)
#define PT_DEBUG(expr) PT_LOG(::pt::fw::LogLevel::kDebug, expr)
