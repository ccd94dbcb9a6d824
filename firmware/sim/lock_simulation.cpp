#include "lock_simulation.h"

#include <algorithm>
#include <cmath>

namespace pt::sim {

const char* camera_name(CameraKind kind) {
  switch (kind) {
    case CameraKind::kOv5647:
      return "OV5647 1080p mode (640x360)";
    case CameraKind::kOv5647Vga:
      return "OV5647 VGA mode (pinned)";
    case CameraKind::kImx296:
      return "IMX296 trigger";
  }
  return "?";
}

const char* order_name(EmissionOrder order) {
  return order == EmissionOrder::kOnePhasePerCycle ? "one phase per cycle" : "four-phase train";
}

LockScenario standard_scenario(CameraKind camera, EmissionOrder order, int phones, uint32_t seed) {
  LockScenario s;
  s.seed = seed;
  s.camera = camera == CameraKind::kImx296      ? imx296_trigger_mode()
             : camera == CameraKind::kOv5647Vga ? ov5647_vga_mode()
                                                : ov5647_1080p_mode_for_640x360();
  std::mt19937 rng(seed * 104729u + 17u);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  s.camera.sensor_clock_ppm = 40 * unit(rng) - 20;
  s.lock.geometry = s.camera.geometry;
  s.lock.sweep_seed = seed;
  for (int i = 0; i < phones; ++i) {
    EmitterTimingParams e;
    e.order = order;
    e.clock_offset_ppm = 100 * unit(rng) - 50;
    e.drift_ppm_per_min = unit(rng) - 0.5;
    e.first_cycle_ns = s.start_ns - static_cast<int64_t>(unit(rng) * 1e9 / e.cycle_hz);
    const int first = static_cast<int>(unit(rng) * 4) % 4;
    for (int j = 0; j < 4; ++j) e.phase_order[j] = (first + j) % 4;
    s.emitters.push_back(e);
  }
  return s;
}

LockSimulation::LockSimulation(const LockScenario& s)
    : scenario_(s), lock_(s.lock), camera_(s.camera, s.seed * 7919u + 3u), rng_(s.seed) {
  std::uniform_real_distribution<double> row(0.0, s.camera.geometry.stream_rows - 1.0);
  for (std::size_t i = 0; i < s.emitters.size(); ++i) {
    emitters_.emplace_back(static_cast<int>(i), s.emitters[i]);
    for (int phase = 0; phase < 4; ++phase) {
      auto& rows = dot_rows_[{static_cast<int>(i), phase}];
      for (int d = 0; d < s.dots_per_phase; ++d) rows.push_back(row(rng_));
    }
  }
  if (s.camera.geometry.rolling_shutter) {
    camera_.start(s.start_ns, s.lock.frame_period_ns, s.lock.exposure_ns);
  } else {
    for (int i = 0; i <= s.lock.trigger_lead_frames; ++i) {
      pending_triggers_.push_back(lock_.first_trigger_ns(s.start_ns));
      pending_exposures_.push_back(s.lock.sweep_exposure_ns);
    }
  }
}

int LockSimulation::true_emitter_of(int track) const {
  int best = -1, n = 0;
  for (const auto& [key, count] : votes_) {
    if (key.first == track && count > n) best = key.second, n = count;
  }
  return best;
}

std::vector<SimDot> LockSimulation::observe(const SimFrame& f) const {
  const fw::SensorGeometry& g = scenario_.camera.geometry;
  const double readout = g.readout_ns();
  const int64_t t0 = f.first_row_exposure_start_ns;
  const int64_t t1 = t0 + f.exposure_ns + static_cast<int64_t>(readout) + 1;
  std::normal_distribution<double> noise(0.0, scenario_.row_noise_px);
  std::vector<SimDot> dots;
  for (const EmitterTimingModel& m : emitters_) {
    for (const Emission& e : m.emissions_overlapping(t0, t1)) {
      for (double row : dot_rows_.at({e.emitter, e.phase})) {
        const double w0 = static_cast<double>(t0) + g.row_offset_ns(row);
        const double w1 = w0 + static_cast<double>(f.exposure_ns);
        const double e0 = static_cast<double>(e.start_ns);
        const double e1 = e0 + static_cast<double>(e.duration_ns);
        const double overlap = std::max(0.0, std::min(w1, e1) - std::max(w0, e0));
        if (overlap < scenario_.min_overlap * static_cast<double>(e.duration_ns)) continue;
        dots.push_back(
            {std::clamp(row + noise(rng_), 0.0, g.stream_rows - 1.0), e.emitter, e.index});
      }
    }
  }
  return dots;
}

void LockSimulation::score(const SimFrame& f, FrameRecord* r) const {
  const fw::FrameLabel& label = r->output.frame;
  if (label.emitter < 0) return;
  r->true_emitter = true_emitter_of(label.emitter);
  if (r->true_emitter < 0) return;
  const fw::SensorGeometry& g = scenario_.camera.geometry;
  // Target window: the target row's (rolling) or the frame's (global).
  double w0 = static_cast<double>(f.first_row_exposure_start_ns);
  if (g.rolling_shutter) {
    const double row = scenario_.lock.target_row_px >= 0 ? scenario_.lock.target_row_px
                                                         : 0.5 * (g.stream_rows - 1);
    w0 += g.row_offset_ns(row);
  }
  const double w1 = w0 + static_cast<double>(f.exposure_ns);
  const double p = label.predicted_start_ns;
  const auto near = emitters_[r->true_emitter].emissions_overlapping(
      static_cast<int64_t>(p) - 10'000'000, static_cast<int64_t>(p) + 10'000'000);
  if (near.empty()) return;
  const Emission* best = &near.front();
  for (const Emission& e : near) {
    if (std::abs(static_cast<double>(e.start_ns) - p) <
        std::abs(static_cast<double>(best->start_ns) - p))
      best = &e;
  }
  r->timing_error_ns = p - static_cast<double>(best->start_ns);
  r->inside = static_cast<double>(best->start_ns) >= w0 &&
              static_cast<double>(best->start_ns + best->duration_ns) <= w1;
  bool other = false;
  for (const EmitterTimingModel& m : emitters_) {
    for (const Emission& e :
         m.emissions_overlapping(static_cast<int64_t>(w0), static_cast<int64_t>(w1))) {
      if (e.emitter != best->emitter || e.index != best->index) other = true;
    }
  }
  r->clean = r->inside && !other;
  r->locked = r->inside && std::abs(r->timing_error_ns) <= 500'000;
}

FrameRecord LockSimulation::step() {
  const bool rolling = scenario_.camera.geometry.rolling_shutter;
  SimFrame f;
  if (rolling) {
    f = camera_.next_frame();
  } else {
    f = camera_.trigger(pending_triggers_.front(), pending_exposures_.front());
    pending_triggers_.erase(pending_triggers_.begin());
    pending_exposures_.erase(pending_exposures_.begin());
  }
  FrameRecord r;
  r.sequence = f.metadata.sequence;
  r.sensor_timestamp_ns = f.metadata.sensor_timestamp_ns;
  r.dots = observe(f);
  std::vector<double> rows;
  for (const SimDot& d : r.dots) rows.push_back(d.row_px);
  r.output = lock_.on_frame(f.metadata, rows);
  // Votes: which phone's dots fill the bands each track emitter explains.
  std::vector<int> order(rows.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  std::sort(order.begin(), order.end(), [&](int a, int b) { return rows[a] < rows[b]; });
  for (const fw::BandLabel& b : r.output.bands) {
    if (b.emitter < 0) continue;
    for (int i = b.band.first_dot; i < b.band.first_dot + b.band.dots; ++i)
      ++votes_[{b.emitter, r.dots[order[i]].emitter}];
  }
  score(f, &r);
  if (rolling) {
    camera_.request(f.metadata.sequence, r.output.next_frame_duration_ns,
                    r.output.next_exposure_ns);
  } else {
    pending_triggers_.push_back(r.output.next_trigger_ns);
    pending_exposures_.push_back(r.output.next_exposure_ns);
  }
  return r;
}

}  // namespace pt::sim
