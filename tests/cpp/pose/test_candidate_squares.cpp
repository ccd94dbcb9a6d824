// Candidate squares on a flat lattice of dots: complete unit squares, and with
// missing_corner the corners of three dots whose fourth dot is missing.
#include <gtest/gtest.h>

#include <algorithm>

#include "patterntrack/pose/candidate_squares.h"

using pt::pose::candidate_squares;
using pt::pose::CandidateSquareOptions;
using pt::pose::corner_point;

namespace {

// A 6 x 6 lattice of 5 cm on a plane 1 m in front of the viewer, without dot `hole`.
Eigen::Matrix3Xd lattice(int hole) {
  Eigen::Matrix3Xd P(3, 35);
  int k = 0;
  for (int i = 0; i < 36; ++i)
    if (i != hole)
      P.col(k++) = Eigen::Vector3d(0.05 * (i % 6) - 0.125, 0.05 * (i / 6) - 0.125, 1.0);
  return P;
}

}  // namespace

TEST(CandidateSquares, CompleteSquaresHaveFourDots) {
  const auto quads = candidate_squares(lattice(14));
  ASSERT_FALSE(quads.empty());
  for (const auto& q : quads)
    EXPECT_TRUE(std::all_of(q.begin(), q.end(), [](int i) { return i >= 0; }));
}

TEST(CandidateSquares, MissingCornersAreCompletedAtTheHole) {
  const int hole = 14;  // column 2, row 2
  const Eigen::Vector3d at(0.05 * 2 - 0.125, 0.05 * 2 - 0.125, 1.0);
  const Eigen::Matrix3Xd P = lattice(hole);
  CandidateSquareOptions o;
  o.missing_corner = true;
  const auto quads = candidate_squares(P, o);
  ASSERT_FALSE(quads.empty());
  int at_hole = 0;
  for (const auto& q : quads) {
    ASSERT_EQ(q[2], -1);
    for (const int k : {0, 1, 3}) ASSERT_GE(q[k], 0);
    const Eigen::Vector3d c = corner_point(P, q, 2);
    at_hole += (c - at).norm() < 1e-9;
    // Completed where no dot is (the hole, or past the lattice's edge).
    EXPECT_GT((P.colwise() - c).colwise().norm().minCoeff(), 0.025);
  }
  // The hole is the missing corner of (at least) the four squares around it.
  EXPECT_GE(at_hole, 4);
  // Without missing_corner no candidate has a missing corner.
  for (const auto& q : candidate_squares(P)) EXPECT_GE(q[2], 0);
}
