// patterntrackd with free-running emitters, end to end on the simulator's
// timing models: a camera source renders the dots each frame's exposure
// windows catch (camera_timing_model.h, emitter_timing_model.h), the Daemon
// detects them, runs the passive lock, steers the source (frame durations,
// trigger times) and writes labelled dot frames to a jsonl link.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <random>

#include "camera_timing_model.h"
#include "config.h"
#include "daemon.h"
#include "emitter_lock_stage.h"
#include "emitter_timing_model.h"
#include "test_helpers.h"

namespace pt::fw {
namespace {

using nlohmann::json;

constexpr int kWidth = 640;
constexpr int kDotsPerPhase = 100;

struct LitDot {
  double row_px;
  int phone;
  int64_t emission_index;
};

// The dots lit in each frame (by sequence): the truth, kept beyond the source.
using LitFrames = std::map<uint32_t, std::vector<LitDot>>;

// A camera on the timing model: rolling frames at the durations the daemon
// requests, or global frames at the exposures it triggers.
class TimingModelSource : public FrameSource, public TriggerSink {
 public:
  TimingModelSource(const sim::CameraTimingParams& camera,
                    const std::vector<sim::EmitterTimingParams>& phones, int frames,
                    int64_t frame_ns, int64_t exposure_ns, bool steerable)
      : params_(camera),
        model_(camera, 11),
        frames_(frames),
        frame_ns_(frame_ns),
        exposure_ns_(exposure_ns),
        steerable_(steerable),
        image_(static_cast<std::size_t>(kWidth) * camera.geometry.stream_rows),
        camera_model_(kWidth, camera.geometry.stream_rows, 500, 500, (kWidth - 1) / 2.0,
                      (camera.geometry.stream_rows - 1) / 2.0, LensModel::kPinhole, {}) {
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> row(3, camera.geometry.stream_rows - 4.0),
        col(3, kWidth - 4.0);
    for (std::size_t i = 0; i < phones.size(); ++i) {
      phones_.emplace_back(static_cast<int>(i), phones[i]);
      for (int phase = 0; phase < 4; ++phase) {
        for (int d = 0; d < kDotsPerPhase; ++d)
          layout_[{static_cast<int>(i), phase}].push_back(
              {std::round(col(rng)), std::round(row(rng))});
      }
    }
  }

  std::string name() const override { return "timing-model"; }
  void start() override {
    if (params_.geometry.rolling_shutter) model_.start(start_ns_, frame_ns_, exposure_ns_);
  }
  void stop() override {}
  bool is_camera() const override { return steerable_; }
  const CameraModel& camera() const override { return camera_model_; }

  NextStatus next(SourceFrame* out, int, std::string* error) override {
    if (delivered_ >= frames_) return NextStatus::kEnd;
    if (before_frame_) before_frame_(delivered_);
    sim::SimFrame f;
    if (params_.geometry.rolling_shutter) {
      f = model_.next_frame();
    } else {
      if (triggers_.empty()) {
        *error = "no trigger queued";
        return NextStatus::kTimeout;
      }
      f = model_.trigger(triggers_.front().first, triggers_.front().second);
      triggers_.erase(triggers_.begin());
    }
    ++delivered_;
    render(f);
    out->image = ImageView{image_.data(), kWidth, params_.geometry.stream_rows, kWidth, 8, 255};
    out->sequence = f.metadata.sequence;
    out->exposure_us = static_cast<uint32_t>(f.metadata.exposure_ns / 1000);
    out->timestamp_ns = f.metadata.sensor_timestamp_ns - f.metadata.exposure_ns;
    out->frame_duration_ns = f.metadata.frame_duration_ns;
    out->name = std::to_string(out->sequence);
    current_ = f.metadata.sequence;
    return NextStatus::kFrame;
  }
  void release(int64_t frame_duration_ns) override {
    if (params_.geometry.rolling_shutter && frame_duration_ns > 0)
      model_.request(current_, frame_duration_ns, exposure_ns_);
  }
  void fire_at(int64_t start_ns, int64_t exposure_ns) override {
    triggers_.emplace_back(start_ns, exposure_ns);
  }

  std::shared_ptr<const LitFrames> truth() const { return lit_; }
  // Called on the daemon's thread before each frame (frames delivered so far).
  void before_frame(std::function<void(int)> hook) { before_frame_ = std::move(hook); }

 private:
  void render(const sim::SimFrame& f) {
    const SensorGeometry& g = params_.geometry;
    std::fill(image_.begin(), image_.end(), uint8_t{12});
    const int64_t t0 = f.first_row_exposure_start_ns;
    const int64_t t1 = t0 + f.exposure_ns + static_cast<int64_t>(g.readout_ns()) + 1;
    std::vector<LitDot>& lit = (*lit_)[f.metadata.sequence];
    for (const sim::EmitterTimingModel& m : phones_) {
      for (const sim::Emission& e : m.emissions_overlapping(t0, t1)) {
        for (const auto& [u, v] : layout_.at({e.emitter, e.phase})) {
          const double w0 = static_cast<double>(t0) + g.row_offset_ns(v);
          const double w1 = w0 + static_cast<double>(f.exposure_ns);
          const double e0 = static_cast<double>(e.start_ns);
          const double e1 = e0 + static_cast<double>(e.duration_ns);
          if (std::min(w1, e1) - std::max(w0, e0) < 0.5 * static_cast<double>(e.duration_ns))
            continue;
          blob(u, v);
          lit.push_back({v, e.emitter, e.index});
        }
      }
    }
  }
  void blob(double u, double v) {
    for (int dy = -2; dy <= 2; ++dy) {
      for (int dx = -2; dx <= 2; ++dx) {
        const int x = static_cast<int>(u) + dx, y = static_cast<int>(v) + dy;
        uint8_t& p = image_[static_cast<std::size_t>(y) * kWidth + x];
        const double add = 180 * std::exp(-(dx * dx + dy * dy) / 2.0);
        p = static_cast<uint8_t>(std::min(255.0, p + add));
      }
    }
  }

  sim::CameraTimingParams params_;
  sim::CameraTimingModel model_;
  std::vector<sim::EmitterTimingModel> phones_;
  std::map<std::pair<int, int>, std::vector<std::pair<double, double>>> layout_;  // (u, v)
  std::shared_ptr<LitFrames> lit_ = std::make_shared<LitFrames>();
  std::vector<std::pair<int64_t, int64_t>> triggers_;
  int frames_, delivered_ = 0;
  int64_t frame_ns_, exposure_ns_;
  int64_t start_ns_ = 10'000'000'000;
  bool steerable_;
  std::function<void(int)> before_frame_;
  uint32_t current_ = 0;
  std::vector<uint8_t> image_;
  CameraModel camera_model_;
};

sim::EmitterTimingParams phone(double ppm, int64_t first_cycle_ns) {
  sim::EmitterTimingParams e;
  e.clock_offset_ppm = ppm;
  e.drift_ppm_per_min = 0.3;
  e.first_cycle_ns = first_cycle_ns;
  return e;
}

DaemonConfig lock_config(const sim::CameraTimingParams& cam) {
  DaemonConfig c;
  c.module_id = 0x77;
  c.log_level = LogLevel::kWarn;
  c.camera.sensor = cam.geometry.rolling_shutter ? "ov5647" : "imx296";
  c.camera.width = kWidth;
  c.camera.height = cam.geometry.stream_rows;
  c.camera.exposure_us = 1000;
  c.camera.frame_duration_us = 33333;
  c.slot.min_frame_ns = cam.geometry.min_frame_ns;
  c.lock.emitters = "free-running";
  c.lock.line_us = static_cast<double>(cam.geometry.line_ns) / 1000;
  c.lock.sensor_rows_per_row = cam.geometry.sensor_rows_per_stream_row;
  c.lock.max_frame_us = 200000;
  c.plane = Plane{};  // z = 1 m ahead: lifted dots, every frame is sent
  c.status_period_ms = 0;
  c.link.queue_messages = 1024;  // a whole run: a slow link thread drops nothing
  return c;
}

std::vector<json> run_daemon_on(std::unique_ptr<TimingModelSource> source, DaemonConfig cfg,
                                TriggerSink* trigger = nullptr) {
  test::TempDir dir;
  DaemonOptions opt;
  opt.source = "timing-model";
  opt.link = "jsonl:" + dir.file("frames.jsonl");
  {
    Daemon d(opt, std::move(cfg), std::move(source), trigger);
    std::atomic<bool> stop{false};
    EXPECT_EQ(d.run(stop), 0);
  }
  std::vector<json> frames;
  std::ifstream in(dir.file("frames.jsonl"));
  for (std::string line; std::getline(in, line);) {
    json j = json::parse(line);
    if (j["type"] == "dot_frame") frames.push_back(std::move(j));
  }
  return frames;
}

// The true (phone, emission) most dots of the band hold.
std::pair<int, int64_t> band_truth(const json& band, const std::vector<LitDot>& lit) {
  std::map<std::pair<int, int64_t>, int> votes;
  for (const LitDot& d : lit) {
    if (d.row_px >= band["first_row"].get<double>() - 0.6 &&
        d.row_px <= band["last_row"].get<double>() + 0.6)
      ++votes[{d.phone, d.emission_index}];
  }
  std::pair<int, int64_t> best{-1, -1};
  int n = 0;
  for (const auto& [k, c] : votes)
    if (c > n) best = k, n = c;
  return best;
}

// Locked frames: their emitter is one phone, and label and truth count
// emissions alike (index differences agree).
void expect_locked_labels_follow_the_phone(const std::vector<json>& frames, const LitFrames& lit,
                                           double min_locked) {
  ASSERT_GE(frames.size(), 250u);
  int locked = 0, checked = 0;
  std::map<int, std::map<int, int>> phone_of_emitter;  // emitter -> phone -> frames
  std::map<int, std::map<int64_t, int>> offsets;       // emitter -> label - truth -> frames
  for (std::size_t i = 100; i < frames.size(); ++i) {
    const json& f = frames[i];
    ASSERT_TRUE(f.contains("lock")) << f.dump();
    const json& l = f["lock"];
    if (!l["locked"].get<bool>()) continue;
    ++locked;
    const int emitter = l["emitter"];
    for (const json& b : l["bands"]) {
      if (b["emitter"] != emitter || b["emission_index"] != l["emission_index"]) continue;
      const auto [truth_phone, truth_index] = band_truth(b, lit.at(f["sequence"]));
      ASSERT_GE(truth_phone, 0);
      ++phone_of_emitter[emitter][truth_phone];
      ++offsets[emitter][l["emission_index"].get<int64_t>() - truth_index];
      ++checked;
    }
  }
  const double n = static_cast<double>(frames.size() - 100);
  EXPECT_GE(locked / n, min_locked) << locked << " of " << n;
  EXPECT_GE(checked, locked * 9 / 10);
  for (const auto& [emitter, phones] : phone_of_emitter) {
    int most = 0, all = 0;
    for (const auto& [p, c] : phones) most = std::max(most, c), all += c;
    EXPECT_GE(most, all * 95 / 100) << "emitter " << emitter << " follows several phones";
  }
  for (const auto& [emitter, offs] : offsets) {
    int most = 0, all = 0;
    for (const auto& [o, c] : offs) most = std::max(most, c), all += c;
    EXPECT_GE(most, all * 95 / 100) << "emitter " << emitter << " miscounts emissions";
  }
}

TEST(EmitterLockDaemon, SteersTheOv5647OntoAFreeRunningPhoneAndLabelsItsFrames) {
  const sim::CameraTimingParams cam = sim::ov5647_vga_mode();
  auto src = std::make_unique<TimingModelSource>(
      cam, std::vector{phone(31, 10'000'000'000 - 7'300'000)}, 300, 33'333'333, 1'000'000, true);
  const auto truth = src->truth();
  const auto frames = run_daemon_on(std::move(src), lock_config(cam));
  expect_locked_labels_follow_the_phone(frames, *truth, 0.9);
}

TEST(EmitterLockDaemon, TriggersTheImx296OntoAFreeRunningPhone) {
  const sim::CameraTimingParams cam = sim::imx296_trigger_mode();
  auto src = std::make_unique<TimingModelSource>(
      cam, std::vector{phone(-22, 10'000'000'000 - 3'100'000)}, 300, 33'333'333, 1'000'000, true);
  const auto truth = src->truth();
  TriggerSink* trigger = src.get();  // the daemon owns the source until run_daemon_on returns
  const auto frames = run_daemon_on(std::move(src), lock_config(cam), trigger);
  expect_locked_labels_follow_the_phone(frames, *truth, 0.85);
}

TEST(EmitterLockDaemon, AnUnsteerableSourceStillGetsItsBandsLabelled) {
  const sim::CameraTimingParams cam = sim::ov5647_vga_mode();
  auto src = std::make_unique<TimingModelSource>(
      cam, std::vector{phone(12, 10'000'000'000 - 11'000'000)}, 300, 33'333'333, 1'000'000, false);
  const auto truth = src->truth();
  const auto frames = run_daemon_on(std::move(src), lock_config(cam));
  ASSERT_EQ(frames.size(), 300u);
  int with_bands = 0, explained = 0;
  std::map<int, std::map<int, int>> phone_of_emitter;
  for (std::size_t i = 60; i < frames.size(); ++i) {
    const json& l = frames[i]["lock"];
    EXPECT_EQ(l["emitter"], 0) << "nothing aims an unsteerable source's frames";
    if (l["bands"].empty()) continue;
    ++with_bands;
    for (const json& b : l["bands"]) {
      if (b["emitter"] == 0) continue;
      ++explained;
      ++phone_of_emitter[b["emitter"]][band_truth(b, truth->at(frames[i]["sequence"])).first];
    }
  }
  EXPECT_GE(with_bands, 200);
  EXPECT_GE(explained, with_bands * 8 / 10);
  for (const auto& [emitter, phones] : phone_of_emitter) EXPECT_EQ(phones.size(), 1u) << emitter;
}

TEST(EmitterLockDaemon, ConfigSwitchAndItsChecks) {
  const DaemonConfig on = parse_config_text(R"({"lock": {"emitters": "free-running"}})", "t");
  EXPECT_TRUE(on.lock.free_running());
  EXPECT_FALSE(DaemonConfig{}.lock.free_running());
  EXPECT_THROW(parse_config_text(R"({"lock": {"emitters": "obedient"}})", "t"), ConfigError);
  try {
    parse_config_text(
        R"({"slot_clock": {"mode": "phase_lock"}, "lock": {"emitters": "free-running"}})", "t");
    FAIL() << "free-running emitters with the slot clock on were accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("slot_clock.mode"), std::string::npos) << e.what();
  }
  // An exposure the shortest frame cannot hold stops the start with the reason.
  DaemonConfig bad = lock_config(sim::ov5647_vga_mode());
  bad.camera.exposure_us = 20000;
  EXPECT_THROW(EmitterLockStage(bad, bad.camera.exposure_us), std::invalid_argument);
}

TEST(EmitterLockDaemon, WireLabelMergesTouchingBandsAndCapsTheirNumber) {
  LockOutput out;
  out.frame.emitter = 2;
  out.frame.emission_index = 40;
  out.frame.caught = true;
  out.frame.locked = true;
  for (int i = 0; i < 40; ++i) {
    BandLabel b;
    b.band.first_row_px = 10.0 * i;
    b.band.last_row_px = 10.0 * i + 4;
    b.band.dots = i < 5 ? 2 : i == 39 ? 4 : 3;  // 2 dots: go first; then the highest 3s
    b.emitter = i % 2 ? 2 : -1;
    b.emission_index = i % 2 ? 40 : -1;
    out.bands.push_back(b);
  }
  BandLabel touching = out.bands.back();
  touching.band.first_row_px = out.bands.back().band.last_row_px + 0.01;
  touching.band.last_row_px = touching.band.first_row_px + 3;
  touching.emitter = 5;
  touching.band.dots = 4;
  out.bands.push_back(touching);
  const LockLabel l = wire_lock_label(out);
  // 32 kept (the two 4-dot bands, bands 5 .. 34), the touching pair then merged.
  ASSERT_EQ(l.bands.size(), wire::kMaxLockBands - 1);
  EXPECT_EQ(l.bands.front().first_row_px, 50.0f);
  EXPECT_EQ(l.bands[l.bands.size() - 2].first_row_px, 340.0f);
  EXPECT_TRUE(l.bands.back().several);
  EXPECT_EQ(l.bands.back().emitter, 0u) << "two emitters in one wire band: unexplained";
  EXPECT_EQ(l.emitter, 2u);
  EXPECT_TRUE(l.locked);
  LockOutput sweeping;
  sweeping.frame.caught = true;  // no emitter: nothing of it goes out
  EXPECT_EQ(wire_lock_label(sweeping).emitter, 0u);
  EXPECT_FALSE(wire_lock_label(sweeping).caught);
}

std::vector<json> read_frames(const std::string& path) {
  std::vector<json> frames;
  std::ifstream in(path);
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line.back() != '}') break;  // a line still being written
    json j = json::parse(line);
    if (j["type"] == "dot_frame") frames.push_back(std::move(j));
  }
  return frames;
}

// The phone each emitter track's locked frames caught most (the truth stands
// in for the host's peer identity).
std::map<int, int> phone_of_tracks(const std::vector<json>& frames, const LitFrames& lit) {
  std::map<int, std::map<int, int>> votes;
  for (const json& f : frames) {
    const json& l = f["lock"];
    if (!l["locked"].get<bool>()) continue;
    for (const json& b : l["bands"]) {
      if (b["emitter"] != l["emitter"]) continue;
      const auto it = lit.find(f["sequence"].get<uint32_t>());
      if (it != lit.end()) ++votes[l["emitter"]][band_truth(b, it->second).first];
    }
  }
  std::map<int, int> out;
  for (const auto& [emitter, phones] : votes) {
    int most = 0;
    for (const auto& [p, c] : phones)
      if (c > most) most = c, out[emitter] = p;
  }
  return out;
}

TEST(EmitterLockDaemon, ACapturePlanWithoutTheOwnPhoneSpendsTheFramesOnThePeer) {
  // Two phones on the table: phone 0 carries the module, phone 1 is its peer.
  const sim::CameraTimingParams cam = sim::ov5647_vga_mode();
  auto src = std::make_unique<TimingModelSource>(
      cam,
      std::vector{phone(18, 10'000'000'000 - 4'000'000), phone(-27, 10'000'000'000 - 12'500'000)},
      450, 33'333'333, 1'000'000, true);
  const auto truth = src->truth();
  TimingModelSource* source = src.get();
  test::TempDir dir;
  DaemonOptions opt;
  opt.source = "timing-model";
  opt.link = "jsonl:" + dir.file("frames.jsonl");
  constexpr int kPlanAt = 150;
  uint32_t own_track = 0;
  {
    Daemon d(opt, lock_config(cam), std::move(src));
    // At frame 150 the host names the tracks (here from the truth) and sends
    // the plan that leaves out the module's own phone.
    source->before_frame([&](int delivered) {
      if (delivered != kPlanAt) return;
      for (const auto& [track, p] : phone_of_tracks(read_frames(dir.file("frames.jsonl")), *truth))
        if (p == 0) own_track = static_cast<uint32_t>(track);
      if (own_track == 0) return;
      HostChanges ch;
      ch.capture_plan = wire::CapturePlan{wire::CapturePlan::Mode::kAllExcept, {own_track}};
      d.apply(std::move(ch));
    });
    std::atomic<bool> stop{false};
    EXPECT_EQ(d.run(stop), 0);
  }
  ASSERT_NE(own_track, 0u) << "no locked frame caught the own phone before the plan";
  const std::vector<json> frames = read_frames(dir.file("frames.jsonl"));
  ASSERT_GE(frames.size(), 440u);
  const std::map<int, int> phone_of = phone_of_tracks(frames, *truth);
  int before_peer = 0, after_peer = 0, after_own = 0;
  for (std::size_t i = 60; i < frames.size(); ++i) {
    const json& l = frames[i]["lock"];
    const auto it = phone_of.find(l["emitter"].get<int>());
    const int p = it == phone_of.end() ? -1 : it->second;
    if (static_cast<int>(i) < kPlanAt) {
      before_peer += p == 1 && l["locked"].get<bool>();
    } else if (static_cast<int>(i) >= kPlanAt + 15) {  // the frames planned before it
      after_peer += p == 1 && l["locked"].get<bool>();
      after_own += l["emitter"].get<uint32_t>() == own_track;
    }
  }
  const double before = before_peer / double(kPlanAt - 60);
  const double after = after_peer / double(frames.size() - kPlanAt - 15);
  EXPECT_EQ(after_own, 0) << "the own phone's track was still aimed at";
  EXPECT_GE(after, 0.85) << "share of frames locked on the peer after the plan";
  EXPECT_GT(after, before + 0.2) << "before the plan: " << before;
}

TEST(EmitterLockDaemon, ThePlanNamesTracksOfThisLockOnly) {
  const DaemonConfig c = lock_config(sim::ov5647_vga_mode());
  EmitterLockStage stage(c, c.camera.exposure_us);
  // No track has been labelled yet: the listed id names nothing, so "only"
  // it is unmet and every emitter is followed.
  stage.set_capture_plan({wire::CapturePlan::Mode::kOnly, {4}});
  EXPECT_TRUE(stage.plan_unmet());
  stage.set_capture_plan({wire::CapturePlan::Mode::kAllExcept, {}});
  EXPECT_FALSE(stage.plan_unmet());
  stage.set_capture_plan({wire::CapturePlan::Mode::kOnly, {4}});
  stage.restart(c.camera.exposure_us);  // a restart drops the plan
  EXPECT_FALSE(stage.plan_unmet());
  LockOutput out;
  out.frame.emitter = 2;
  out.frame.emission_index = 7;
  BandLabel b;
  b.emitter = 3;
  b.emission_index = 1;
  out.bands.push_back(b);
  const LockLabel l = wire_lock_label(out, 10);
  EXPECT_EQ(l.emitter, 12u);
  EXPECT_EQ(l.bands.at(0).emitter, 13u);
}

}  // namespace
}  // namespace pt::fw
