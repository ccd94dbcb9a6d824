// Link: sends encoded frames to the host over one Transport and receives the
// host's messages, surviving the host going away.
//
// send_frame()/send_message() encode on the caller's thread and queue the
// units of one message; the queue holds at most queue_messages messages and
// drops the oldest when full (counted in stats().dropped). On a transport
// whose writes never block (UDP) a one-unit message meeting an empty queue is
// written at once on the caller's thread, which saves waking the I/O thread
// for every frame. One I/O thread writes queued messages, reads host -> module
// bytes and, on any transport error, closes and reopens the transport every
// reconnect_ms until it is back (counted in stats().reconnects). Received bytes
// are put back into whole wire messages (stream: Deframer; HID: report
// reassembly; UDP: one datagram) and handed to the message handler on the I/O
// thread together with the module clock (CLOCK_MONOTONIC, ns) at reception.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "encoder.h"
#include "links/transport.h"

namespace pt::fw {

struct LinkParams {
  int queue_messages = 8;      // bounded queue, messages
  int reconnect_ms = 500;      // retry period while the transport is down
  int write_timeout_ms = 100;  // a write that cannot proceed this long fails
  // HID gadget report size: 1024 (high speed, the Pi Zero 2 W) or 64 (full speed).
  std::size_t hid_report_bytes = 1024;
};

struct LinkStats {
  uint64_t sent = 0;        // messages written completely
  uint64_t dropped = 0;     // messages dropped (queue full or write failed)
  uint64_t reconnects = 0;  // successful reopenings after a failure
  uint64_t received = 0;    // host messages handed to the handler
  bool connected = false;
};

class Link {
 public:
  using MessageHandler = std::function<void(const uint8_t* msg, std::size_t size, int64_t rx_ns)>;

  Link(const LinkSpec& spec, const LinkParams& params, std::unique_ptr<FrameEncoder> encoder);
  // Same with an explicit transport (tests).
  Link(std::unique_ptr<Transport> transport, const LinkParams& params, LinkKind kind,
       std::unique_ptr<FrameEncoder> encoder);
  ~Link();
  Link(const Link&) = delete;
  Link& operator=(const Link&) = delete;

  void start(MessageHandler handler);
  // Writes what is queued (bounded by a second), then stops the I/O thread.
  void stop();

  // False (and *error) only when the frame cannot be encoded.
  bool send_frame(const DotFrame& frame, std::string* error);
  bool send_message(uint64_t module_id, const wire::Payload& payload, std::string* error);

  LinkStats stats() const;
  std::string name() const { return name_; }

 private:
  void push(std::vector<Unit> units);
  void run();
  void receive();
  // Closes the transport after marking it closed for push() (I/O thread only).
  void close_transport();

  std::unique_ptr<Transport> transport_;
  LinkParams params_;
  LinkKind kind_;
  std::unique_ptr<FrameEncoder> encoder_;
  std::string name_;
  MessageHandler handler_;

  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<std::vector<Unit>> queue_;
  LinkStats stats_;
  bool running_ = false;
  bool draining_ = false;
  bool down_ = false;           // the last open attempt failed
  bool open_ = false;           // the transport is open (set by the I/O thread)
  bool writing_ = false;        // the I/O thread is writing a message it took off the queue
  bool write_through_ = false;  // transport_->write_never_blocks()
  int wake_[2] = {-1, -1};      // self-pipe: wakes the I/O thread's poll()
  std::thread thread_;
  std::vector<uint8_t> rx_;
  struct Reassembly;
  std::unique_ptr<Reassembly> rx_state_;
};

}  // namespace pt::fw
