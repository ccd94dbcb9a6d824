#include "emitter_lock_stage.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "log.h"
#include "patterntrack/wire/messages.h"
#include "sources/camera_timing.h"

namespace pt::fw {

PassiveLockConfig passive_lock_config(const DaemonConfig& c, uint32_t exposure_us) {
  PassiveLockConfig l;
  SensorGeometry& g = l.geometry;
  g.rolling_shutter = c.camera.sensor != "imx296";
  g.line_ns = static_cast<int64_t>(std::llround(c.lock.line_us * 1000));
  g.stream_rows = c.camera.height;
  double per_row = c.lock.sensor_rows_per_row;
  if (per_row <= 0) {
    const SensorMode mode = default_sensor_mode(c.camera.sensor);
    per_row = mode.empty() ? 1.0 : static_cast<double>(mode.height) / c.camera.height;
  }
  g.sensor_rows_per_stream_row = per_row;
  g.min_frame_ns = c.slot.min_frame_ns;
  g.max_frame_ns = int64_t{c.lock.max_frame_us} * 1000;
  l.frame_period_ns = int64_t{c.camera.frame_duration_us} * 1000;
  l.exposure_ns = int64_t{exposure_us} * 1000;
  l.sweep_exposure_ns = int64_t{c.lock.sweep_exposure_us} * 1000;
  l.emitter_cycle_hz = c.lock.emitter_hz;
  l.target_row_px = c.lock.target_row;
  l.sweep_seed = static_cast<uint32_t>(c.module_id) | 1u;
  return l;
}

FrameMetadata lock_metadata(const SourceFrame& f) {
  FrameMetadata md;
  md.sequence = f.sequence;
  md.exposure_ns = int64_t{f.exposure_us} * 1000;
  md.sensor_timestamp_ns = f.timestamp_ns + md.exposure_ns;
  md.frame_duration_ns = f.frame_duration_ns;
  return md;
}

LockLabel wire_lock_label(const LockOutput& out, uint32_t id_base) {
  LockLabel l;
  const FrameLabel& f = out.frame;
  if (f.emitter > 0 && f.emission_index >= 0) {
    l.emitter = static_cast<uint32_t>(f.emitter) + id_base;
    l.emission_index = f.emission_index;
    l.predicted_start_ns = static_cast<int64_t>(std::llround(f.predicted_start_ns));
    l.caught = f.caught;
    l.locked = f.caught && f.locked;
  }
  std::vector<const BandLabel*> kept;
  for (const BandLabel& b : out.bands) kept.push_back(&b);
  if (kept.size() > wire::kMaxLockBands) {
    std::stable_sort(kept.begin(), kept.end(), [](const BandLabel* a, const BandLabel* b) {
      return a->band.dots > b->band.dots;
    });
    kept.resize(wire::kMaxLockBands);
  }
  std::sort(kept.begin(), kept.end(), [](const BandLabel* a, const BandLabel* b) {
    return a->band.first_row_px < b->band.first_row_px;
  });
  // The wire carries rows in 1/32 px: bands closer than that are one band there.
  constexpr double kRowStep = 1.0 / 32;
  for (const BandLabel* b : kept) {
    LockBand w;
    w.first_row_px = static_cast<float>(b->band.first_row_px);
    w.last_row_px = static_cast<float>(b->band.last_row_px);
    w.several = b->band.several;
    if (b->emitter > 0 && b->emission_index >= 0) {
      w.emitter = static_cast<uint32_t>(b->emitter) + id_base;
      w.emission_index = b->emission_index;
    }
    if (!l.bands.empty() && w.first_row_px <= l.bands.back().last_row_px + kRowStep) {
      LockBand& prev = l.bands.back();
      prev.last_row_px = std::max(prev.last_row_px, w.last_row_px);
      prev.several = true;
      if (prev.emitter != w.emitter || prev.emission_index != w.emission_index) {
        prev.emitter = 0;
        prev.emission_index = 0;
      }
      continue;
    }
    l.bands.push_back(w);
  }
  return l;
}

EmitterLockStage::EmitterLockStage(const DaemonConfig& config, uint32_t exposure_us)
    : config_(passive_lock_config(config, exposure_us)),
      lock_(std::make_unique<PassiveLock>(config_)) {}

void EmitterLockStage::restart(uint32_t exposure_us) {
  config_.exposure_ns = int64_t{exposure_us} * 1000;
  const bool had_plan = !lock_->peer_filter().emitter_ids.empty();
  lock_ = std::make_unique<PassiveLock>(config_);
  locked_ = false;
  id_base_ = highest_id_;
  logged_unmet_ = false;
  if (had_plan) {
    PT_INFO("capture plan dropped: the lock restarted, its emitter tracks start again from "
            << id_base_ + 1 << "; following every emitter");
  }
}

void EmitterLockStage::set_capture_plan(const wire::CapturePlan& plan) {
  PeerFilter filter;
  filter.only_listed = plan.mode == wire::CapturePlan::Mode::kOnly;
  std::string listed;
  for (uint32_t id : plan.emitter_tracks) {
    listed += (listed.empty() ? "" : ", ") + std::to_string(id);
    // Ids of an earlier lock (or never sent) name no emitter of this one.
    if (id > id_base_ && id <= highest_id_)
      filter.emitter_ids.push_back(static_cast<int>(id - id_base_));
  }
  if (filter.only_listed && filter.emitter_ids.empty()) filter.emitter_ids.push_back(-1);
  lock_->set_peer_filter(std::move(filter));
  logged_unmet_ = false;
  if (plan.emitter_tracks.empty()) {
    PT_INFO("capture plan: every emitter");
  } else {
    PT_INFO("capture plan: " << (plan.mode == wire::CapturePlan::Mode::kOnly ? "only" : "all but")
                             << " emitter tracks " << listed);
  }
  log_plan_state();
}

void EmitterLockStage::log_plan_state() {
  const bool unmet = plan_unmet();
  if (unmet && !logged_unmet_) {
    PT_INFO("capture plan: none of its emitter tracks is tracked; following every emitter");
  } else if (!unmet && logged_unmet_) {
    PT_INFO("capture plan: a listed emitter track is tracked again; following the plan");
  }
  logged_unmet_ = unmet;
}

std::vector<LockSteering> EmitterLockStage::start_triggers(int64_t now_ns) {
  std::vector<LockSteering> out;
  for (int i = 0; i <= config_.trigger_lead_frames; ++i) {
    out.push_back({0, lock_->first_trigger_ns(now_ns), config_.sweep_exposure_ns});
  }
  return out;
}

LockSteering EmitterLockStage::on_frame(const SourceFrame& source_frame, DotFrame* frame) {
  rows_.clear();
  for (const Dot& d : frame->dots) rows_.push_back(d.v_px);
  const LockOutput out = lock_->on_frame(lock_metadata(source_frame), rows_);
  frame->lock = wire_lock_label(out, id_base_);
  locked_ = frame->lock->locked;
  highest_id_ = std::max(highest_id_, frame->lock->emitter);
  for (const LockBand& b : frame->lock->bands) highest_id_ = std::max(highest_id_, b.emitter);
  log_plan_state();
  LockSteering s;
  if (config_.geometry.rolling_shutter) {
    s.frame_duration_ns = out.next_frame_duration_ns;
  } else {
    s.trigger_ns = out.next_trigger_ns;
    s.trigger_exposure_ns = out.next_exposure_ns;
  }
  return s;
}

}  // namespace pt::fw
