// Host -> module messages through HostControl with the real pt_wire codec and
// HMAC authenticator: accepted, tampered, replayed, unpaired, time sync; the
// auth counter file (durable, unreadable, reset); refusals logged at a bounded rate.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "host_control.h"
#include "patterntrack/wire/auth.h"
#include "patterntrack/wire/codec.h"
#include "test_helpers.h"

namespace pt::fw {
namespace {

constexpr uint64_t kModule = 0xABCDEF;

wire::AuthKey test_key(uint8_t seed) {
  wire::AuthKey key;
  for (std::size_t i = 0; i < key.size(); ++i) key[i] = static_cast<uint8_t>(i * 7 + seed);
  return key;
}

std::unique_ptr<HostControl> make_host(std::optional<wire::AuthKey> key,
                                       const std::string& counter_file, bool reset = false,
                                       bool free_running_lock = false) {
  HostControlOptions o;
  o.module_id = kModule;
  o.key = key;
  o.counter_file = counter_file;
  o.reset_counter = reset;
  o.free_running_lock = free_running_lock;
  return std::make_unique<HostControl>(std::move(o));
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

wire::SlotSchedule test_schedule() {
  wire::SlotSchedule sch;
  sch.superframe_start_ns = 42;
  sch.slot_duration_ns = 8'000'000;
  sch.slot_count = 4;
  sch.capture_slot = 2;
  sch.slot_owner = {1, 2, kModule, 0};
  return sch;
}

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
  const wire::AuthKey key = test_key(1);
  test::TempDir d;
  auto host_ptr = make_host(key, d.file("counter"));
  HostControl& host = *host_ptr;
  auto cap = std::make_unique<Capture>();
  Capture* raw = cap.get();
  Link link(std::move(cap), LinkParams{}, LinkKind::kUdp,
            make_wire_encoder(WireFraming::kDatagram, 0));
  link.start(nullptr);
  wire::AuthSigner signer(key, 1000);
  std::vector<uint8_t> m1;
  ASSERT_EQ(signer.encode(kModule, test_schedule(), m1), wire::Error::kOk);
  host.on_message(link, m1.data(), m1.size(), 1);
  HostChanges ch = host.take();
  ASSERT_TRUE(ch.schedule);
  EXPECT_EQ(ch.schedule->capture_slot, 2);
  EXPECT_EQ(ch.schedule->slot_duration_ns, 8'000'000);
  EXPECT_EQ(read_text(d.file("counter")), "1000\n");  // durable before the ack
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
  EXPECT_FALSE(host.take().settings);
  EXPECT_GE(host.auth_rejects(), 2u);
  // The counter survives a restart: the replay is still refused.
  auto restarted = make_host(key, d.file("counter"));
  restarted->on_message(link, m1.data(), m1.size(), 6);
  EXPECT_FALSE(restarted->take().schedule);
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

// Acks in the order sent: (type, code, ref).
std::vector<wire::Ack> acks_of(Link& link, Capture* cap) {
  std::vector<wire::Ack> out;
  for (const auto& msg : drain(link, cap))
    if (const auto* a = std::get_if<wire::Ack>(&msg.payload)) out.push_back(*a);
  return out;
}

TEST(HostControl, CapturePlanAppliesOnlyToAFreeRunningLockAndIsNotReplayed) {
  const wire::AuthKey key = test_key(3);
  test::TempDir d;
  auto free_running = make_host(key, d.file("counter"), false, true);
  auto cap = std::make_unique<Capture>();
  Capture* raw = cap.get();
  Link link(std::move(cap), LinkParams{}, LinkKind::kUdp,
            make_wire_encoder(WireFraming::kDatagram, 0));
  link.start(nullptr);
  wire::AuthSigner signer(key, 500);
  const wire::CapturePlan skip_own{wire::CapturePlan::Mode::kAllExcept, {3}};
  std::vector<uint8_t> m1, m2, m3;
  ASSERT_EQ(signer.encode(kModule, skip_own, m1), wire::Error::kOk);
  free_running->on_message(link, m1.data(), m1.size(), 1);
  HostChanges ch = free_running->take();
  ASSERT_TRUE(ch.capture_plan);
  EXPECT_EQ(ch.capture_plan->mode, wire::CapturePlan::Mode::kAllExcept);
  EXPECT_EQ(ch.capture_plan->emitter_tracks, std::vector<uint32_t>{3});
  free_running->on_message(link, m1.data(), m1.size(), 2);  // replayed
  EXPECT_FALSE(free_running->take().capture_plan);
  // Unsigned: refused before it is looked at.
  ASSERT_EQ(wire::encode(kModule, skip_own, m2), wire::Error::kOk);
  free_running->on_message(link, m2.data(), m2.size(), 3);
  EXPECT_FALSE(free_running->take().capture_plan);
  // A module without the passive lock has no tracks to choose from: rejected.
  auto controlled = make_host(key, d.file("counter2"), false, false);
  ASSERT_EQ(signer.encode(kModule, skip_own, m3), wire::Error::kOk);
  controlled->on_message(link, m3.data(), m3.size(), 4);
  EXPECT_FALSE(controlled->take().capture_plan);
  const auto acks = acks_of(link, raw);
  ASSERT_EQ(acks.size(), 4u);
  for (const wire::Ack& a : acks) EXPECT_EQ(a.acked_type, wire::MsgType::kCapturePlan);
  EXPECT_EQ(acks[0].code, wire::Error::kOk);
  EXPECT_EQ(acks[0].ref, 500u);
  EXPECT_EQ(acks[1].code, wire::Error::kAuthReplay);
  EXPECT_EQ(acks[2].code, wire::Error::kAuthMissing);
  EXPECT_EQ(acks[3].code, wire::Error::kRejected);
  EXPECT_EQ(acks[3].ref, 501u);
}

TEST(HostControl, TimeSyncIsAnsweredAndUnpairedModulesRefuseChanges) {
  auto host_ptr = make_host(std::nullopt, "");
  HostControl& host = *host_ptr;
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
  EXPECT_FALSE(host.take().settings);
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

std::vector<wire::Ack> acks(Link& link, Capture* cap) {
  std::vector<wire::Ack> out;
  for (const auto& msg : drain(link, cap)) {
    if (const auto* a = std::get_if<wire::Ack>(&msg.payload)) out.push_back(*a);
  }
  return out;
}

// A counter that cannot be made durable: the change is refused (not acked ok)
// and the counter does not move on, so the same message is accepted once the
// file can be written.
TEST(HostControl, ChangeWhoseCounterCannotBeStoredIsRefused) {
  const wire::AuthKey key = test_key(3);
  test::TempDir d;
  const std::string counter = d.file("missing-folder/counter");
  auto host = make_host(key, counter);
  auto cap = std::make_unique<Capture>();
  Capture* raw = cap.get();
  Link link(std::move(cap), LinkParams{}, LinkKind::kUdp,
            make_wire_encoder(WireFraming::kDatagram, 0));
  link.start(nullptr);
  wire::AuthSigner signer(key, 500);
  std::vector<uint8_t> m;
  ASSERT_EQ(signer.encode(kModule, test_schedule(), m), wire::Error::kOk);
  testing::internal::CaptureStderr();
  host->on_message(link, m.data(), m.size(), 1);
  const std::string log = testing::internal::GetCapturedStderr();
  EXPECT_FALSE(host->take().schedule);
  EXPECT_NE(log.find("cannot be made durable"), std::string::npos) << log;
  std::filesystem::create_directories(d.file("missing-folder"));
  host->on_message(link, m.data(), m.size(), 2);
  EXPECT_TRUE(host->take().schedule);
  EXPECT_EQ(read_text(counter), "500\n");
  const auto a = acks(link, raw);
  ASSERT_EQ(a.size(), 2u);
  EXPECT_EQ(a[0].code, wire::Error::kRejected);
  EXPECT_EQ(a[0].ref, 500u);
  EXPECT_EQ(a[1].code, wire::Error::kOk);
}

TEST(HostControl, UnreadableCounterFileRefusesToStartUnlessReset) {
  const wire::AuthKey key = test_key(5);
  test::TempDir d;
  const std::string counter = d.file("counter");
  const std::pair<std::string, std::string> bad[] = {
      {"", "empty"},
      {"\n\n", "empty"},
      {"12abc\n", "garbled"},
      {"-4\n", "garbled"},
      {"99999999999999999999999\n", "garbled"},
      {std::string("\x01\xff\x00\x10", 4), "garbled"},
      {"retired xyz\n", "garbled"}};
  for (const auto& [content, why] : bad) {
    { std::ofstream(counter, std::ios::binary) << content; }
    try {
      make_host(key, counter);
      ADD_FAILURE() << "started on counter file '" << content << "'";
    } catch (const AuthCounterError& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(why), std::string::npos) << msg;
      EXPECT_NE(msg.find(counter), std::string::npos) << msg;
      EXPECT_NE(msg.find("--reset-auth-counter"), std::string::npos) << msg;
    }
    EXPECT_EQ(read_text(counter), content);  // left as it was for the operator
  }
  // A folder where the file should be: cannot be read either.
  std::filesystem::create_directories(d.file("dir"));
  EXPECT_THROW(make_host(key, d.file("dir")), AuthCounterError);
  // Unpaired modules do not read the counter: nothing to protect.
  EXPECT_NO_THROW(make_host(std::nullopt, counter));
}

// After a reset the old key is retired: none of the messages it signed (the
// ones accepted before, replayed, and new ones) is accepted, across restarts,
// until a new key is paired; that key starts a new counter.
TEST(HostControl, ResetRetiresTheKeySoNoEarlierMessageReplays) {
  const wire::AuthKey old_key = test_key(7), new_key = test_key(9);
  test::TempDir d;
  const std::string counter = d.file("counter");
  auto cap = std::make_unique<Capture>();
  Capture* raw = cap.get();
  Link link(std::move(cap), LinkParams{}, LinkKind::kUdp,
            make_wire_encoder(WireFraming::kDatagram, 0));
  link.start(nullptr);
  wire::AuthSigner old_signer(old_key, 2000);
  std::vector<uint8_t> accepted, later;
  ASSERT_EQ(old_signer.encode(kModule, test_schedule(), accepted), wire::Error::kOk);
  ASSERT_EQ(old_signer.encode(kModule, test_schedule(), later), wire::Error::kOk);
  {
    auto host = make_host(old_key, counter);
    host->on_message(link, accepted.data(), accepted.size(), 1);
    ASSERT_TRUE(host->take().schedule);
  }
  test::write_text(counter, "garbage");  // the counter is lost
  EXPECT_THROW(make_host(old_key, counter), AuthCounterError);
  {
    auto host = make_host(old_key, counter, /*reset=*/true);
    EXPECT_TRUE(host->key_retired());
    EXPECT_EQ(read_text(counter), "retired " + auth_key_id(old_key) + "\n");
    host->on_message(link, accepted.data(), accepted.size(), 2);  // the replay
    host->on_message(link, later.data(), later.size(), 3);
    EXPECT_FALSE(host->take().schedule);
  }
  {
    auto host = make_host(old_key, counter);  // restarted without the flag: still retired
    host->on_message(link, accepted.data(), accepted.size(), 4);
    EXPECT_FALSE(host->take().schedule);
  }
  auto paired = make_host(new_key, counter);
  EXPECT_FALSE(paired->key_retired());
  EXPECT_EQ(read_text(counter), "0\n");
  paired->on_message(link, accepted.data(), accepted.size(), 5);  // old key: bad tag
  EXPECT_FALSE(paired->take().schedule);
  wire::AuthSigner new_signer(new_key, 1);
  std::vector<uint8_t> fresh;
  ASSERT_EQ(new_signer.encode(kModule, test_schedule(), fresh), wire::Error::kOk);
  paired->on_message(link, fresh.data(), fresh.size(), 6);
  EXPECT_TRUE(paired->take().schedule);
  EXPECT_EQ(read_text(counter), "1\n");
  std::vector<wire::Error> codes;
  for (const wire::Ack& a : acks(link, raw)) codes.push_back(a.code);
  const std::vector<wire::Error> want = {wire::Error::kOk,         wire::Error::kRejected,
                                         wire::Error::kRejected,   wire::Error::kRejected,
                                         wire::Error::kAuthBadTag, wire::Error::kOk};
  EXPECT_EQ(codes, want);
}

TEST(AuthCounterFile, StoresDurablyAndReadsBack) {
  test::TempDir d;
  AuthCounterFile f(d.file("c"));
  EXPECT_EQ(f.load().last_counter, 0u);  // no file: nothing accepted yet
  std::string err;
  ASSERT_TRUE(f.store(18446744073709551615ULL, &err)) << err;
  EXPECT_EQ(f.load().last_counter, 18446744073709551615ULL);
  EXPECT_FALSE(std::filesystem::exists(d.file("c.tmp")));
  AuthCounterFile nowhere(d.file("no/such/folder/c"));
  EXPECT_FALSE(nowhere.store(5, &err));
  EXPECT_NE(err.find("no/such/folder"), std::string::npos) << err;
}

// 6000 bad host messages: the first few of each kind in full, then one line
// with the counts per interval, not 6000 lines.
TEST(HostControl, RefusalsAreLoggedAtABoundedRateWithCounts) {
  auto host = make_host(std::nullopt, "");
  auto cap = std::make_unique<Capture>();
  Link link(std::move(cap), LinkParams{}, LinkKind::kUdp,
            make_wire_encoder(WireFraming::kDatagram, 0));
  link.start(nullptr);
  std::vector<uint8_t> unsigned_config;
  ASSERT_EQ(wire::encode(kModule, wire::Config{}, unsigned_config), wire::Error::kOk);
  const uint8_t junk[] = {'P', 'T', 9, 9, 9};
  testing::internal::CaptureStderr();
  for (int i = 0; i < 6000; ++i) {
    const int64_t t = 1'000'000'000LL + i * 1'000'000LL;  // 1 ms apart: 6 s
    if (i % 2)
      host->on_message(link, junk, sizeof(junk), t);
    else
      host->on_message(link, unsigned_config.data(), unsigned_config.size(), t);
  }
  host->poll(1'000'000'000LL + 5'999'000'000LL);  // interval (10 s) not over: nothing yet
  const std::string before = testing::internal::GetCapturedStderr();
  testing::internal::CaptureStderr();
  host->flush_log(1'000'000'000LL + 6'000'000'000LL);
  const std::string summary = testing::internal::GetCapturedStderr();
  link.stop();
  auto lines = [](const std::string& s) {
    std::vector<std::string> out;
    std::istringstream in(s);
    for (std::string l; std::getline(in, l);) out.push_back(l);
    return out;
  };
  const auto full = lines(before);
  ASSERT_EQ(full.size(), 10u) << before;  // 5 of each kind
  int undecodable = 0, unpaired = 0;
  for (const auto& l : full) {
    undecodable += l.find("undecodable host message") != std::string::npos;
    unpaired += l.find("module not paired") != std::string::npos;
  }
  EXPECT_EQ(undecodable, 5);
  EXPECT_EQ(unpaired, 5);
  const auto s = lines(summary);
  ASSERT_EQ(s.size(), 1u) << summary;
  EXPECT_NE(s[0].find("suppressed 5990 similar messages in the last 6.0 s"), std::string::npos)
      << s[0];
  EXPECT_NE(s[0].find("config: not paired: 2995"), std::string::npos) << s[0];
  EXPECT_EQ(host->refusals_suppressed(), 5990u);
  EXPECT_EQ(host->auth_rejects(), 3000u);  // every refusal counted for Status
}

TEST(LogLimiter, NewIntervalLogsAgainAfterTheSummary) {
  std::vector<std::string> out;
  LogLimiter lim("things", 2, 1000, [&](const std::string& m) { out.push_back(m); });
  for (int i = 0; i < 5; ++i) lim.event("a", "a" + std::to_string(i), i);
  lim.poll(999);
  EXPECT_EQ(out.size(), 2u);
  lim.event("a", "a-late", 1500);  // the interval is over: summary, then this one in full
  ASSERT_EQ(out.size(), 4u);
  EXPECT_EQ(out[2], "things: suppressed 3 similar messages in the last 0.0 s (a: 3)");
  EXPECT_EQ(out[3], "a-late");
  EXPECT_EQ(lim.suppressed(), 3u);
  lim.flush(1600);  // nothing held back: no line
  EXPECT_EQ(out.size(), 4u);
}

TEST(HostControl, HostConfigBecomesSettings) {
  HostSettings startup;
  startup.exposure_us = 9000;
  startup.analogue_gain = 4;
  HostSettings current = startup;
  current.exposure_us = 3000;
  wire::Config c;
  c.analog_gain = 2;  // exposure 0: the start-up exposure
  c.max_dots = 5000;
  c.min_area_px = 3;
  c.max_area_px = 2;  // raised to min_area_px
  c.threshold_dn = 17;
  c.flags = wire::kConfigStreamEnabled;
  HostSettings s;
  std::string err;
  ASSERT_TRUE(settings_from_host_config(c, current, startup, &s, &err)) << err;
  EXPECT_EQ(s.exposure_us, 9000u);
  EXPECT_EQ(s.analogue_gain, 2);
  EXPECT_EQ(s.max_dots, static_cast<int>(wire::kMaxDots));
  EXPECT_EQ(s.detector.min_area_px, 3);
  EXPECT_EQ(s.detector.max_area_px, 3);
  EXPECT_EQ(s.detector.threshold_dn, 17);
  EXPECT_TRUE(s.stream_enabled);
  EXPECT_FALSE(s.send_unlifted);
  EXPECT_EQ(s.status_period_ms, current.status_period_ms);  // 0: kept
  // Outside the detector table's limits (a current value no file could set): refused.
  current.detector.threshold_sigma = 0.1;
  EXPECT_FALSE(settings_from_host_config(c, current, startup, &s, &err));
  EXPECT_NE(err.find("detector.threshold_sigma"), std::string::npos) << err;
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
