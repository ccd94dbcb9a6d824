#include "patterntrack/pose/tracker.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace pt::pose {
namespace {

// Rotation vector of R (radians), inverse of so3_exp.
Eigen::Vector3d so3_log(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

// A search result the tracker may take: ok, or ambiguous (the pose passed every
// test but one frame could not tell it from its runner-up; the track can).
bool usable(const PoseEstimate& f) { return f.ok || f.ambiguous; }

}  // namespace

Tracker::Tracker(const PatternModel& model, TrackerOptions options, EstimatorOptions estimator)
    : est_(model, std::move(estimator)), opt_(options) {}

Rigid Tracker::predict(double dt) const {
  return Rigid{so3_exp(w_ * dt) * pose_.R, pose_.t + v_ * dt};
}

bool Tracker::passes_gate(const Rigid& T, const Rigid& pred, double dt) const {
  return (T.t - pred.t).norm() <= std::max(opt_.gate_floor, opt_.max_speed * dt);
}

bool Tracker::turns_plausibly(const Rigid& T, const Rigid& pred, double dt) const {
  return rotation_angle_between(T.R, pred.R) <= opt_.max_turn_rate * std::max(0.0, dt);
}

bool Tracker::accept(PoseEstimate& e, double timestamp) {
  const Rigid meas = e.T_viewer_projector;
  e.raw_T_viewer_projector = meas;
  const double dt = timestamp - last_time_;
  const bool restart = !have_ || !turns_plausibly(meas, predict(dt), dt);
  if (restart) identity_open_ = e.ambiguous;
  e.ok = true;
  e.ambiguous = false;
  e.reason.clear();
  if (restart) {
    pose_ = meas;
    v_.setZero();
    w_.setZero();
  } else {
    const Rigid pred = predict(dt);
    const Eigen::Vector3d r = meas.t - pred.t;
    const Eigen::Vector3d dr = so3_log(meas.R * pred.R.transpose());
    pose_.t = pred.t + opt_.alpha * r;
    pose_.R = so3_exp(opt_.alpha * dr) * pred.R;
    if (dt > 0.0) {
      v_ += (opt_.beta / dt) * r;
      w_ += (opt_.beta / dt) * dr;
    }
  }
  have_ = true;
  last_time_ = timestamp;
  e.T_viewer_projector = pose_;
  return restart;
}

void Tracker::weigh_twin(const Eigen::Matrix3Xd& points, PoseEstimate& e, double timestamp,
                         double dt, bool fresh) {
  if (!opt_.resolve_twin || !est_.index().has_twin()) {
    identity_open_ = false;  // no twin weighed: the track takes the search's word
    return;
  }
  if (fresh) {  // a new identity (the filter restarted): start weighing afresh
    evidence_ = 0.0;
    twin_ruled_out_ = false;
    twin_quiet_until_ = -1e300;
  }
  evidence_ *= std::exp(-std::max(0.0, dt) / opt_.twin_memory);
  if (timestamp < twin_quiet_until_) return;
  // The twin of this frame's own measurement: no drift of a separately tracked twin.
  const PoseEstimate twin = est_.twin_of(points, e);
  const double n = static_cast<double>(points.cols());
  // The twin's refined cost is the evidence, also when it fails the estimator's fit
  // test on this frame (a frame the track fits poorly too); too few dots is no twin.
  if (twin.inliers < opt_.min_track_fraction * e.inliers) {
    evidence_ = 0.0;
    twin_quiet_until_ = timestamp + opt_.twin_recheck;
    identity_open_ = false;  // the twin does not explain the frame
    twin_ruled_out_ = true;
    return;
  }
  // Each side in its labelling that fits best: the frames cannot tell the phase, and a
  // row shift off its best costs a side more than what tells the twin from the truth.
  const PoseEstimate a = best_labelling(points, twin);
  const PoseEstimate t = best_labelling(points, e);
  // One frame's say is bounded: a frame that fits neither well (a partial or doubled
  // pattern, a reflection) must not settle the question for twin_recheck seconds.
  const double frame_evidence = n * (a.cost - t.cost);
  evidence_ += std::clamp(frame_evidence, -opt_.twin_frame_clip, opt_.twin_frame_clip);
  if (evidence_ < -opt_.twin_switch) {
    // The twin explains the dots better: it becomes the track, with the phases its
    // labels show (all of them moved).
    const PoseEstimate s = est_.refine_from(points, a.T_viewer_projector, opt_.track_tolerance);
    pose_ = s.T_viewer_projector;
    e.T_viewer_projector = pose_;
    e.raw_T_viewer_projector = pose_;
    e.matches = s.matches;
    e.inliers = s.inliers;
    e.rms = s.rms;
    e.cost = s.cost;
    e.matched_phases = s.matched_phases;
    e.phase_shifts = s.phase_shifts;
    e.possible_phases = s.possible_phases;
    e.source = "twin";
    evidence_ = -evidence_;
    twin_ruled_out_ = false;
  } else if (evidence_ > opt_.twin_settled) {
    // Settled for the track. The evidence is kept (and fades meanwhile): weighing
    // again from zero would let one noisy frame that favours the twin flip the track.
    twin_quiet_until_ = timestamp + opt_.twin_recheck;
  }
  // The identity is known once the evidence against the twin is as clear as an
  // unambiguous single frame's (the estimator's ambiguity_scale and max_ambiguity).
  const EstimatorOptions& eo = est_.options();
  twin_ruled_out_ = std::exp(-std::max(0.0, evidence_) / eo.ambiguity_scale) < eo.max_ambiguity;
  if (twin_ruled_out_) identity_open_ = false;
}

bool Tracker::twin_evidence_turns(double frame_evidence) {
  evidence_ += std::clamp(frame_evidence, -opt_.twin_frame_clip, opt_.twin_frame_clip);
  return evidence_ < -opt_.twin_switch;
}

void Tracker::report_identity(PoseEstimate& e) const {
  if (!identity_open_ || !e.ok) return;
  e.ok = false;
  e.ambiguous = true;
  e.reason = "ambiguous: the roll twin explains the frames as well so far";
}

std::map<int, double> Tracker::screen_phase_shifts(const Eigen::Matrix3Xd& points,
                                                   const PoseEstimate& e) const {
  const PatternIndex& index = est_.index();
  const RefineOptions& ro = est_.options().refine;
  const int n = static_cast<int>(points.cols());
  std::map<int, double> best;  // rows -> cheapest parity's screened cost
  if (static_cast<int>(e.matches.size()) != n) return best;
  // The points e was refined on (its matches and cost are theirs).
  const Eigen::Matrix3Xd P = est_.on_surface(points);
  // Screened like the estimator's phase sweep: one Gauss-Newton step on the relabelled
  // dots, a dot that leaves the lattice costing as much as an unmatched one.
  const double clip_half = 0.5 * ro.cost_clip * ro.cost_clip;
  auto screened = [&](const std::vector<int>& labels, const Rigid& T_pv) {
    int count = 0;
    for (const int id : labels) count += id >= 0;
    return gauss_newton_cost(index, P, labels, T_pv, ro) + clip_half * (n - count);
  };
  const Rigid T_pv = e.raw_T_viewer_projector.inverse();
  std::vector<int> relabel(e.matches.size());
  for (const PhaseShift& ps : index.phase_shifts()) {
    for (std::size_t i = 0; i < relabel.size(); ++i)
      relabel[i] = e.matches[i] >= 0 ? index.rotated_dot(ps.Q, e.matches[i]) : -1;
    const double c = screened(relabel, Rigid{ps.Q, Eigen::Vector3d::Zero()} * T_pv);
    auto it = best.find(ps.rows);
    if (it == best.end() || c < it->second) best[ps.rows] = c;
  }
  best[0] = screened(e.matches, T_pv);
  return best;
}

PoseEstimate Tracker::best_labelling(const Eigen::Matrix3Xd& points, const PoseEstimate& e) const {
  // Every row shift refined: a shift turns the pose by 1-4 deg, more than the screen's
  // one Gauss-Newton step covers (demo frames, simulated: the true labelling of a twin
  // screened 5-17 sigma^2 above it and refined 10-20 below), so the screen cannot pick.
  PoseEstimate best = e;
  const Eigen::Matrix3Xd P = est_.on_surface(points);  // once: a local surface fit
  for (const auto& [rows, screened] : screen_phase_shifts(points, e)) {
    if (rows == 0) continue;
    PoseEstimate f = est_.phase_shifted(P, e, rows);
    if (static_cast<Eigen::Index>(f.matches.size()) == points.cols() && f.cost < best.cost)
      best = std::move(f);
  }
  return best;
}

void Tracker::weigh_phase_shifts(const Eigen::Matrix3Xd& points, const PoseEstimate& e) {
  const std::map<int, double> screen = screen_phase_shifts(points, e);
  if (screen.empty()) return;
  const double own = screen.at(0);
  for (const auto& [rows, c] : screen) phase_excess_[rows] += c - own;
  phase_dots_ += static_cast<double>(points.cols());
}

void Tracker::drop_outweighed_shifts() {
  if (phase_dots_ < opt_.phase_evidence_dots) return;
  double least = std::numeric_limits<double>::infinity();
  for (const int r : phase_rows_) least = std::min(least, phase_excess_[r]);
  std::vector<int> kept;
  for (const int r : phase_rows_)
    if (phase_excess_[r] - least <= opt_.phase_evidence_margin * phase_dots_) kept.push_back(r);
  phase_rows_ = std::move(kept);
}

bool Tracker::phase_step(int& step) const {
  if (phase_steps_.size() < static_cast<std::size_t>(opt_.phase_step_frames)) return false;
  for (const int k : phase_steps_) {
    const auto agree = std::count(phase_steps_.begin(), phase_steps_.end(), k);
    if (agree + 1 >= static_cast<long>(phase_steps_.size())) {
      step = k;
      return true;
    }
  }
  return false;
}

bool Tracker::timed_phase(const FrameTiming& timing, int& phase) const {
  const int count = static_cast<int>(est_.index().phases().size());
  if (!timing.known() || timing.emitter_track != offset_track_ || label_offsets_.empty())
    return false;
  // The offset most of the recent frames show, when it is a clear majority of them.
  for (const int c : label_offsets_) {
    const auto agree = std::count(label_offsets_.begin(), label_offsets_.end(), c);
    if (agree >= opt_.phase_step_frames / 2 + 1 &&
        2 * agree > static_cast<long>(label_offsets_.size())) {
      phase = static_cast<int>((timing.emission_index + c) % count);
      return true;
    }
  }
  return false;
}

void Tracker::hold_phase_step(const Eigen::Matrix3Xd& points, PoseEstimate& e, const Rigid& pred,
                              const FrameTiming& timing) {
  const int count = static_cast<int>(est_.index().phases().size());
  if (!e.ok || e.matched_phases.size() != 1) return;
  // The phase the frame should show: from its emission index and the track's recent
  // label offsets, else from the previous frame and the step the frames keep.
  int want = 0, step = 0;
  if (!timed_phase(timing, want)) {
    if (last_phase_ < 0 || frame_count_ != last_phase_frame_ + 1 || !phase_step(step)) return;
    want = last_phase_ + step;
  }
  const int d = ((want - e.matched_phases[0]) % count + count) % count;
  if (d == 0) return;
  // The labelling that shows the expected phase: of its row shifts (d rows on, or the
  // rest of the way round back), the one whose pose lands nearest the prediction.
  PoseEstimate best;
  double best_angle = std::numeric_limits<double>::infinity();
  const Eigen::Matrix3Xd P = est_.on_surface(points);
  for (const int rows : {d, d - count}) {
    PoseEstimate f = est_.phase_shifted(P, e, rows);
    const double a = rotation_angle_between(f.T_viewer_projector.R, pred.R);
    if (f.ok && a < best_angle) {
      best_angle = a;
      best = std::move(f);
    }
  }
  // "As well" as a frame's own phase test has it (phase_margin per dot): the step held
  // over frames outweighs the sphere map's slight preference of one frame.
  if (!best.ok || best.cost - e.cost > est_.options().phase_margin) return;
  best.source = e.source;
  best.time_s += e.time_s;
  best.cpu_time_s += e.cpu_time_s;
  e = std::move(best);
}

void Tracker::note_phase_step(const PoseEstimate& e, bool fresh, const FrameTiming& timing) {
  const int count = static_cast<int>(est_.index().phases().size());
  if (count < 2) return;
  // A twin switch relabels every dot (phase k becomes about 3 - k): the steps reverse.
  if (e.source == "twin") phase_steps_.clear();
  if (fresh || e.source == "twin") {
    last_phase_ = -1;
    label_offsets_.clear();
  }
  if (!e.ok || e.matched_phases.size() != 1) return;
  const int k = e.matched_phases[0];
  if (timing.known()) {
    if (timing.emitter_track != offset_track_) label_offsets_.clear();
    offset_track_ = timing.emitter_track;
    label_offsets_.push_back(
        static_cast<int>(((k - timing.emission_index) % count + count) % count));
    if (label_offsets_.size() > static_cast<std::size_t>(opt_.phase_step_frames))
      label_offsets_.erase(label_offsets_.begin());
  }
  if (last_phase_ >= 0 && frame_count_ == last_phase_frame_ + 1) {
    phase_steps_.push_back(((k - last_phase_) % count + count) % count);
    if (phase_steps_.size() > static_cast<std::size_t>(opt_.phase_step_frames))
      phase_steps_.erase(phase_steps_.begin());
  }
  last_phase_ = k;
  last_phase_frame_ = frame_count_;
}

void Tracker::resolve_phase(const Eigen::Matrix3Xd& points, PoseEstimate& e, bool fresh,
                            bool continued, const Rigid& pred, const FrameTiming& timing) {
  const PatternIndex& index = est_.index();
  const int count = static_cast<int>(index.phases().size());
  if (!opt_.resolve_phase || index.phase_shifts().empty() || !e.ok) return;
  std::vector<int> frame = e.phase_shifts;  // shifts this frame allows, in e's labels
  if (frame.empty()) frame = {0};
  if (!fresh && !continued) {
    // A search's labels may sit a phase shift from the track's: the shift whose turn
    // lands nearest the prediction says by how much; keep the track's labels.
    int rows = 0;
    double best = rotation_angle_between(e.raw_T_viewer_projector.R, pred.R);
    for (const PhaseShift& ps : index.phase_shifts()) {
      const double a =
          rotation_angle_between(e.raw_T_viewer_projector.R * ps.Q.transpose(), pred.R);
      if (a < best) {
        best = a;
        rows = ps.rows;
      }
    }
    if (rows != 0 && std::find(frame.begin(), frame.end(), rows) != frame.end()) {
      const PoseEstimate f = est_.phase_shifted(est_.on_surface(points), e, rows);
      if (f.ok) {
        const Rigid D = e.raw_T_viewer_projector.inverse() * f.raw_T_viewer_projector;
        pose_ = pose_ * D;
        e = f;
        e.raw_T_viewer_projector = f.T_viewer_projector;
        e.T_viewer_projector = pose_;
        frame = e.phase_shifts.empty() ? std::vector<int>{0} : e.phase_shifts;
      }
    }
  }
  // The timing label pins the phase once this emitter's phase/emission relation is known.
  auto known = phase_of_emission_.end();
  if (timing.known()) known = phase_of_emission_.find(timing.emitter_track);
  if (known != phase_of_emission_.end() && e.matched_phases.size() == 1) {
    const int want = static_cast<int>((timing.emission_index + known->second) % count);
    const int rows = want - e.matched_phases[0];
    if (std::find(frame.begin(), frame.end(), rows) != frame.end()) phase_rows_ = {rows};
  } else {
    std::vector<int> kept;
    if (!fresh)
      for (const int r : phase_rows_)
        if (std::find(frame.begin(), frame.end(), r) != frame.end()) kept.push_back(r);
    // A new track, a twin switch (all labels moved), or no shift left (a frame
    // contradicts the track's history): start over from this frame.
    if (kept.empty() || e.source == "twin") {
      phase_rows_ = frame;
      phase_excess_.clear();
      phase_dots_ = 0.0;
    } else {
      phase_rows_ = kept;
    }
    if (phase_rows_.size() > 1) {
      weigh_phase_shifts(points, e);
      drop_outweighed_shifts();
    }
  }
  if (phase_rows_.size() == 1 && phase_rows_[0] != 0) {
    const PoseEstimate f = est_.phase_shifted(est_.on_surface(points), e, phase_rows_[0]);
    if (f.ok) {
      const Rigid D = e.raw_T_viewer_projector.inverse() * f.raw_T_viewer_projector;
      pose_ = pose_ * D;
      e = f;
      e.raw_T_viewer_projector = f.T_viewer_projector;
      e.T_viewer_projector = pose_;
      e.source = "phase";
      if (last_phase_ >= 0) last_phase_ = ((last_phase_ + phase_rows_[0]) % count + count) % count;
      for (int& c : label_offsets_) c = ((c + phase_rows_[0]) % count + count) % count;
      phase_rows_ = {0};
    }
  }
  if (phase_resolved() && timing.known() && e.matched_phases.size() == 1) {
    const long long offset = (e.matched_phases[0] - timing.emission_index) % count;
    phase_of_emission_[timing.emitter_track] = static_cast<int>((offset + count) % count);
  }
  // The estimate speaks for the track: its remaining shifts and the phases they show.
  std::vector<std::vector<int>> sets;
  for (const int r : phase_rows_) {
    std::vector<int> ph;
    // A shift of r rows carries phase k to phase k + r of the same or the next minigrid.
    for (const int k : e.matched_phases) ph.push_back(((k + r) % count + count) % count);
    std::sort(ph.begin(), ph.end());
    sets.push_back(std::move(ph));
  }
  e.phase_shifts = phase_rows_;
  e.possible_phases = std::move(sets);
}

bool Tracker::choose_against_prior(PoseEstimate& f, const Rigid& pred, double dt, int n) const {
  struct Option {
    bool gate, turn;
    double cost, dist;
  };
  auto option = [&](const Rigid& T, double cost) {
    return Option{passes_gate(T, pred, dt), turns_plausibly(T, pred, dt), cost,
                  (T.t - pred.t).norm()};
  };
  const Option best = option(f.T_viewer_projector, f.cost);
  const Option ru = f.has_runner_up ? option(f.runner_up_T_viewer_projector, f.runner_up_cost)
                                    : Option{false, false, 0.0, 0.0};
  if (!best.gate && !ru.gate) return false;
  bool take_ru = !best.gate;
  if (best.gate && ru.gate) {
    if (best.turn != ru.turn)
      // A relabelling (the roll twin, a lattice shift) against one consistent with the
      // track: the track's identity stands unless this frame clearly refutes it.
      take_ru = ru.turn && static_cast<double>(n) * (ru.cost - best.cost) <= opt_.research_margin;
    else if (f.ambiguity >= opt_.tie_ambiguity)
      take_ru = ru.dist < best.dist;
  }
  if (take_ru) {
    std::swap(f.T_viewer_projector, f.runner_up_T_viewer_projector);
    std::swap(f.matches, f.runner_up_matches);
    std::swap(f.inliers, f.runner_up_inliers);
    std::swap(f.cost, f.runner_up_cost);
    f.source = "runner-up";
  }
  return true;
}

PoseEstimate Tracker::update(const Eigen::Matrix3Xd& points, double timestamp,
                             const FrameTiming& timing) {
  if (!std::isfinite(timestamp)) throw std::invalid_argument("timestamp is not finite");
  validate_points(points);
  if (have_frame_ && timestamp <= last_frame_time_) have_ = false;  // clock went back: reset
  have_frame_ = true;
  last_frame_time_ = timestamp;
  ++frame_count_;
  const int n = static_cast<int>(points.cols());
  if (have_ && timestamp - last_time_ > opt_.lost_after) have_ = false;

  if (have_) {
    const double dt = timestamp - last_time_;
    const Rigid pred = predict(dt);
    // While the absolute phase is open every tracked frame reports its phase shifts.
    PoseEstimate e = est_.refine_from(points, pred, opt_.track_tolerance, !phase_resolved());
    // p becomes the frame's answer: into the track, its roll twin weighed, its phase
    // bookkept (`continued`: p kept the track's labels).
    auto take = [&](PoseEstimate p, bool continued) {
      if (continued) hold_phase_step(points, p, pred, timing);
      const bool fresh = accept(p, timestamp);
      weigh_twin(points, p, timestamp, dt, fresh);
      resolve_phase(points, p, fresh, continued && p.source != "twin", pred, timing);
      note_phase_step(p, fresh, timing);
      report_identity(p);
      return p;
    };
    // f explains the dots better than the track's fit by research_margin (summed cost).
    // The roll twin of the track (turned by more than a right angle) is not judged on
    // one frame: its evidence is summed over frames (weigh_twin).
    auto beats_track = [&](const PoseEstimate& f) {
      const bool twin_of_track =
          rotation_angle_between(f.T_viewer_projector.R, pred.R) > 0.5 * M_PI;
      return !twin_of_track && static_cast<double>(n) * (e.cost - f.cost) > opt_.research_margin;
    };
    if (e.ok && e.inliers >= opt_.min_track_fraction * n &&
        passes_gate(e.T_viewer_projector, pred, dt)) {
      const bool poor_fit = e.cost > opt_.research_cost;
      if (poor_fit || timestamp - last_search_ >= opt_.research_period) {
        last_search_ = timestamp;
        // A track that fits well can only be wrong by a relabelling: checking those is
        // enough. A poor fit may be anything, so it gets the full search.
        PoseEstimate f =
            poor_fit ? est_.estimate(points) : est_.relabellings_of(points, e.T_viewer_projector);
        if (usable(f) && beats_track(f)) return take(std::move(f), false);
      }
      e.source = "track";
      return take(std::move(e), true);
    }
    // A weak fit near the prediction (part of the pattern hidden, doubled or off the
    // surface) is weighed by the fast search pass alone: a pose it finds within the gate
    // that explains the dots better by research_margin replaces the track, otherwise
    // the track stands. The thorough pass, ~30 times the fast one, is left to frames
    // the track does not explain at all.
    const bool weak = e.ok && passes_gate(e.T_viewer_projector, pred, dt);
    PoseEstimate f = est_.estimate(points, !weak);
    last_search_ = timestamp;
    const bool chosen = usable(f) && choose_against_prior(f, pred, dt, n);
    if (weak && !(chosen && beats_track(f))) {
      e.source = "track";
      return take(std::move(e), true);
    }
    if (!usable(f)) return f;
    if (!chosen) {
      PoseEstimate none;
      none.matches.assign(n, -1);
      none.reason = "motion gate: no hypothesis within " +
                    std::to_string(std::max(opt_.gate_floor, opt_.max_speed * dt)) +
                    " m of the prediction";
      none.squares_tried = f.squares_tried;
      none.hypotheses = f.hypotheses;
      none.time_s = f.time_s;
      none.cpu_time_s = f.cpu_time_s;
      return none;
    }
    // The search's answer is the track's roll twin: one frame does not overturn the
    // track's identity, the summed evidence does (weigh_twin). The answer's twin, refined,
    // continues the track when it explains the frame; when it explains the dots but fails
    // the fit test, the frame's preference is added to the evidence, and until that turns
    // the frame gets no pose (ambiguous, the track's guess given).
    if (opt_.resolve_twin && est_.index().has_twin() &&
        rotation_angle_between(f.T_viewer_projector.R, pred.R) > 0.5 * M_PI) {
      f.raw_T_viewer_projector = f.T_viewer_projector;
      PoseEstimate g = est_.twin_of(points, f);
      g.source = "search";
      g.time_s += f.time_s;
      g.cpu_time_s += f.cpu_time_s;
      g.squares_tried = f.squares_tried;
      g.hypotheses = f.hypotheses;
      const bool near = passes_gate(g.T_viewer_projector, pred, dt);
      if (g.ok && near) return take(std::move(g), false);
      if (near && g.inliers >= opt_.min_track_fraction * f.inliers &&
          !twin_evidence_turns(n * (f.cost - g.cost))) {
        g.ambiguous = true;
        g.reason =
            "ambiguous: the frame favours the track's roll twin, the track's evidence stands";
        return g;
      }
    }
    return take(std::move(f), false);
  }
  PoseEstimate f = est_.estimate(points);
  last_search_ = timestamp;
  if (usable(f)) {
    const bool fresh = accept(f, timestamp);
    weigh_twin(points, f, timestamp, 0.0, fresh);
    resolve_phase(points, f, true, false, f.T_viewer_projector, timing);
    note_phase_step(f, true, timing);
    report_identity(f);
  }
  return f;
}

}  // namespace pt::pose
