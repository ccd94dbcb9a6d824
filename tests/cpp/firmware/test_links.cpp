// Links over real OS transports: a UDP socket, a pty (the CDC-ACM gadget's
// stand-in), a FIFO carrying HID reports, and a JSON-lines file; the host
// going away and coming back; the bounded drop-oldest queue; writing on the
// sender's thread when the transport never blocks.
#include <arpa/inet.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <pty.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>

#include "links/link.h"
#include "patterntrack/wire/codec.h"
#include "patterntrack/wire/hid.h"
#include "patterntrack/wire/stream.h"
#include "test_helpers.h"

namespace pt::fw {
namespace {

using namespace std::chrono_literals;

DotFrame make_frame(uint32_t seq, int ndots) {
  DotFrame f;
  f.module_id = 0x1234;
  f.sequence = seq;
  f.exposure_start_ns = 1'000'000'000LL + seq;
  f.width_px = 640;
  f.height_px = 360;
  for (int i = 0; i < ndots; ++i) {
    Dot d;
    d.u_px = 10.25f + i;
    d.v_px = 20.5f;
    d.point_m = {0.1f * i, 0.2f, 1.0f};
    d.intensity = 50;
    d.area_px = 5;
    d.quality = kDotLifted;
    f.dots.push_back(d);
  }
  return f;
}

bool wait_for(const std::function<bool()>& cond, std::chrono::milliseconds timeout = 3000ms) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < end) {
    if (cond()) return true;
    std::this_thread::sleep_for(5ms);
  }
  return cond();
}

int udp_listener(uint16_t* port) {
  const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  EXPECT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
  socklen_t len = sizeof(a);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  *port = ntohs(a.sin_port);
  return fd;
}

TEST(LinkSpec, ParsesAndRejects) {
  LinkSpec s;
  std::string err;
  ASSERT_TRUE(parse_link_spec("udp://192.168.7.1:5500", &s, &err));
  EXPECT_EQ(s.kind, LinkKind::kUdp);
  EXPECT_EQ(s.host, "192.168.7.1");
  EXPECT_EQ(s.port, 5500);
  ASSERT_TRUE(parse_link_spec("udp://[::1]:9", &s, &err));
  EXPECT_EQ(s.host, "::1");
  ASSERT_TRUE(parse_link_spec("serial:/dev/ttyGS0", &s, &err));
  EXPECT_EQ(s.kind, LinkKind::kSerial);
  ASSERT_TRUE(parse_link_spec("-", &s, &err));
  EXPECT_EQ(s.kind, LinkKind::kJsonl);
  for (const char* bad : {"udp://host", "udp://:5", "udp://h:70000", "tcp://x:1", "hid:", ""}) {
    EXPECT_FALSE(parse_link_spec(bad, &s, &err)) << bad;
    EXPECT_FALSE(err.empty());
  }
}

TEST(Link, UdpDeliversWireDotFramesAndSurvivesNoListener) {
  uint16_t port = 0;
  int rx = udp_listener(&port);
  LinkSpec spec;
  std::string err;
  ASSERT_TRUE(parse_link_spec("udp://127.0.0.1:" + std::to_string(port), &spec, &err));
  Link link(spec, LinkParams{}, make_wire_encoder(WireFraming::kDatagram, 0));
  link.start(nullptr);
  ASSERT_TRUE(link.send_frame(make_frame(7, 30), &err)) << err;
  pollfd p{rx, POLLIN, 0};
  ASSERT_EQ(::poll(&p, 1, 3000), 1);
  uint8_t buf[20000];
  const ssize_t n = ::recv(rx, buf, sizeof(buf), 0);
  const wire::DecodeResult r = wire::decode(buf, static_cast<std::size_t>(n));
  ASSERT_TRUE(r.ok()) << wire::error_name(r.error);
  const auto& f = std::get<DotFrame>(r.message.payload);
  EXPECT_EQ(f.sequence, 7u);
  ASSERT_EQ(f.dots.size(), 30u);
  EXPECT_NEAR(f.dots[3].u_px, 13.25, 0.01);
  // The host goes away: sends keep succeeding (datagrams are lost), nothing blocks.
  ::close(rx);
  for (uint32_t i = 0; i < 50; ++i) ASSERT_TRUE(link.send_frame(make_frame(100 + i, 5), &err));
  EXPECT_TRUE(wait_for([&] { return link.stats().sent + link.stats().dropped >= 51; }));
  // It comes back on the same port and receives again.
  rx = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(port);
  ASSERT_EQ(::bind(rx, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
  bool got = false;
  for (int i = 0; i < 50 && !got; ++i) {
    link.send_frame(make_frame(500, 1), &err);
    pollfd q{rx, POLLIN, 0};
    got = ::poll(&q, 1, 50) == 1;
  }
  EXPECT_TRUE(got);
  link.stop();
  ::close(rx);
}

TEST(Link, SerialStreamOverAPtyWithHostMessages) {
  int master = -1, slave = -1;
  char name[256];
  ASSERT_EQ(::openpty(&master, &slave, name, nullptr, nullptr), 0);
  ::close(slave);
  LinkSpec spec;
  std::string err;
  ASSERT_TRUE(parse_link_spec(std::string("serial:") + name, &spec, &err));
  Link link(spec, LinkParams{}, make_wire_encoder(WireFraming::kStream, 0));
  std::atomic<int> host_msgs{0};
  link.start([&](const uint8_t* m, std::size_t n, int64_t) {
    if (wire::decode(m, n).ok()) ++host_msgs;
  });
  // termios raw on the master side too, so bytes pass unchanged.
  termios t{};
  ::tcgetattr(master, &t);
  ::cfmakeraw(&t);
  ::tcsetattr(master, TCSANOW, &t);
  for (uint32_t i = 0; i < 5; ++i) ASSERT_TRUE(link.send_frame(make_frame(i, 20), &err));
  wire::Deframer deframer;
  std::vector<uint32_t> seqs;
  const auto end = std::chrono::steady_clock::now() + 3s;
  while (seqs.size() < 5 && std::chrono::steady_clock::now() < end) {
    pollfd p{master, POLLIN, 0};
    if (::poll(&p, 1, 100) != 1) continue;
    uint8_t buf[4096];
    const ssize_t n = ::read(master, buf, sizeof(buf));
    if (n <= 0) continue;
    deframer.feed(buf, static_cast<std::size_t>(n), [&](const uint8_t* m, std::size_t sz) {
      const auto r = wire::decode(m, sz);
      if (r.ok() && std::holds_alternative<DotFrame>(r.message.payload)) {
        seqs.push_back(std::get<DotFrame>(r.message.payload).sequence);
      }
    });
  }
  EXPECT_EQ(seqs, (std::vector<uint32_t>{0, 1, 2, 3, 4}));
  // Host -> module: a time sync request arrives as a framed message.
  std::vector<uint8_t> req;
  ASSERT_EQ(wire::encode(0x1234, wire::TimeSyncRequest{9, 123}, req), wire::Error::kOk);
  ASSERT_EQ(::write(master, req.data(), req.size()), static_cast<ssize_t>(req.size()));
  EXPECT_TRUE(wait_for([&] { return host_msgs.load() == 1; }));
  // The host closes the port: the link notices, keeps running, counts drops.
  ::close(master);
  for (uint32_t i = 0; i < 20; ++i) link.send_frame(make_frame(50 + i, 5), &err);
  EXPECT_TRUE(wait_for([&] { return !link.stats().connected; }));
  link.stop();
  EXPECT_GT(link.stats().dropped, 0u);
}

TEST(Link, HidDefaultsToHighSpeedReports) {
  // 64-byte reports carry ~9 frames/s of 576 dots; the gadget's default is 1024.
  EXPECT_EQ(LinkParams{}.hid_report_bytes, 1024u);
}

class HidReportSize : public ::testing::TestWithParam<std::size_t> {};

TEST_P(HidReportSize, ReportsThroughAPty) {
  // A pty in raw mode stands in for /dev/hidg0 (no gadget here): the link
  // writes whole reports of R bytes, the host side reads and reassembles them.
  const std::size_t R = GetParam();
  int master = -1, slave = -1;
  char name[256];
  ASSERT_EQ(::openpty(&master, &slave, name, nullptr, nullptr), 0);
  termios t{};
  ::tcgetattr(slave, &t);
  ::cfmakeraw(&t);
  ::tcsetattr(slave, TCSANOW, &t);
  LinkParams params;
  params.hid_report_bytes = R;
  LinkSpec spec;
  std::string err;
  ASSERT_TRUE(parse_link_spec(std::string("hid:") + name, &spec, &err));
  Link link(spec, params, make_wire_encoder(WireFraming::kHid, R));
  std::atomic<int> host_msgs{0};
  link.start([&](const uint8_t* m, std::size_t n, int64_t) {
    if (wire::decode(m, n).ok()) ++host_msgs;
  });
  ASSERT_TRUE(link.send_frame(make_frame(42, 576), &err));
  wire::HidReassembler re(R);
  std::size_t reports_read = 0;
  std::vector<uint8_t> msg, pending;
  bool complete = false;
  const auto end = std::chrono::steady_clock::now() + 3s;
  while (!complete && std::chrono::steady_clock::now() < end) {
    uint8_t buf[4096];
    pollfd p{master, POLLIN, 0};
    if (::poll(&p, 1, 100) != 1) continue;
    const ssize_t n = ::read(master, buf, sizeof(buf));
    if (n <= 0) continue;
    pending.insert(pending.end(), buf, buf + n);
    while (pending.size() >= R && !complete) {
      ASSERT_EQ(re.feed(pending.data(), R, complete, msg), wire::Error::kOk);
      pending.erase(pending.begin(), pending.begin() + static_cast<std::ptrdiff_t>(R));
      ++reports_read;
    }
  }
  ASSERT_TRUE(complete);
  const auto r = wire::decode(msg);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(std::get<DotFrame>(r.message.payload).dots.size(), 576u);
  // Each report carries R - 4 message bytes.
  EXPECT_EQ(reports_read, (msg.size() + R - 5) / (R - 4));
  // Host -> module: output reports carrying a time sync request.
  std::vector<uint8_t> req;
  ASSERT_EQ(wire::encode(0x1234, wire::TimeSyncRequest{1, 2}, req), wire::Error::kOk);
  std::vector<std::vector<uint8_t>> reports;
  ASSERT_EQ(wire::fragment_hid(req.data(), req.size(), R, reports), wire::Error::kOk);
  for (const auto& rep : reports) {
    ASSERT_EQ(::write(master, rep.data(), R), static_cast<ssize_t>(R));
  }
  EXPECT_TRUE(wait_for([&] { return host_msgs.load() == 1; }));
  link.stop();
  ::close(master);
  ::close(slave);
}

INSTANTIATE_TEST_SUITE_P(Link, HidReportSize,
                         ::testing::Values(std::size_t{1024}, std::size_t{64}));

// A transport that blocks writes until released: the queue must drop the oldest.
class StuckTransport : public Transport {
 public:
  std::atomic<bool> release{false};
  std::vector<uint32_t> written;
  std::string name() const override { return "stuck"; }
  bool open(std::string*) override { return open_ = true; }
  bool is_open() const override { return open_; }
  void close() override { open_ = false; }
  bool write(const std::vector<uint8_t>& unit, std::string*) override {
    while (!release) std::this_thread::sleep_for(1ms);
    const auto j = nlohmann::json::parse(unit.begin(), unit.end());
    written.push_back(j["sequence"].get<uint32_t>());
    return true;
  }
  bool open_ = false;
};

TEST(Link, BoundedQueueDropsOldest) {
  auto t = std::make_unique<StuckTransport>();
  StuckTransport* raw = t.get();
  LinkParams params;
  params.queue_messages = 4;
  Link link(std::move(t), params, LinkKind::kJsonl, make_jsonl_encoder());
  link.start(nullptr);
  std::string err;
  link.send_frame(make_frame(0, 1), &err);  // taken by the I/O thread, stuck in write
  std::this_thread::sleep_for(50ms);
  for (uint32_t i = 1; i <= 10; ++i) link.send_frame(make_frame(i, 1), &err);
  EXPECT_EQ(link.stats().dropped, 6u);
  raw->release = true;
  EXPECT_TRUE(wait_for([&] { return link.stats().sent == 5; }));
  link.stop();
  EXPECT_EQ(raw->written, (std::vector<uint32_t>{0, 7, 8, 9, 10}));
}

// A transport like a datagram socket: writes return at once. One write can be
// made to fail, as a socket error would.
class InstantTransport : public Transport {
 public:
  struct Write {
    uint32_t sequence;
    std::thread::id thread;
  };
  std::mutex mutex;
  std::vector<Write> written;
  int fail_next = 0;
  std::string name() const override { return "instant"; }
  bool open(std::string*) override { return open_ = true; }
  bool is_open() const override { return open_; }
  void close() override { open_ = false; }
  bool write_never_blocks() const override { return true; }
  bool write(const std::vector<uint8_t>& unit, std::string* error) override {
    std::lock_guard<std::mutex> lock(mutex);
    if (fail_next > 0) {
      --fail_next;
      *error = "injected failure";
      return false;
    }
    const auto j = nlohmann::json::parse(unit.begin(), unit.end());
    written.push_back({j["sequence"].get<uint32_t>(), std::this_thread::get_id()});
    return true;
  }
  bool open_ = false;
};

TEST(Link, NonBlockingTransportIsWrittenOnTheSendersThreadInOrder) {
  auto t = std::make_unique<InstantTransport>();
  InstantTransport* raw = t.get();
  Link link(std::move(t), LinkParams{}, LinkKind::kJsonl, make_jsonl_encoder());
  link.start(nullptr);
  ASSERT_TRUE(wait_for([&] { return link.stats().connected; }));
  std::string err;
  for (uint32_t i = 0; i < 10; ++i) {
    ASSERT_TRUE(link.send_frame(make_frame(i, 1), &err));
    EXPECT_EQ(link.stats().sent, i + 1);  // written before send_frame returned
  }
  // A failed write is handed to the I/O thread, which writes it again.
  {
    std::lock_guard<std::mutex> lock(raw->mutex);
    raw->fail_next = 1;
  }
  ASSERT_TRUE(link.send_frame(make_frame(10, 1), &err));
  EXPECT_TRUE(wait_for([&] { return link.stats().sent == 11; }));
  ASSERT_TRUE(link.send_frame(make_frame(11, 1), &err));
  EXPECT_EQ(link.stats().sent, 12u);
  link.stop();
  EXPECT_EQ(link.stats().dropped, 0u);
  ASSERT_EQ(raw->written.size(), 12u);
  for (uint32_t i = 0; i < 12; ++i) {
    EXPECT_EQ(raw->written[i].sequence, i);
    if (i == 10) {
      EXPECT_NE(raw->written[i].thread, std::this_thread::get_id());
    } else {
      EXPECT_EQ(raw->written[i].thread, std::this_thread::get_id()) << "frame " << i;
    }
  }
}

TEST(Link, JsonLinesFile) {
  test::TempDir d;
  LinkSpec spec;
  std::string err;
  ASSERT_TRUE(parse_link_spec("jsonl:" + d.file("dots.jsonl"), &spec, &err));
  {
    Link link(spec, LinkParams{}, make_jsonl_encoder());
    link.start(nullptr);
    link.send_frame(make_frame(3, 2), &err);
    link.send_frame(make_frame(4, 0), &err);
    link.stop();
  }
  std::ifstream in(d.file("dots.jsonl"));
  std::string line;
  std::vector<nlohmann::json> lines;
  while (std::getline(in, line)) lines.push_back(nlohmann::json::parse(line));
  ASSERT_EQ(lines.size(), 2u);
  EXPECT_EQ(lines[0]["type"], "dot_frame");
  EXPECT_EQ(lines[0]["sequence"], 3);
  ASSERT_EQ(lines[0]["dots"].size(), 2u);
  EXPECT_NEAR(lines[0]["dots"][1]["u"].get<double>(), 11.25, 1e-6);
  EXPECT_NEAR(lines[0]["dots"][1]["point"][0].get<double>(), 0.1, 1e-6);
  EXPECT_EQ(lines[0]["dots"][1]["area"], 5);
  EXPECT_TRUE(lines[1]["dots"].empty());
}

TEST(Link, MissingDeviceRetriesWithoutFailing) {
  LinkSpec spec;
  std::string err;
  ASSERT_TRUE(parse_link_spec("serial:/nonexistent/ttyGS0", &spec, &err));
  LinkParams params;
  params.reconnect_ms = 20;
  Link link(spec, params, make_wire_encoder(WireFraming::kStream, 0));
  link.start(nullptr);
  for (uint32_t i = 0; i < 20; ++i) link.send_frame(make_frame(i, 1), &err);
  std::this_thread::sleep_for(100ms);
  EXPECT_FALSE(link.stats().connected);
  EXPECT_EQ(link.stats().sent, 0u);
  link.stop();
}

}  // namespace
}  // namespace pt::fw
