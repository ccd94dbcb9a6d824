// AuthCounterFile: the last accepted auth counter of host -> module messages,
// kept on disk so that a signed message accepted before a restart is refused
// (auth_replay) after it.
//
// File content (text, one line):
//   <counter>              decimal u64: the last accepted counter with the current key
//   retired <key id>       written by a reset (--reset-auth-counter): every message
//                          signed with the key of that id is refused; pairing again
//                          (a new key) starts a new counter
// No file at all is a module that never accepted a change (counter 0). An empty,
// unreadable or garbled file is not read as 0: load() throws, and the daemon
// refuses to start until the operator resets it.
//
// Why a reset retires the key instead of guessing a counter: every message the
// module ever accepted was signed with the pairing key in use; once that key is
// refused, none of them can be replayed, whatever counters they carried. A guessed
// floor (say, wall-clock microseconds) would not hold on a module without a
// real-time clock or against a host whose counters ran ahead of its clock.
//
// store() is durable before it returns true: write a temporary file in the same
// folder, fsync it, rename it over the file, fsync the folder.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>

#include "patterntrack/wire/auth.h"

namespace pt::fw {

class AuthCounterError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct AuthCounterState {
  uint64_t last_counter = 0;  // last accepted counter (0: none yet)
  std::string retired_key;    // non-empty: the id of a key a reset retired
};

// A short public id of a pairing key (16 hex digits of an HMAC of a fixed
// label), so the file names the retired key without holding it.
std::string auth_key_id(const wire::AuthKey& key);

class AuthCounterFile {
 public:
  explicit AuthCounterFile(std::string path) : path_(std::move(path)) {}
  const std::string& path() const { return path_; }

  // The stored state; {0, ""} when the file does not exist. Throws
  // AuthCounterError naming the file when it exists but cannot be read or parsed.
  AuthCounterState load() const;
  // Durably replaces the file; false with *error (the old file is kept).
  bool store(uint64_t counter, std::string* error) const;
  bool store_retired(const std::string& key_id, std::string* error) const;

 private:
  bool replace(const std::string& text, std::string* error) const;
  std::string path_;
};

}  // namespace pt::fw
