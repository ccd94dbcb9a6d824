// PoseEstimator on synthetic scenes: exact and noisy data, any roll, outliers,
// partial patterns, too few dots, non-finite input.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "patterntrack/pose/pose_estimator.h"
#include "synthetic_scene.h"  // sdk/pose/bench

using pt::pose::PoseEstimator;
using pt::pose::Rigid;
using pt::pose::testing::make_scene;
using pt::pose::testing::Scene;
using pt::pose::testing::SceneOptions;

namespace {

const pt::PatternModel& model() {
  static const pt::PatternModel m =
      pt::PatternModel::from_file(std::string(PT_PATTERNS_DIR) + "/iphone-lidar.json");
  return m;
}

double pos_err(const Rigid& a, const Rigid& b) { return (a.t - b.t).norm(); }
double ang_err(const Rigid& a, const Rigid& b) {
  return pt::pose::rotation_angle_between(a.R, b.R);
}

}  // namespace

TEST(PoseEstimator, ExactScenesAnyRoll) {
  const PoseEstimator est(model());
  std::mt19937 rng(1);
  SceneOptions o;
  o.noise = false;
  o.outliers = 0;
  int tried = 0, good = 0;
  for (int k = 0; k < 40; ++k) {
    const Scene s = make_scene(model(), rng, o);
    if (s.points.cols() < 12) continue;
    ++tried;
    const auto e = est.estimate(s.points);
    good += e.ok && pos_err(e.T_viewer_projector, s.T_viewer_projector) < 1e-4 &&
            ang_err(e.T_viewer_projector, s.T_viewer_projector) < 1e-4;
  }
  ASSERT_GT(tried, 20);
  EXPECT_GE(good, tried * 95 / 100) << good << " of " << tried;
}

TEST(PoseEstimator, NoisyScenesWithOutliers) {
  const PoseEstimator est(model());
  std::mt19937 rng(2);
  int tried = 0, good = 0, matched_right = 0, matched_total = 0;
  for (int k = 0; k < 80; ++k) {
    const Scene s = make_scene(model(), rng);
    if (s.points.cols() < 15) continue;
    ++tried;
    const auto e = est.estimate(s.points);
    const bool g = e.ok && pos_err(e.T_viewer_projector, s.T_viewer_projector) < 0.1 &&
                   ang_err(e.T_viewer_projector, s.T_viewer_projector) < 5 * M_PI / 180;
    good += g;
    if (!g) continue;
    for (std::size_t i = 0; i < s.ids.size(); ++i) {
      if (s.ids[i] < 0) continue;
      ++matched_total;
      matched_right += e.matches[i] == s.ids[i];
    }
  }
  ASSERT_GT(tried, 30);
  EXPECT_GE(good, tried * 9 / 10) << good << " of " << tried;
  EXPECT_GE(matched_right, matched_total * 95 / 100);
}

TEST(PoseEstimator, FastPassOnlyWhenATrackerAsksForIt) {
  // Stray light (40 points beside 60 or more dots) leaves the fast pass unsettled, so the
  // full search goes on with the thorough pass; asked for the fast pass alone, it
  // stops within the fast pass's squares and still finds the pose.
  const PoseEstimator est(model());
  std::mt19937 rng(9);
  int compared = 0;
  SceneOptions stray;
  stray.outliers = 40;
  for (int k = 0; k < 40 && compared < 5; ++k) {
    const Scene s = make_scene(model(), rng, stray);
    if (s.points.cols() < 100) continue;  // at least 60 dots besides the stray points
    const auto full = est.estimate(s.points);
    const auto fast = est.estimate(s.points, false);
    if (full.squares_tried <= est.options().fast.max_squares) continue;  // settled fast
    ++compared;
    EXPECT_LE(fast.squares_tried, est.options().fast.max_squares);
    ASSERT_TRUE(fast.ok) << fast.reason;
    EXPECT_LT(pos_err(fast.T_viewer_projector, s.T_viewer_projector), 0.1);
  }
  EXPECT_GE(compared, 3);
}

TEST(PoseEstimator, PartialPatternOneSquarePlusAFewDots) {
  const PoseEstimator est(model());
  std::mt19937 rng(5);
  SceneOptions o;
  o.outliers = 0;
  o.noise = false;
  Scene s;
  do s = make_scene(model(), rng, o);
  while (s.points.cols() < 20);
  // Keep the 8 dots nearest to the first visible dot.
  std::vector<std::pair<double, int>> d;
  for (int i = 0; i < s.points.cols(); ++i)
    d.push_back({(s.points.col(i) - s.points.col(0)).norm(), i});
  std::sort(d.begin(), d.end());
  Eigen::Matrix3Xd few(3, 8);
  for (int i = 0; i < 8; ++i) few.col(i) = s.points.col(d[i].second);
  const auto e = est.estimate(few);
  // A handful of dots cannot always be told from its minigrid-shifted twins, but
  // the call must return a well-formed answer and, when ok, explain the dots.
  if (e.ok) {
    EXPECT_GE(e.inliers, 5);
  }
  EXPECT_EQ(e.matches.size(), 8u);
}

TEST(PoseEstimator, TooFewDotsIsNotOk) {
  const PoseEstimator est(model());
  Eigen::Matrix3Xd p(3, 3);
  p << 0, 0.1, 0, 0, 0, 0.1, 1, 1, 1;
  const auto e = est.estimate(p);
  EXPECT_FALSE(e.ok);
  EXPECT_NE(e.reason.find("too few dots"), std::string::npos);
  const auto empty = est.estimate(Eigen::Matrix3Xd(3, 0));
  EXPECT_FALSE(empty.ok);
}

TEST(PoseEstimator, RandomPointsGiveNoPose) {
  const PoseEstimator est(model());
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  int ok = 0;
  for (int k = 0; k < 10; ++k) {
    Eigen::Matrix3Xd p(3, 40);
    for (int i = 0; i < 40; ++i) p.col(i) = Eigen::Vector3d(u(rng), u(rng), 1.5 + 0.1 * u(rng));
    ok += est.estimate(p).ok;
  }
  EXPECT_LE(ok, 1);
}

TEST(PoseEstimator, NonFiniteInputThrows) {
  const PoseEstimator est(model());
  Eigen::Matrix3Xd p = Eigen::Matrix3Xd::Ones(3, 10);
  p(1, 4) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(est.estimate(p), std::invalid_argument);
  p(1, 4) = std::numeric_limits<double>::infinity();
  EXPECT_THROW(est.estimate(p), std::invalid_argument);
}

TEST(PoseEstimator, SymmetryShortcutMatchesFullEnumeration) {
  pt::pose::EstimatorOptions full;
  full.use_symmetry = false;
  const PoseEstimator fast(model()), slow(model(), full);
  std::mt19937 rng(4);
  int tried = 0, agree = 0;
  for (int k = 0; k < 25; ++k) {
    const Scene s = make_scene(model(), rng);
    if (s.points.cols() < 15) continue;
    ++tried;
    const auto a = fast.estimate(s.points), b = slow.estimate(s.points);
    agree += a.ok == b.ok && (!a.ok || pos_err(a.T_viewer_projector, b.T_viewer_projector) < 0.01);
  }
  EXPECT_GE(agree, tried * 9 / 10);
}

TEST(PoseEstimator, RelabellingsOfAShiftedPoseFindTheTruth) {
  // A track locked one or two lattice steps off (or on the roll twin) fits the dots
  // almost as well locally; relabellings_of must bring it back, and must leave a
  // right pose where it is.
  const PoseEstimator est(model());
  const auto& index = est.index();
  std::mt19937 rng(7);
  int tried = 0, recovered = 0, kept = 0;
  for (int k = 0; k < 60 && tried < 20; ++k) {
    const Scene s = make_scene(model(), rng);
    if (s.points.cols() < 40) continue;
    const Rigid T_pv = s.T_viewer_projector.inverse();
    const int dc = 1 + k % 2, dr = k % 3 - 1, tw = k % 4 == 0 && index.has_twin();
    // The projector rotation taking each seen dot's ray onto its relabelled ray.
    Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
    int moved = 0;
    for (std::size_t i = 0; i < s.ids.size(); ++i) {
      if (s.ids[i] < 0) continue;
      const int t = tw ? index.twin_dot(s.ids[i]) : s.ids[i];
      const int id = t < 0 ? -1 : index.shifted_dot(t, dc, dr);
      if (id < 0) continue;
      C += index.ray(id) * index.ray(s.ids[i]).transpose();
      ++moved;
    }
    if (moved < 30) continue;
    ++tried;
    const Rigid wrong_pv = Rigid{pt::pose::kabsch_rotation(C), Eigen::Vector3d::Zero()} * T_pv;
    ASSERT_GT(ang_err(wrong_pv, T_pv), 0.5 * M_PI / 180);  // a genuinely different pose
    const auto from_wrong = est.relabellings_of(s.points, wrong_pv.inverse());
    recovered += from_wrong.ok &&
                 pos_err(from_wrong.T_viewer_projector, s.T_viewer_projector) < 0.05 &&
                 ang_err(from_wrong.T_viewer_projector, s.T_viewer_projector) < M_PI / 180;
    const auto from_truth = est.relabellings_of(s.points, s.T_viewer_projector);
    kept += from_truth.ok && pos_err(from_truth.T_viewer_projector, s.T_viewer_projector) < 0.05 &&
            ang_err(from_truth.T_viewer_projector, s.T_viewer_projector) < M_PI / 180;
  }
  ASSERT_GE(tried, 15);
  EXPECT_GE(recovered, tried * 9 / 10) << recovered << " of " << tried;
  EXPECT_GE(kept, tried * 9 / 10) << kept << " of " << tried;
}

TEST(PoseEstimator, MorePointsThanMaxPointsIsNotOk) {
  pt::pose::EstimatorOptions o;
  o.max_points = 50;
  const PoseEstimator est(model(), o);
  std::mt19937 rng(7);
  Scene s;
  do s = make_scene(model(), rng);
  while (s.points.cols() <= 50);
  const auto e = est.estimate(s.points);
  EXPECT_FALSE(e.ok);
  EXPECT_NE(e.reason.find("too many points"), std::string::npos) << e.reason;
  EXPECT_EQ(e.hypotheses, 0);
  EXPECT_EQ(e.matches.size(), static_cast<std::size_t>(s.points.cols()));
}

TEST(PoseEstimator, StopRequestEndsTheSearchCancelled) {
  const PoseEstimator est(model());
  std::mt19937 rng(8);
  Scene s;
  do s = make_scene(model(), rng);
  while (s.points.cols() < 40);
  int asked = 0;
  const auto e = est.estimate(s.points, true, [&asked] { return ++asked > 0; });
  // The predicate is polled at most every 10 ms: a search shorter than that may finish.
  if (asked > 0) {
    EXPECT_TRUE(e.cancelled);
    EXPECT_FALSE(e.ok);
    EXPECT_EQ(e.reason, "cancelled");
  }
  const auto f = est.estimate(s.points, true, [] { return false; });
  EXPECT_FALSE(f.cancelled);
  EXPECT_TRUE(f.ok) << f.reason;
}

TEST(PoseEstimator, OptionsOutsideTheirLimitsAreRefused) {
  pt::pose::EstimatorOptions o;
  o.refine.depth_sigma_rel = std::nan("");
  EXPECT_THROW(PoseEstimator(model(), o), std::invalid_argument);
  o = {};
  o.max_rms = -1.0;
  try {
    PoseEstimator bad(model(), o);
    FAIL() << "accepted max_rms < 0";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("max_rms"), std::string::npos) << e.what();
  }
  o = {};
  o.thorough.min_squares = 40;
  EXPECT_THROW(PoseEstimator(model(), o), std::invalid_argument);
}

TEST(PoseEstimator, AmbiguityIsTheRunnerUpsExcessCostAndAmbiguousIsNotOk) {
  // One phase: the model the ambiguity is calibrated for (max_ambiguity applies).
  const pt::PatternModel one = model().select(model().default_phase());
  const PoseEstimator est(one);
  const auto& o = est.options();
  std::mt19937 rng(11);
  int with_runner_up = 0, ambiguous = 0;
  for (int k = 0; k < 40; ++k) {
    const Scene s = make_scene(one, rng);
    if (s.points.cols() < 12) continue;
    const auto e = est.estimate(s.points);
    if (!e.has_runner_up) continue;
    ++with_runner_up;
    const double excess = static_cast<double>(s.points.cols()) * (e.runner_up_cost - e.cost);
    EXPECT_NEAR(e.ambiguity, std::exp(-std::max(0.0, excess) / o.ambiguity_scale), 1e-9);
    if (e.ok) {
      EXPECT_LT(e.ambiguity, o.max_ambiguity);
    }
    if (e.ambiguous) {
      ++ambiguous;
      EXPECT_FALSE(e.ok);
      EXPECT_GE(e.ambiguity, o.max_ambiguity);
      EXPECT_NE(e.reason.find("ambiguous"), std::string::npos) << e.reason;
    }
  }
  EXPECT_GE(with_runner_up, 20);
  EXPECT_LT(ambiguous, with_runner_up);
}

TEST(PoseEstimator, APoseThatFitsItsMatchedDotsPoorlyIsNotOk) {
  std::mt19937 rng(12);
  Scene s;
  do s = make_scene(model(), rng);
  while (s.points.cols() < 30);
  const PoseEstimator est(model());
  const auto e = est.refine_from(s.points, s.T_viewer_projector, 0.4);
  ASSERT_TRUE(e.ok) << e.reason;
  EXPECT_GT(e.inlier_cost, 0.0);
  EXPECT_LT(e.inlier_cost, est.options().max_inlier_cost);
  pt::pose::EstimatorOptions strict;
  strict.max_inlier_cost = 0.5 * e.inlier_cost;
  const auto f = PoseEstimator(model(), strict).refine_from(s.points, s.T_viewer_projector, 0.4);
  EXPECT_FALSE(f.ok);
  EXPECT_NE(f.reason.find("per matched dot"), std::string::npos) << f.reason;
}
