// Candidate squares on a flat lattice of dots: complete unit squares, with
// missing_corner the corners of three dots whose fourth dot is missing, and the cells
// of a sheared lattice.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cstdlib>
#include <vector>

#include "patterntrack/pose/candidate_squares.h"

using pt::pose::candidate_squares;
using pt::pose::CandidateSquareOptions;
using pt::pose::corner_point;
using pt::pose::dense_lattice_squares;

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

// The iPhone lattice's rows on a plane 1.5 m away, 3 cm per column: row r at 0.31 r
// columns down, even rows half a column right; only the rows r mod 4 in `phases`.
// row_of and half_col_of get each dot's row and its position in half columns.
Eigen::Matrix3Xd interleaved(const std::vector<int>& phases, std::vector<int>& row_of,
                             std::vector<int>& half_col_of) {
  std::vector<Eigen::Vector3d> pts;
  row_of.clear();
  half_col_of.clear();
  for (int r = 0; r < 24; ++r) {
    if (std::find(phases.begin(), phases.end(), r % 4) == phases.end()) continue;
    for (int c = 0; c < 10; ++c) {
      const int half = 2 * c + (r % 2 == 0 ? 1 : 0);
      pts.emplace_back(0.03 * (0.5 * half - 5.0), 0.03 * 0.31 * (r - 12), 1.5);
      row_of.push_back(r);
      half_col_of.push_back(half);
    }
  }
  Eigen::Matrix3Xd P(3, static_cast<Eigen::Index>(pts.size()));
  for (std::size_t i = 0; i < pts.size(); ++i) P.col(static_cast<Eigen::Index>(i)) = pts[i];
  return P;
}

// A 7 x 7 lattice on a plane 1 m away whose unit cell is sheared to 40 deg (sides 3 cm
// along x and 3.9 cm at 40 deg to it, as a pattern lit at a grazing angle lands); the
// dot of cell (i, j) is column i + 7 j.
Eigen::Matrix3Xd sheared_lattice() {
  Eigen::Matrix3Xd P(3, 49);
  for (int j = 0; j < 7; ++j)
    for (int i = 0; i < 7; ++i)
      P.col(i + 7 * j) = Eigen::Vector3d(0.03 * (i + j) - 0.18, 0.025 * j - 0.075, 1.0);
  return P;
}

// True when q is a unit cell of sheared_lattice(): corners (i, j), (i + 1, j),
// (i + 1, j + 1), (i, j + 1) in some order.
bool sheared_cell(const std::array<int, 4>& q) {
  std::array<int, 4> key = q;
  std::sort(key.begin(), key.end());
  const int i = key[0] % 7;
  if (i == 6 || key[0] / 7 == 6) return false;
  std::array<int, 4> cell{key[0], key[0] + 1, key[0] + 7, key[0] + 8};
  return key == cell;
}

}  // namespace

TEST(CandidateSquares, ShearedLatticesGiveTheirCells) {
  const Eigen::Matrix3Xd P = sheared_lattice();
  // The plain tests (corners 55-125 deg) refuse the 40 deg cells.
  CandidateSquareOptions plain;
  plain.max_stretch = 0.0;
  for (const auto& q : candidate_squares(P, plain)) EXPECT_FALSE(sheared_cell(q));
  // The stretched lattice's cells hold them, the centre dot's among the first few, and
  // the default candidates take them in turn with the plain ones.
  const auto sheared = pt::pose::sheared_squares(P);
  ASSERT_FALSE(sheared.empty());
  int first = -1;
  for (std::size_t k = 0; k < sheared.size() && first < 0; ++k)
    if (sheared_cell(sheared[k])) first = static_cast<int>(k);
  ASSERT_GE(first, 0);
  EXPECT_LT(first, 6);
  int in_default = 0;
  for (const auto& q : candidate_squares(P)) in_default += sheared_cell(q);
  EXPECT_GE(in_default, 1);
  // Wound like the plain candidates: cross(c1 - c0, c3 - c0) points away from the viewer.
  for (const auto& q : sheared) {
    const Eigen::Vector3d n = (P.col(q[1]) - P.col(q[0])).cross(P.col(q[3]) - P.col(q[0]));
    EXPECT_GT(n.dot(P.col(q[0])), 0.0);
  }
}

TEST(CandidateSquares, DenseFramesGiveSquaresOfOnePhase) {
  std::vector<int> row, half;
  const Eigen::Matrix3Xd P = interleaved({0, 1, 2, 3}, row, half);
  const auto quads = dense_lattice_squares(P);
  ASSERT_FALSE(quads.empty());
  int phase_squares = 0, first_seed = 0;
  for (std::size_t k = 0; k < quads.size(); ++k) {
    const auto& q = quads[k];
    std::array<int, 4> key = q;
    std::sort(key.begin(), key.end());
    ASSERT_TRUE(std::adjacent_find(key.begin(), key.end()) == key.end());  // four dots
    // A square of one phase: corners 0 and 2 four rows and two half columns apart,
    // every corner in the same phase (row mod 4).
    bool one_phase = true;
    for (const int c : q) one_phase = one_phase && row[c] % 4 == row[q[0]] % 4;
    const bool square =
        one_phase && std::abs(row[q[2]] - row[q[0]]) == 4 && std::abs(half[q[2]] - half[q[0]]) == 2;
    phase_squares += square;
    first_seed += square && k < 3;
  }
  // One of the three ring pairings of each dot is the phase's square (the centre dot's
  // among the first three).
  EXPECT_EQ(first_seed, 1);
  EXPECT_GE(phase_squares * 4, static_cast<int>(quads.size()));
}

TEST(CandidateSquares, FramesOfOneOrTwoPhasesAreNotDense) {
  std::vector<int> row, half;
  EXPECT_TRUE(dense_lattice_squares(interleaved({2}, row, half)).empty());
  EXPECT_TRUE(dense_lattice_squares(interleaved({0, 1}, row, half)).empty());
  EXPECT_TRUE(dense_lattice_squares(interleaved({0, 2}, row, half)).empty());
}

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
