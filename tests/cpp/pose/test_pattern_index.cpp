// PatternIndex on the shipped iPhone model: nearest-dot queries, lattice shifts,
// and the roll twin (the rotation that lands the 180-degree-rolled phase on itself).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cstdio>

#include "patterntrack/pose/pattern_index.h"

using pt::pose::PatternIndex;

namespace {

const PatternIndex& index() {
  static const PatternIndex idx(
      pt::PatternModel::from_file(std::string(PT_PATTERNS_DIR) + "/iphone-lidar.json"));
  return idx;
}

double angle(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

}  // namespace

TEST(PatternIndex, NearestFindsEveryDotAndNothingBetween) {
  const PatternIndex& idx = index();
  for (int id = 0; id < static_cast<int>(idx.size()); ++id) {
    double d2 = 1.0;
    EXPECT_EQ(idx.nearest(idx.gnomonic(id), 0.3 * idx.pitch(), d2), id);
    EXPECT_LT(d2, 1e-20);
  }
  // Half a pitch beside a dot is farther than a 0.3-pitch radius from any dot.
  double d2 = 0.0;
  const Eigen::Vector2d between = idx.gnomonic(0) + Eigen::Vector2d(0.5 * idx.pitch(), 0.0);
  EXPECT_EQ(idx.nearest(between, 0.3 * idx.pitch(), d2), -1);
}

TEST(PatternIndex, LatticeShiftsAreInverse) {
  const PatternIndex& idx = index();
  int shifted = 0;
  for (int id = 0; id < static_cast<int>(idx.size()); ++id) {
    const int j = idx.shifted_dot(id, 1, -2);
    if (j < 0) continue;
    ++shifted;
    EXPECT_EQ(idx.shifted_dot(j, -1, 2), id);
  }
  EXPECT_GT(shifted, 100);  // 12 x 12 lattice: 11 x 10 dots have that neighbour
}

TEST(PatternIndex, RollTwinLandsEveryDotOnADot) {
  const PatternIndex& idx = index();
  ASSERT_TRUE(idx.has_twin());
  const Eigen::Matrix3d& M = idx.twin();
  EXPECT_LT((M.transpose() * M - Eigen::Matrix3d::Identity()).norm(), 1e-12);
  EXPECT_NEAR(M.determinant(), 1.0, 1e-12);
  // A roll by about 180 degrees about the emitter axis, its own inverse.
  EXPECT_NEAR(Eigen::AngleAxisd(M).angle(), M_PI, 0.1);
  std::printf("twin twice: %.3g rad\n", Eigen::AngleAxisd(M * M).angle());
  EXPECT_LT(Eigen::AngleAxisd(M * M).angle(), 1e-3);
  double worst = 0.0;
  for (int id = 0; id < static_cast<int>(idx.size()); ++id) {
    const int j = idx.twin_dot(id);
    ASSERT_GE(j, 0) << "dot " << id << " has no twin";
    EXPECT_EQ(idx.twin_dot(j), id) << "twin of the twin of dot " << id;
    worst = std::max(worst, angle(M * idx.ray(id), idx.ray(j)));
  }
  // docs/pattern.md (phase versus turn): the turned phase lands every dot within ~0.1 pitch, while
  // the shift that suits most dots (0.3 pitch) leaves a quarter of them in the gaps.
  EXPECT_LT(worst, 0.15 * idx.pitch());
}
