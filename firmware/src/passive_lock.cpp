#include "passive_lock.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace pt::fw {
namespace {
double wrap_distance(double a, double b, double cycle) {
  double d = std::fmod(std::abs(a - b), cycle);
  return std::min(d, cycle - d);
}
double wrap_forward(double d, double cycle) {  // into [0, cycle)
  const double r = std::fmod(d, cycle);
  return r < 0 ? r + cycle : r;
}
}  // namespace

std::string validate_lock_config(const PassiveLockConfig& c) {
  std::ostringstream why;
  const SensorGeometry& g = c.geometry;
  if (!g.valid()) {
    why << "sensor geometry incomplete (stream rows, line time, minimum frame length)";
  } else if (c.frame_period_ns < g.min_frame_ns) {
    why << "frame period " << c.frame_period_ns / 1000 << " us is below the sensor mode's "
        << "minimum frame length " << g.min_frame_ns / 1000 << " us";
  } else if (c.exposure_ns <= 0 || c.sweep_exposure_ns <= 0) {
    why << "exposure must be positive";
  } else if (g.rolling_shutter &&
             c.exposure_ns > g.min_frame_ns - g.frame_integration_diff_lines * g.line_ns) {
    why << "exposure " << c.exposure_ns / 1000 << " us does not fit the shortest frame";
  } else if (!(c.emitter_cycle_hz > 1 && c.emitter_cycle_hz < 1000)) {
    why << "emitter cycle " << c.emitter_cycle_hz << " Hz out of range";
  } else if (c.target_row_px >= g.stream_rows) {
    why << "target row " << c.target_row_px << " outside the stream's " << g.stream_rows << " rows";
  } else if (c.trigger_lead_frames < 0 || c.max_control_delay_frames < 1) {
    why << "trigger lead and control delay bound must be >= 0 and >= 1";
  }
  return why.str();
}

PassiveLock::PassiveLock(const PassiveLockConfig& config)
    : config_(config),
      cycle_ns_(1e9 / config.emitter_cycle_hz),
      discovery_(cycle_ns_, config.discovery),
      delay_(config.max_control_delay_frames, std::max<int64_t>(1000, 2 * config.geometry.line_ns)),
      sweep_state_(config.sweep_seed * 2654435761u + 1u) {
  const std::string why = validate_lock_config(config);
  if (!why.empty()) throw std::invalid_argument("passive lock: " + why);
}

const EmitterTrack* PassiveLock::track(int id) const {
  for (const EmitterTrack& t : tracks_) {
    if (t.id() == id) return &t;
  }
  return nullptr;
}

double PassiveLock::sweep_fraction() {
  sweep_state_ ^= sweep_state_ << 13;
  sweep_state_ ^= sweep_state_ >> 17;
  sweep_state_ ^= sweep_state_ << 5;
  return static_cast<double>(sweep_state_ % 1024) / 1024.0;
}

double PassiveLock::row_target_offset_ns() const {
  const SensorGeometry& g = config_.geometry;
  const double row = config_.target_row_px >= 0 ? config_.target_row_px : 0.5 * (g.stream_rows - 1);
  return g.row_offset_ns(row) - 0.5 * static_cast<double>(config_.exposure_ns);
}

void PassiveLock::update_tracks(const FrameCoverage& c, const std::vector<EmissionBand>& bands) {
  const int64_t centre = (c.first_ns + c.last_ns) / 2;
  for (EmitterTrack& t : tracks_) {
    t.predict(centre);
    t.update(c, bands);
  }
  // Lost tracks go; two tracks on one pulse keep the elder.
  tracks_.erase(std::remove_if(tracks_.begin(), tracks_.end(),
                               [](const EmitterTrack& t) { return t.lost(); }),
                tracks_.end());
  for (std::size_t i = 0; i < tracks_.size(); ++i) {
    for (std::size_t j = i + 1; j < tracks_.size();) {
      const double a = tracks_[i].predicted_ns(tracks_[i].nearest_index(centre));
      const double b = tracks_[j].predicted_ns(tracks_[j].nearest_index(centre));
      if (wrap_distance(a, b, cycle_ns_) < 300'000) {
        tracks_.erase(tracks_.begin() + static_cast<std::ptrdiff_t>(j));
      } else {
        ++j;
      }
    }
  }
  std::vector<double> taken;
  for (const EmitterTrack& t : tracks_) taken.push_back(t.predicted_ns(t.nearest_index(centre)));
  const double window = static_cast<double>(
      config_.geometry.rolling_shutter ? config_.exposure_ns : config_.sweep_exposure_ns);
  const double exclusion = 0.75 * window + 300'000;
  for (const PulseCandidate& p : discovery_.candidates(taken, exclusion)) {
    if (static_cast<double>(p.latest_ns - p.earliest_ns) > 1.5 * window + 100'000) continue;
    tracks_.emplace_back(next_track_id_++, p.earliest_ns, p.latest_ns, cycle_ns_, config_.track);
  }
  regroup();
}

const EmitterTrack* PassiveLock::slot_track(const EmitterInfo& e, std::size_t slot) const {
  return e.track_ids[slot] >= 0 ? track(e.track_ids[slot]) : nullptr;
}

std::optional<EmitterInfo> PassiveLock::partial_train(const double phase[3],
                                                      const int ids[3]) const {
  const double g1 = wrap_forward(phase[1] - phase[0], cycle_ns_);
  const double g2 = wrap_forward(phase[2] - phase[1], cycle_ns_);
  const double tol = static_cast<double>(config_.train_spacing_tolerance_ns);
  if (g1 + g2 > static_cast<double>(config_.train_max_span_ns) || std::min(g1, g2) < 2 * tol)
    return std::nullopt;
  EmitterInfo e;
  if (std::abs(g1 - g2) <= tol) {  // three in a row: the fourth before or after them
    const double spacing = 0.5 * (g1 + g2);
    e.track_ids = {ids[0], ids[1], ids[2], -1};
    e.slot_offset_ns = {0, g1, g1 + g2, g1 + g2 + spacing};
    e.alt_missing_offset_ns = cycle_ns_ - spacing;
  } else if (std::abs(g1 - 2 * g2) <= tol) {  // the second of four missing
    e.track_ids = {ids[0], -1, ids[1], ids[2]};
    e.slot_offset_ns = {0, g1 - g2, g1, g1 + g2};
  } else if (std::abs(g2 - 2 * g1) <= tol) {  // the third of four missing
    e.track_ids = {ids[0], ids[1], -1, ids[2]};
    e.slot_offset_ns = {0, g1, 2 * g1, g1 + g2};
  } else {
    return std::nullopt;
  }
  e.id = *std::min_element(ids, ids + 3);
  return e;
}

template <typename PhaseOf>
bool PassiveLock::crowded_train(const EmitterInfo& e, const PhaseOf& phase_of) const {
  // A train with an empty slot whose span holds a pulse that fits none of
  // its slots was grouped from several phones' pulses: it dissolves.
  std::size_t anchor = 0;
  while (slot_track(e, anchor) == nullptr) ++anchor;
  const double base = phase_of(*slot_track(e, anchor)) - e.slot_offset_ns[anchor];
  double lo = 1e300, hi = -1e300;
  for (std::size_t k = 0; k < e.track_ids.size(); ++k) {
    if (e.track_ids[k] < 0) continue;
    lo = std::min(lo, e.slot_offset_ns[k]);
    hi = std::max(hi, e.slot_offset_ns[k]);
  }
  const double margin = 0.5 * (hi - lo);
  const double tol = static_cast<double>(config_.train_spacing_tolerance_ns);
  for (const EmitterTrack& t : tracks_) {
    if (std::find(e.track_ids.begin(), e.track_ids.end(), t.id()) != e.track_ids.end()) continue;
    const double p = phase_of(t);
    if (wrap_forward(p - (base + lo - margin), cycle_ns_) > hi - lo + 2 * margin) continue;
    bool fits = false;
    for (std::size_t k = 0; k < e.track_ids.size(); ++k) {
      if (e.track_ids[k] >= 0) continue;
      fits |= wrap_distance(p, base + e.slot_offset_ns[k], cycle_ns_) <= tol;
      fits |= e.alt_missing_offset_ns >= 0 &&
              wrap_distance(p, base + e.alt_missing_offset_ns, cycle_ns_) <= tol;
    }
    if (!fits) return true;
  }
  return false;
}

void PassiveLock::regroup() {
  // Groups once formed stay (their members keep their train slots; a lost
  // member leaves its slot empty, a group with one member left dissolves).
  // Tracks in no group are sorted by phase of the cycle at a common time and
  // searched: first for the empty slots of groups, then for four evenly
  // spaced pulses, then for three that fit a train with one slot missing.
  const double ref = last_md_ ? static_cast<double>(last_md_->sensor_timestamp_ns) : 0.0;
  auto phase_of = [&](const EmitterTrack& t) {
    return wrap_forward(t.predicted_ns(t.nearest_index(ref)) - ref, cycle_ns_);
  };
  std::vector<EmitterInfo> out;
  std::vector<int> grouped;
  for (EmitterInfo e : emitters_) {
    if (e.track_ids.size() < 2) continue;
    int alive = 0;
    for (int& id : e.track_ids) {
      if (id >= 0 && track(id) == nullptr) id = -1;
      alive += id >= 0;
    }
    // A member that drifts off its slot is another phone's pulse: it leaves.
    std::size_t anchor = 0;
    while (anchor < e.track_ids.size() && slot_track(e, anchor) == nullptr) ++anchor;
    for (std::size_t k = anchor + 1; alive >= 2 && k < e.track_ids.size(); ++k) {
      const EmitterTrack* a = slot_track(e, anchor);
      const EmitterTrack* t = slot_track(e, k);
      if (!t) continue;
      const double want = phase_of(*a) - e.slot_offset_ns[anchor] + e.slot_offset_ns[k];
      const double slack = 3 * static_cast<double>(config_.train_spacing_tolerance_ns) +
                           2 * (a->sigma_ns() + t->sigma_ns());
      if (wrap_distance(phase_of(*t), want, cycle_ns_) > slack) {
        e.track_ids[k] = -1;
        --alive;
      }
    }
    if (alive < 2) continue;
    if (alive < static_cast<int>(e.track_ids.size()) && crowded_train(e, phase_of)) continue;
    for (int id : e.track_ids) {
      if (id >= 0) grouped.push_back(id);
    }
    for (std::size_t k = 0; k < e.track_ids.size(); ++k) {
      if (const EmitterTrack* t = slot_track(e, k)) {
        e.period_ns = t->period_ns();
        break;
      }
    }
    out.push_back(e);
  }
  struct Item {
    int id;
    double phase;
    double period;
  };
  std::vector<Item> items;
  for (const EmitterTrack& t : tracks_) {
    if (std::find(grouped.begin(), grouped.end(), t.id()) != grouped.end()) continue;
    items.push_back({t.id(), phase_of(t), t.period_ns()});
  }
  std::sort(items.begin(), items.end(),
            [](const Item& a, const Item& b) { return a.phase < b.phase; });
  const int n = static_cast<int>(items.size());
  std::vector<bool> used(n, false);
  const double tol = static_cast<double>(config_.train_spacing_tolerance_ns);
  // Empty slots: the unused track at the slot's expected phase.
  for (EmitterInfo& e : out) {
    std::size_t anchor = 0;
    while (slot_track(e, anchor) == nullptr) ++anchor;
    const double anchor_phase = phase_of(*slot_track(e, anchor));
    for (std::size_t k = 0; k < e.track_ids.size(); ++k) {
      if (e.track_ids[k] >= 0) continue;
      for (int i = 0; i < n; ++i) {
        if (used[i]) continue;
        const double want = anchor_phase - e.slot_offset_ns[anchor] + e.slot_offset_ns[k];
        const double alt = anchor_phase - e.slot_offset_ns[anchor] + e.alt_missing_offset_ns;
        const bool at_alt =
            e.alt_missing_offset_ns >= 0 && wrap_distance(items[i].phase, alt, cycle_ns_) <= tol;
        if (!at_alt && wrap_distance(items[i].phase, want, cycle_ns_) > tol) continue;
        if (at_alt) e.slot_offset_ns[k] = e.alt_missing_offset_ns;
        e.alt_missing_offset_ns = -1;
        e.track_ids[k] = items[i].id;
        used[i] = true;
        break;
      }
    }
  }
  for (int i = 0; n >= 4 && i < n; ++i) {
    double s[3];
    bool ok = true;
    for (int m = 0; m < 3 && ok; ++m) {
      const int a = (i + m) % n, b = (i + m + 1) % n;
      ok = !used[a] && !used[b];
      s[m] = wrap_forward(items[b].phase - items[a].phase, cycle_ns_);
    }
    if (!ok || s[0] + s[1] + s[2] > static_cast<double>(config_.train_max_span_ns)) continue;
    const double mean = (s[0] + s[1] + s[2]) / 3;
    if (std::abs(s[0] - mean) > tol || std::abs(s[1] - mean) > tol || std::abs(s[2] - mean) > tol)
      continue;
    EmitterInfo e;
    double offset = 0;
    for (int m = 0; m < 4; ++m) {
      used[(i + m) % n] = true;
      e.track_ids.push_back(items[(i + m) % n].id);
      e.slot_offset_ns.push_back(offset);
      if (m < 3) offset += s[m];
    }
    e.id = *std::min_element(e.track_ids.begin(), e.track_ids.end());
    e.period_ns = items[i].period;
    out.push_back(e);
  }
  // A partial train only where no other pulse is near: among several phones'
  // pulses three fit some spacing by chance.
  auto isolated = [&](int a, int c, double margin) {
    const double from = items[a].phase - margin;
    const double span = wrap_forward(items[c].phase - items[a].phase, cycle_ns_) + 2 * margin;
    for (const EmitterTrack& t : tracks_) {
      if (t.id() == items[a].id || t.id() == items[(a + 1) % n].id || t.id() == items[c].id)
        continue;
      if (wrap_forward(phase_of(t) - from, cycle_ns_) <= span) return false;
    }
    return true;
  };
  // Only once the whole cycle was looked at: before, the missing pulse may
  // simply not have been seen yet, and other phones' pulses neither.
  const bool swept = discovery_.covered_fraction() >= 0.98;
  for (int i = 0; swept && n >= 3 && i < n; ++i) {
    const int a = i, b = (i + 1) % n, c = (i + 2) % n;
    if (used[a] || used[b] || used[c]) continue;
    const double spacing = wrap_forward(items[c].phase - items[a].phase, cycle_ns_) / 2;
    if (!isolated(a, c, 1.5 * spacing)) continue;
    const double phase[3] = {items[a].phase, items[b].phase, items[c].phase};
    const int ids[3] = {items[a].id, items[b].id, items[c].id};
    std::optional<EmitterInfo> e = partial_train(phase, ids);
    if (!e) continue;
    used[a] = used[b] = used[c] = true;
    e->period_ns = items[a].period;
    out.push_back(*e);
  }
  for (int i = 0; i < n; ++i) {
    if (!used[i]) out.push_back({items[i].id, {items[i].id}, {0}, -1, items[i].period});
  }
  std::sort(out.begin(), out.end(),
            [](const EmitterInfo& a, const EmitterInfo& b) { return a.id < b.id; });
  emitters_ = std::move(out);
}

int64_t PassiveLock::emission_index(const EmitterInfo& e, int track_id, int64_t track_index) const {
  if (e.track_ids.size() == 1) return track_index;
  const auto slot = static_cast<std::size_t>(
      std::find(e.track_ids.begin(), e.track_ids.end(), track_id) - e.track_ids.begin());
  std::size_t anchor = 0;
  while (anchor < e.track_ids.size() && slot_track(e, anchor) == nullptr) ++anchor;
  const EmitterTrack* t = track(track_id);
  if (slot >= e.track_ids.size() || anchor >= e.track_ids.size() || !t) return -1;
  // The anchor's pulse of the same train numbers the train.
  const double anchor_ns =
      t->predicted_ns(track_index) - e.slot_offset_ns[slot] + e.slot_offset_ns[anchor];
  const int64_t train = slot_track(e, anchor)->nearest_index(anchor_ns);
  return train * static_cast<int64_t>(e.track_ids.size()) + static_cast<int64_t>(slot);
}

std::vector<int> PassiveLock::active_peers() const {
  const std::vector<int>& ids = filter_.emitter_ids;
  std::vector<int> out;
  for (const EmitterInfo& e : emitters_) {
    const bool listed = std::find(ids.begin(), ids.end(), e.id) != ids.end();
    if (listed == filter_.only_listed) out.push_back(e.id);
  }
  if (out.empty() && filter_.only_listed) {
    for (const EmitterInfo& e : emitters_) out.push_back(e.id);
  }
  return out;
}

bool PassiveLock::peer_filter_unmet() const {
  if (!filter_.only_listed) return false;
  const std::vector<int>& ids = filter_.emitter_ids;
  return std::none_of(emitters_.begin(), emitters_.end(), [&](const EmitterInfo& e) {
    return std::find(ids.begin(), ids.end(), e.id) != ids.end();
  });
}

int PassiveLock::pick_track(const EmitterInfo& e) const {
  if (e.track_ids.size() == 1) return e.track_ids.front();
  // The pulse of the train farthest from every other emitter's pulses.
  const double ref = last_md_ ? static_cast<double>(last_md_->sensor_timestamp_ns) : 0.0;
  int best = -1;
  double best_clear = -1;
  for (int id : e.track_ids) {
    const EmitterTrack* t = id >= 0 ? track(id) : nullptr;
    if (!t) continue;
    const double at = t->predicted_ns(t->nearest_index(ref));
    double clear = cycle_ns_;
    for (const EmitterTrack& o : tracks_) {
      if (std::find(e.track_ids.begin(), e.track_ids.end(), o.id()) != e.track_ids.end()) continue;
      clear = std::min(clear, wrap_distance(at, o.predicted_ns(o.nearest_index(at)), cycle_ns_));
    }
    if (clear > best_clear + 1000) best = id, best_clear = clear;
  }
  return best;
}

int64_t PassiveLock::plan_rolling(const FrameMetadata& md, int* refused) {
  const SensorGeometry& g = config_.geometry;
  const double nominal = static_cast<double>(config_.frame_period_ns);
  const double line = static_cast<double>(g.line_ns);
  auto quantise = [&](double want_ns) {
    want_ns += carry_ns_;
    auto d = static_cast<int64_t>(std::llround(want_ns / line) * line);
    const auto shortest =
        static_cast<int64_t>(std::ceil(static_cast<double>(g.min_frame_ns) / line) * line);
    d = std::clamp(d, shortest, g.max_frame_ns);
    carry_ns_ = std::clamp(want_ns - static_cast<double>(d), -line, line);
    return d;
  };
  const std::vector<int> peers = active_peers();
  const auto delay = delay_.delay_frames();
  if (!delay || peers.empty()) {
    // Sweep: lengthen by up to half a cycle, a different amount each frame.
    carry_ns_ = 0;
    return quantise(nominal + std::floor(sweep_fraction() * 24) / 24 * 0.5 * cycle_ns_);
  }
  const int d = *delay;
  // Start of frame n + d: this frame's duration, then the requests already queued.
  double span = static_cast<double>(md.frame_duration_ns > 0 ? md.frame_duration_ns
                                                             : config_.frame_period_ns);
  for (int j = 1; j < d; ++j) {
    const auto it = requests_.find(md.sequence + j - d);
    span += it != requests_.end() ? static_cast<double>(it->second) : nominal;
  }
  const double start = static_cast<double>(md.sensor_timestamp_ns) + rate_ * span;
  const uint32_t steered = md.sequence + d + 1;
  Plan plan;
  plan.emitter = peers[plans_++ % peers.size()];
  const EmitterInfo& e = *std::find_if(emitters_.begin(), emitters_.end(),
                                       [&](const EmitterInfo& x) { return x.id == plan.emitter; });
  plan.track = pick_track(e);
  const EmitterTrack* t = track(plan.track);
  // Frame n + d's length x puts pulse k at the target row of frame n + d + 1.
  const double offset = row_target_offset_ns();
  const double shortest = rate_ * static_cast<double>(g.min_frame_ns);
  const double lo = std::max(shortest, rate_ * nominal - 0.5 * cycle_ns_);
  int64_t k = t->nearest_index(start + rate_ * nominal + offset);
  auto x_of = [&](int64_t i) { return t->predicted_ns(i) - offset - start; };
  if (x_of(k) < shortest) ++*refused;  // the nearest pulse would need a frame below the minimum
  while (x_of(k) < lo) ++k;
  while (x_of(k - 1) >= lo) --k;
  plan.track_index = k;
  plan.emission_index = emission_index(e, plan.track, k);
  plan.predicted_ns = t->predicted_ns(k);
  rolling_plans_[steered] = plan;
  while (!rolling_plans_.empty() && rolling_plans_.begin()->first + 8 < md.sequence)
    rolling_plans_.erase(rolling_plans_.begin());
  return quantise(x_of(k) / rate_);
}

PassiveLock::Trigger PassiveLock::plan_trigger() {
  const SensorGeometry& g = config_.geometry;
  const double nominal = static_cast<double>(config_.frame_period_ns);
  const double prev = static_cast<double>(last_trigger_ns_);
  const std::vector<int> peers = active_peers();
  const bool swept = discovery_.covered_fraction() >= 0.98;
  const bool scan =
      config_.scan_every_frames > 0 && ++frames_since_scan_ >= config_.scan_every_frames;
  Trigger out{0, config_.sweep_exposure_ns, Plan{}};
  if (peers.empty() || !swept || scan) {
    frames_since_scan_ = 0;
    // Step the window by 0.8 of its length through the cycle, so that trigger
    // latency leaves no gaps (a random phase when scanning).
    const double step = scan && swept && !peers.empty()
                            ? sweep_fraction() * cycle_ns_
                            : 0.8 * static_cast<double>(config_.sweep_exposure_ns);
    out.start_ns = static_cast<int64_t>(prev + nominal + step);
  } else {
    Plan plan;
    plan.emitter = peers[plans_++ % peers.size()];
    const EmitterInfo& e =
        *std::find_if(emitters_.begin(), emitters_.end(),
                      [&](const EmitterInfo& x) { return x.id == plan.emitter; });
    plan.track = pick_track(e);
    const EmitterTrack* t = track(plan.track);
    const double exposure = static_cast<double>(config_.exposure_ns);
    // Wide histogram: put the window's leading edge on its median, so either
    // outcome halves it; sharp: centre the window on the pulse.
    const bool refine = t->sigma_ns() > static_cast<double>(config_.refine_sigma_ns);
    auto start_of = [&](int64_t i) {
      return refine ? t->median_ns(i) : t->predicted_ns(i) - 0.5 * exposure;
    };
    const double lo = std::max(static_cast<double>(g.min_frame_ns), nominal - 0.5 * cycle_ns_);
    int64_t k = t->nearest_index(prev + nominal);
    while (start_of(k) - prev < lo) ++k;
    while (start_of(k - 1) - prev >= lo) --k;
    plan.track_index = k;
    plan.emission_index = emission_index(e, plan.track, k);
    plan.predicted_ns = t->predicted_ns(k);
    out.start_ns = static_cast<int64_t>(start_of(k));
    out.exposure_ns = config_.exposure_ns;
    out.plan = plan;
  }
  last_trigger_ns_ = out.start_ns;
  return out;
}

int64_t PassiveLock::first_trigger_ns(int64_t now_ns) {
  if (triggers_.empty() && last_trigger_ns_ == 0)
    last_trigger_ns_ = now_ns - config_.frame_period_ns;
  triggers_.push_back(plan_trigger());
  return triggers_.back().start_ns;
}

LockOutput PassiveLock::on_frame(const FrameMetadata& md, const std::vector<double>& rows) {
  const SensorGeometry& g = config_.geometry;
  LockOutput out;
  // Sensor clock against module clock, from frame intervals and their echoed durations.
  if (last_md_ && md.sequence == last_md_->sequence + 1 && last_md_->frame_duration_ns > 0) {
    const double measured =
        static_cast<double>(md.sensor_timestamp_ns - last_md_->sensor_timestamp_ns);
    const double echoed = static_cast<double>(last_md_->frame_duration_ns);
    if (std::abs(measured / echoed - 1.0) < 0.01) {
      intervals_.emplace_back(measured, echoed);
      if (intervals_.size() > 32) intervals_.erase(intervals_.begin());
      double m = 0, e = 0;
      for (const auto& [a, b] : intervals_) m += a, e += b;
      rate_ = m / e;
    }
  }
  if (g.rolling_shutter) delay_.on_frame(md.sequence, md.frame_duration_ns);
  const std::vector<EmissionBand> bands = find_emission_bands(md, g, rows, config_.bands);
  const FrameCoverage coverage = frame_coverage(md, g);
  discovery_.add_frame(coverage, bands);
  last_md_ = md;
  update_tracks(coverage, bands);

  // What this frame was steered at.
  std::optional<Plan> plan;
  if (g.rolling_shutter) {
    if (auto it = rolling_plans_.find(md.sequence); it != rolling_plans_.end()) plan = it->second;
  } else {
    const int64_t exposure_start = md.sensor_timestamp_ns - md.exposure_ns;
    while (!triggers_.empty() && triggers_.front().start_ns < exposure_start - 1'000'000)
      triggers_.erase(triggers_.begin());
    if (!triggers_.empty() &&
        std::llabs(triggers_.front().start_ns - exposure_start) <= 1'000'000) {
      if (triggers_.front().plan.track >= 0) plan = triggers_.front().plan;
      triggers_.erase(triggers_.begin());
    }
  }
  if (plan && track(plan->track)) {
    const EmitterTrack* t = track(plan->track);
    out.frame.emitter = plan->emitter;
    out.frame.emission_index = plan->emission_index;
    out.frame.predicted_start_ns = t->predicted_ns(plan->track_index);
    for (const EmissionBand& b : bands) {
      if (out.frame.predicted_start_ns >= static_cast<double>(b.earliest_ns) &&
          out.frame.predicted_start_ns <= static_cast<double>(b.latest_ns))
        out.frame.caught = true;
    }
    out.frame.locked =
        out.frame.caught && t->sigma_ns() <= static_cast<double>(config_.locked_sigma_ns);
  }
  // Every band: the tracked pulse that explains it best.
  for (const EmissionBand& b : bands) {
    BandLabel label{b, -1, -1};
    const double mid = 0.5 * static_cast<double>(b.earliest_ns + b.latest_ns);
    double best = 1e300;
    for (const EmitterInfo& e : emitters_) {
      for (int id : e.track_ids) {
        const EmitterTrack* t = id >= 0 ? track(id) : nullptr;
        if (!t) continue;
        const int64_t k = t->nearest_index(mid);
        const double at = t->predicted_ns(k);
        const double slack = 2 * t->sigma_ns();
        if (at < static_cast<double>(b.earliest_ns) - slack ||
            at > static_cast<double>(b.latest_ns) + slack)
          continue;
        if (std::abs(at - mid) < best) {
          best = std::abs(at - mid);
          label.emitter = e.id;
          label.emission_index = emission_index(e, id, k);
        }
      }
    }
    out.bands.push_back(label);
  }
  if (g.rolling_shutter) {
    out.next_frame_duration_ns = plan_rolling(md, &out.refused_short_frames);
    out.next_exposure_ns = config_.exposure_ns;
    requests_[md.sequence] = out.next_frame_duration_ns;
    while (requests_.size() > 64) requests_.erase(requests_.begin());
    delay_.on_request(md.sequence, out.next_frame_duration_ns);
  } else {
    triggers_.push_back(plan_trigger());
    out.next_trigger_ns = triggers_.back().start_ns;
    out.next_exposure_ns = triggers_.back().exposure_ns;
  }
  return out;
}

}  // namespace pt::fw
