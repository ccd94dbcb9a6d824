// Candidate squares: quadruples of observed dots that may be one unit square
// of the pattern.
//
// Input: observed 3D points (viewer camera frame, metres) on a locally planar
// surface. A candidate is a dot, two of its nearest neighbours along roughly
// perpendicular directions, and a dot near the predicted fourth corner. It is
// accepted when it is close to planar, opposite sides agree within the
// trapezoid an oblique view makes, both diagonals are longer than every side
// and no dot sits at its centre (which rejects rhombi of lattice diagonals).
// Corners are wound so that cross(c1 - c0, c3 - c0) points away from the
// viewer, the winding of the model's squares (TL, TR, BR, BL) as seen from any
// device on the lit side. Dots are visited from the centre of the dot cloud
// outwards until max_candidates are found; candidates are ordered by the
// distance of their centre from the cloud's (the greedy-from-the-centre order)
// and contain no duplicates.
// With missing_corner, the candidates are instead the corners whose fourth dot is
// missing (a hole: a dim dot dropped out, or the edge of the patch): the quad
// holds -1 in place of the fourth corner (index 2, opposite the first), which a
// caller completes as the parallelogram of the other three (corner_point()).
// With max_stretch > 0 (and neither missing_corner nor mixed_phases), the plain
// candidates alternate with the cells of a stretched lattice (sheared_squares below).
#pragma once

#include <Eigen/Core>
#include <array>
#include <vector>

namespace pt::pose {

struct CandidateSquareOptions {
  int neighbours = 6;           // nearest neighbours considered per dot
  double min_angle_deg = 55.0;  // angle between the two sides at the corner
  double max_angle_deg = 125.0;
  double max_side_ratio = 2.0;           // adjacent sides
  double max_opposite_ratio = 1.6;       // opposite sides (trapezoids)
  double fourth_tolerance = 0.3;         // of the mean side, for the predicted fourth corner
  double planarity_tolerance = 0.2;      // of the mean side
  bool mixed_phases = false;             // also look for squares of one phase in a mix
  int mixed_neighbours = 18;             // ... among this many neighbours,
  double mixed_centre_tolerance = 0.18;  // ... rejecting a dot this near the centre
  std::size_t max_candidates = 64;
  bool missing_corner = false;  // only squares with their fourth corner missing (above)
  // Cells of the local lattice (sheared_squares) whose sides are stretched against each
  // other by at most this factor are candidates too (0: none).
  double max_stretch = 4.0;
  int sheared_neighbours = 16;  // ... whose sides go to this many nearest neighbours
  // Dense frames (dense_lattice_squares below): a dot's six nearest neighbours form the
  // whole lattice's ring when the longest is at most dense_ring_ratio times the
  // shortest and opposite and adjacent vectors close within dense_ring_tolerance of
  // their mean length; a frame is dense when dense_share of the dots tested from the
  // centre have such a ring.
  double dense_ring_ratio = 1.45;
  double dense_ring_tolerance = 0.35;
  double dense_share = 0.5;
};

// Corner k of a candidate: the point, or for a missing fourth corner (quad[2] = -1)
// the parallelogram of the other three, c1 + c3 - c0 (a lattice is locally affine).
inline Eigen::Vector3d corner_point(const Eigen::Matrix3Xd& points, const std::array<int, 4>& quad,
                                    int k) {
  if (quad[k] >= 0) return points.col(quad[k]);
  return points.col(quad[1]) + points.col(quad[3]) - points.col(quad[0]);
}

// Squares of one emission phase read off a dense frame (every phase lit: the whole
// lattice). There the phases interleave into one lattice with basis a, b (0.5 pitch
// across, one row down either way), whose six nearest neighbours of a dot, a, a + b,
// b and their opposites, are almost equally far (0.59 and 0.62 pitch). Among them the
// phase's own square is spanned by a - b (one column, 1 pitch) and 2 (a + b) (four
// rows, 1.24 pitch), reached by walking the ring's steps from the dot. Which ring
// vector is a + b (the column) cannot be told locally once the surface stretches the
// pattern by 5 %, so each dot with a dense ring gives three squares, one per choice;
// the search's fourth-corner gate and scoring reject the two wrong ones. Ordered from
// the cloud's centre outwards, wound like candidate_squares(), at most max_candidates;
// empty when the frame is not dense (see dense_share), as a frame of one phase or a
// mix of two has no such ring.
std::vector<std::array<int, 4>> dense_lattice_squares(const Eigen::Matrix3Xd& points,
                                                      const CandidateSquareOptions& opt = {});

// Cells of a stretched lattice: a pattern lit at a grazing angle lands on the surface
// stretched by up to 1 / cos(incidence) along one direction, which turns its unit
// squares into long, sheared parallelograms; the nearest neighbours and the square
// tests of candidate_squares() then find only the cells of the lattice's shortest
// basis, which are not images of the model's square. Any basis of a (locally affine)
// lattice spans a cell that holds no other dot, and the image of the square is one of
// them: a dot, two of its sheared_neighbours nearest neighbours, and the dot nearest
// the parallelogram's fourth corner (within fourth_tolerance of the shorter side),
// kept when no other dot near the surface lies inside or on the sides and its sides
// are stretched against each other (the ratio of the singular values of the two side
// vectors) by at most max_stretch. Per dot, from the cloud's centre outwards, its
// cells from the least stretched. Wound like candidate_squares(), no duplicates, at
// most max_candidates.
std::vector<std::array<int, 4>> sheared_squares(const Eigen::Matrix3Xd& points,
                                                const CandidateSquareOptions& opt = {});

// points: 3 x N. Returns corner index quadruples.
std::vector<std::array<int, 4>> candidate_squares(const Eigen::Matrix3Xd& points,
                                                  const CandidateSquareOptions& opt = {});

}  // namespace pt::pose
