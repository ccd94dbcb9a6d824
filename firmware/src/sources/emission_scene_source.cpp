#include "sources/emission_scene_source.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "monotonic_clock.h"
#include "sources/file_source.h"

namespace pt::fw {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;

[[noreturn]] void bad(const std::string& dir, const std::string& what) {
  throw SourceError(dir + "/manifest.json: " + what);
}

double number(const json& j, const char* key, const std::string& dir, double fallback) {
  if (!j.contains(key)) {
    if (std::isnan(fallback)) bad(dir, std::string("missing '") + key + "'");
    return fallback;
  }
  if (!j[key].is_number() || !std::isfinite(j[key].get<double>()))
    bad(dir, std::string("'") + key + "' must be a finite number");
  return j[key].get<double>();
}

sim::CameraTimingParams camera_preset(const std::string& name, const std::string& dir) {
  if (name == "imx296-trigger") return sim::imx296_trigger_mode();
  if (name == "ov5647-1080p") return sim::ov5647_1080p_mode_for_640x360();
  if (name == "ov5647-vga") return sim::ov5647_vga_mode();
  bad(dir, "camera.model '" + name + "' is not one of imx296-trigger, ov5647-1080p, ov5647-vga");
}

sim::EmitterTimingParams emitter_params(const json& e, const std::string& dir) {
  sim::EmitterTimingParams p;
  p.cycle_hz = number(e, "cycle_hz", dir, 60.0);
  if (!(p.cycle_hz > 0)) bad(dir, "emitter cycle_hz must be > 0");
  p.clock_offset_ppm = number(e, "clock_offset_ppm", dir, 0.0);
  p.drift_ppm_per_min = number(e, "drift_ppm_per_min", dir, 0.0);
  p.first_cycle_ns = std::llround(number(e, "first_cycle_s", dir, 0.0) * 1e9);
  p.pulse_ns = std::llround(number(e, "pulse_us", dir, 100.0) * 1e3);
  p.train_spacing_ns = std::llround(number(e, "train_spacing_us", dir, 2000.0) * 1e3);
  if (p.pulse_ns <= 0) bad(dir, "emitter pulse_us must be > 0");
  const std::string order = e.value("order", "one-phase-per-cycle");
  if (order == "one-phase-per-cycle") {
    p.order = sim::EmissionOrder::kOnePhasePerCycle;
  } else if (order == "four-phase-train") {
    p.order = sim::EmissionOrder::kFourPhaseTrain;
  } else {
    bad(dir, "emitter order '" + order + "' is not one-phase-per-cycle or four-phase-train");
  }
  if (e.contains("phase_order")) {
    const json& o = e["phase_order"];
    std::array<int, 4> seen{};
    if (!o.is_array() || o.size() != 4) bad(dir, "emitter phase_order must list 4 phases");
    for (int i = 0; i < 4; ++i) {
      if (!o[i].is_number_integer() || o[i].get<int>() < 0 || o[i].get<int>() > 3)
        bad(dir, "emitter phase_order must be a permutation of 0..3");
      p.phase_order[i] = o[i].get<int>();
      ++seen[p.phase_order[i]];
    }
    if (std::count(seen.begin(), seen.end(), 1) != 4)
      bad(dir, "emitter phase_order must be a permutation of 0..3");
  }
  return p;
}

// Share of [e0, e1) inside [w0, w1).
double overlap_share(double w0, double w1, double e0, double e1) {
  return std::max(0.0, std::min(w1, e1) - std::max(w0, e0)) / (e1 - e0);
}

}  // namespace

EmissionSceneManifest read_emission_scene_manifest(const std::string& dir) {
  const fs::path path = fs::path(dir) / "manifest.json";
  std::ifstream in(path);
  if (!in) throw SourceError(path.string() + ": cannot open (is " + dir + " an emission scene?)");
  std::stringstream ss;
  ss << in.rdbuf();
  json j;
  try {
    j = json::parse(ss.str());
  } catch (const json::exception& e) {
    throw SourceError(path.string() + ": not valid JSON (" + e.what() + ")");
  }
  if (!j.is_object()) bad(dir, "expected an object");
  EmissionSceneManifest m;
  const json cam = j.value("camera", json::object());
  if (!cam.is_object()) bad(dir, "'camera' must be an object");
  m.camera = cam.value("model", m.camera);
  m.camera_timing = camera_preset(m.camera, dir);
  m.camera_seed = static_cast<uint32_t>(number(cam, "seed", dir, 1));
  m.frame_duration_ns = std::llround(number(cam, "frame_duration_us", dir, 33333.333) * 1e3);
  m.exposure_ns = std::llround(number(cam, "exposure_us", dir, 1000) * 1e3);
  if (m.exposure_ns <= 0 || m.frame_duration_ns <= 0)
    bad(dir, "camera exposure_us and frame_duration_us must be > 0");
  m.step_ns = std::llround(number(j, "step_s", dir, NAN) * 1e9);
  m.steps = static_cast<int>(number(j, "steps", dir, NAN));
  if (m.step_ns <= 0 || m.steps <= 0) bad(dir, "step_s and steps must be > 0");
  m.start_lead_ns = std::llround(number(j, "start_lead_s", dir, 0.1) * 1e9);
  if (!j.contains("emitters") || !j["emitters"].is_array() || j["emitters"].empty())
    bad(dir, "'emitters' must list at least one emitter");
  for (const json& e : j["emitters"]) {
    if (!e.is_object() || !e.contains("id") || !e["id"].is_number_integer())
      bad(dir, "every emitter needs an integer 'id'");
    m.emitters.emplace_back(e["id"].get<int>(), emitter_params(e, dir));
  }
  if (j.contains("loop")) {
    if (!j["loop"].is_boolean()) bad(dir, "'loop' must be true or false");
    m.loop = j["loop"].get<bool>();
  }
  if (j.contains("truth_log")) {
    if (!j["truth_log"].is_string()) bad(dir, "'truth_log' must be a path");
    m.truth_log = j["truth_log"].get<std::string>();
  }
  return m;
}

EmissionSceneSource::EmissionSceneSource(std::string dir) : dir_(std::move(dir)) {}

void EmissionSceneSource::start() {
  if (!background_) {  // the scene and the phones' clocks start once, not per camera restart
    preload();
    origin_ns_ = monotonic_now_ns() + manifest_.start_lead_ns;
    for (const auto& [id, params] : manifest_.emitters) {
      sim::EmitterTimingParams p = params;
      p.first_cycle_ns += origin_ns_;
      emitters_.emplace_back(id, p);
    }
  }
  model_ = std::make_unique<sim::CameraTimingModel>(manifest_.camera_timing,
                                                    manifest_.camera_seed + ++starts_);
  if (manifest_.camera_timing.geometry.rolling_shutter)
    model_->start(std::max(origin_ns_, monotonic_now_ns()), manifest_.frame_duration_ns,
                  exposure_ns_);
  std::lock_guard<std::mutex> g(triggers_mutex_);
  triggers_.clear();
}

void EmissionSceneSource::preload() {
  manifest_ = read_emission_scene_manifest(dir_);
  exposure_ns_ = manifest_.exposure_ns;
  try {
    background_ = std::make_unique<CaptureFolder>(CaptureFolder::open(dir_ + "/background"));
    if (static_cast<int>(background_->size()) != manifest_.steps)
      throw SourceError(dir_ + "/background: " + std::to_string(background_->size()) +
                        " frames, the manifest says " + std::to_string(manifest_.steps));
    if (manifest_.camera_timing.geometry.stream_rows != camera().height())
      throw SourceError(dir_ + ": camera " + manifest_.camera + " streams " +
                        std::to_string(manifest_.camera_timing.geometry.stream_rows) +
                        " rows, the frames have " + std::to_string(camera().height()));
    for (const auto& [id, params] : manifest_.emitters) {
      for (int phase = 0; phase < 4; ++phase) {
        const std::string sub =
            dir_ + "/emitter-" + std::to_string(id) + "-phase-" + std::to_string(phase);
        const CaptureFolder f = CaptureFolder::open(sub);
        if (f.size() != background_->size() || f.camera().width() != camera().width() ||
            f.camera().height() != camera().height()) {
          throw SourceError(sub + ": needs as many frames as background/, of its size");
        }
        std::vector<SparseImage>& steps = emission_images_[{id, phase}];
        for (std::size_t k = 0; k < f.size(); ++k) {
          const Image im = f.read(k).image;
          if (im.bit_depth != 16)
            throw SourceError(sub + ": emission images must be 16-bit (signal above black)");
          const auto* px = reinterpret_cast<const uint16_t*>(im.bytes.data());
          SparseImage sp;
          for (uint32_t i = 0; i < static_cast<uint32_t>(im.width * im.height); ++i) {
            if (px[i] == 0) continue;
            sp.pixel.push_back(i);
            sp.dn.push_back(static_cast<float>(px[i]) / 256.0f);  // 16-bit signal to 8-bit DN
          }
          steps.push_back(std::move(sp));
        }
      }
    }
    const std::size_t frame_bytes = static_cast<std::size_t>(camera().width()) * camera().height();
    const std::size_t budget = default_sim_preload_bytes();
    for (std::size_t k = 0; k < background_->size() && (k + 1) * 3 * frame_bytes <= budget; ++k) {
      backgrounds_.push_back(background_->read(k));
      if (backgrounds_.back().image.bit_depth != 8)
        throw SourceError(dir_ + "/background: frames must be 8-bit");
    }
  } catch (const CaptureFolderError& e) {
    throw SourceError(e.what());
  }
  if (!manifest_.truth_log.empty()) {
    truth_.open(manifest_.truth_log, std::ios::trunc);
    if (!truth_) throw SourceError(manifest_.truth_log + ": cannot write the truth log");
  }
}

const CapturedFrame& EmissionSceneSource::background(int step) {
  if (step < static_cast<int>(backgrounds_.size())) return backgrounds_[step];
  if (step != late_step_) {
    late_background_ = background_->read(step);
    late_step_ = step;
    if (late_background_.image.bit_depth != 8)
      throw CaptureFolderError(dir_ + "/background: frames must be 8-bit");
  }
  return late_background_;
}

void EmissionSceneSource::stop() {
  std::lock_guard<std::mutex> g(triggers_mutex_);
  triggers_.clear();
}

const CameraModel& EmissionSceneSource::camera() const {
  if (!background_) throw SourceError(dir_ + ": not started");
  return background_->camera();
}

void EmissionSceneSource::set_exposure(uint32_t exposure_us, double) {
  if (exposure_us > 0) exposure_ns_ = int64_t{exposure_us} * 1000;
}

void EmissionSceneSource::fire_at(int64_t start_ns, int64_t exposure_ns) {
  if (start_ns < monotonic_now_ns()) {  // too late to raise the edge: skipped, never late
    ++skipped_triggers_;
    return;
  }
  std::lock_guard<std::mutex> g(triggers_mutex_);
  triggers_.emplace_back(start_ns, exposure_ns);
}

NextStatus EmissionSceneSource::next(SourceFrame* out, int timeout_ms, std::string* error) {
  const sim::CameraTimingParams& p = manifest_.camera_timing;
  sim::SimFrame f;
  if (p.geometry.rolling_shutter) {
    f = model_->next_frame();
  } else {
    std::pair<int64_t, int64_t> t{0, 0};
    {
      std::lock_guard<std::mutex> g(triggers_mutex_);
      if (!triggers_.empty()) {
        t = triggers_.front();
        triggers_.erase(triggers_.begin());
      }
    }
    if (t.first == 0) {  // no edge: the sensor waits, as a camera without a trigger would
      std::this_thread::sleep_for(std::chrono::milliseconds(timeout_ms));
      *error = "no trigger queued";
      return NextStatus::kTimeout;
    }
    f = model_->trigger(t.first, t.second);
  }
  // Handed out when its last row is read, in real time.
  const int64_t readout_end =
      f.metadata.sensor_timestamp_ns +
      (p.geometry.rolling_shutter ? static_cast<int64_t>(p.geometry.readout_ns()) : p.readout_ns);
  sleep_until_ns(readout_end);
  const int64_t mid = f.first_row_exposure_start_ns + f.exposure_ns / 2 +
                      static_cast<int64_t>(p.geometry.readout_ns() / 2);
  int64_t step = (mid - origin_ns_ + manifest_.step_ns / 2) / manifest_.step_ns;
  if (mid < origin_ns_) step = 0;
  if (step >= manifest_.steps) {
    if (!manifest_.loop) return NextStatus::kEnd;
    step %= manifest_.steps;
  }
  std::vector<Lit> lit;
  try {
    compose(f, static_cast<int>(step), &lit);
  } catch (const CaptureFolderError& e) {
    *error = e.what();
    return NextStatus::kBadFrame;
  }
  out->image = image_.view();
  out->sequence = f.metadata.sequence;
  out->exposure_us = static_cast<uint32_t>(f.metadata.exposure_ns / 1000);
  out->timestamp_ns = f.metadata.sensor_timestamp_ns - f.metadata.exposure_ns;
  out->frame_duration_ns = f.metadata.frame_duration_ns;
  out->row_time_ns = static_cast<uint32_t>(
      p.geometry.rolling_shutter ? p.geometry.line_ns * p.geometry.sensor_rows_per_stream_row : 0);
  out->surface = background(static_cast<int>(step)).surface;
  out->name = "step " + std::to_string(step);
  current_sequence_ = f.metadata.sequence;
  log_truth(out->timestamp_ns, static_cast<int>(step), lit);
  return NextStatus::kFrame;
}

void EmissionSceneSource::release(int64_t frame_duration_ns) {
  if (manifest_.camera_timing.geometry.rolling_shutter && frame_duration_ns > 0)
    model_->request(current_sequence_, frame_duration_ns, exposure_ns_);
}

void EmissionSceneSource::compose(const sim::SimFrame& f, int step, std::vector<Lit>* lit) {
  const Image& bg = background(step).image;
  image_ = bg;
  const fw::SensorGeometry& g = manifest_.camera_timing.geometry;
  const int64_t t0 = f.first_row_exposure_start_ns;
  const int64_t t1 = t0 + f.exposure_ns + static_cast<int64_t>(g.readout_ns()) + 1;
  std::vector<float> sum;
  std::vector<double> row_weight(static_cast<std::size_t>(bg.height));
  for (const sim::EmitterTimingModel& m : emitters_) {
    for (const sim::Emission& e : m.emissions_overlapping(t0, t1)) {
      Lit l{e, 0.0};
      const double e0 = static_cast<double>(e.start_ns);
      const double e1 = e0 + static_cast<double>(e.duration_ns);
      for (int r = 0; r < bg.height; ++r) {
        const double w0 = static_cast<double>(t0) + g.row_offset_ns(r);
        row_weight[r] = overlap_share(w0, w0 + static_cast<double>(f.exposure_ns), e0, e1);
        if (row_weight[r] <= 0) continue;
        l.weight = std::max(l.weight, row_weight[r]);
        if (l.first_row < 0) l.first_row = r;
        l.last_row = r;
      }
      if (l.weight <= 0) continue;
      if (sum.empty()) sum.assign(image_.bytes.size(), 0.0f);
      const SparseImage& em = emission_images_.at({e.emitter, e.phase}).at(step);
      for (std::size_t i = 0; i < em.pixel.size(); ++i) {
        const uint32_t px = em.pixel[i];
        sum[px] += static_cast<float>(row_weight[px / bg.width]) * em.dn[i];
      }
      lit->push_back(l);
    }
  }
  if (sum.empty()) return;
  for (std::size_t i = 0; i < sum.size(); ++i) {
    if (sum[i] == 0.0f) continue;
    const float v = static_cast<float>(image_.bytes[i]) + sum[i];
    image_.bytes[i] = static_cast<uint8_t>(std::min(255.0f, std::round(v)));
  }
}

void EmissionSceneSource::log_truth(int64_t timestamp_ns, int step, const std::vector<Lit>& lit) {
  if (!truth_.is_open()) return;
  json j;
  j["timestamp_ns"] = timestamp_ns;
  j["step"] = step;
  j["scene_s"] = static_cast<double>(timestamp_ns - origin_ns_) * 1e-9;
  j["lit"] = json::array();
  for (const Lit& l : lit) {
    j["lit"].push_back({{"emitter", l.emission.emitter},
                        {"phase", l.emission.phase},
                        {"index", l.emission.index},
                        {"start_ns", l.emission.start_ns},
                        {"weight", l.weight},
                        {"rows", {l.first_row, l.last_row}}});
  }
  truth_ << j.dump() << '\n';
  truth_.flush();
}

}  // namespace pt::fw
