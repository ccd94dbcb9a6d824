#include "links/link.h"

#include <fcntl.h>
#include <poll.h>
#include <unistd.h>

#include <chrono>
#include <ctime>

#include "log.h"
#include "monotonic_clock.h"
#include "patterntrack/wire/hid.h"
#include "patterntrack/wire/stream.h"

namespace pt::fw {

struct Link::Reassembly {
  explicit Reassembly(std::size_t report) : hid(report) {}
  wire::Deframer deframer;
  wire::HidReassembler hid;
};

Link::Link(const LinkSpec& spec, const LinkParams& params, std::unique_ptr<FrameEncoder> encoder)
    : Link(make_transport(spec, params.write_timeout_ms, params.hid_report_bytes), params,
           spec.kind, std::move(encoder)) {}

Link::Link(std::unique_ptr<Transport> transport, const LinkParams& params, LinkKind kind,
           std::unique_ptr<FrameEncoder> encoder)
    : transport_(std::move(transport)),
      params_(params),
      kind_(kind),
      encoder_(std::move(encoder)),
      name_(transport_->name()),
      rx_state_(std::make_unique<Reassembly>(params.hid_report_bytes)) {
  if (params_.queue_messages < 1) params_.queue_messages = 1;
  write_through_ = transport_->write_never_blocks();
  if (::pipe2(wake_, O_NONBLOCK | O_CLOEXEC) != 0) wake_[0] = wake_[1] = -1;
}

Link::~Link() {
  stop();
  for (int fd : wake_) {
    if (fd >= 0) ::close(fd);
  }
}

void Link::start(MessageHandler handler) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (running_) return;
  handler_ = std::move(handler);
  running_ = true;
  thread_ = std::thread(&Link::run, this);
}

void Link::stop() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!running_) return;
    draining_ = true;
  }
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(1);
  {
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait_until(lock, deadline, [&] { return queue_.empty() || down_; });
    running_ = false;
  }
  if (wake_[1] >= 0) (void)!::write(wake_[1], "x", 1);
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  close_transport();
}

void Link::close_transport() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    open_ = false;
  }
  transport_->close();
}

bool Link::send_frame(const DotFrame& frame, std::string* error) {
  std::vector<Unit> units;
  if (!encoder_->encode_frame(frame, &units, error)) return false;
  push(std::move(units));
  return true;
}

bool Link::send_message(uint64_t module_id, const wire::Payload& payload, std::string* error) {
  std::vector<Unit> units;
  if (!encoder_->encode_message(module_id, payload, &units, error)) return false;
  if (!units.empty()) push(std::move(units));
  return true;
}

void Link::push(std::vector<Unit> units) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (write_through_ && open_ && !writing_ && queue_.empty() && units.size() == 1) {
      std::string err;
      if (transport_->write(units.front(), &err)) {
        ++stats_.sent;
        return;
      }
      // The I/O thread writes it again and reconnects if that fails too.
    }
    while (static_cast<int>(queue_.size()) >= params_.queue_messages) {
      queue_.pop_front();
      ++stats_.dropped;
    }
    queue_.push_back(std::move(units));
  }
  if (wake_[1] >= 0) (void)!::write(wake_[1], "x", 1);
  cv_.notify_all();
}

LinkStats Link::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return stats_;
}

void Link::receive() {
  uint8_t buf[2048];
  std::string err;
  for (;;) {
    const long n = transport_->read(buf, sizeof(buf), &err);
    if (n < 0) {
      PT_WARN(name_ << ": " << err << "; reconnecting");
      close_transport();
      return;
    }
    if (n == 0) return;
    const int64_t rx_ns = monotonic_now_ns();
    auto deliver = [&](const uint8_t* m, std::size_t size) {
      {
        std::lock_guard<std::mutex> lock(mutex_);
        ++stats_.received;
      }
      if (handler_) handler_(m, size, rx_ns);
    };
    switch (kind_) {
      case LinkKind::kUdp:
        deliver(buf, static_cast<std::size_t>(n));
        break;
      case LinkKind::kSerial:
        rx_state_->deframer.feed(buf, static_cast<std::size_t>(n), deliver);
        break;
      case LinkKind::kHid: {
        // One report per read on /dev/hidg0; collect whole reports anyway.
        rx_.insert(rx_.end(), buf, buf + n);
        const std::size_t rs = params_.hid_report_bytes;
        std::size_t used = 0;
        for (; rx_.size() - used >= rs; used += rs) {
          bool complete = false;
          std::vector<uint8_t> message;
          const wire::Error e = rx_state_->hid.feed(rx_.data() + used, rs, complete, message);
          if (e != wire::Error::kOk) {
            PT_WARN(name_ << ": bad HID report from host (" << wire::error_name(e) << ")");
          } else if (complete) {
            deliver(message.data(), message.size());
          }
        }
        rx_.erase(rx_.begin(), rx_.begin() + static_cast<std::ptrdiff_t>(used));
        break;
      }
      case LinkKind::kJsonl:
        return;
    }
  }
}

void Link::run() {
  bool was_connected = false;
  bool warned = false;
  std::string err;
  for (;;) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!running_) break;
    }
    if (!transport_->is_open()) {
      if (transport_->open(&err)) {
        rx_state_->deframer.reset();
        rx_state_->hid.reset();
        rx_.clear();
        std::lock_guard<std::mutex> lock(mutex_);
        stats_.connected = true;
        down_ = false;
        open_ = true;
        if (was_connected) ++stats_.reconnects;
        was_connected = true;
        if (warned) PT_INFO(name_ << ": connected again");
        warned = false;
      } else {
        {
          std::lock_guard<std::mutex> lock(mutex_);
          stats_.connected = false;
          down_ = true;
          // Stopping while down: what is queued cannot be sent (counted as dropped).
          if (draining_) {
            stats_.dropped += queue_.size();
            queue_.clear();
          }
        }
        cv_.notify_all();
        if (!warned)
          PT_WARN(name_ << ": " << err << "; retrying every " << params_.reconnect_ms << " ms");
        warned = true;
        std::unique_lock<std::mutex> lock(mutex_);
        cv_.wait_for(lock, std::chrono::milliseconds(params_.reconnect_ms),
                     [&] { return !running_; });
        continue;
      }
    }
    // Write everything queued.
    for (;;) {
      std::vector<Unit> msg;
      {
        std::lock_guard<std::mutex> lock(mutex_);
        if (queue_.empty()) break;
        msg = std::move(queue_.front());
        queue_.pop_front();
        writing_ = true;
      }
      bool ok = true;
      for (const Unit& u : msg) {
        err.clear();
        if (!transport_->write(u, &err)) {
          ok = false;
          break;
        }
      }
      std::lock_guard<std::mutex> lock(mutex_);
      writing_ = false;
      if (ok) {
        ++stats_.sent;
      } else {
        ++stats_.dropped;
        stats_.connected = false;
      }
      if (!ok) {
        PT_WARN(name_ << ": " << err << "; reconnecting");
        warned = true;
        open_ = false;  // mutex_ held: push() sees it before the transport closes
        transport_->close();
        break;
      }
    }
    cv_.notify_all();
    if (!transport_->is_open()) continue;
    // Wait for queued data or host data.
    pollfd fds[2];
    int nfds = 0;
    fds[nfds++] = pollfd{wake_[0], POLLIN, 0};
    const int rfd = transport_->read_fd();
    if (rfd >= 0) fds[nfds++] = pollfd{rfd, POLLIN, 0};
    const int r = ::poll(fds, static_cast<nfds_t>(nfds), 200);
    if (r > 0 && (fds[0].revents & POLLIN)) {
      char drain[64];
      while (::read(wake_[0], drain, sizeof(drain)) > 0) {
      }
    }
    if (r > 0 && nfds > 1 && (fds[1].revents & (POLLIN | POLLERR | POLLHUP))) receive();
  }
}

}  // namespace pt::fw
