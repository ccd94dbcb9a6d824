// Tracker on synthetic trajectories: fast path, motion gate, re-acquisition,
// timestamps, smoothing lag; DeviceModel loading and composition.
#include <gtest/gtest.h>

#include <cstdio>
#include <random>

#include "patterntrack/pose/device_model.h"
#include "patterntrack/pose/tracker.h"
#include "synthetic_scene.h"  // sdk/pose/bench

using pt::pose::Rigid;
using pt::pose::Tracker;
using namespace pt::pose::testing;

namespace {

const pt::PatternModel& model() {
  static const pt::PatternModel m =
      pt::PatternModel::from_file(std::string(PT_PATTERNS_DIR) + "/iphone-lidar.json");
  return m;
}

const Eigen::Vector3d kNormal = Eigen::Vector3d(0.1, -0.2, -1.0).normalized();
const double kD = kNormal.dot(Eigen::Vector3d(0, 0, 1.8));

// Angle between two poses' rotations, radians.
double ang_err(const Rigid& a, const Rigid& b) {
  return pt::pose::rotation_angle_between(a.R, b.R);
}

// Projector moving right at `speed` m/s and rolling slowly, aimed at the wall.
Rigid pose_at(double t, double speed) {
  const Eigen::Vector3d c(-0.3 + speed * t, 0.1, 0.2);
  return Rigid{look_rotation(Eigen::Vector3d(0, 0, 1.8) - c, 0.4 + 0.5 * t), c};
}

// Frames 0 .. n-1 of the slow trajectory (10 cm/s), each tracked.
void track_slowly(Tracker& trk, std::mt19937& rng, int n) {
  for (int k = 0; k < n; ++k) {
    const Scene s = observe(model(), rng, pose_at(k / 30.0, 0.1), kNormal, kD);
    ASSERT_TRUE(trk.update(s.points, k / 30.0).ok);
  }
}

// A narrow view of a far pattern: about 20 noisy dots, where one frame often
// cannot tell the pose from its near-180-degree roll twin (docs/pattern.md). The
// projector at x metres (y 0.05, z 0.3) aims at the wall 2.2 m away, rolling.
Scene narrow_far_view(std::mt19937& rng, double x, double t) {
  SceneOptions narrow;
  narrow.half_fov_x = 0.16;
  narrow.half_fov_y = 0.12;
  narrow.outliers = 1;
  const Eigen::Vector3d n(0.0, 0.0, -1.0);
  const Eigen::Vector3d c(x, 0.05, 0.3);
  const Rigid pose{look_rotation(Eigen::Vector3d(0.05, 0, 2.2) - c, 2.0 + 0.2 * t), c};
  return observe(model(), rng, pose, n, n.dot(Eigen::Vector3d(0, 0, 2.2)), narrow);
}

}  // namespace

TEST(Tracker, FollowsASmoothTrajectoryOnTheFastPath) {
  Tracker trk(model());
  std::mt19937 rng(3);
  int ok = 0, tracked = 0;
  double max_err = 0.0;
  for (int k = 0; k < 45; ++k) {
    const double t = 100.0 + k / 30.0;  // any epoch
    const Scene s = observe(model(), rng, pose_at(t - 100.0, 0.3), kNormal, kD);
    const auto e = trk.update(s.points, t);
    ok += e.ok;
    tracked += e.ok && e.source == "track";
    if (e.ok && k > 3)
      max_err = std::max(max_err, (e.T_viewer_projector.t - s.T_viewer_projector.t).norm());
  }
  EXPECT_EQ(ok, 45);
  EXPECT_GE(tracked, 40);
  EXPECT_LT(max_err, 0.03);
}

TEST(Tracker, ConstantVelocityAddsNoLag) {
  pt::pose::TrackerOptions o;
  Tracker trk(model(), o);
  std::mt19937 rng(4);
  SceneOptions clean;
  clean.noise = false;
  clean.outliers = 0;
  double last_err = 1.0;
  for (int k = 0; k < 40; ++k) {
    const double t = k / 30.0;
    const Scene s = observe(model(), rng, pose_at(t, 0.6), kNormal, kD, clean);
    const auto e = trk.update(s.points, t);
    ASSERT_TRUE(e.ok) << e.reason;
    last_err = (e.T_viewer_projector.t - s.T_viewer_projector.t).norm();
  }
  // A lagging filter would trail by about speed * dt = 2 cm; this one converges.
  EXPECT_LT(last_err, 0.002);
}

TEST(Tracker, MotionGateRejectsAnImplausibleJump) {
  Tracker trk(model());
  std::mt19937 rng(5);
  ASSERT_NO_FATAL_FAILURE(track_slowly(trk, rng, 10));
  // Next frame: a projector 60 cm away, 33 ms later.
  Rigid far = pose_at(10 / 30.0, 0.1);
  far.t += Eigen::Vector3d(0.6, 0.0, 0.0);
  const Scene s = observe(model(), rng, far, kNormal, kD);
  const auto e = trk.update(s.points, 10 / 30.0);
  EXPECT_FALSE(e.ok);
  EXPECT_NE(e.reason.find("motion gate"), std::string::npos) << e.reason;
}

TEST(Tracker, AWeakFitNearThePredictionKeepsTheTrack) {
  Tracker trk(model());
  std::mt19937 rng(8);
  ASSERT_NO_FATAL_FAILURE(track_slowly(trk, rng, 10));
  // One frame where a third of the points are stray light: the track explains
  // fewer than min_track_fraction of them, yet it is right, and it stands.
  SceneOptions stray;
  Scene s = observe(model(), rng, pose_at(10 / 30.0, 0.1), kNormal, kD, stray);
  stray.outliers = static_cast<int>(s.points.cols()) / 2;
  s = observe(model(), rng, pose_at(10 / 30.0, 0.1), kNormal, kD, stray);
  const auto e = trk.update(s.points, 10 / 30.0);
  ASSERT_TRUE(e.ok) << e.reason;
  EXPECT_LT(e.inliers, pt::pose::TrackerOptions{}.min_track_fraction * s.points.cols());
  EXPECT_EQ(e.source, "track");
  EXPECT_LT((e.T_viewer_projector.t - s.T_viewer_projector.t).norm(), 0.03);
  EXPECT_LT(ang_err(e.T_viewer_projector, s.T_viewer_projector), 0.02);
}

TEST(Tracker, ReacquiresAfterLoss) {
  Tracker trk(model());
  std::mt19937 rng(6);
  ASSERT_NO_FATAL_FAILURE(track_slowly(trk, rng, 5));
  for (int k = 5; k < 40; ++k) EXPECT_FALSE(trk.update(Eigen::Matrix3Xd(3, 0), k / 30.0).ok);
  // The peer reappears far away after more than lost_after seconds: no gate applies.
  Rigid moved = pose_at(40 / 30.0, 0.1);
  moved.t += Eigen::Vector3d(0.5, 0.0, 0.0);
  const Scene s = observe(model(), rng, moved, kNormal, kD);
  const auto e = trk.update(s.points, 40 / 30.0);
  ASSERT_TRUE(e.ok) << e.reason;
  EXPECT_EQ(e.source, "search");
  EXPECT_LT((e.T_viewer_projector.t - moved.t).norm(), 0.05);
}

TEST(Tracker, TimestampsAreCheckedAndBackwardsResets) {
  Tracker trk(model());
  std::mt19937 rng(7);
  const Scene s = observe(model(), rng, pose_at(0.0, 0.1), kNormal, kD);
  EXPECT_THROW(trk.update(s.points, std::numeric_limits<double>::quiet_NaN()),
               std::invalid_argument);
  ASSERT_TRUE(trk.update(s.points, 5.0).ok);
  EXPECT_TRUE(trk.tracking());
  const auto e = trk.update(s.points, 4.0);  // clock went back: fresh search
  EXPECT_TRUE(e.ok);
  EXPECT_EQ(e.source, "search");
}

TEST(DeviceModel, LoadsAndComposes) {
  const std::string path = std::string(PT_PATTERNS_DIR) + "/devices.json";
  const auto names = pt::pose::DeviceModel::names(path);
  ASSERT_FALSE(names.empty());
  const auto dm = pt::pose::DeviceModel::from_file(path, "iphone-13-pro");
  EXPECT_EQ(dm.pattern(), "iphone-lidar");
  Rigid T_vp{look_rotation(Eigen::Vector3d(0.2, 0.1, 1.0), 0.7), Eigen::Vector3d(0.1, 0.2, 0.3)};
  const Rigid T_vd = dm.device_pose(T_vp);
  // Composing back with T_device_projector gives the projector pose.
  const Rigid back = T_vd * dm.T_device_projector();
  EXPECT_LT((back.t - T_vp.t).norm(), 1e-12);
  EXPECT_LT((back.R - T_vp.R).norm(), 1e-12);
  EXPECT_THROW(pt::pose::DeviceModel::from_file(path, "no-such-phone"), std::invalid_argument);
  EXPECT_THROW(pt::pose::DeviceModel::from_file("/nonexistent.json", "x"), std::invalid_argument);
}

TEST(Tracker, SettlesTheRollTwinOverTime) {
  // The narrow view of a far pattern (narrow_far_view), moving right.
  int single_twins = 0, tracker_twins = 0, counted = 0;
  for (int seed = 0; seed < 3; ++seed) {
    Tracker trk(model());
    pt::pose::PoseEstimator single(model());
    std::mt19937 rng(100 + seed);
    for (int k = 0; k < 45; ++k) {
      const double t = k / 30.0;
      const Scene s = narrow_far_view(rng, -0.25 + 0.1 * t, t);
      const auto e = trk.update(s.points, t);
      const auto f = single.estimate(s.points);
      if (k < 15) continue;  // the tracker needs a few frames of evidence
      ++counted;
      single_twins += f.ok && ang_err(f.T_viewer_projector, s.T_viewer_projector) > 0.05;
      tracker_twins += e.ok && ang_err(e.T_viewer_projector, s.T_viewer_projector) > 0.05;
    }
  }
  std::printf("wrong orientation: single frame %d, tracker %d of %d frames\n", single_twins,
              tracker_twins, counted);
  EXPECT_GT(single_twins, 0);                  // the scene is hard for one frame ...
  EXPECT_LT(tracker_twins * 4, single_twins);  // ... and the tracker settles it
}

TEST(Tracker, ASettledTrackSurvivesTheTwinRechecks) {
  // The narrow view of a far pattern (narrow_far_view), swaying, for five seconds:
  // once the track has settled against its roll twin, the twin is weighed again
  // every twin_recheck seconds. Noise must not flip a settled track then: one
  // frame's say (up to twin_frame_clip) is more than twin_switch, so weighing must
  // go on from the evidence so far, not from zero.
  int wrong = 0, counted = 0;
  // Settled early and weighed again often, so a recheck comes every few frames.
  pt::pose::TrackerOptions often;
  often.twin_settled = 20.0;
  often.twin_recheck = 0.1;
  for (int seed = 0; seed < 6; ++seed) {
    Tracker trk(model(), often);
    std::mt19937 rng(300 + seed);
    for (int k = 0; k < 150; ++k) {
      const double t = k / 30.0;
      const Scene s = narrow_far_view(rng, -0.25 + 0.1 * std::sin(t), t);
      const auto e = trk.update(s.points, t);
      if (k < 45) continue;  // settled by then
      ++counted;
      wrong += e.ok && ang_err(e.T_viewer_projector, s.T_viewer_projector) > 0.05;
    }
  }
  EXPECT_LE(wrong * 90, counted) << wrong << " of " << counted << " settled frames wrong";
}
