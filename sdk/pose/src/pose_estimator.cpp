#include "patterntrack/pose/pose_estimator.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <functional>
#include <map>
#include <numeric>
#include <stdexcept>

#include "patterntrack/pose/hypothesis_scorer.h"
#include "patterntrack/pose/p4p.h"
#include "patterntrack/pose/pose_options.h"

namespace pt::pose {
namespace {

struct Hypothesis {
  Rigid T;  // T_projector_viewer
  CoarseScore score;
};

void sort_by_cost(std::vector<RefineResult>& results) {
  std::sort(results.begin(), results.end(),
            [](const RefineResult& a, const RefineResult& b) { return a.cost < b.cost; });
}

bool better(const CoarseScore& a, const CoarseScore& b) {
  if (a.inliers != b.inliers) return a.inliers > b.inliers;
  return a.sq_sum < b.sq_sum;
}

bool same_pose(const Rigid& a, const Rigid& b, double dpos, double dang) {
  // Compare projector centres in the viewer frame and orientations.
  const Eigen::Vector3d ca = -(a.R.transpose() * a.t), cb = -(b.R.transpose() * b.t);
  return (ca - cb).norm() < dpos && rotation_angle_between(a.R, b.R) < dang;
}

// The smallest stride that leaves at most `at_most` of n points (1 when n is no more).
Eigen::Index stride_for(Eigen::Index n, int at_most) {
  return n <= at_most ? 1 : (n + at_most - 1) / at_most;
}

// Every k-th column of P, k = stride_for(P.cols(), at_most) (P itself when it has no more).
Eigen::Matrix3Xd strided(const Eigen::Matrix3Xd& P, int at_most) {
  const Eigen::Index n = P.cols(), stride = stride_for(n, at_most);
  if (stride == 1) return P;
  Eigen::Matrix3Xd out(3, (n + stride - 1) / stride);
  for (Eigen::Index i = 0, k = 0; i < n; i += stride, ++k) out.col(k) = P.col(i);
  return out;
}

// r with the matches of strided(P, at_most)'s points (P of r.match.size() points).
RefineResult strided(const RefineResult& r, int at_most) {
  const Eigen::Index n = static_cast<Eigen::Index>(r.match.size()), stride = stride_for(n, at_most);
  RefineResult out = r;
  out.match.clear();
  for (Eigen::Index i = 0; i < n; i += stride) out.match.push_back(r.match[i]);
  return out;
}

// Wall and thread CPU time since construction.
class Stopwatch {
 public:
  Stopwatch() : wall0_(std::chrono::steady_clock::now()), cpu0_(thread_cpu()) {}
  void stamp(PoseEstimate& e) const {
    e.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0_).count();
    e.cpu_time_s = thread_cpu() - cpu0_;
  }

 private:
  static double thread_cpu() {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
  }
  std::chrono::steady_clock::time_point wall0_;
  double cpu0_;
};

}  // namespace

void validate_points(const Eigen::Matrix3Xd& points) {
  for (Eigen::Index i = 0; i < points.cols(); ++i)
    if (!points.col(i).allFinite())
      throw std::invalid_argument("points: row " + std::to_string(i) +
                                  " is not finite (NaN or inf)");
}

PoseEstimator::PoseEstimator(const PatternModel& model, EstimatorOptions options)
    : index_(model), opt_(std::move(options)) {
  validate(opt_);
  // One noise model for the estimator: the quick refinement weighs points as the final one.
  opt_.quick.pixel_sigma_rad = opt_.refine.pixel_sigma_rad;
  opt_.quick.depth_sigma_const = opt_.refine.depth_sigma_const;
  opt_.quick.depth_sigma_rel = opt_.refine.depth_sigma_rel;
  opt_.quick.floor_sigma_rad = opt_.refine.floor_sigma_rad;
  opt_.surface.depth_sigma_const = opt_.refine.depth_sigma_const;
  opt_.surface.depth_sigma_rel = opt_.refine.depth_sigma_rel;
  if (model.phase_indices().size() < 2) return;
  // Several phases: the search runs on one of them, the model's default phase when it
  // is among the selected ones, else the first single-phase selection inside it.
  const PatternPhase* chosen = nullptr;
  for (const PatternPhase& ph : model.phases()) {
    if (ph.index < 0 ||
        !std::binary_search(model.phase_indices().begin(), model.phase_indices().end(), ph.index))
      continue;
    if (chosen == nullptr || ph.name == model.default_phase()) chosen = &ph;
  }
  if (chosen == nullptr)
    throw std::invalid_argument("PoseEstimator: model " + model.name() + " selection " +
                                model.phase_name() + " spans phases that have no selection");
  search_index_ = std::make_shared<const PatternIndex>(model.select(chosen->name));
  preferred_phase_ = chosen->index;
}

Eigen::Matrix3Xd PoseEstimator::on_surface(const Eigen::Matrix3Xd& points) const {
  if (!opt_.surface.enabled) return points;
  {
    const std::lock_guard<std::mutex> lock(memo_->mu);
    if (memo_->in.cols() == points.cols() && memo_->in == points) return memo_->out;
  }
  Eigen::Matrix3Xd out = fit_local_surface(points, opt_.surface).points;
  const std::lock_guard<std::mutex> lock(memo_->mu);
  memo_->in = points;
  memo_->out = out;
  return out;
}

// Adds f to `full` unless a result with the same pose is there; that one then keeps
// the lower cost of the two.
void PoseEstimator::add_distinct(std::vector<RefineResult>& full, RefineResult f) const {
  for (RefineResult& g : full)
    if (same_pose(g.T_projector_viewer, f.T_projector_viewer, opt_.distinct_position,
                  opt_.distinct_angle)) {
      if (f.cost < g.cost) g = std::move(f);
      return;
    }
  full.push_back(std::move(f));
}

bool PoseEstimator::admit(const Eigen::Matrix3Xd& P, PoseEstimate& est) const {
  validate_points(P);
  const int n = static_cast<int>(P.cols());
  est.matches.assign(n, -1);
  if (n > opt_.max_points) {
    est.reason = "too many points: " + std::to_string(n) + " > max_points " +
                 std::to_string(opt_.max_points) + " (decimate, or raise max_points)";
    return false;
  }
  if (n >= opt_.min_points) return true;
  est.reason = "too few dots: " + std::to_string(n) + " < " + std::to_string(opt_.min_points);
  return false;
}

void PoseEstimator::take(const RefineResult& r, const std::string& what, PoseEstimate& est) const {
  const int n = static_cast<int>(r.match.size());
  est.T_viewer_projector = r.T_projector_viewer.inverse();
  est.raw_T_viewer_projector = est.T_viewer_projector;  // a tracker smooths T, not raw
  est.inliers = r.inliers;
  est.rms = r.rms;
  est.cost = r.cost;
  est.inlier_cost = r.inlier_cost;
  est.matches = r.match;
  const int floor_needed =
      std::max(opt_.min_inliers, static_cast<int>(std::ceil(opt_.min_inlier_fraction * n)));
  if (!r.ok || r.inliers < floor_needed)
    est.reason =
        what + " explains only " + std::to_string(r.inliers) + " of " + std::to_string(n) + " dots";
  else if (r.rms > (search_index_ ? opt_.lattice_max_rms : opt_.max_rms) * index_.pitch())
    est.reason =
        what + " fits its dots poorly (rms " + std::to_string(r.rms / index_.pitch()) + " pitch)";
  else if (r.inlier_cost > (search_index_ ? opt_.lattice_max_inlier_cost : opt_.max_inlier_cost))
    est.reason = what + " fits its dots poorly (" + std::to_string(r.inlier_cost) +
                 " sigma^2 per matched dot)";
  else
    est.ok = true;
}

PoseEstimate PoseEstimator::estimate(const Eigen::Matrix3Xd& measured, bool thorough_if_unsettled,
                                     const StopRequested& stop) const {
  const Stopwatch watch;
  StopPoll poll(stop);
  PoseEstimate est;
  const int n = static_cast<int>(measured.cols());
  if (!admit(measured, est)) {
    watch.stamp(est);
    return est;
  }
  const Eigen::Matrix3Xd P = on_surface(measured);
  auto settled = [&](const std::vector<RefineResult>& full) {
    return !full.empty() && full[0].inliers >= opt_.good_fraction * n &&
           full[0].cost <= opt_.settled_cost;
  };
  auto merge = [&](std::vector<RefineResult>& full, std::vector<RefineResult> more) {
    for (RefineResult& f : more) add_distinct(full, std::move(f));
    sort_by_cost(full);
  };
  // A frame of every phase (the whole lattice) holds few squares of one phase among
  // the many rhombi of the interleaved rows: a fast pass first tries the squares read
  // off the lattice's neighbourhood. Unsettled (a one-phase frame stretched into the
  // dense ring's shape, or a dense frame whose squares missed), the usual passes follow.
  // Its answers count only when their matches show every phase: a frame of one phase,
  // stretched, can pass the dense test, and the usual passes then search it alone.
  auto dense_pass = [&](const std::vector<std::array<int, 4>>& dense) {
    std::vector<RefineResult> found = search(P, dense, opt_.dense, est, poll, true);
    found.erase(std::remove_if(found.begin(), found.end(),
                               [&](const RefineResult& r) {
                                 return phases_shown(r) != static_cast<int>(index_.phases().size());
                               }),
                found.end());
    return found;
  };
  // A frame whose rings pass only the looser dense_late_ring_ratio (a dense frame on a
  // steep surface, or more often a frame of one phase stretched) gets the dense pass
  // after the thorough one, when that leaves it unsettled.
  std::vector<RefineResult> full;
  bool dense_tried = false;
  if (search_index_) {
    const auto dense = dense_lattice_squares(P, opt_.squares);
    dense_tried = !dense.empty();
    if (dense_tried) full = dense_pass(dense);
  }
  std::vector<std::array<int, 4>> quads;
  if (!settled(full)) {
    quads = candidate_squares(P, squares_options());
    if (!quads.empty()) merge(full, search(P, quads, opt_.fast, est, poll));
  }
  const bool more_passes = !settled(full) && thorough_if_unsettled;
  if (more_passes && !quads.empty()) merge(full, search(P, quads, opt_.thorough, est, poll));
  if (more_passes && !settled(full) && search_index_ && !dense_tried &&
      opt_.dense_late_ring_ratio > opt_.squares.dense_ring_ratio && !poll.stopped()) {
    CandidateSquareOptions loose = opt_.squares;
    loose.dense_ring_ratio = opt_.dense_late_ring_ratio;
    const auto late = dense_lattice_squares(P, loose);
    if (!late.empty()) merge(full, dense_pass(late));
  }
  // Rescue: a frame still unexplained (often a lattice with holes from dim dots, or a
  // steep view) also gets the squares the wider tests of rescue_squares accept.
  std::size_t rescued = 0;
  if (!settled(full) && thorough_if_unsettled && opt_.rescue.max_squares > 0 && !poll.stopped()) {
    // The wider tests' squares and the corners with a missing fourth dot, in turn.
    std::vector<std::array<int, 4>> wide;
    {
      const auto squares = candidate_squares(P, opt_.rescue_squares);
      const auto corners = candidate_squares(P, opt_.rescue_corners);
      for (std::size_t i = 0; i < std::max(squares.size(), corners.size()); ++i)
        for (const auto* list : {&squares, &corners})
          if (i < list->size()) wide.push_back((*list)[i]);
    }
    auto key = [](std::array<int, 4> q) {
      std::sort(q.begin(), q.end());
      return q;
    };
    std::vector<std::array<int, 4>> tried;
    for (const auto& q : quads) tried.push_back(key(q));
    std::sort(tried.begin(), tried.end());
    wide.erase(std::remove_if(wide.begin(), wide.end(),
                              [&](const std::array<int, 4>& q) {
                                return std::binary_search(tried.begin(), tried.end(), key(q));
                              }),
               wide.end());
    rescued = wide.size();
    if (!wide.empty()) merge(full, search(P, wide, opt_.rescue, est, poll));
  }
  if (quads.empty() && rescued == 0 && full.empty()) {
    est.reason = "no candidate square among the dots";
    watch.stamp(est);
    return est;
  }
  if (poll.stopped()) {
    est = PoseEstimate{};
    est.matches.assign(n, -1);
    est.cancelled = true;
    est.reason = "cancelled";
    watch.stamp(est);
    return est;
  }
  if (full.empty()) {
    est.reason = "no hypothesis explains " + std::to_string(coarse_needed(n)) + " of " +
                 std::to_string(n) + " dots";
    watch.stamp(est);
    return est;
  }
  // Each pass swept its own best's relabellings; the best of the merged passes gets
  // its sweep too (its twin or a lattice shift may fit better than all of them).
  // (Several phases: the phase sweep below weighs the merged best's alternatives.)
  if (more_passes && opt_.relabel_radius > 0 && !search_index_) relabel_sweep(P, full);
  if (search_index_) {
    phase_sweep(P, full);
    // The labelling that fits the frame best is what the fit tests and the ambiguity
    // judge; the convention's labelling (the default phase, when the frame cannot
    // tell) is the pose returned, a row shift away and costlier by up to phase_margin.
    const RefineResult fit = full[0];
    report_phases(P, full[0], est, true, true);
    take_best(full, fit, "best pose", est);
  } else {
    report_phases(P, full[0], est, false, false);
    take_best(full, full[0], "best pose", est);
  }
  watch.stamp(est);
  return est;
}

void PoseEstimator::take_best(const std::vector<RefineResult>& full, const RefineResult& fit,
                              const std::string& what, PoseEstimate& est) const {
  take(fit, what, est);
  // The returned labelling's pose, matches and cost (what a tracker refines and compares).
  est.T_viewer_projector = full[0].T_projector_viewer.inverse();
  est.raw_T_viewer_projector = est.T_viewer_projector;
  est.matches = full[0].match;
  est.cost = full[0].cost;
  if (full.size() < 2) return;
  const RefineResult& ru = full[1];
  est.has_runner_up = true;
  est.runner_up_T_viewer_projector = ru.T_projector_viewer.inverse();
  est.runner_up_cost = ru.cost;
  est.runner_up_inliers = ru.inliers;
  est.runner_up_matches = ru.match;
  const double excess = static_cast<double>(fit.match.size()) * (ru.cost - fit.cost);
  est.ambiguity = std::exp(-std::max(0.0, excess) / opt_.ambiguity_scale);
  const double max_ambiguity = search_index_ ? opt_.lattice_max_ambiguity : opt_.max_ambiguity;
  if (est.ok && max_ambiguity < 1.0 && est.ambiguity >= max_ambiguity) {
    est.ok = false;
    est.ambiguous = true;
    est.reason = what + " is ambiguous: the runner-up fits within " + std::to_string(excess) +
                 " sigma^2 (ambiguity " + std::to_string(est.ambiguity) + ")";
  }
}

PoseEstimate PoseEstimator::relabellings_of(const Eigen::Matrix3Xd& measured,
                                            const Rigid& T_vp) const {
  const Stopwatch watch;
  PoseEstimate est;
  if (admit(measured, est)) {
    const Eigen::Matrix3Xd P = on_surface(measured);
    std::vector<RefineResult> full;
    RefineResult b = refine_pose(index_, P, T_vp.inverse(), opt_.refine);
    if (b.ok) full.push_back(std::move(b));
    if (opt_.relabel_radius > 0 && !full.empty()) relabel_sweep(P, full);
    if (!full.empty() && search_index_) {
      phase_sweep(P, full);
      report_phases(P, full[0], est, false, false);
    }
    if (full.empty())
      est.reason = "the pose explains too few dots to relabel";
    else
      take_best(full, full[0], "best relabelling", est);
  }
  watch.stamp(est);
  return est;
}

CandidateSquareOptions PoseEstimator::squares_options() const {
  CandidateSquareOptions o = opt_.squares;
  o.mixed_phases = search_index_ != nullptr;  // a frame may hold several phases
  return o;
}

int PoseEstimator::phases_shown(const RefineResult& r) const {
  std::vector<int> count(index_.phases().empty() ? 0 : index_.phases().back() + 1, 0);
  for (const int id : r.match)
    if (id >= 0 && index_.phase(id) >= 0) ++count[index_.phase(id)];
  const int total = std::accumulate(count.begin(), count.end(), 0);
  const int enough = std::max(opt_.min_phase_dots, static_cast<int>(opt_.min_phase_share * total));
  return static_cast<int>(
      std::count_if(count.begin(), count.end(), [&](int c) { return c >= enough; }));
}

int PoseEstimator::coarse_needed(int n) const {
  // The search index holds one phase: a frame of several shows it on a share of its dots.
  const double phases = search_index_ ? static_cast<double>(index_.phases().size()) : 1.0;
  return std::max(opt_.min_inliers, static_cast<int>(std::ceil(opt_.coarse_fraction * n / phases)));
}

RefineResult PoseEstimator::lift(const Eigen::Matrix3Xd& P, const RefineResult& q) const {
  return search_index_ ? refine_pose(index_, P, q.T_projector_viewer, opt_.quick) : q;
}

std::vector<int> PoseEstimator::phase_relabel(const RefineResult& b, int k) const {
  const std::vector<int>& moved = index_.phase_shifts()[k].dot;
  std::vector<int> relabel(b.match.size(), -1);
  for (std::size_t i = 0; i < b.match.size(); ++i)
    if (b.match[i] >= 0) relabel[i] = moved[b.match[i]];
  return relabel;
}

double PoseEstimator::screened_cost(const Eigen::Matrix3Xd& P, const std::vector<int>& labels,
                                    const Rigid& T) const {
  const RefineOptions& ro = opt_.refine;
  const int n = static_cast<int>(P.cols());
  int count = 0;
  for (const int id : labels) count += id >= 0;
  const double lost = 0.5 * ro.cost_clip * ro.cost_clip * (n - count);
  if (n <= opt_.screen_points) return gauss_newton_cost(index_, P, labels, T, ro) + lost;
  // Every stride-th point stands for the stride it starts: the relabellings a screen
  // ranks differ by whole rows or minigrids (~10 sigma^2 per dot across a gap), which
  // a few hundred dots tell apart as well as all of them; the few it keeps are then
  // refined on every dot.
  const int stride = (n + opt_.screen_points - 1) / opt_.screen_points;
  std::vector<int> sampled(labels.size(), -1);
  int picked = 0;
  for (int i = 0; i < n; i += stride) {
    sampled[i] = labels[i];
    ++picked;
  }
  const double scale = static_cast<double>(n) / picked;
  return scale * gauss_newton_cost(index_, P, sampled, T, ro) + lost;
}

std::vector<std::pair<double, int>> PoseEstimator::screen_phase_shifts(
    const Eigen::Matrix3Xd& P, const RefineResult& b) const {
  std::vector<std::pair<double, int>> out;
  const auto& shifts = index_.phase_shifts();
  if (shifts.empty() || !b.ok) return out;
  out.push_back({screened_cost(P, b.match, b.T_projector_viewer), -1});
  for (int k = 0; k < static_cast<int>(shifts.size()); ++k) {
    const std::vector<int> relabel = phase_relabel(b, k);
    const Rigid T = Rigid{shifts[k].Q, Eigen::Vector3d::Zero()} * b.T_projector_viewer;
    out.push_back({screened_cost(P, relabel, T), k});
  }
  std::sort(out.begin(), out.end());
  return out;
}

RefineResult PoseEstimator::refine_large(
    const Eigen::Matrix3Xd& P, const RefineResult& r,
    const std::function<RefineResult(const Eigen::Matrix3Xd&, const RefineResult&)>& refine) const {
  const Eigen::Matrix3Xd Ps = strided(P, opt_.screen_points);
  if (Ps.cols() == P.cols()) return refine(P, r);
  const RefineResult s = refine(Ps, strided(r, opt_.screen_points));
  if (!s.ok) return s;
  // Every dot matched and costed at the strided dots' pose: within a few sigma^2
  // summed of that pose refined on every dot, which only a near-tie needs.
  RefineOptions once = opt_.refine;
  once.rounds = 0;
  RefineResult f = refine_pose(index_, P, s.T_projector_viewer, once);
  if (!f.ok || f.cost > r.cost + opt_.relabel_margin / static_cast<double>(P.cols())) return f;
  return refine_pose(index_, P, s.T_projector_viewer, opt_.refine);
}

RefineResult PoseEstimator::refine_phase_shift(const Eigen::Matrix3Xd& P, const RefineResult& b,
                                               int k) const {
  const Rigid T0 =
      Rigid{index_.phase_shifts()[k].Q, Eigen::Vector3d::Zero()} * b.T_projector_viewer;
  const Rigid T =
      lm_refine(index_, P, phase_relabel(b, k), T0, opt_.refine.iterations, opt_.refine);
  return refine_pose(index_, P, T, opt_.refine);
}

void PoseEstimator::take_best_phase_labelling(const Eigen::Matrix3Xd& P, RefineResult& r) const {
  const auto screen = screen_phase_shifts(P, r);
  double own = 0.0;
  for (const auto& [cost, k] : screen)
    if (k < 0) own = cost;
  // The screen is one Gauss-Newton step: a row shift turns the pose by 1-4 deg, so a
  // shift that refines far below r can screen a little above it (by ~10 sigma^2).
  int refined = 0;
  for (const auto& [cost, k] : screen) {
    if (cost > own + opt_.relabel_margin || refined >= opt_.relabel_refine) break;
    if (k < 0) continue;
    ++refined;
    RefineResult f = refine_large(P, r, [&](const Eigen::Matrix3Xd& Q, const RefineResult& rq) {
      return refine_phase_shift(Q, rq, k);
    });
    if (f.ok && f.cost < r.cost) r = std::move(f);
  }
}

void PoseEstimator::phase_sweep(const Eigen::Matrix3Xd& P, std::vector<RefineResult>& full) const {
  if (full.empty()) return;
  // The roll twin of r (refine_large: a large frame's on its strided dots first).
  auto twin = [&](const RefineResult& r) {
    return refine_large(P, r, [&](const Eigen::Matrix3Xd& Q, const RefineResult& rq) {
      return refine_twin(index_, Q, rq, opt_.refine);
    });
  };
  // Each result takes its best phase labelling: a shift that explains the frame better
  // (the search's phase put dots across a minigrid gap, or a turned labelling paid for
  // the sphere map's distortion) replaces it. Every result, not only the best: with
  // the phases free, the roll twin of a one-phase frame fits nearly as well as the
  // truth, and only the truth's own labelling fits exactly: the best's twin joins.
  const RefineResult first = full[0];
  if (index_.has_twin()) {
    RefineResult tw = twin(first);
    if (tw.ok) add_distinct(full, std::move(tw));
  }
  for (RefineResult& r : full) take_best_phase_labelling(P, r);
  sort_by_cost(full);
  // A new best (a phase labelling or the twin beat the first) has its own twin, in its
  // best phase labelling, compete too: when the search found the twin of a one-phase
  // frame first, the first's twin is the truth only up to a phase shift, and that
  // shift's twin is the truth's labelling.
  if (index_.has_twin() && !same_pose(full[0].T_projector_viewer, first.T_projector_viewer,
                                      opt_.distinct_position, opt_.distinct_angle)) {
    RefineResult tw = twin(full[0]);
    if (tw.ok) {
      take_best_phase_labelling(P, tw);
      add_distinct(full, std::move(tw));
      sort_by_cost(full);
    }
  }
  // Other results that are the best moved by a phase shift are not alternatives to it.
  const RefineResult& b = full[0];
  std::vector<RefineResult> kept{b};
  for (std::size_t i = 1; i < full.size(); ++i) {
    bool shifted = false;
    for (const PhaseShift& ps : index_.phase_shifts())
      shifted = shifted ||
                same_pose(Rigid{ps.Q, Eigen::Vector3d::Zero()} * b.T_projector_viewer,
                          full[i].T_projector_viewer, opt_.distinct_position, opt_.distinct_angle);
    if (!shifted) kept.push_back(std::move(full[i]));
  }
  full = std::move(kept);
}

bool PoseEstimator::report_phases(const Eigen::Matrix3Xd& P, RefineResult& r, PoseEstimate& est,
                                  bool report, bool prefer) const {
  // A phase is shown when it holds a fair share of the matches: in the dense lattice
  // an outlier lands near some dot of some phase.
  auto phases_of = [&](const std::vector<int>& labels) {
    std::map<int, int> count;
    int total = 0;
    for (const int id : labels)
      if (id >= 0 && index_.phase(id) >= 0) {
        ++count[index_.phase(id)];
        ++total;
      }
    std::vector<int> ph;
    for (const auto& [k, c] : count)
      if (c >= std::max(opt_.min_phase_dots, static_cast<int>(opt_.min_phase_share * total)))
        ph.push_back(k);
    return ph;
  };
  est.matched_phases = phases_of(r.match);
  est.phase_shifts.clear();
  est.possible_phases.clear();
  if (!report || index_.phase_shifts().empty() || !r.ok) return false;
  const auto screen = screen_phase_shifts(P, r);
  double own = 0.0;
  for (const auto& [cost, k] : screen)
    if (k < 0) own = cost;
  // Own labelling first, then each row shift that screens within the margin of it
  // (the cheapest of each row count: the parities share their row shift).
  std::vector<int> rows{0}, shift_of{-1};
  std::vector<std::vector<int>> sets{est.matched_phases};
  for (const auto& [cost, k] : screen) {
    if (k < 0 || cost > own + opt_.phase_margin * static_cast<double>(P.cols())) continue;
    const int a = index_.phase_shifts()[k].rows;
    if (std::find(rows.begin(), rows.end(), a) != rows.end()) continue;
    rows.push_back(a);
    shift_of.push_back(k);
    sets.push_back(phases_of(phase_relabel(r, k)));
  }
  std::size_t chosen = 0;
  if (prefer && preferred_phase_ >= 0 &&
      !std::binary_search(sets[0].begin(), sets[0].end(), preferred_phase_))
    for (std::size_t i = 1; i < sets.size() && chosen == 0; ++i)
      if (std::binary_search(sets[i].begin(), sets[i].end(), preferred_phase_)) chosen = i;
  if (chosen != 0) {
    RefineResult f = refine_phase_shift(P, r, shift_of[chosen]);
    if (f.ok && f.cost - r.cost <= opt_.phase_margin) {
      r = std::move(f);
      est.matched_phases = phases_of(r.match);
    } else {
      chosen = 0;
    }
  }
  const int base = rows[chosen];
  est.phase_shifts.push_back(0);
  est.possible_phases.push_back(sets[chosen]);
  for (std::size_t i = 0; i < rows.size(); ++i)
    if (i != chosen) {
      est.phase_shifts.push_back(rows[i] - base);
      est.possible_phases.push_back(sets[i]);
    }
  return chosen != 0;
}

PoseEstimate PoseEstimator::phase_shifted(const Eigen::Matrix3Xd& P, const PoseEstimate& e,
                                          int rows) const {
  const Stopwatch watch;
  PoseEstimate est;
  if (admit(P, est)) {
    RefineResult src;
    src.T_projector_viewer = e.raw_T_viewer_projector.inverse();
    src.match = e.matches;
    src.ok = static_cast<Eigen::Index>(e.matches.size()) == P.cols();
    int best = -1;
    double best_cost = 0.0;
    if (src.ok)
      for (const auto& [cost, k] : screen_phase_shifts(P, src))
        if (k >= 0 && index_.phase_shifts()[k].rows == rows && (best < 0 || cost < best_cost)) {
          best = k;
          best_cost = cost;
        }
    if (best < 0) {
      est.reason = "no phase shift of " + std::to_string(rows) + " rows";
    } else {
      RefineResult r = refine_phase_shift(P, src, best);
      r.match.resize(P.cols(), -1);
      take(r, "phase-shifted pose", est);
      report_phases(P, r, est, true, false);
      est.raw_T_viewer_projector = est.T_viewer_projector;
    }
  }
  watch.stamp(est);
  return est;
}

std::vector<RefineResult> PoseEstimator::search(const Eigen::Matrix3Xd& P,
                                                const std::vector<std::array<int, 4>>& quads,
                                                const SearchEffort& effort, PoseEstimate& est,
                                                StopPoll& poll, bool dense) const {
  const int n = static_cast<int>(P.cols());
  const PatternIndex& sindex = search_index();
  const double p4_gate = opt_.max_fourth_angle * sindex.pitch();
  // Coarse hypotheses come from one noisy square: far dots may miss; ask less of them.
  // A dense frame's dots sit 0.6 pitch apart: within coarse_tolerance of one phase's
  // dots lies a third of any pose's dots, so there the whole lattice scores, tightly.
  const PatternIndex& coarse_index = dense ? index_ : sindex;
  const double coarse_tolerance = dense ? opt_.dense_coarse_tolerance : opt_.coarse_tolerance;
  const auto& squares = sindex.squares();
  const auto& classes = sindex.square_classes();

  // The coarse scores and quick refinements of a dense pass run on every
  // screen_points-th share of a large frame: they rank hypotheses that differ on every
  // dot (a right pose and a wrong one, a row shift across the gaps), which a few hundred
  // dots rank as well as all of them; the full refinement below uses every dot.
  const Eigen::Matrix3Xd Pq = dense ? strided(P, opt_.screen_points) : P;
  const int nq = static_cast<int>(Pq.cols());
  const int needed0 = dense ? std::max(opt_.min_inliers,
                                       static_cast<int>(std::ceil(opt_.dense_coarse_fraction * nq)))
                            : coarse_needed(n);
  std::vector<Hypothesis> pool;       // this square's hypotheses
  std::vector<RefineResult> refined;  // quick refinements over all squares, distinct poses
  std::vector<std::pair<double, int>> byd(nq);
  std::vector<int> order(nq);
  int best_refined_inliers = 0;

  auto try_square = [&](const std::array<int, 4>& quad, int s, int o, int needed,
                        Hypothesis& h) -> bool {
    std::array<Eigen::Vector3d, 4> y, x;
    for (int i = 0; i < 4; ++i) {
      y[i] = sindex.ray(squares[s][(i + o) & 3]);
      x[i] = corner_point(P, quad, i);
    }
    P4PResult r;
    ++est.hypotheses;
    if (!p4p(y, x, r) || r.fourth_angle > p4_gate) return false;
    h.T = r.T_camera_world;
    h.score = score_hypothesis(coarse_index, Pq, order, h.T, coarse_tolerance, needed);
    return h.score.complete;
  };

  int tried = 0;
  for (const auto& quad : quads) {
    if (tried >= effort.max_squares || poll.stopped()) break;
    ++tried;
    ++est.squares_tried;
    pool.clear();
    const Eigen::Vector3d c = 0.25 * (corner_point(P, quad, 0) + corner_point(P, quad, 1) +
                                      corner_point(P, quad, 2) + corner_point(P, quad, 3));
    for (int i = 0; i < nq; ++i) byd[i] = {(Pq.col(i) - c).squaredNorm(), i};
    std::sort(byd.begin(), byd.end());
    for (int i = 0; i < nq; ++i) order[i] = byd[i].second;

    if (opt_.use_symmetry) {
      // Stage 1: each class through its representative, every ordering.
      struct Pair {
        int cls, o;
        CoarseScore score;
      };
      std::vector<Pair> pairs;
      int most = 0;  // inliers of the best so far: far weaker ones are not worth finishing
      for (int ci = 0; ci < static_cast<int>(classes.size()); ++ci)
        for (int o = 0; o < 4; ++o) {
          Hypothesis h;
          if (try_square(quad, classes[ci][0], o, std::max(needed0, most / 2), h)) {
            pairs.push_back({ci, o, h.score});
            pool.push_back(h);
            most = std::max(most, h.score.inliers);
          }
        }
      std::sort(pairs.begin(), pairs.end(),
                [](const Pair& a, const Pair& b) { return better(a.score, b.score); });
      if (static_cast<int>(pairs.size()) > effort.classes_expanded)
        pairs.resize(effort.classes_expanded);
      // Stage 2: expand the best pairs to every member of their class.
      for (const Pair& pr : pairs) {
        const int needed = std::max(needed0, pr.score.inliers / 2);
        for (std::size_t m = 1; m < classes[pr.cls].size(); ++m) {
          if (classes[pr.cls][m] == classes[pr.cls][0]) continue;  // the representative: scored
          Hypothesis h;
          if (try_square(quad, classes[pr.cls][m], pr.o, needed, h)) pool.push_back(h);
        }
      }
    } else {
      for (int s = 0; s < static_cast<int>(squares.size()); ++s)
        for (int o = 0; o < 4; ++o) {
          Hypothesis h;
          if (try_square(quad, s, o, needed0, h)) pool.push_back(h);
        }
    }

    // Quick refinement of this square's best distinct hypotheses.
    std::sort(pool.begin(), pool.end(),
              [](const Hypothesis& a, const Hypothesis& b) { return better(a.score, b.score); });
    std::vector<Rigid> distinct;
    for (const Hypothesis& h : pool) {
      if (static_cast<int>(distinct.size()) >= effort.quick_refine) break;
      bool dup = false;
      for (const Rigid& d : distinct)
        dup = dup || same_pose(d, h.T, opt_.distinct_position, opt_.distinct_angle);
      if (!dup) distinct.push_back(h.T);
    }
    bool explained = false;  // a dense pass: a quick result settles the frame
    for (const Rigid& T : distinct) {
      if (explained) break;
      // A dense pass's coarse pose already lands its dots within dense_coarse_tolerance
      // of the whole lattice's: it is refined there directly.
      RefineResult q = refine_pose(dense ? index_ : sindex, Pq, T, opt_.quick);
      if (!q.ok) continue;
      if (!dense) q = lift(Pq, q);  // over every model dot: all phases in the frame
      if (!q.ok) continue;
      // A dense frame's square is of any phase, labelled as the search index's: the
      // lifted pose is then a row shift off, explaining the dots inside the minigrids
      // but not across their gaps, often still within settled_cost (one row in 16
      // crosses a gap). Such a result takes its best phase labelling, on the strided
      // dots, before it is judged settled: the phase sweep then finds it in place.
      // (Not in the other passes: on a frame of one phase every labelling fits about
      // as well, and a high cost there means a wrong pose, whose relabellings only add
      // near-ties; measured, two more roll twins on the study bench.)
      if (dense && q.inliers >= opt_.good_fraction * nq) take_best_phase_labelling(Pq, q);
      // A wrong pose can land most dots near some model dot: any pose in the whole
      // lattice (dots ~0.6 pitch apart), the pose of a sheared cell that is not the
      // square's in a pattern lit at a grazing angle. Only a low cost shows a good fit.
      if (q.cost <= opt_.settled_cost)
        best_refined_inliers = std::max(best_refined_inliers, q.inliers);
      explained = dense && q.inliers >= opt_.good_fraction * nq && q.cost <= opt_.settled_cost;
      add_distinct(refined, std::move(q));
    }
    if (tried >= effort.min_squares && best_refined_inliers >= opt_.good_fraction * nq) break;
  }

  // Full refinement of the best few, then the best's relabellings; sorted by cost.
  sort_by_cost(refined);
  std::vector<RefineResult> full;
  for (const RefineResult& q : refined) {
    if (static_cast<int>(full.size()) >= effort.full_refine || poll.stopped()) break;
    RefineResult f = refine_pose(index_, P, q.T_projector_viewer, opt_.refine);
    if (f.ok) add_distinct(full, std::move(f));
  }
  sort_by_cost(full);
  // A dense pass whose best explains the frame skips the lattice shifts: each moves
  // the whole lattice's dots across a minigrid gap (the phase sweep screens them).
  const bool settled = dense && !full.empty() && full[0].inliers >= opt_.good_fraction * n &&
                       full[0].cost <= opt_.settled_cost;
  if (opt_.relabel_radius > 0 && !full.empty() && !settled && !poll.stopped())
    relabel_sweep(P, full);
  return full;
}

void PoseEstimator::relabel_sweep(const Eigen::Matrix3Xd& P,
                                  std::vector<RefineResult>& full) const {
  const RefineResult b = full[0];
  const int n = static_cast<int>(P.cols());
  const int rad = opt_.relabel_radius;
  const RefineOptions& ro = opt_.refine;
  int matched = 0;
  for (const int id : b.match) matched += id >= 0;
  // A relabelling may lose some dots (outliers b matched, or b's wrong matches past the
  // pattern's edge when b is the shifted one) but not push the patch off the lattice:
  // then it is not an alternative explanation of the same dots. Lost dots count in
  // the screened cost.
  // (A model of several phases keeps the tight limit: there the phase sweep weighs
  // the twin and its phase labellings, and more candidates only add near-ties.)
  const int keep = matched - std::max(2, matched / (search_index_ ? 20 : 5));
  // Labels of b's matches after the twin (tw) and a lattice shift (dc, dr); false
  // once more dots fall off the lattice than `keep` allows.
  std::vector<int> relabel(n);
  auto relabelled = [&](int tw, int dc, int dr, int& count) {
    count = 0;
    int lost = 0;
    for (int i = 0; i < n; ++i) {
      relabel[i] = -1;
      const int id = b.match[i];
      if (id < 0) continue;
      const int t1 = tw ? index_.twin_dot(id) : id;
      relabel[i] = t1 < 0 ? -1 : index_.shifted_dot(t1, dc, dr);
      if (relabel[i] >= 0)
        ++count;
      else if (++lost > matched - keep)
        return false;
    }
    return count >= 4;
  };
  struct Candidate {
    double cost;  // predicted Huber cost after one Gauss-Newton step, sigma^2
    Rigid T;
    int tw, dc, dr;
  };
  std::vector<Candidate> cands;
  for (int tw = 0; tw < (index_.has_twin() ? 2 : 1); ++tw)
    for (int dr = -rad; dr <= rad; ++dr)
      for (int dc = -rad; dc <= rad; ++dc) {
        int count = 0;
        if ((tw == 0 && dc == 0 && dr == 0) || !relabelled(tw, dc, dr, count)) continue;
        // Rotation Q of the projector frame taking each matched ray onto its new label's ray.
        Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
        for (int i = 0; i < n; ++i)
          if (relabel[i] >= 0) C += index_.ray(relabel[i]) * index_.ray(b.match[i]).transpose();
        const Rigid T = Rigid{kabsch_rotation(C), Eigen::Vector3d::Zero()} * b.T_projector_viewer;
        const double cost = screened_cost(P, relabel, T);
        cands.push_back({cost, T, tw, dc, dr});
      }
  // Only relabellings that the screen puts near b's own screened cost are refined.
  const double limit = screened_cost(P, b.match, b.T_projector_viewer) + opt_.relabel_margin;
  const std::size_t k = std::min<std::size_t>(cands.size(), opt_.relabel_refine);
  std::partial_sort(cands.begin(), cands.begin() + k, cands.end(),
                    [](const Candidate& a, const Candidate& c) { return a.cost < c.cost; });
  for (std::size_t j = 0; j < k && cands[j].cost <= limit; ++j) {
    int count = 0;
    relabelled(cands[j].tw, cands[j].dc, cands[j].dr, count);
    const Rigid T = lm_refine(index_, P, relabel, cands[j].T, ro.iterations, ro);
    RefineResult f = refine_pose(index_, P, T, ro);
    if (f.ok) add_distinct(full, std::move(f));
  }
  // The roll twin always competes, of b and of the sweep's new best (a relabelling
  // that combines the twin and a shift can beat b and still be the truth's twin):
  // on a small patch the twin's relabelling loses more dots than the screen keeps,
  // and it is the alternative a single frame most often fails. (Several phases: the
  // phase sweep weighs the twin with its phase labellings.)
  if (index_.has_twin() && !search_index_) {
    sort_by_cost(full);
    const RefineResult top = full[0];
    for (const RefineResult* r : {&b, &top}) {
      if (r == &top && same_pose(top.T_projector_viewer, b.T_projector_viewer,
                                 opt_.distinct_position, opt_.distinct_angle))
        break;
      RefineResult tw = refine_twin(index_, P, *r, ro);
      if (tw.ok) add_distinct(full, std::move(tw));
    }
  }
  sort_by_cost(full);
}

PoseEstimate PoseEstimator::refine_from(const Eigen::Matrix3Xd& measured, const Rigid& T_vp,
                                        double first_tolerance, bool report) const {
  const Stopwatch watch;
  PoseEstimate est;
  if (admit(measured, est)) {
    const Eigen::Matrix3Xd P = on_surface(measured);
    RefineOptions ro = opt_.refine;
    ro.match_tolerance_first = first_tolerance;
    RefineResult r = refine_pose(index_, P, T_vp.inverse(), ro);
    take(r, "refined prior", est);
    report_phases(P, r, est, report, false);
  }
  watch.stamp(est);
  return est;
}

PoseEstimate PoseEstimator::twin_of(const Eigen::Matrix3Xd& measured, const PoseEstimate& e) const {
  const Stopwatch watch;
  PoseEstimate est;
  est.matches.assign(measured.cols(), -1);
  if (!index_.has_twin() || static_cast<Eigen::Index>(e.matches.size()) != measured.cols()) {
    est.reason = "no roll twin";
  } else {
    const Eigen::Matrix3Xd P = on_surface(measured);
    RefineResult src;
    src.T_projector_viewer = e.raw_T_viewer_projector.inverse();
    src.match = e.matches;
    RefineResult r = refine_twin(index_, P, src, opt_.refine);
    r.match.resize(P.cols(), -1);  // a failed refinement leaves no matches
    take(r, "twin", est);
    est.raw_T_viewer_projector = est.T_viewer_projector;
  }
  watch.stamp(est);
  return est;
}

}  // namespace pt::pose
