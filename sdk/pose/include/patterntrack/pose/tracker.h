// Tracker: a peer's projector pose over time from successive dot frames.
//
// Input per frame: observed points (3 x N, viewer frame, metres) and the
// frame's capture time (seconds, any epoch, increasing). Output: a
// PoseEstimate whose T_viewer_projector is the smoothed pose; `source` tells
// how it was found and raw_T_viewer_projector holds the measurement.
//
// Per frame: predict the pose at the frame's time with constant linear and
// angular velocity; fast path: match the dots around the prediction and refine
// (no search). If that explains the frame only weakly (fewer than
// min_track_fraction of the dots, but within the gate), the fast search pass
// weighs it and the track stands unless that finds a better pose within the gate.
// If it does not explain the frame at all, run the full search and
// take the best pose that passes the motion gate (a jump of more than
// max_speed * dt from the prediction, by default 20 cm in 33 ms, is
// implausible), else its runner-up, else report no estimate. Of two that pass,
// one consistent with the track's orientation beats a relabelling of it (the
// roll twin, a lattice shift) unless the frame refutes the track by
// research_margin; otherwise on a near tie the one closer to the prediction
// wins. After lost_after seconds without a pose the tracker re-acquires from
// scratch with no gate. Smoothing is an alpha-beta filter on position and
// rotation: it follows constant velocity without lag and never delays a
// measurement by more than the frame itself. A timestamp that does not
// increase resets the tracker.
//
// The near-180-degree roll twin fits almost every single frame as well as the
// truth (docs/pattern.md), and it moves consistently, so neither the prior nor the
// gate separates them. The tracker therefore refines the twin of each frame's
// measurement and sums the refined costs of both over time; when the twin
// explains the dots better by twin_switch (whitened sigma^2, summed over dots
// and frames) the track switches to it (source "twin"), and once it is worse by
// twin_settled it is not weighed for twin_recheck seconds; weighing then goes on
// from the faded evidence, not from zero.
// A periodic check (research_period) corrects a track that locked onto a
// minigrid-shifted assignment: the track's relabellings (lattice shifts, the
// twin) are refined, and the best wins when its refined cost is lower by
// research_margin. A frame the track fits poorly (research_cost) gets the full
// search instead, judged the same way.
#pragma once

#include <Eigen/Core>

#include "patterntrack/pose/pose_estimator.h"

namespace pt::pose {

struct TrackerOptions {
  double max_speed = 0.20 / 0.033;  // m/s, motion gate
  double gate_floor = 0.05;         // metres, smallest gate radius
  double lost_after = 0.5;          // seconds without a pose before re-acquiring
  double alpha = 0.7;               // alpha-beta filter gains (position and rotation)
  double beta = 0.3;
  double track_tolerance = 0.4;     // pitch units, first match around the prediction
  double min_track_fraction = 0.8;  // fast path must explain this share of dots
  double tie_ambiguity = 0.8;       // best/runner-up closer than this: prior decides
  // Roll twin: the pose rolled 180 deg about the projector axis is tracked alongside
  // and the summed whitened costs of both (forgetting with twin_memory) decide.
  bool resolve_twin = true;
  double twin_memory = 3.0;       // seconds, forgetting time constant of the evidence
  double twin_switch = 6.0;       // sigma^2: switch when the twin is better by this much
  double twin_frame_clip = 15.0;  // sigma^2: most one frame adds to the evidence
  double twin_settled = 60.0;     // sigma^2: stop weighing when the twin is worse by this
  double twin_recheck = 1.0;      // seconds before weighing a settled twin again
  // While tracking, the track's relabellings are checked every research_period seconds;
  // the best replaces the track when it explains the frame better by research_margin
  // (sigma^2 summed;
  // with 100 dots the difference of two hypotheses' sums scatters by about 20 from
  // noise alone, so 40 asks for two of those).
  double research_period = 0.25;
  double research_margin = 40.0;
  // Mean whitened cost per dot (sigma^2) above which a fast-path frame also searches:
  // a track locked on a wrong relabelling fits worse than this most of the time.
  double research_cost = 5.0;
  // rad/s: a measurement rotated further than this (times dt) from the prediction is
  // a relabelling (the roll twin or a lattice shift), not motion: the filter restarts
  // from it instead of blending the jump into pose and velocity.
  double max_turn_rate = 6.0;
};

class Tracker {
 public:
  explicit Tracker(const PatternModel& model, TrackerOptions options = {},
                   EstimatorOptions estimator = {});

  // Throws std::invalid_argument on non-finite points or timestamp.
  PoseEstimate update(const Eigen::Matrix3Xd& points, double timestamp);
  void reset() { have_ = false; }
  bool tracking() const { return have_; }
  const PoseEstimator& estimator() const { return est_; }

 private:
  Rigid predict(double dt) const;
  bool passes_gate(const Rigid& T, const Rigid& pred, double dt) const;
  // Rotation from the prediction within max_turn_rate * dt: motion, not a relabelling.
  bool turns_plausibly(const Rigid& T, const Rigid& pred, double dt) const;
  // Picks best or runner-up of a search against the prediction (gate, then the track's
  // identity, then nearness on a tie), swapping the runner-up in; false: neither passes.
  bool choose_against_prior(PoseEstimate& f, const Rigid& pred, double dt, int n) const;
  // Blends the measurement into the filter; true when the filter restarted from it.
  bool accept(PoseEstimate& e, double timestamp);
  void weigh_twin(const Eigen::Matrix3Xd& points, PoseEstimate& e, double timestamp, double dt,
                  bool fresh);

  PoseEstimator est_;
  TrackerOptions opt_;
  bool have_ = false;
  double last_time_ = 0.0;  // time of the last accepted pose
  double last_frame_time_ = 0.0;
  bool have_frame_ = false;
  Rigid pose_;                                   // smoothed T_viewer_projector at last_time_
  Eigen::Vector3d v_ = Eigen::Vector3d::Zero();  // m/s, viewer frame
  Eigen::Vector3d w_ = Eigen::Vector3d::Zero();  // rad/s, viewer frame (left increment)
  double evidence_ = 0.0;                        // summed cost(twin) - cost(track), sigma^2
  double twin_quiet_until_ = -1e300;
  double last_search_ = -1e300;
};

}  // namespace pt::pose
