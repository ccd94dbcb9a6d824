// PoseEstimator: a peer's projector pose from one frame of its dots.
//
// Input: observed dots as 3D points (3 x N, viewer IR camera frame, metres) on
// the surface the peer's projector lights. Output: T_viewer_projector
// (x_viewer = R x_projector + t) with the match of each dot to a model dot.
//
// Method: each point moved along its viewing ray onto its local surface where
// its neighbours fit a plane (local_surface.h) -> candidate squares among the
// dots (nearest first from the cloud's
// centre; in turn with the cells of a lattice stretched by a grazing light) -> for
// each pattern square and all four corner orderings, P4P
// (Lambda Twist P3P on three corners, the fourth picks the solution) -> coarse
// score over all dots with early exit -> the best distinct hypotheses refined
// over all dots (LM on ray angles, Huber) -> a relabelling sweep around the
// best: its roll twin and every lattice shift up to relabel_radius dots, each
// as the rotation of the projector that carries the matched rays onto their new
// labels, screened by one Gauss-Newton step and the closest refined -> the
// lowest refined cost wins.
// Identical minigrids make square classes: each class is first scored with
// its representative square; the sweep then reaches the minigrid-shifted
// alternatives, and a thorough pass also expands the best (class, ordering)
// pairs to every member. A fast pass (one square, few refinements) settles most
// frames; the thorough pass runs only when it does not (SearchEffort), and a
// rescue pass over the squares that wider tests accept, and the corners of three
// dots whose fourth is missing, when that leaves the frame unexplained.
// Dense frames (every phase lit, the whole lattice; dense_lattice_squares in
// candidate_squares.h) first get a dense pass over the squares of one phase read off
// the whole lattice's neighbourhood, scored against the whole lattice; its answers
// count only when they show every phase.
// Emission phases: a model of several phases (the whole lattice, "all") is
// searched through one of its phases (its default phase: squares of any phase
// are that phase's squares moved by some rows), each quick result is then
// refined against every model dot, and a phase sweep tries the best moved by
// the index's phase shifts. The estimate lists the phases its matches belong to
// and, from the same shifts screened against the frame, which absolute
// labellings explain it as well (within phase_margin per dot): one phase alone fits all
// four, since a one-row shift looks like a 1.1-2.3 deg turn of the projector;
// the minigrid gaps rule out shifts that carry a mix or the whole lattice
// across them. When several remain, the one showing the model's default phase
// is returned (a fixed convention; a tracker resolves the rest over time).
// Ambiguity says how well one frame tells the answer from its runner-up (most often
// the near-180-degree roll twin or a minigrid shift, which the sweep refines):
// exp(-D / ambiguity_scale) with D = N (cost(runner-up) - cost(best)), the
// runner-up's excess whitened cost summed over the frame's N dots (sigma^2), in
// [0, 1]; 1 is a tie, 0 no runner-up. With Gaussian noise exp(-D / 2) would be the
// likelihood ratio; the scale is wider as real noise exceeds the model.
// An estimate with ambiguity >= max_ambiguity is not ok (ambiguous = true, the
// pose and the runner-up still filled in): one frame cannot tell, a tracker can.
// Calibrated for a model of one phase (lattice_max_ambiguity for several).
// A pose must also fit the dots it matches: at most max_inlier_cost sigma^2 per
// matched dot (about 2 for the truth; a wrong pose that lands half the dots within
// the match radius by chance costs 8-14).
// Measured meaning (independent robustness bench, one-phase model, simulated;
// docs/robustness.md): of ok estimates (so ambiguity < 0.5), 7 of 501 wrong (1.4 %,
// off by more than 10 cm or 5 deg) on tuning seeds 0 and 2 and 5 of 338 (1.48 %) on
// reporting seed 1000; the contract's 0.5 % is not met yet. What is left wrong is
// mostly not a tie with the runner-up (a miss, or data favouring the roll twin).
#pragma once

#include <Eigen/Core>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "patterntrack/pattern_model.h"
#include "patterntrack/pose/candidate_squares.h"
#include "patterntrack/pose/local_surface.h"
#include "patterntrack/pose/pattern_index.h"
#include "patterntrack/pose/pose_refiner.h"
#include "patterntrack/pose/rigid.h"
#include "patterntrack/pose/stop_poll.h"

namespace pt::pose {

// Refinement settings for the per-square quick refinement: 2 rounds x 3 iterations.
inline RefineOptions quick_refine_options() {
  RefineOptions o;
  o.rounds = 2;
  o.iterations = 3;
  return o;
}

// How hard one search pass works: candidate squares tried at least (it stops
// after that once a quick refinement explains good_fraction of the dots) and at
// most, (class, ordering) pairs expanded to every member, distinct hypotheses per
// square given a quick refinement, best quick results given the full refinement.
struct SearchEffort {
  int min_squares;
  int max_squares;
  int classes_expanded;
  int quick_refine;
  int full_refine;
};

// Candidate-square tests for steep views and lattices with holes: sides up to 3:1,
// corners 35-145 deg, opposite sides up to 2.2:1, up to 96 candidates (the stretched
// lattice's cells are the other passes' already).
inline CandidateSquareOptions wide_square_options() {
  CandidateSquareOptions o;
  o.max_stretch = 0.0;
  o.max_side_ratio = 3.0;
  o.min_angle_deg = 35.0;
  o.max_angle_deg = 145.0;
  o.max_opposite_ratio = 2.2;
  o.max_candidates = 96;
  return o;
}

// Corners of three dots whose fourth is missing (candidate_squares.h), the plain tests.
inline CandidateSquareOptions missing_corner_options() {
  CandidateSquareOptions o;
  o.missing_corner = true;
  return o;
}

struct EstimatorOptions {
  int min_points = 5;  // fewer dots: ok = false without searching
  // More points: ok = false without searching ("too many points"). Bounds the work of
  // one call: candidate squares cost O(N^2) on dots that form no square. A module
  // frame holds at most 1024 dots (wire) from at most 2048 detected.
  int max_points = 4096;
  int min_inliers = 5;               // a pose must explain at least this many dots
  double min_inlier_fraction = 0.5;  // ... and this share of all dots
  double max_rms = 0.22;             // pitch units: inlier RMS of an accepted pose
  double max_inlier_cost = 5.0;      // sigma^2 per matched dot of an accepted pose
  // ... for a model of several phases, judged on the labelling that fits best (a
  // right one-phase frame: median 1.4, 99.9th percentile 4.9 on the study bench,
  // simulated); the convention's row-shifted labelling it returns costs up to
  // phase_margin more per dot. Its lattice_max_rms test stays the main one.
  double lattice_max_inlier_cost = 10.0;
  double max_ambiguity = 0.5;  // an estimate this ambiguous or more is not ok (1: never)
  // ... for a model of several phases, where a one-phase frame's roll twin fits nearly
  // as well as the truth on most frames yet the best is right: not calibrated there,
  // so the ambiguity is reported and a tracker decides (1: never refused).
  double lattice_max_ambiguity = 1.0;
  double ambiguity_scale = 4.0;    // sigma^2 summed: ambiguity = exp(-D / scale), above
  double coarse_fraction = 0.2;    // share of dots a coarse hypothesis must explain
  double coarse_tolerance = 0.35;  // pitch units, coarse scoring
  double max_fourth_angle = 0.35;  // pitch units, P4P fourth-corner gate
  double good_fraction = 0.85;     // a refined pose explaining this share of dots ...
  double settled_cost = 6.0;       // ... at most this cost (sigma^2 per dot) ends the search
  bool use_symmetry = true;        // score square classes first (see above)
  // The fast pass runs first; the thorough pass only when the fast one leaves the
  // frame unsettled (see good_fraction, settled_cost), and both answers compete.
  SearchEffort fast{1, 8, 0, 2, 1};
  SearchEffort thorough{3, 32, 10, 10, 3};
  // The fast pass over a dense frame's lattice squares (dense_lattice_squares): a third
  // of them are right (one per ring pairing), and a frame showing most of the pattern
  // rarely has its square in the minigrid the class representative assumes, so the
  // best pairs are expanded to every member.
  SearchEffort dense{1, 12, 4, 2, 1};
  // ... whose coarse hypotheses are scored against the whole lattice (the dots of a
  // dense frame sit 0.6 pitch apart, so coarse_tolerance would match any pose to a
  // third of them): within this radius (a random pose lands ~10 % of the dots, a right
  // one ~70 %, simulated) on at least this share of the dots.
  double dense_coarse_tolerance = 0.1;  // pitch units
  double dense_coarse_fraction = 0.25;
  // Rings that pass only this looser ratio (squares.dense_ring_ratio is the first
  // test) have the dense pass run after the fast pass, when that leaves the frame
  // unsettled: a surface at 50-60 deg to the emitter stretches the lattice by 1.5-2, and
  // stretched as much a frame of one phase can show a ring as regular.
  double dense_late_ring_ratio = 1.8;
  // A frame both leave unexplained gets a rescue pass over the further squares that
  // rescue_squares' wider tests accept (steep views, squares beside holes).
  SearchEffort rescue{0, 64, 10, 10, 3};
  CandidateSquareOptions rescue_squares = wide_square_options();
  // ... and, in turn with those, the corners whose fourth dot is missing (holes).
  CandidateSquareOptions rescue_corners = missing_corner_options();
  int relabel_radius = 4;  // sweep: twin x lattice shifts up to this many dots
  // Relabellings (the sweep's, the phase shifts') are screened on at most about this
  // many points, evenly strided through a larger frame (a mix, the whole lattice).
  int screen_points = 160;
  int relabel_refine = 3;        // ... best screened relabellings refined from scratch,
  double relabel_margin = 20.0;  // ... if screened within this of the best (sigma^2 summed)
  // Phase shifts screened within this of the best (sigma^2 per dot) explain the
  // frame as well: the absolute phase stays open between them. Per dot, as what
  // tells one phase from the next in a single-phase frame is the sphere map's
  // slight distortion (~1 sigma^2 per dot with an exact model), which an emitter a
  // milliradian off its model swamps; a shift across a minigrid gap costs ~10.
  double phase_margin = 2.5;
  // A phase is among matched_phases when it holds this many of the matches and share.
  int min_phase_dots = 4;
  double min_phase_share = 0.08;
  // pitch units: inlier RMS of an accepted pose for a model of several phases, whose
  // dots sit ~0.6 pitch apart (random matches there leave ~0.16 pitch RMS).
  double lattice_max_rms = 0.11;
  double distinct_position = 0.02;  // metres: hypotheses closer than this and
  double distinct_angle = 0.035;    // radians: ... this are the same solution
  CandidateSquareOptions squares;
  // Points moved onto their local surface before anything else (local_surface.h); its
  // range noise model is refine's (depth_sigma_const, depth_sigma_rel).
  LocalSurfaceOptions surface;
  RefineOptions refine;
  RefineOptions quick = quick_refine_options();  // per-square quick refinement
};

struct PoseEstimate {
  bool ok = false;
  std::string reason;        // why ok is false; empty when ok
  Rigid T_viewer_projector;  // x_viewer = R x_projector + t, metres
  // A model of several phases: inliers, rms and inlier_cost (and the ambiguity) are
  // those of the labelling that fits best; cost, the pose and matches those of the
  // labelling returned (the default phase's, when the frame cannot tell).
  int inliers = 0;
  double rms = 0.0;          // radians, inlier ray-angle RMS
  double cost = 0.0;         // refined cost, sigma^2 per dot (see pose_refiner.h)
  double inlier_cost = 0.0;  // ... over the matched dots only
  double ambiguity = 0.0;    // 0..1, how well the runner-up explains the frame (see above)
  // The pose passed every test but ambiguity: ok = false, the pose is the best guess.
  bool ambiguous = false;
  std::vector<int> matches;  // per input point: model dot id or -1
  bool has_runner_up = false;
  Rigid runner_up_T_viewer_projector;
  double runner_up_cost = 0.0;
  int runner_up_inliers = 0;
  std::vector<int> runner_up_matches;
  std::string source = "search";  // "search", "track" (from the prior) or "runner-up"
  bool cancelled = false;         // the caller's stop request ended the call (ok = false)
  Rigid raw_T_viewer_projector;   // the tracker's unsmoothed measurement
  // Emission phases of the matched dots (sorted), and each labelling that explains
  // the frame as well: the rows it moves every label by (0, the estimate's own,
  // first) and the phases it then shows. One entry: the absolute phase is known.
  std::vector<int> matched_phases;
  std::vector<int> phase_shifts;
  std::vector<std::vector<int>> possible_phases;
  int squares_tried = 0;
  int hypotheses = 0;       // P4P hypotheses scored
  double time_s = 0.0;      // wall time of the call, seconds
  double cpu_time_s = 0.0;  // CPU time of the calling thread during the call, seconds
};

class PoseEstimator {
 public:
  // Throws std::invalid_argument naming the option when one breaks its limits
  // (pose_options.h).
  explicit PoseEstimator(const PatternModel& model, EstimatorOptions options = {});

  // Single-frame search: the fast pass, then the thorough pass when the fast one
  // leaves the frame unsettled, unless thorough_if_unsettled is false (a tracker
  // that has a pose of its own to weigh the answer against). Throws
  // std::invalid_argument on non-finite input. `stop` (optional) is polled between
  // candidate squares; when it returns true the call ends with ok = false, cancelled.
  PoseEstimate estimate(const Eigen::Matrix3Xd& points, bool thorough_if_unsettled = true,
                        const StopRequested& stop = {}) const;

  // Local solution from a prior pose (no search): match, refine, validate.
  // report_phases: also screen the phase shifts (matched_phases, phase_shifts,
  // possible_phases; otherwise only matched_phases is set).
  PoseEstimate refine_from(const Eigen::Matrix3Xd& points, const Rigid& T_viewer_projector,
                           double first_tolerance, bool report_phases = true) const;

  // The estimate e relabelled by `rows` phase rows (one of e.phase_shifts), refined
  // and validated like refine_from, with its phases reported; ok = false when no
  // phase shift moves by that many rows or it does not explain the frame. Unlike the
  // other entry points it takes the points as they are: pass on_surface(points) for
  // a cost comparable with theirs.
  PoseEstimate phase_shifted(const Eigen::Matrix3Xd& points, const PoseEstimate& e, int rows) const;

  // The roll twin of an estimate (its raw_T_viewer_projector and matches), refined
  // and validated like refine_from; ok = false when the pattern has no twin.
  PoseEstimate twin_of(const Eigen::Matrix3Xd& points, const PoseEstimate& e) const;

  // A pose refined from T_viewer_projector and its relabellings (the roll twin and
  // lattice shifts, swept as the search does): the best, with the runner-up. Checks
  // a tracked pose against the pattern's symmetries at a fraction of a search's cost.
  PoseEstimate relabellings_of(const Eigen::Matrix3Xd& points,
                               const Rigid& T_viewer_projector) const;

  // The points every entry point works on: moved onto their local surface (opt_.surface).
  // The last frame's result is kept: a tracker asks several times about one frame.
  Eigen::Matrix3Xd on_surface(const Eigen::Matrix3Xd& points) const;

  const PatternIndex& index() const { return index_; }
  // The index the search's squares come from: one phase of a multi-phase model.
  const PatternIndex& search_index() const { return search_index_ ? *search_index_ : index_; }
  // Emission phase index the estimate prefers when the frame cannot tell (-1: none).
  int preferred_phase() const { return preferred_phase_; }
  const EstimatorOptions& options() const { return opt_; }

 private:
  // The best's roll twin and lattice shifts (|dc|, |dr| <= relabel_radius) as
  // rotations of the projector (Kabsch on the relabelled rays), screened by cost;
  // the best few refined from scratch join `full`, which ends sorted by cost.
  void relabel_sweep(const Eigen::Matrix3Xd& points, std::vector<RefineResult>& full) const;
  // One search pass over the candidate squares at `effort`: refined results, distinct
  // poses, sorted by cost (counts go to est.squares_tried and est.hypotheses). dense:
  // the squares are a dense frame's (dense_lattice_squares), scored as dense_coarse_*.
  std::vector<RefineResult> search(const Eigen::Matrix3Xd& points,
                                   const std::vector<std::array<int, 4>>& quads,
                                   const SearchEffort& effort, PoseEstimate& est, StopPoll& poll,
                                   bool dense = false) const;
  void add_distinct(std::vector<RefineResult>& full, RefineResult f) const;
  // take() of `fit` (the best labelling: the fit tests, inliers, rms, inlier_cost),
  // the pose, matches and cost of full[0] (fit, or its convention's phase labelling)
  // and the runner-up full[1] (full sorted by cost, not empty); ambiguity from fit.
  void take_best(const std::vector<RefineResult>& full, const RefineResult& fit,
                 const std::string& what, PoseEstimate& est) const;
  // Validates the points (throws on NaN or inf) and sets est.matches; false, with the
  // reason, when there are too few or too many dots to search.
  bool admit(const Eigen::Matrix3Xd& points, PoseEstimate& est) const;
  struct SurfaceMemo {
    std::mutex mu;
    Eigen::Matrix3Xd in, out;
  };
  // Fills est from a refined result and accepts it (ok) or says why not; `what` names
  // the result in the reason ("best pose", "refined prior", "twin").
  void take(const RefineResult& r, const std::string& what, PoseEstimate& est) const;
  int coarse_needed(int n) const;  // dots a coarse hypothesis must explain
  // Emission phases holding a fair share of r's matches (min_phase_dots, min_phase_share).
  int phases_shown(const RefineResult& r) const;
  CandidateSquareOptions squares_options() const;  // opt_.squares, for mixes when multi-phase
  // A search-index result as a result over all model dots (refined against them).
  RefineResult lift(const Eigen::Matrix3Xd& points, const RefineResult& q) const;
  // The phase shifts of b screened against the frame: (screened cost, shift index;
  // -1 for b itself), sorted by cost; empty for a model of one phase.
  std::vector<std::pair<double, int>> screen_phase_shifts(const Eigen::Matrix3Xd& points,
                                                          const RefineResult& b) const;
  // Huber cost (sigma^2 summed) of `labels` after one Gauss-Newton step from T, with
  // each dot without a label at half the clip; on every screen_points-th share of the
  // points, scaled to all, when there are more.
  double screened_cost(const Eigen::Matrix3Xd& points, const std::vector<int>& labels,
                       const Rigid& T_projector_viewer) const;
  // b's matches moved by phase shift k (-1 where a dot leaves the lattice).
  std::vector<int> phase_relabel(const RefineResult& b, int k) const;
  // refine(points, r) (a relabelled r refined: its twin, a phase shift), for a frame of
  // more than screen_points dots run on the strided dots, then matched and costed on
  // every dot at that pose, and refined on every dot only when that cost is within
  // relabel_margin (summed) of r's: a clear loser is returned as costed.
  RefineResult refine_large(const Eigen::Matrix3Xd& points, const RefineResult& r,
                            const std::function<RefineResult(const Eigen::Matrix3Xd&,
                                                             const RefineResult&)>& refine) const;
  // b relabelled by phase shift k, LM on those labels, then refined.
  RefineResult refine_phase_shift(const Eigen::Matrix3Xd& points, const RefineResult& b,
                                  int k) const;
  // r replaced by its phase shift that refines cheaper, among the relabel_refine
  // shifts that screen below r's own labelling.
  void take_best_phase_labelling(const Eigen::Matrix3Xd& points, RefineResult& r) const;
  // The best's phase shifts refined when screened within relabel_margin, into `full`.
  void phase_sweep(const Eigen::Matrix3Xd& points, std::vector<RefineResult>& full) const;
  // Fills matched_phases, and (report) phase_shifts and possible_phases of est, whose
  // result is r; with prefer, switches r to the labelling showing preferred_phase()
  // when the frame allows it (returns true when it did).
  bool report_phases(const Eigen::Matrix3Xd& points, RefineResult& r, PoseEstimate& est,
                     bool report, bool prefer) const;

  PatternIndex index_;
  std::shared_ptr<const PatternIndex> search_index_;  // null: the model has one phase
  int preferred_phase_ = -1;
  EstimatorOptions opt_;
  std::shared_ptr<SurfaceMemo> memo_ = std::make_shared<SurfaceMemo>();
};

// Throws std::invalid_argument naming the problem when points hold NaN or inf.
void validate_points(const Eigen::Matrix3Xd& points);

}  // namespace pt::pose
