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
// measurement and sums the refined costs of both over time, each in its labelling
// that fits best (a model of several phases: the frame's phase is open, and a row
// shift off costs a side more than what tells the twin from the truth); when the twin
// explains the dots better by twin_switch (whitened sigma^2, summed over dots
// and frames) the track switches to it (source "twin"), and once it is worse by
// twin_settled it is not weighed for twin_recheck seconds; weighing then goes on
// from the faded evidence, not from zero. The twin's refined cost counts also on a
// frame where it fails the estimator's per-dot fit test, and a search's answer
// that is the track's twin (turned by more than a right angle) does not replace
// the track on one frame's margin: its twin, refined, continues the track, or the
// frame's preference joins the evidence and the frame gets no pose until it turns.
// A track that starts from an ambiguous search (PoseEstimate::ambiguous) reports
// ok = false, ambiguous, with its pose, until that evidence is as clear as an
// unambiguous frame's.
// A periodic check (research_period) corrects a track that locked onto a
// minigrid-shifted assignment: the track's relabellings (lattice shifts, the
// twin) are refined, and the best wins when its refined cost is lower by
// research_margin. A frame the track fits poorly (research_cost) gets the full
// search instead, judged the same way.
//
// Absolute phase (models of several emission phases, e.g. the whole lattice):
// one frame of one phase fits every absolute labelling (PoseEstimate::
// phase_shifts). The track keeps its labels from frame to frame, so the shifts
// that stay possible are those every frame of the track allows: as the emitter
// rotates through its phases, a shift that would carry some frame's phase across
// a minigrid gap drops out. Each shift's screened cost over the track's own labels
// is also summed over the frames (the sphere map's distortion, a gap that does not
// line up): a shift costlier per dot than the cheapest left by phase_evidence_margin
// drops out too. A twin switch relabels every dot: the bookkeeping starts over.
// Once one shift is left the track moves onto it (source "phase"); it is resolved
// when the roll twin, whose phases are others, is ruled out too. phase_shifts()
// lists the track's labellings still possible, never fewer than the data allows.
// The labels themselves can slip between frames by a row shift (the dense
// lattice's rows are close); once consecutive frames show a constant phase step
// (phase_step_frames) a frame that breaks it takes the expected phase when that
// explains it as well. An optional timing label per frame (emitter
// track id and emission index, from the module) gives that expected phase first:
// the emitter steps one phase per emission, so the track's labels keep one offset
// to the emission index, which most of the last phase_step_frames timed frames show
// (a frame after an odd number of missed emissions shows another phase, and its
// labels slip onto the old one). Once the phase is resolved the label ties the
// absolute phase to the emission index, so a track that is lost and re-acquired, or
// a frame the search alone labels, takes the known phase at once.
#pragma once

#include <Eigen/Core>
#include <map>
#include <vector>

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
  bool resolve_phase = true;  // see "Absolute phase" above
  // Over the frames of a track, a phase shift whose screened cost exceeds the cheapest
  // shift still possible by this much per dot (sigma^2, summed over frames and divided
  // by their dots) is ruled out, once this many dots are summed. One frame's test
  // (EstimatorOptions::phase_margin, 2.5) allows for an emitter a milliradian off its
  // model; summed over frames the noise averages out but not that model error, which
  // put a wrong shift up to 0.36 per dot below the truth (simulator, 1.5 mrad
  // structured + 0.5 mrad random). At 0.5 one track of 17 resolved wrongly there.
  double phase_evidence_margin = 0.75;
  double phase_evidence_dots = 300.0;
  // An emitter sampled at a fixed frame rate steps its phase by a near-constant amount
  // per frame (a 59.9 Hz emitter of one phase per cycle at 30 FPS: two phases, slipping
  // by one every 10 s). When all but one of this many consecutive frames took the same
  // step, a frame whose labels break it is relabelled onto the expected phase if that
  // explains the frame as well (EstimatorOptions::phase_margin): the dense lattice's
  // rows are 0.31 pitch apart, and a prediction off by half of that slips the labels
  // by a row shift (1-4 deg).
  int phase_step_frames = 4;
};

// The module's timing label of a frame: which emitter it saw (track id, >= 0) and
// the emission index of that emitter's pulse train the exposure held (one phase per
// emission, in the emitter's fixed rotation order). -1: not known.
struct FrameTiming {
  int emitter_track = -1;
  long long emission_index = -1;
  bool known() const { return emitter_track >= 0 && emission_index >= 0; }
};

class Tracker {
 public:
  explicit Tracker(const PatternModel& model, TrackerOptions options = {},
                   EstimatorOptions estimator = {});

  // Throws std::invalid_argument on non-finite points or timestamp.
  PoseEstimate update(const Eigen::Matrix3Xd& points, double timestamp,
                      const FrameTiming& timing = {});
  void reset() { have_ = false; }
  bool tracking() const { return have_; }
  // Row shifts of the track's labels still possible (0: as tracked); one entry, 0,
  // when no other shift fits or the model has one phase. These are the track's own
  // labellings: until the twin evidence settles, the roll twin's stay possible too.
  const std::vector<int>& phase_shifts() const { return phase_rows_; }
  // Resolved: one shift left and the roll twin ruled out (its phases are others).
  bool phase_resolved() const { return phase_rows_.size() == 1 && twin_ruled_out(); }
  const PoseEstimator& estimator() const { return est_; }

 private:
  Rigid predict(double dt) const;
  bool passes_gate(const Rigid& T, const Rigid& pred, double dt) const;
  // Rotation from the prediction within max_turn_rate * dt: motion, not a relabelling.
  bool turns_plausibly(const Rigid& T, const Rigid& pred, double dt) const;
  // Picks best or runner-up of a search against the prediction (gate, then the track's
  // identity, then nearness on a tie), swapping the runner-up in; false: neither passes.
  bool choose_against_prior(PoseEstimate& f, const Rigid& pred, double dt, int n) const;
  // Blends the measurement into the filter (e becomes ok); true when the filter
  // restarted from it, which opens the track's identity when e was ambiguous.
  bool accept(PoseEstimate& e, double timestamp);
  // Adds one frame's cost(twin) - cost(track) (sigma^2 summed, clipped) to the twin
  // evidence; true when the twin now explains the frames better by twin_switch.
  bool twin_evidence_turns(double frame_evidence);
  // An open identity makes the answer ambiguous: ok = false, the pose still given.
  void report_identity(PoseEstimate& e) const;
  void weigh_twin(const Eigen::Matrix3Xd& points, PoseEstimate& e, double timestamp, double dt,
                  bool fresh);
  // The absolute phase bookkeeping of an accepted estimate (see above); may move the
  // track onto another labelling. `continued`: e kept the track's labels.
  void resolve_phase(const Eigen::Matrix3Xd& points, PoseEstimate& e, bool fresh, bool continued,
                     const Rigid& pred, const FrameTiming& timing);

  // Screened cost (sigma^2 summed, one Gauss-Newton step) of e's labels moved by each
  // row shift of the index (0: e's own), the cheapest parity per row count.
  std::map<int, double> screen_phase_shifts(const Eigen::Matrix3Xd& points,
                                            const PoseEstimate& e) const;
  // e or, when one refines cheaper, the cheapest of e moved by each row shift (with its
  // phases reported); e itself for a model of one phase.
  PoseEstimate best_labelling(const Eigen::Matrix3Xd& points, const PoseEstimate& e) const;
  // Adds each phase shift's screened cost over e's own labelling on this frame to
  // phase_excess_ (rows relative to the track's labels).
  void weigh_phase_shifts(const Eigen::Matrix3Xd& points, const PoseEstimate& e);
  // Drops from phase_rows_ the shifts whose summed excess over the cheapest left exceeds
  // phase_evidence_margin per dot, once phase_evidence_dots dots are summed.
  void drop_outweighed_shifts();
  // The emitter's phase step per frame: the step all but one of the last
  // phase_step_frames consecutive frames took (in the track's labels); false: none yet.
  bool phase_step(int& step) const;
  // The phase a frame of this timing shows in the track's labels: its emission index
  // plus the offset (phase - emission index) most of the track's recent frames showed.
  bool timed_phase(const FrameTiming& timing, int& phase) const;
  // A tracked frame of one phase that breaks the phase its timing label gives (else the
  // known step) is relabelled onto that phase when that explains it as well (within the
  // estimator's phase_margin).
  void hold_phase_step(const Eigen::Matrix3Xd& points, PoseEstimate& e, const Rigid& pred,
                       const FrameTiming& timing);
  // Records the step from the previous frame's phase to e's and its label offset (after
  // its labels settle).
  void note_phase_step(const PoseEstimate& e, bool fresh, const FrameTiming& timing);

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
  // The track started from an ambiguous search and the twin evidence has not settled.
  bool identity_open_ = false;
  // The twin evidence is as clear against the twin as an unambiguous frame's (or the
  // twin does not explain the frames) since the track's identity last changed.
  bool twin_ruled_out_ = false;
  bool twin_ruled_out() const {
    return twin_ruled_out_ || !opt_.resolve_twin || !est_.index().has_twin();
  }
  double twin_quiet_until_ = -1e300;
  double last_search_ = -1e300;
  std::vector<int> phase_rows_{0};
  std::map<int, int> phase_of_emission_;  // emitter track: phase - emission index, mod phases
  std::map<int, double> phase_excess_;    // rows -> summed screened excess, sigma^2
  double phase_dots_ = 0.0;               // dots of the frames summed there
  long long frame_count_ = 0;             // update() calls
  int last_phase_ = -1;                   // phase of the last one-phase frame, track's labels
  long long last_phase_frame_ = -2;       // ... its frame_count_
  std::vector<int> phase_steps_;          // steps between consecutive frames, newest last
  // (phase - emission index) mod phases of the recent timed frames of emitter track
  // offset_track_, in the track's labels, newest last.
  std::vector<int> label_offsets_;
  int offset_track_ = -1;
};

}  // namespace pt::pose
