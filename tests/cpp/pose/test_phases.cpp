// Emission phases: the whole-lattice model ("all") finds the pose from frames of
// any single phase, any mix of phases and the full lattice; it reports the phases
// it matched and which absolute labellings remain possible, as the geometry says
// (one phase: all four; a mix or the whole lattice: only those that keep every
// phase inside its minigrid).
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <set>

#include "patterntrack/pose/pose_estimator.h"
#include "synthetic_scene.h"  // sdk/pose/bench

using pt::PatternModel;
using pt::pose::PoseEstimate;
using pt::pose::PoseEstimator;
using pt::pose::Rigid;
using pt::pose::testing::make_scene;
using pt::pose::testing::Scene;
using pt::pose::testing::SceneOptions;

namespace {

const PatternModel& lattice() {
  static const PatternModel m =
      PatternModel::from_file(std::string(PT_PATTERNS_DIR) + "/iphone-lidar.json", "all");
  return m;
}

const PoseEstimator& estimator() {
  static const PoseEstimator e(lattice());
  return e;
}

// A scene of the dots of `phases`, their ids mapped to lattice ids.
Scene scene_of(const std::set<int>& phases, std::mt19937& rng, const SceneOptions& o) {
  for (;;) {
    Scene s = make_scene(lattice(), rng, o);
    std::vector<int> keep;
    for (Eigen::Index i = 0; i < s.points.cols(); ++i)
      if (s.ids[i] < 0 || phases.count(lattice().dots()[s.ids[i]].phase)) keep.push_back(i);
    Scene out;
    out.T_viewer_projector = s.T_viewer_projector;
    out.points.resize(3, static_cast<Eigen::Index>(keep.size()));
    for (std::size_t k = 0; k < keep.size(); ++k) {
      out.points.col(static_cast<Eigen::Index>(k)) = s.points.col(keep[k]);
      out.ids.push_back(s.ids[keep[k]]);
    }
    if (out.points.cols() >= 20) return out;
  }
}

double pos_err(const Rigid& a, const Rigid& b) { return (a.t - b.t).norm(); }
double ang_err(const Rigid& a, const Rigid& b) {
  return pt::pose::rotation_angle_between(a.R, b.R);
}

// Share of the estimate's matches that are the true dot moved by `rows` rows.
double labelled_by(const Scene& s, const PoseEstimate& e, int rows) {
  int right = 0, total = 0;
  for (std::size_t i = 0; i < s.ids.size(); ++i) {
    if (s.ids[i] < 0) continue;
    ++total;
    right +=
        e.matches[i] >= 0 && e.matches[i] == estimator().index().phase_shifted_dot(s.ids[i], rows);
  }
  return total ? static_cast<double>(right) / total : 0.0;
}

struct Tally {
  int tried = 0, good = 0, exact = 0, shifts_right = 0;
};

// Frames of `phases`: the pose within 10 cm / 5 deg; the labels the true ones
// shifted by a row count the estimate lists; relabelled by it, the true pose.
Tally run(const std::set<int>& phases, int frames, unsigned seed) {
  std::mt19937 rng(seed);
  SceneOptions o;
  Tally t;
  for (int k = 0; k < frames; ++k) {
    const Scene s = scene_of(phases, rng, o);
    ++t.tried;
    const PoseEstimate e = estimator().estimate(s.points);
    if (!e.ok) continue;
    t.good += pos_err(e.T_viewer_projector, s.T_viewer_projector) < 0.1 &&
              ang_err(e.T_viewer_projector, s.T_viewer_projector) < 5 * M_PI / 180;
    // The estimate's labels are the truth moved by some rows; undoing that gives the truth.
    for (int rows = -3; rows <= 3; ++rows) {
      if (labelled_by(s, e, rows) < 0.9) continue;
      const bool listed =
          std::find(e.phase_shifts.begin(), e.phase_shifts.end(), -rows) != e.phase_shifts.end();
      t.shifts_right += listed;
      const PoseEstimate f = rows == 0 ? e : estimator().phase_shifted(s.points, e, -rows);
      t.exact += f.ok && pos_err(f.T_viewer_projector, s.T_viewer_projector) < 0.05 &&
                 ang_err(f.T_viewer_projector, s.T_viewer_projector) < 1.0 * M_PI / 180;
    }
  }
  return t;
}

}  // namespace

TEST(Phases, EveryPhaseIsFoundAndTheTruthIsAmongThePossibleLabellings) {
  for (int phase = 0; phase < 4; ++phase) {
    const Tally t = run({phase}, 20, 10 + phase);
    EXPECT_GE(t.good, t.tried * 85 / 100) << "phase " << phase << ": " << t.good << "/" << t.tried;
    EXPECT_GE(t.shifts_right, t.tried * 85 / 100) << "phase " << phase;
    EXPECT_GE(t.exact, t.tried * 8 / 10) << "phase " << phase;
  }
}

TEST(Phases, MixesAreFound) {
  for (const std::set<int>& mix : {std::set<int>{0, 1}, {1, 2}, {2, 3}, {0, 2}, {1, 3}, {0, 3}}) {
    const Tally t = run(mix, 12, 40 + static_cast<unsigned>(mix.size() * 7 + *mix.begin()));
    EXPECT_GE(t.good, t.tried * 2 / 3)
        << "mix of " << mix.size() << " from " << *mix.begin() << ": " << t.good << "/" << t.tried;
    EXPECT_GE(t.exact, t.tried * 2 / 3) << "mix of " << mix.size() << " from " << *mix.begin();
  }
}

// The whole lattice: its squares of one phase read off the dense neighbourhood (the
// phase bench measures ~98 % within 10 cm / 5 deg).
TEST(Phases, TheWholeLatticeIsFound) {
  const Tally t = run({0, 1, 2, 3}, 16, 68);
  EXPECT_GE(t.good, t.tried * 85 / 100) << t.good << "/" << t.tried;
  EXPECT_GE(t.exact, t.tried * 85 / 100) << t.exact << "/" << t.tried;
}

// A frame of a phase other than the default one is returned in the default phase's
// labelling (a row shift: the convention), but judged on the labelling it fits: its
// per-dot fit cost is that of a right pose (~2 sigma^2), not the shifted one's (6-7).
TEST(Phases, AnotherPhaseIsJudgedOnTheLabellingItFits) {
  std::mt19937 rng(77);
  const SceneOptions o;
  std::vector<double> fit;
  int shown_default = 0;
  for (int k = 0; k < 12; ++k) {
    const Scene s = scene_of({0}, rng, o);
    const PoseEstimate e = estimator().estimate(s.points);
    if (!e.ok || pos_err(e.T_viewer_projector, s.T_viewer_projector) > 0.1 ||
        ang_err(e.T_viewer_projector, s.T_viewer_projector) > 5 * M_PI / 180)
      continue;
    fit.push_back(e.inlier_cost);
    shown_default += std::binary_search(e.matched_phases.begin(), e.matched_phases.end(),
                                        estimator().preferred_phase());
  }
  ASSERT_GE(fit.size(), 9u);
  std::sort(fit.begin(), fit.end());
  EXPECT_LT(fit[fit.size() / 2], 3.0);
  EXPECT_GE(shown_default, static_cast<int>(fit.size()) / 2);  // the convention was applied
}
