#include "patterntrack/pose/tracker.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace pt::pose {
namespace {

// Rotation vector of R (radians), inverse of so3_exp.
Eigen::Vector3d so3_log(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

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
  if (!opt_.resolve_twin || !est_.index().has_twin()) return;
  if (fresh) {  // a new identity (the filter restarted): start weighing afresh
    evidence_ = 0.0;
    twin_quiet_until_ = -1e300;
  }
  evidence_ *= std::exp(-std::max(0.0, dt) / opt_.twin_memory);
  if (timestamp < twin_quiet_until_) return;
  // The twin of this frame's own measurement: no drift of a separately tracked twin.
  const PoseEstimate a = est_.twin_of(points, e);
  const double n = static_cast<double>(points.cols());
  if (!a.ok || a.inliers < opt_.min_track_fraction * e.inliers) {
    evidence_ = 0.0;
    twin_quiet_until_ = timestamp + opt_.twin_recheck;
    return;
  }
  // One frame's say is bounded: a frame that fits neither well (a partial or doubled
  // pattern, a reflection) must not settle the question for twin_recheck seconds.
  evidence_ += std::clamp(n * (a.cost - e.cost), -opt_.twin_frame_clip, opt_.twin_frame_clip);
  if (evidence_ < -opt_.twin_switch) {
    // The twin explains the dots better: it becomes the track.
    pose_ = a.T_viewer_projector;
    e.T_viewer_projector = pose_;
    e.raw_T_viewer_projector = a.T_viewer_projector;
    e.matches = a.matches;
    e.inliers = a.inliers;
    e.rms = a.rms;
    e.cost = a.cost;
    e.source = "twin";
    evidence_ = -evidence_;
  } else if (evidence_ > opt_.twin_settled) {
    // Settled for the track. The evidence is kept (and fades meanwhile): weighing
    // again from zero would let one noisy frame that favours the twin flip the track.
    twin_quiet_until_ = timestamp + opt_.twin_recheck;
  }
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

PoseEstimate Tracker::update(const Eigen::Matrix3Xd& points, double timestamp) {
  if (!std::isfinite(timestamp)) throw std::invalid_argument("timestamp is not finite");
  validate_points(points);
  if (have_frame_ && timestamp <= last_frame_time_) have_ = false;  // clock went back: reset
  have_frame_ = true;
  last_frame_time_ = timestamp;
  const int n = static_cast<int>(points.cols());
  if (have_ && timestamp - last_time_ > opt_.lost_after) have_ = false;

  if (have_) {
    const double dt = timestamp - last_time_;
    const Rigid pred = predict(dt);
    PoseEstimate e = est_.refine_from(points, pred, opt_.track_tolerance);
    // p becomes the frame's answer: into the track, its roll twin weighed.
    auto take = [&](PoseEstimate p) {
      const bool fresh = accept(p, timestamp);
      weigh_twin(points, p, timestamp, dt, fresh);
      return p;
    };
    // f explains the dots better than the track's fit by research_margin (summed cost).
    auto beats_track = [&](const PoseEstimate& f) {
      return static_cast<double>(n) * (e.cost - f.cost) > opt_.research_margin;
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
        if (f.ok && beats_track(f)) return take(std::move(f));
      }
      e.source = "track";
      return take(std::move(e));
    }
    // A weak fit near the prediction (part of the pattern hidden, doubled or off the
    // surface) is weighed by the fast search pass alone: a pose it finds within the gate
    // that explains the dots better by research_margin replaces the track, otherwise
    // the track stands. The thorough pass, ~30 times the fast one, is left to frames
    // the track does not explain at all.
    const bool weak = e.ok && passes_gate(e.T_viewer_projector, pred, dt);
    PoseEstimate f = est_.estimate(points, !weak);
    last_search_ = timestamp;
    const bool chosen = f.ok && choose_against_prior(f, pred, dt, n);
    if (weak && !(chosen && beats_track(f))) {
      e.source = "track";
      return take(std::move(e));
    }
    if (!f.ok) return f;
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
    return take(std::move(f));
  }
  PoseEstimate f = est_.estimate(points);
  last_search_ = timestamp;
  if (f.ok) weigh_twin(points, f, timestamp, 0.0, accept(f, timestamp));
  return f;
}

}  // namespace pt::pose
