#include "patterntrack/pose/pose_options.h"

#include <cmath>
#include <sstream>
#include <stdexcept>
#include <type_traits>

namespace pt::pose {
namespace {

bool is_count(const OptionField& f, PoseOptions& o) {
  const OptionRef r = f.member(o);
  return std::holds_alternative<int*>(r) || std::holds_alternative<std::size_t*>(r);
}

bool is_flag(const OptionField& f, PoseOptions& o) {
  return std::holds_alternative<bool*>(f.member(o));
}

std::string limits(const OptionField& f) {
  std::ostringstream s;
  s << (f.lo_open ? "(" : "[") << f.lo << ", " << f.hi << "]";
  if (*f.unit) s << " " << f.unit;
  return s.str();
}

[[noreturn]] void refuse(const std::string& name, const std::string& why) {
  throw std::invalid_argument("option " + name + ": " + why);
}

}  // namespace

const std::vector<OptionField>& option_fields() {
  // clang-format off
  static const std::vector<OptionField> table = {
      {"min_points", "", 1, 1000000.0, false, "fewer points: ok = false without searching",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.min_points; }},
      {"max_points", "", 4, 10000000.0, false, "more points: ok = false without searching (bounds the work)",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.max_points; }},
      {"min_inliers", "", 4, 1000000.0, false, "a pose must explain at least this many dots",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.min_inliers; }},
      {"min_inlier_fraction", "", 0, 1, false, "... and this share of all points",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.min_inlier_fraction; }},
      {"max_rms", "pitch", 0, 10, true, "inlier RMS of an accepted pose",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.max_rms; }},
      {"max_inlier_cost", "sigma^2", 0, 1000000.0, true, "mean whitened cost per matched dot of an accepted pose",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.max_inlier_cost; }},
      {"lattice_max_inlier_cost", "sigma^2", 0, 1000000.0, true, "max_inlier_cost for a model of several phases",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.lattice_max_inlier_cost; }},
      {"max_ambiguity", "", 0, 1, true, "an estimate with this ambiguity or more is not ok (ambiguous; 1: never)",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.max_ambiguity; }},
      {"lattice_max_ambiguity", "", 0, 1, true, "max_ambiguity for a model of several phases (1: never refused)",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.lattice_max_ambiguity; }},
      {"ambiguity_scale", "sigma^2", 0, 1000000.0, true, "ambiguity = exp(-runner-up's excess summed cost / this)",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.ambiguity_scale; }},
      {"coarse_fraction", "", 0, 1, false, "share of points a coarse hypothesis must explain",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.coarse_fraction; }},
      {"coarse_tolerance", "pitch", 0, 1, true, "match radius of coarse scoring",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.coarse_tolerance; }},
      {"max_fourth_angle", "pitch", 0, 10, true, "P4P fourth-corner gate",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.max_fourth_angle; }},
      {"good_fraction", "", 0, 1, false, "a refined pose explaining this share of points ...",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.good_fraction; }},
      {"settled_cost", "sigma^2", 0, 1000000.0, false, "... at most this mean cost per point settles the search",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.settled_cost; }},
      {"use_symmetry", "", 0, 1, false, "score square classes through a representative first",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.use_symmetry; }},
      {"fast_min_squares", "", 0, 1000000.0, false, "fast pass: candidate squares tried at least",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.fast.min_squares; }},
      {"fast_max_squares", "", 1, 1000000.0, false, "fast pass: candidate squares tried at most",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.fast.max_squares; }},
      {"fast_classes_expanded", "", 0, 1000000.0, false, "fast pass: (class, ordering) pairs expanded to every member",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.fast.classes_expanded; }},
      {"fast_quick_refine", "", 0, 1000000.0, false, "fast pass: distinct hypotheses per square given a quick refinement",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.fast.quick_refine; }},
      {"fast_full_refine", "", 0, 1000000.0, false, "fast pass: best quick results given the full refinement",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.fast.full_refine; }},
      {"thorough_min_squares", "", 0, 1000000.0, false, "thorough pass: candidate squares tried at least",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.thorough.min_squares; }},
      {"thorough_max_squares", "", 1, 1000000.0, false, "thorough pass: candidate squares tried at most",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.thorough.max_squares; }},
      {"thorough_classes_expanded", "", 0, 1000000.0, false, "thorough pass: (class, ordering) pairs expanded to every member",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.thorough.classes_expanded; }},
      {"thorough_quick_refine", "", 0, 1000000.0, false, "thorough pass: distinct hypotheses per square given a quick refinement",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.thorough.quick_refine; }},
      {"thorough_full_refine", "", 0, 1000000.0, false, "thorough pass: best quick results given the full refinement",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.thorough.full_refine; }},
      {"dense_min_squares", "", 0, 1000000.0, false, "dense-lattice pass: candidate squares tried at least",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.dense.min_squares; }},
      {"dense_max_squares", "", 1, 1000000.0, false, "dense-lattice pass: candidate squares tried at most",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.dense.max_squares; }},
      {"dense_classes_expanded", "", 0, 1000000.0, false, "dense-lattice pass: (class, ordering) pairs expanded to every member",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.dense.classes_expanded; }},
      {"dense_quick_refine", "", 0, 1000000.0, false, "dense-lattice pass: distinct hypotheses per square given a quick refinement",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.dense.quick_refine; }},
      {"dense_full_refine", "", 0, 1000000.0, false, "dense-lattice pass: best quick results given the full refinement",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.dense.full_refine; }},
      {"dense_coarse_tolerance", "pitch", 0, 1, true, "dense-lattice pass: coarse match radius against the whole lattice",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.dense_coarse_tolerance; }},
      {"dense_coarse_fraction", "", 0, 1, false, "dense-lattice pass: share of points a coarse hypothesis must explain",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.dense_coarse_fraction; }},
      {"dense_late_ring_ratio", "", 1, 10, false, "dense frames passing only this ring ratio: dense pass after the fast pass",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.dense_late_ring_ratio; }},
      {"rescue_min_squares", "", 0, 1e6, false, "rescue pass: candidate squares tried at least",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue.min_squares; }},
      {"rescue_max_squares", "", 0, 1e6, false, "rescue pass: candidate squares tried at most (0: no rescue)",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue.max_squares; }},
      {"rescue_classes_expanded", "", 0, 1e6, false, "rescue pass: (class, ordering) pairs expanded to every member",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue.classes_expanded; }},
      {"rescue_quick_refine", "", 0, 1e6, false, "rescue pass: distinct hypotheses per square given a quick refinement",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue.quick_refine; }},
      {"rescue_full_refine", "", 0, 1e6, false, "rescue pass: best quick results given the full refinement",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue.full_refine; }},
      {"rescue_squares_neighbours", "", 3, 64, false, "rescue candidate squares: nearest neighbours per dot",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue_squares.neighbours; }},
      {"rescue_squares_min_angle_deg", "deg", 0, 180, false, "rescue candidate squares: smallest corner angle",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue_squares.min_angle_deg; }},
      {"rescue_squares_max_angle_deg", "deg", 0, 180, false, "rescue candidate squares: largest corner angle",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue_squares.max_angle_deg; }},
      {"rescue_squares_max_side_ratio", "", 1, 100, false, "rescue candidate squares: adjacent sides",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue_squares.max_side_ratio; }},
      {"rescue_squares_max_opposite_ratio", "", 1, 100, false, "rescue candidate squares: opposite sides",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue_squares.max_opposite_ratio; }},
      {"rescue_squares_fourth_tolerance", "side", 0, 1, true, "rescue candidate squares: predicted fourth corner",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue_squares.fourth_tolerance; }},
      {"rescue_squares_planarity_tolerance", "side", 0, 10, true, "rescue candidate squares: out of plane",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue_squares.planarity_tolerance; }},
      {"rescue_squares_max_candidates", "", 1, 1e6, false, "rescue candidate squares: candidates found at most",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue_squares.max_candidates; }},
      {"rescue_corners_max_candidates", "", 0, 1e6, false, "rescue pass: corners with a missing fourth dot found at most (0: none)",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.rescue_corners.max_candidates; }},
      {"relabel_radius", "dots", 0, 20, false, "relabelling sweep: lattice shifts up to this many dots",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.relabel_radius; }},
      {"relabel_refine", "", 0, 1000000.0, false, "best screened relabellings refined from scratch",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.relabel_refine; }},
      {"relabel_margin", "sigma^2", 0, 1000000000.0, false, "... if screened within this of the best (summed)",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.relabel_margin; }},
      {"screen_points", "", 16, 1000000.0, false, "relabellings screened on at most about this many points",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.screen_points; }},
      {"distinct_position", "m", 0, 100, false, "hypotheses closer than this ...",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.distinct_position; }},
      {"distinct_angle", "rad", 0, 3.15, false, "... and this are the same solution",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.distinct_angle; }},
      {"squares_neighbours", "", 3, 64, false, "candidate squares: nearest neighbours per dot",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.squares.neighbours; }},
      {"squares_min_angle_deg", "deg", 0, 180, false, "candidate squares: smallest corner angle",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.squares.min_angle_deg; }},
      {"squares_max_angle_deg", "deg", 0, 180, false, "candidate squares: largest corner angle",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.squares.max_angle_deg; }},
      {"squares_max_side_ratio", "", 1, 100, false, "candidate squares: adjacent sides",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.squares.max_side_ratio; }},
      {"squares_max_opposite_ratio", "", 1, 100, false, "candidate squares: opposite sides",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.squares.max_opposite_ratio; }},
      {"squares_fourth_tolerance", "side", 0, 1, true, "candidate squares: predicted fourth corner",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.squares.fourth_tolerance; }},
      {"squares_planarity_tolerance", "side", 0, 10, true, "candidate squares: out of plane",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.squares.planarity_tolerance; }},
      {"squares_dense_ring_ratio", "", 1, 10, false, "dense frames: longest to shortest of a dot's six nearest neighbours",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.squares.dense_ring_ratio; }},
      {"squares_dense_ring_tolerance", "spacing", 0, 1, true, "dense frames: ring closure and symmetry",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.squares.dense_ring_tolerance; }},
      {"squares_dense_share", "", 0, 1, true, "dense frames: share of the dots tested from the centre with a dense ring",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.squares.dense_share; }},
      {"squares_max_candidates", "", 1, 1000000.0, false, "candidate squares found at most",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.squares.max_candidates; }},
      {"squares_max_stretch", "", 0, 100, false, "candidate squares: also the stretched lattice's cells up to this stretch (0: none)",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.squares.max_stretch; }},
      {"surface_enabled", "", 0, 1, false, "move points onto their local surface first",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.surface.enabled; }},
      {"surface_neighbours", "", 3, 64, false, "local surface: nearest neighbours fitted per point",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.surface.neighbours; }},
      {"surface_min_neighbours", "", 3, 64, false, "local surface: at least this many left after rejection",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.surface.min_neighbours; }},
      {"surface_radius_spacings", "spacings", 0, 100, true, "local surface: neighbours within this many typical spacings",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.surface.radius_spacings; }},
      {"surface_reject_sigmas", "sigma", 0, 100, true, "local surface: neighbours further off the plane are dropped",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.surface.reject_sigmas; }},
      {"surface_max_chi2", "", 0, 1000000.0, true, "local surface: largest chi^2 per degree of freedom of a fit used",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.surface.max_chi2; }},
      {"refine_rounds", "", 1, 100, false, "final refinement: match + LM rounds",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.refine.rounds; }},
      {"refine_iterations", "", 1, 1000, false, "final refinement: LM iterations per round",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.refine.iterations; }},
      {"refine_match_tolerance_first", "pitch", 0, 1, true, "final refinement: match radius, first round",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.refine.match_tolerance_first; }},
      {"refine_match_tolerance", "pitch", 0, 1, true, "final refinement: match radius, later rounds and the final match",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.refine.match_tolerance; }},
      {"refine_huber", "sigma", 0, 1000000000000.0, true, "final refinement: Huber threshold of whitened residuals",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.refine.huber; }},
      {"refine_cost_clip", "sigma", 0, 1000, true, "final refinement: clip of a point's whitened distance in the cost",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.refine.cost_clip; }},
      {"quick_rounds", "", 1, 100, false, "per-square quick refinement: match + LM rounds",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.quick.rounds; }},
      {"quick_iterations", "", 1, 1000, false, "per-square quick refinement: LM iterations per round",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.quick.iterations; }},
      {"quick_match_tolerance_first", "pitch", 0, 1, true, "per-square quick refinement: match radius, first round",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.quick.match_tolerance_first; }},
      {"quick_match_tolerance", "pitch", 0, 1, true, "per-square quick refinement: match radius, later rounds and the final match",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.quick.match_tolerance; }},
      {"quick_huber", "sigma", 0, 1000000000000.0, true, "per-square quick refinement: Huber threshold of whitened residuals",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.quick.huber; }},
      {"quick_cost_clip", "sigma", 0, 1000, true, "per-square quick refinement: clip of a point's whitened distance in the cost",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.quick.cost_clip; }},
      {"pixel_sigma_rad", "rad", 0, 0.1, true, "point noise across the viewer ray",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.refine.pixel_sigma_rad; }},
      {"depth_sigma_const", "m", 0, 1, false, "point noise along the viewer ray ...",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.refine.depth_sigma_const; }},
      {"depth_sigma_rel", "", 0, 1, false, "... plus this share of the range",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.refine.depth_sigma_rel; }},
      {"floor_sigma_rad", "rad", 0, 0.1, false, "projector-side floor (model error)",
       [](PoseOptions& o) -> OptionRef { return &o.estimator.refine.floor_sigma_rad; }},
      {"max_speed", "m/s", 0, 1000, true, "tracker motion gate",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.max_speed; }},
      {"gate_floor", "m", 0, 100, false, "smallest gate radius",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.gate_floor; }},
      {"lost_after", "s", 0, 1000000.0, true, "without a pose this long the tracker re-acquires",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.lost_after; }},
      {"alpha", "", 0, 1, true, "alpha-beta filter gain (position and rotation)",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.alpha; }},
      {"beta", "", 0, 1, false, "alpha-beta filter velocity gain",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.beta; }},
      {"track_tolerance", "pitch", 0, 1, true, "first match radius around the prediction",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.track_tolerance; }},
      {"min_track_fraction", "", 0, 1, false, "the fast path must explain this share of points",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.min_track_fraction; }},
      {"tie_ambiguity", "", 0, 1, false, "best and runner-up closer than this: the prior decides",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.tie_ambiguity; }},
      {"resolve_twin", "", 0, 1, false, "track the roll twin alongside and switch on evidence",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.resolve_twin; }},
      {"twin_memory", "s", 0, 1000000.0, true, "forgetting time of the twin evidence",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.twin_memory; }},
      {"twin_switch", "sigma^2", 0, 1000000000.0, false, "switch when the twin is better by this much",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.twin_switch; }},
      {"twin_frame_clip", "sigma^2", 0, 1000000000.0, false, "most one frame adds to the twin evidence",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.twin_frame_clip; }},
      {"twin_settled", "sigma^2", 0, 1000000000.0, false, "stop weighing when the twin is worse by this",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.twin_settled; }},
      {"twin_recheck", "s", 0, 1000000.0, false, "before weighing a settled twin again",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.twin_recheck; }},
      {"research_period", "s", 0, 1000000.0, false, "the track's relabellings are checked this often",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.research_period; }},
      {"research_margin", "sigma^2", 0, 1000000000.0, false, "a relabelling replaces the track when better by this",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.research_margin; }},
      {"research_cost", "sigma^2", 0, 1000000000.0, false, "mean cost per point above which a tracked frame also searches",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.research_cost; }},
      {"max_turn_rate", "rad/s", 0, 1000, true, "faster turns are relabellings: the filter restarts",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.max_turn_rate; }},
      {"phase_evidence_margin", "sigma^2", 0, 1000000000.0, false, "a phase shift costlier per dot by this over a track is ruled out",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.phase_evidence_margin; }},
      {"phase_evidence_dots", "", 0, 1000000000.0, false, "dots summed before the phase evidence rules out a shift",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.phase_evidence_dots; }},
      {"phase_step_frames", "", 2, 1000, false, "frames of one phase step before it is held",
       [](PoseOptions& o) -> OptionRef { return &o.tracker.phase_step_frames; }},
  };
  // clang-format on
  return table;
}

const OptionField* find_option(const std::string& name) {
  for (const OptionField& f : option_fields())
    if (name == f.name) return &f;
  return nullptr;
}

double option_value(const OptionField& f, PoseOptions& o) {
  return std::visit([](auto* p) { return static_cast<double>(*p); }, f.member(o));
}

void set_option(const OptionField& f, PoseOptions& o, double value) {
  std::ostringstream v;
  v << value;
  if (!std::isfinite(value)) refuse(f.name, "must be finite, got " + v.str());
  if (is_flag(f, o) && value != 0.0 && value != 1.0)
    refuse(f.name, "is a flag (0/1, False/True), got " + v.str());
  if (is_count(f, o) && value != std::floor(value))
    refuse(f.name, "is a count (an integer), got " + v.str());
  if (value < f.lo || value > f.hi || (f.lo_open && value == f.lo))
    refuse(f.name, "must be in " + limits(f) + ", got " + v.str());
  std::visit([value](auto* p) { *p = static_cast<std::remove_pointer_t<decltype(p)>>(value); },
             f.member(o));
}

void validate(const PoseOptions& options) {
  PoseOptions o = options;  // the table's accessors take a mutable reference
  for (const OptionField& f : option_fields()) set_option(f, o, option_value(f, o));
  const EstimatorOptions& e = o.estimator;
  if (e.min_points > e.max_points) refuse("min_points", "must be at most max_points");
  if (e.fast.min_squares > e.fast.max_squares)
    refuse("fast_min_squares", "must be at most fast_max_squares");
  if (e.thorough.min_squares > e.thorough.max_squares)
    refuse("thorough_min_squares", "must be at most thorough_max_squares");
  if (e.surface.min_neighbours > e.surface.neighbours)
    refuse("surface_min_neighbours", "must be at most surface_neighbours");
  if (e.dense.min_squares > e.dense.max_squares)
    refuse("dense_min_squares", "must be at most dense_max_squares");
  if (e.rescue.min_squares > e.rescue.max_squares)
    refuse("rescue_min_squares", "must be at most rescue_max_squares");
  if (e.rescue_squares.min_angle_deg >= e.rescue_squares.max_angle_deg)
    refuse("rescue_squares_min_angle_deg", "must be below rescue_squares_max_angle_deg");
  if (e.squares.min_angle_deg >= e.squares.max_angle_deg)
    refuse("squares_min_angle_deg", "must be below squares_max_angle_deg");
}

void validate(const EstimatorOptions& e) {
  PoseOptions o;
  o.estimator = e;
  validate(o);
}

}  // namespace pt::pose
