// Host -> module messages through HostControl with the real pt_wire codec and
// HMAC authenticator: accepted, tampered, replayed, unpaired, time sync.
#include <gtest/gtest.h>

#include <cmath>
#include <thread>

#include "host_control.h"
#include "patterntrack/wire/auth.h"
#include "patterntrack/wire/codec.h"
#include "test_helpers.h"

namespace pt::fw {
namespace {

constexpr uint64_t kModule = 0xABCDEF;

// Captures what the module sends back.
class Capture : public Transport {
 public:
  std::mutex m;
  std::vector<std::vector<uint8_t>> out;
  std::string name() const override { return "capture"; }
  bool open(std::string*) override { return true; }
  bool is_open() const override { return true; }
  void close() override {}
  bool write(const std::vector<uint8_t>& u, std::string*) override {
    std::lock_guard<std::mutex> l(m);
    out.push_back(u);
    return true;
  }
};

std::vector<wire::Message> drain(Link& link, Capture* cap) {
  link.stop();
  std::vector<wire::Message> msgs;
  for (const auto& u : cap->out) {
    auto r = wire::decode(u);
    if (r.ok()) msgs.push_back(r.message);
  }
  return msgs;
}

TEST(HostControl, AuthenticatedScheduleAndSurfaceAreAppliedTamperedAndReplayedAreNot) {
  wire::AuthKey key;
  for (std::size_t i = 0; i < key.size(); ++i) key[i] = static_cast<uint8_t>(i * 7 + 1);
  test::TempDir d;
  HostControl host(kModule, key, d.file("counter"));
  auto cap = std::make_unique<Capture>();
  Capture* raw = cap.get();
  Link link(std::move(cap), LinkParams{}, LinkKind::kUdp,
            make_wire_encoder(WireFraming::kDatagram, 0));
  link.start(nullptr);
  wire::AuthSigner signer(key, 1000);
  wire::SlotSchedule sch;
  sch.superframe_start_ns = 42;
  sch.slot_duration_ns = 8'000'000;
  sch.slot_count = 4;
  sch.capture_slot = 2;
  sch.slot_owner = {1, 2, kModule, 0};
  std::vector<uint8_t> m1;
  ASSERT_EQ(signer.encode(kModule, sch, m1), wire::Error::kOk);
  host.on_message(link, m1.data(), m1.size(), 1);
  HostChanges ch = host.take();
  ASSERT_TRUE(ch.schedule);
  EXPECT_EQ(ch.schedule->capture_slot, 2);
  EXPECT_EQ(ch.schedule->slot_duration_ns, 8'000'000);
  // Replay of the same bytes: refused.
  host.on_message(link, m1.data(), m1.size(), 2);
  EXPECT_FALSE(host.take().schedule);
  // Tampered payload byte (CRC fixed up would still fail the tag; here the CRC fails first).
  wire::Surface surf;
  surf.kind = wire::Surface::Kind::kPlane;
  surf.n = {0, 0, -1};
  surf.d = -1.2;
  std::vector<uint8_t> m2;
  ASSERT_EQ(signer.encode(kModule, surf, m2), wire::Error::kOk);
  std::vector<uint8_t> bad = m2;
  bad[wire::kHeaderBytes + 3] ^= 0x40;
  host.on_message(link, bad.data(), bad.size(), 3);
  EXPECT_FALSE(host.take().surface);
  host.on_message(link, m2.data(), m2.size(), 4);
  ch = host.take();
  ASSERT_TRUE(ch.surface && ch.surface->plane);
  EXPECT_NEAR(ch.surface->plane->d, -1.2, 1e-6);
  // Unsigned config: refused.
  std::vector<uint8_t> m3;
  ASSERT_EQ(wire::encode(kModule, wire::Config{}, m3), wire::Error::kOk);
  host.on_message(link, m3.data(), m3.size(), 5);
  EXPECT_FALSE(host.take().config);
  EXPECT_GE(host.auth_rejects(), 2u);
  // The counter survives a restart: the replay is still refused.
  HostControl restarted(kModule, key, d.file("counter"));
  restarted.on_message(link, m1.data(), m1.size(), 6);
  EXPECT_FALSE(restarted.take().schedule);
  // Acks went back: applied ones with kOk.
  int ok_acks = 0, refused = 0;
  for (const auto& msg : drain(link, raw)) {
    if (const auto* a = std::get_if<wire::Ack>(&msg.payload)) {
      (a->code == wire::Error::kOk ? ok_acks : refused)++;
    }
  }
  EXPECT_EQ(ok_acks, 2);
  EXPECT_GE(refused, 2);
}

TEST(HostControl, TimeSyncIsAnsweredAndUnpairedModulesRefuseChanges) {
  HostControl host(kModule, std::nullopt, "");
  auto cap = std::make_unique<Capture>();
  Capture* raw = cap.get();
  Link link(std::move(cap), LinkParams{}, LinkKind::kUdp,
            make_wire_encoder(WireFraming::kDatagram, 0));
  link.start(nullptr);
  std::vector<uint8_t> req;
  ASSERT_EQ(wire::encode(kModule, wire::TimeSyncRequest{77, 5000}, req), wire::Error::kOk);
  host.on_message(link, req.data(), req.size(), 123456789);
  wire::AuthKey key{};
  wire::AuthSigner signer(key, 1);
  std::vector<uint8_t> cfg;
  ASSERT_EQ(signer.encode(kModule, wire::Config{}, cfg), wire::Error::kOk);
  host.on_message(link, cfg.data(), cfg.size(), 2);
  EXPECT_FALSE(host.take().config);
  const uint8_t junk[] = {1, 2, 3};
  host.on_message(link, junk, sizeof(junk), 3);  // logged, ignored
  bool answered = false;
  for (const auto& msg : drain(link, raw)) {
    if (const auto* r = std::get_if<wire::TimeSyncResponse>(&msg.payload)) {
      EXPECT_EQ(r->request_id, 77u);
      EXPECT_EQ(r->t1_host_ns, 5000);
      EXPECT_EQ(r->t2_module_ns, 123456789);
      EXPECT_GE(r->t3_module_ns, r->t2_module_ns);
      answered = true;
    }
  }
  EXPECT_TRUE(answered);
}

TEST(HostControl, DepthGridKeepsTheWireStepsAndTurnsBadSamplesIntoHoles) {
  wire::Surface in;
  in.kind = wire::Surface::Kind::kDepthGrid;
  in.cols = 3;
  in.rows = 2;
  in.image_w = 640;
  in.image_h = 360;
  // Depths as the codec decodes them (multiples of 1/4096 m), then what a sender
  // may still hand over in process: NaN, negative, beyond the 16 m range.
  in.depth_m = {1.25f, 0.000244140625f, 15.999755859375f, std::nanf(""), -0.5f, 40.0f};
  Surface out;
  std::string err;
  ASSERT_TRUE(surface_from_wire(in, &out, &err)) << err;
  ASSERT_TRUE(out.depth);
  EXPECT_EQ(out.depth->width, 3);
  EXPECT_EQ(out.depth->height, 2);
  EXPECT_EQ(out.depth->at(0, 0), 1.25f);  // exact, not rounded
  EXPECT_EQ(out.depth->at(1, 0), 0.000244140625f);
  EXPECT_EQ(out.depth->at(2, 0), 15.999755859375f);
  EXPECT_EQ(out.depth->at(0, 1), 0.0f);  // NaN: no depth
  EXPECT_EQ(out.depth->at(1, 1), 0.0f);  // negative: no depth
  EXPECT_EQ(out.depth->at(2, 1), 0.0f);  // beyond the 16 m range: no depth

  in.depth_m.pop_back();  // 5 samples for a 3 x 2 grid
  EXPECT_FALSE(surface_from_wire(in, &out, &err));
  EXPECT_NE(err.find("does not match"), std::string::npos) << err;
}

TEST(HostControl, KeyFiles) {
  test::TempDir d;
  wire::AuthKey k;
  std::string err;
  test::write_text(d.file("hex"), std::string(64, 'a') + "\n");
  ASSERT_TRUE(read_key_file(d.file("hex"), &k, &err)) << err;
  EXPECT_EQ(k[0], 0xaa);
  test::write_text(d.file("short"), "abcd");
  EXPECT_FALSE(read_key_file(d.file("short"), &k, &err));
  EXPECT_FALSE(read_key_file(d.file("none"), &k, &err));
}

}  // namespace
}  // namespace pt::fw
