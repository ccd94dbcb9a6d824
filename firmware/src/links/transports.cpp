#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <poll.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

#include "links/transport.h"

namespace pt::fw {
namespace {

std::string errno_text(const std::string& what) { return what + ": " + std::strerror(errno); }

// Writes all bytes to a non-blocking fd, waiting at most timeout_ms for room.
bool write_all(int fd, const uint8_t* data, std::size_t size, int timeout_ms, std::string* error) {
  std::size_t done = 0;
  while (done < size) {
    const ssize_t n = ::write(fd, data + done, size - done);
    if (n > 0) {
      done += static_cast<std::size_t>(n);
      continue;
    }
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      pollfd p{fd, POLLOUT, 0};
      const int r = ::poll(&p, 1, timeout_ms);
      if (r == 0) {
        *error = "write timed out (host not reading)";
        return false;
      }
      if (r < 0 && errno != EINTR) {
        *error = errno_text("poll");
        return false;
      }
      if (p.revents & (POLLERR | POLLHUP)) {
        *error = "device hung up";
        return false;
      }
      continue;
    }
    *error = errno_text("write");
    return false;
  }
  return true;
}

class FdTransport : public Transport {
 public:
  ~FdTransport() override { close(); }
  bool is_open() const override { return fd_ >= 0; }
  void close() override {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }
  int read_fd() const override { return fd_; }
  long read(uint8_t* buf, std::size_t cap, std::string* error) override {
    if (fd_ < 0) return -1;
    const ssize_t n = ::read(fd_, buf, cap);
    if (n > 0) return n;
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)) return 0;
    *error = n == 0 ? std::string("end of stream (host closed)") : errno_text("read");
    return -1;
  }

 protected:
  int fd_ = -1;
};

class UdpTransport : public FdTransport {
 public:
  UdpTransport(std::string host, uint16_t port) : host_(std::move(host)), port_(port) {}
  std::string name() const override { return "udp://" + host_ + ":" + std::to_string(port_); }
  bool open(std::string* error) override {
    close();
    addrinfo hints{};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_DGRAM;
    addrinfo* res = nullptr;
    const int rc = ::getaddrinfo(host_.c_str(), std::to_string(port_).c_str(), &hints, &res);
    if (rc != 0) {
      *error = "cannot resolve " + host_ + ": " + gai_strerror(rc);
      return false;
    }
    for (addrinfo* ai = res; ai; ai = ai->ai_next) {
      const int fd = ::socket(ai->ai_family, ai->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
      if (fd < 0) continue;
      if (::connect(fd, ai->ai_addr, ai->ai_addrlen) == 0) {
        fd_ = fd;
        break;
      }
      ::close(fd);
    }
    ::freeaddrinfo(res);
    if (fd_ < 0) {
      *error = errno_text("cannot open UDP socket to " + host_);
      return false;
    }
    return true;
  }
  bool write(const std::vector<uint8_t>& unit, std::string* error) override {
    const ssize_t n = ::send(fd_, unit.data(), unit.size(), 0);
    if (n == static_cast<ssize_t>(unit.size())) return true;
    // Nobody listening (ICMP port unreachable) or a full socket buffer: the
    // datagram is lost but the socket stays usable.
    if (n < 0 && (errno == ECONNREFUSED || errno == EAGAIN || errno == EWOULDBLOCK ||
                  errno == EHOSTUNREACH || errno == ENETUNREACH)) {
      *error = errno_text("send");
      return true;
    }
    *error = n < 0 ? errno_text("send") : std::string("short datagram write");
    return false;
  }
  bool write_never_blocks() const override { return true; }
  long read(uint8_t* buf, std::size_t cap, std::string* error) override {
    const ssize_t n = ::recv(fd_, buf, cap, 0);
    if (n >= 0) return n;
    if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR || errno == ECONNREFUSED) {
      return 0;
    }
    *error = errno_text("recv");
    return -1;
  }

 private:
  std::string host_;
  uint16_t port_;
};

class SerialTransport : public FdTransport {
 public:
  SerialTransport(std::string dev, int timeout_ms) : dev_(std::move(dev)), timeout_(timeout_ms) {}
  std::string name() const override { return "serial:" + dev_; }
  bool open(std::string* error) override {
    close();
    const int fd = ::open(dev_.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
      *error = errno_text("cannot open " + dev_);
      return false;
    }
    termios t{};
    if (::tcgetattr(fd, &t) == 0) {  // a tty: raw 8N1; other nodes (pipes) pass through
      ::cfmakeraw(&t);
      t.c_cflag |= CLOCAL | CREAD;
      ::tcsetattr(fd, TCSANOW, &t);
    }
    fd_ = fd;
    return true;
  }
  bool write(const std::vector<uint8_t>& unit, std::string* error) override {
    return write_all(fd_, unit.data(), unit.size(), timeout_, error);
  }

 private:
  std::string dev_;
  int timeout_;
};

class HidTransport : public FdTransport {
 public:
  HidTransport(std::string dev, int timeout_ms, std::size_t report)
      : dev_(std::move(dev)), timeout_(timeout_ms), report_(report) {}
  std::string name() const override { return "hid:" + dev_; }
  bool open(std::string* error) override {
    close();
    const int fd = ::open(dev_.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
      *error = errno_text("cannot open " + dev_);
      return false;
    }
    fd_ = fd;
    return true;
  }
  bool write(const std::vector<uint8_t>& unit, std::string* error) override {
    if (unit.size() != report_) {
      *error = "HID unit is not one report";
      return false;
    }
    return write_all(fd_, unit.data(), unit.size(), timeout_, error);
  }

 private:
  std::string dev_;
  int timeout_;
  std::size_t report_;
};

class JsonlTransport : public Transport {
 public:
  explicit JsonlTransport(std::string path) : path_(std::move(path)) {}
  ~JsonlTransport() override { close(); }
  std::string name() const override { return "jsonl:" + path_; }
  bool open(std::string* error) override {
    close();
    if (path_ == "-") {
      file_ = stdout;
      return true;
    }
    // Truncate on the first open, append after a reconnect.
    file_ = std::fopen(path_.c_str(), opened_before_ ? "a" : "w");
    if (!file_) {
      *error = errno_text("cannot open " + path_);
      return false;
    }
    opened_before_ = true;
    return true;
  }
  bool is_open() const override { return file_ != nullptr; }
  void close() override {
    if (file_ && file_ != stdout) std::fclose(file_);
    file_ = nullptr;
  }
  bool write(const std::vector<uint8_t>& unit, std::string* error) override {
    if (std::fwrite(unit.data(), 1, unit.size(), file_) != unit.size() || std::fflush(file_) != 0) {
      *error = errno_text("write " + path_);
      return false;
    }
    return true;
  }

 private:
  std::string path_;
  std::FILE* file_ = nullptr;
  bool opened_before_ = false;
};

}  // namespace

bool parse_link_spec(const std::string& text, LinkSpec* spec, std::string* error) {
  auto after = [&](const std::string& prefix) { return text.substr(prefix.size()); };
  if (text == "-") {
    *spec = LinkSpec{LinkKind::kJsonl, "-", "", 0};
    return true;
  }
  if (text.rfind("jsonl:", 0) == 0) {
    spec->kind = LinkKind::kJsonl;
    spec->target = after("jsonl:");
  } else if (text.rfind("serial:", 0) == 0) {
    spec->kind = LinkKind::kSerial;
    spec->target = after("serial:");
  } else if (text.rfind("hid:", 0) == 0) {
    spec->kind = LinkKind::kHid;
    spec->target = after("hid:");
  } else if (text.rfind("udp://", 0) == 0) {
    spec->kind = LinkKind::kUdp;
    spec->target = after("udp://");
    std::string hp = spec->target;
    std::string host, port;
    if (!hp.empty() && hp[0] == '[') {  // [v6addr]:port
      const auto close = hp.find(']');
      if (close == std::string::npos || close + 1 >= hp.size() || hp[close + 1] != ':') {
        *error = "link " + text + ": expected udp://[ADDR]:PORT";
        return false;
      }
      host = hp.substr(1, close - 1);
      port = hp.substr(close + 2);
    } else {
      const auto colon = hp.rfind(':');
      if (colon == std::string::npos) {
        *error = "link " + text + ": expected udp://HOST:PORT";
        return false;
      }
      host = hp.substr(0, colon);
      port = hp.substr(colon + 1);
    }
    char* end = nullptr;
    const long p = std::strtol(port.c_str(), &end, 10);
    if (host.empty() || port.empty() || *end != '\0' || p < 1 || p > 65535) {
      *error = "link " + text + ": bad host or port (1..65535)";
      return false;
    }
    spec->host = host;
    spec->port = static_cast<uint16_t>(p);
  } else {
    *error = "unknown link '" + text + "' (udp://HOST:PORT, serial:DEV, hid:DEV, jsonl:PATH, -)";
    return false;
  }
  if (spec->target.empty()) {
    *error = "link " + text + ": missing device or path";
    return false;
  }
  return true;
}

std::unique_ptr<Transport> make_transport(const LinkSpec& spec, int write_timeout_ms,
                                          std::size_t hid_report_bytes) {
  switch (spec.kind) {
    case LinkKind::kUdp:
      return std::make_unique<UdpTransport>(spec.host, spec.port);
    case LinkKind::kSerial:
      return std::make_unique<SerialTransport>(spec.target, write_timeout_ms);
    case LinkKind::kHid:
      return std::make_unique<HidTransport>(spec.target, write_timeout_ms, hid_report_bytes);
    case LinkKind::kJsonl:
      return std::make_unique<JsonlTransport>(spec.target);
  }
  return nullptr;
}

}  // namespace pt::fw
