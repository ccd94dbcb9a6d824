// Transport: the OS end of a link (socket, tty, HID gadget node, file).
//
// Link specs (patterntrackd --link):
//   udp://HOST:PORT  one datagram per unit to HOST:PORT; host -> module datagrams are read
//                    from the same (connected) socket
//   serial:DEV       USB CDC-ACM gadget tty (e.g. /dev/ttyGS0), raw mode, byte stream
//   hid:DEV          USB HID gadget node (e.g. /dev/hidg0): one write per report, reads
//                    return the host's output reports
//   jsonl:PATH | -   JSON lines to a file (truncated at start) or stdout ("-")
// All writes are bounded in time (write_timeout_ms): a host that stops reading
// makes writes fail, never block the daemon.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace pt::fw {

enum class LinkKind { kUdp, kSerial, kHid, kJsonl };

struct LinkSpec {
  LinkKind kind = LinkKind::kJsonl;
  std::string target;  // host:port, device path, file path or "-"
  std::string host;    // udp only
  uint16_t port = 0;   // udp only
};

// Parses a --link argument; false and *error set on a malformed spec.
bool parse_link_spec(const std::string& text, LinkSpec* spec, std::string* error);

class Transport {
 public:
  virtual ~Transport() = default;
  virtual std::string name() const = 0;
  // (Re)connects; false with *error when the peer or device is not there.
  virtual bool open(std::string* error) = 0;
  virtual bool is_open() const = 0;
  virtual void close() = 0;
  // Writes one unit completely; false with *error (the caller closes and reopens).
  virtual bool write(const std::vector<uint8_t>& unit, std::string* error) = 0;
  // True when write() returns at once whatever the host does (a datagram socket
  // drops what does not fit). The link then writes from the sender's thread.
  virtual bool write_never_blocks() const { return false; }
  // File descriptor to poll for host -> module data, or -1 when there is none.
  virtual int read_fd() const { return -1; }
  // Non-blocking read after read_fd() polled readable: bytes read, 0 if
  // nothing, -1 on an error that needs a reconnect (*error set).
  virtual long read(uint8_t* buf, std::size_t cap, std::string* error) {
    (void)buf;
    (void)cap;
    (void)error;
    return 0;
  }
};

std::unique_ptr<Transport> make_transport(const LinkSpec& spec, int write_timeout_ms,
                                          std::size_t hid_report_bytes);

}  // namespace pt::fw
